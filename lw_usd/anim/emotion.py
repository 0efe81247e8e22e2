"""Emotion intensities over time, valence/arousal, and mixing with speech.

Channels are ``emotion:<name>`` with the basic emotions of
:data:`~lw_usd.anim.channels.EMOTIONS`, intensity in [0, 1]. The resolver turns them into
AUs (:data:`DEFAULT_EMOTION_AUS`, the "Wikipedia" column of spec-notes §3.2, or the FACS
helper's table) and then muscles.

Valence / arousal (Russell's circumplex). Each emotion sits at an angle in the
(valence, arousal) plane (:data:`CIRCUMPLEX`). A point ``(v, a)`` with radius
``r = min(1, hypot(v, a))`` and angle ``phi`` gives weights
``k_e = max(0, cos(phi - phi_e)) ** 4``, normalised to sum 1 and multiplied by ``r``: the
direction picks the (one or two) nearest emotions, the distance from neutral sets intensity.

Speech and emotion (:func:`split_face_regions`). Speech owns the mouth: every
``emotion:<name>`` becomes ``emotion:<name>:upper`` (brows, lids, nose: unchanged) and
``emotion:<name>:lower`` (mouth, jaw: multiplied by
``1 - (1 - lower_face_gain) * speaking``), so a smile fades to ``lower_face_gain`` of its
strength while the character talks and returns in the pauses.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from lw_usd.anim.channels import EMOTIONS, parse_channel
from lw_usd.anim.curves import Track, make_track
from lw_usd.errors import AnimationError

__all__ = [
    "CIRCUMPLEX",
    "DEFAULT_EMOTION_AUS",
    "emotions_from_valence_arousal",
    "emotion_track",
    "emotion_cue",
    "valence_arousal_tracks",
    "split_face_regions",
]

#: emotion -> (valence, arousal) direction on the circumplex (unit scale, approximate)
CIRCUMPLEX: dict[str, tuple[float, float]] = {
    "happiness": (0.85, 0.35),
    "surprise": (0.2, 0.95),
    "fear": (-0.5, 0.85),
    "anger": (-0.75, 0.65),
    "disgust": (-0.85, 0.25),
    "contempt": (-0.8, -0.1),
    "sadness": (-0.6, -0.7),
}

#: emotion -> {AU ("12" or "12:R"): intensity} (spec-notes §3.2, Wikipedia column;
#: contempt's unilateral R12A+R14A raised to 0.5 so that intensity 1 is visible)
DEFAULT_EMOTION_AUS: dict[str, dict[str, float]] = {
    "happiness": {"6": 1.0, "12": 1.0},
    "sadness": {"1": 1.0, "4": 1.0, "15": 1.0},
    "surprise": {"1": 1.0, "2": 1.0, "5": 0.4, "26": 1.0},
    "fear": {"1": 1.0, "2": 1.0, "4": 1.0, "5": 1.0, "7": 1.0, "20": 1.0, "26": 1.0},
    "anger": {"4": 1.0, "5": 1.0, "7": 1.0, "23": 1.0},
    "disgust": {"9": 1.0, "15": 1.0, "16": 1.0},
    "contempt": {"12:R": 0.5, "14:R": 0.5},
}

_ANG = {e: np.arctan2(a, v) for e, (v, a) in CIRCUMPLEX.items()}


def emotions_from_valence_arousal(valence: np.ndarray, arousal: np.ndarray, *,
                                  sharpness: float = 4.0) -> dict[str, np.ndarray]:
    """Emotion intensities for valence / arousal in [-1, 1].

    Parameters
    ----------
    valence, arousal : (f,) float64
    sharpness : float    exponent of the angular kernel (higher: fewer emotions mix)

    Returns
    -------
    dict emotion -> (f,) float64 in [0, 1], summing to ``min(1, hypot(v, a))``
    """
    v = np.atleast_1d(np.asarray(valence, np.float64))
    a = np.atleast_1d(np.asarray(arousal, np.float64))
    r = np.minimum(np.hypot(v, a), 1.0)
    phi = np.arctan2(a, v)
    k = {e: np.maximum(np.cos(phi - ang), 0.0) ** sharpness for e, ang in _ANG.items()}
    total = sum(k.values()) + 1e-12
    return {e: r * k[e] / total for e in EMOTIONS}


def emotion_track(name: str, keys: Sequence[Sequence], *, interp: str = "smooth") -> Track:
    """``emotion:<name>`` track from ``(time, intensity)`` keys (mode ``add``)."""
    if name not in EMOTIONS:
        raise AnimationError(f"expected an emotion in {', '.join(EMOTIONS)}, got {name!r}")
    return make_track(f"emotion:{name}", keys, interp=interp)


def emotion_cue(name: str, start: float, end: float, intensity: float, *, attack: float = 0.4,
                release: float = 0.6) -> Track:
    """An emotion that rises over ``attack`` s from ``start``, holds, and decays over
    ``release`` s, reaching 0 at ``end``."""
    if end <= start:
        raise AnimationError(f"emotion {name!r}: expected end > start, got {start}..{end}")
    a = min(attack, 0.5 * (end - start))
    r = min(release, 0.5 * (end - start))
    keys = [(start, 0.0), (start + a, intensity), (end - r, intensity), (end, 0.0)]
    if end - r <= start + a:
        keys = [(start, 0.0), (0.5 * (start + end), intensity), (end, 0.0)]
    return emotion_track(name, keys, interp="ease")


def valence_arousal_tracks(valence_keys: Sequence[Sequence], arousal_keys: Sequence[Sequence],
                           times: np.ndarray) -> list[Track]:
    """Emotion tracks sampled at ``times`` (seconds) from valence and arousal key lists."""
    from lw_usd.anim.curves import evaluate_track, sample_track

    t = np.asarray(times, np.float64)
    v = evaluate_track(make_track("valence", valence_keys, interp="smooth"), t)
    a = evaluate_track(make_track("arousal", arousal_keys, interp="smooth"), t)
    mix = emotions_from_valence_arousal(v, a)
    return [sample_track(f"emotion:{e}", t, mix[e]) for e in EMOTIONS if np.any(mix[e] > 0)]


def split_face_regions(channels: Mapping[str, np.ndarray], speaking: np.ndarray | None, *,
                       lower_face_gain: float = 0.35) -> dict[str, np.ndarray]:
    """Replace each whole-face ``emotion:<name>`` channel by ``:upper`` and ``:lower`` ones.

    Parameters
    ----------
    channels : mapping channel -> (f,) array (other channels are passed through)
    speaking : (f,) float64 in [0, 1], or None (no speech)
    lower_face_gain : float in [0, 1]
        Share of the emotion kept on the mouth while speaking.
    """
    if not 0.0 <= lower_face_gain <= 1.0:
        raise AnimationError(f"lower_face_gain: expected 0..1, got {lower_face_gain}")
    out: dict[str, np.ndarray] = {}
    for ch, val in channels.items():
        if not ch.startswith("emotion:") or parse_channel(ch).region is not None:
            out[ch] = out.get(ch, 0.0) + val
            continue
        gain = 1.0 if speaking is None else 1.0 - (1.0 - lower_face_gain) * np.asarray(speaking)
        for region, g in (("upper", 1.0), ("lower", gain)):
            key = f"{ch}:{region}"
            out[key] = out.get(key, 0.0) + val * g
    return out
