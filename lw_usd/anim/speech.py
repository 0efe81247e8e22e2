"""Phones -> visemes -> coarticulated articulatory parameters -> muscles and jaw.

Pipeline (data in ``data/visemes.json``):

1. :func:`to_visemes` maps a :class:`PhoneTimeline` (ARPAbet, Meta visemes, Rhubarb shapes
   or Preston Blair mouths) onto the 15 Meta visemes; diphthongs become two segments,
   ``HH`` borrows the next viseme with low dominance, unknown labels become ``sil``.
2. :func:`coarticulate` blends per-viseme targets of 8 articulatory parameters
   (:data:`PARAMS`) with Cohen-Massaro dominance functions
   ``D = alpha * exp(-theta * |tau|)`` (``theta`` anticipatory before the centre, carry-over
   after; ``|tau|`` measured outside a central plateau of a quarter of the segment; 0.4 s
   rest segments pad both ends), then
   forces full lip closure during bilabials (a max, not an average), shifts the visual track
   ``lead`` seconds ahead of the audio and rate-limits the jaw.
3. :func:`articulation_to_muscles` maps parameters to activations and jaw degrees with the
   ``articulation`` table.

:func:`make_speech` runs all three and returns tracks for :func:`~.curves.evaluate_tracks`.
Given the line's recording (``audio``, a WAV), text timing from the duration model is
aligned to the speech found in it (:func:`~.audio.align_timeline`) and the result carries an
:class:`~.performance.AudioRef` placing the file on the performance clock.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import numpy as np

from lw_usd.anim.audio import align_timeline, speech_segments
from lw_usd.anim.channels import MUSCLE_NAMES, VISEMES, expand_muscle
from lw_usd.anim.curves import Track, sample_track
from lw_usd.anim.performance import AudioRef
from lw_usd.anim.phonemes import strip_stress, text_to_timeline
from lw_usd.anim.timing import RHUBARB_SHAPES, PhoneTimeline
from lw_usd.errors import AnimationError

__all__ = [
    "PARAMS",
    "Speech",
    "load_viseme_data",
    "to_visemes",
    "coarticulate",
    "articulation_to_muscles",
    "speech_activity",
    "make_speech",
]

#: articulatory parameters, each in [0, 1]
PARAMS: tuple[str, ...] = ("jaw_open", "lip_open", "lip_round", "lip_spread", "upper_lip_raise",
                           "lower_lip_depress", "lip_press", "labiodental")
_VIDX = {v: i for i, v in enumerate(VISEMES)}


@lru_cache(maxsize=1)
def load_viseme_data() -> dict:
    """The parsed ``data/visemes.json`` with ``targets``/``alpha`` as (15, 8) arrays."""
    doc = json.loads(resources.files("lw_usd.anim").joinpath("data/visemes.json")
                     .read_text("utf-8"))
    if tuple(doc["params"]) != PARAMS:
        raise AnimationError(f"@visemes.json@: params: expected {PARAMS}, got {doc['params']}")
    doc["target_array"] = np.array([doc["targets"][v] for v in VISEMES], np.float64)
    doc["alpha_array"] = np.array([doc["alpha"][v] for v in VISEMES], np.float64)
    th = doc["theta"]
    doc["theta_array"] = np.array([th.get(v, th["default"]) for v in VISEMES], np.float64)
    return doc


@dataclass(frozen=True)
class Speech:
    """Speech animation ready to layer.

    Parameters
    ----------
    tracks : tuple of Track      ``muscle:*`` and ``jaw`` tracks (mode ``add``)
    activity : Track             channel ``speech:activity``, 1 while speaking, 0 in pauses
    phones : PhoneTimeline       the input phones (or shapes)
    visemes : PhoneTimeline      viseme segments after diphthong splitting
    audio : AudioRef or None     the line's recording on the performance clock
    """

    tracks: tuple[Track, ...]
    activity: Track
    phones: PhoneTimeline
    visemes: PhoneTimeline
    audio: AudioRef | None = None


def _alphabet(labels: tuple[str, ...]) -> str:
    s = set(labels)
    if s <= set(RHUBARB_SHAPES):
        return "rhubarb"
    if s <= set(load_viseme_data()["preston_blair"]):
        return "preston_blair"
    if s <= set(VISEMES):
        return "viseme"
    return "arpabet"


def to_visemes(timeline: PhoneTimeline, *, alphabet: str = "auto"
               ) -> tuple[PhoneTimeline, np.ndarray]:
    """Viseme segments of a phone timeline.

    Parameters
    ----------
    timeline : PhoneTimeline
    alphabet : {"auto", "arpabet", "viseme", "rhubarb", "preston_blair"}

    Returns
    -------
    visemes : PhoneTimeline      labels in VISEMES
    dominance_scale : (n,) float64   1, or ``hh_dominance`` for segments borrowed by HH
    """
    data = load_viseme_data()
    if alphabet == "auto":
        alphabet = _alphabet(timeline.labels)
    maps = {"rhubarb": data["rhubarb"], "preston_blair": data["preston_blair"],
            "viseme": {v: v for v in VISEMES}}
    if alphabet not in (*maps, "arpabet"):
        raise AnimationError(f"expected alphabet auto, arpabet, viseme, rhubarb or "
                             f"preston_blair, got {alphabet!r}")
    p2v, diph, split = data["phoneme_to_viseme"], data["diphthongs"], data["diphthong_split"]
    rows: list[tuple[float, float, str, float]] = []  # start, end, viseme, dominance scale
    for s, e, lab in zip(timeline.starts.tolist(), timeline.ends.tolist(), timeline.labels):
        if alphabet != "arpabet":
            rows.append((s, e, maps[alphabet].get(lab, "sil"), 1.0))
            continue
        ph = "sil" if lab == "sil" else strip_stress(lab.upper())
        if ph in diph:
            m = s + split * (e - s)
            rows += [(s, m, diph[ph][0], 1.0), (m, e, diph[ph][1], 1.0)]
            continue
        v = p2v.get(ph, "sil")
        rows.append((s, e, v, data["hh_dominance"] if v == "@next" else 1.0))
    labels = [r[2] for r in rows]
    for i in range(len(labels) - 1, -1, -1):  # HH takes the following viseme
        if labels[i] == "@next":
            labels[i] = labels[i + 1] if i + 1 < len(labels) else "sil"
    starts = np.array([r[0] for r in rows], np.float64)
    ends = np.array([r[1] for r in rows], np.float64)
    return (PhoneTimeline(starts, ends, tuple(labels), timeline.source),
            np.array([r[3] for r in rows], np.float64))


def _rate_limit(x: np.ndarray, max_step: float) -> np.ndarray:
    """Limit |x[i] - y[i-1]| to max_step (a sequential filter over a 1-D signal)."""
    y = x.tolist()
    for i in range(1, len(y)):
        lo, hi = y[i - 1] - max_step, y[i - 1] + max_step
        y[i] = lo if y[i] < lo else hi if y[i] > hi else y[i]
    return np.asarray(y)


def coarticulate(visemes: PhoneTimeline, times: np.ndarray, *,
                 dominance_scale: np.ndarray | None = None, lead: float = 0.04,
                 rate_limit: bool = True) -> np.ndarray:
    """Articulatory parameters over time (Cohen-Massaro dominance blending).

    Parameters
    ----------
    visemes : PhoneTimeline       labels in VISEMES (see :func:`to_visemes`)
    times : (t,) float64, seconds, uniformly spaced when ``rate_limit``
    dominance_scale : (n,) float64, optional
    lead : float, seconds         the visual track leads the audio by this much (20-60 ms)

    Returns
    -------
    (t, 8) float64 in [0, 1], columns in PARAMS order
    """
    data = load_viseme_data()
    t = np.asarray(times, np.float64) + lead
    n = len(visemes)
    if n == 0:
        return np.zeros((t.size, len(PARAMS)))
    # rest (sil) segments of 0.4 s before and after, so the face returns to neutral
    sil = _VIDX["sil"]
    vid = np.concatenate([[sil], [_VIDX[v] for v in visemes.labels], [sil]])
    s0 = np.concatenate([[visemes.starts[0] - 0.4], visemes.starts, [visemes.ends[-1]]])
    s1 = np.concatenate([[visemes.starts[0]], visemes.ends, [visemes.ends[-1] + 0.4]])
    c = 0.5 * (s0 + s1)
    half = 0.25 * (s1 - s0)  # plateau half-width
    scale = np.concatenate([[1.0], np.ones(n) if dominance_scale is None
                            else np.asarray(dominance_scale, np.float64), [1.0]])
    tgt = data["target_array"][vid]                          # (n, p)
    alpha = data["alpha_array"][vid] * scale[:, None]        # (n, p)
    th = data["theta_array"][vid]                            # (n, 2)
    rest = data["target_array"][_VIDX["sil"]]
    out = np.empty((t.size, len(PARAMS)))
    pidx = {p: j for j, p in enumerate(PARAMS)}
    forced = [(np.flatnonzero(vid == _VIDX[v]), rule) for v, rule in data["forced"].items()]
    core, edge0 = data["closure_core"], data["closure_edge_s"]
    for a in range(0, t.size, 512):                          # chunks bound the memory
        tc = t[a:a + 512]
        near = np.flatnonzero((s1 > tc[0] - 1.5) & (s0 < tc[-1] + 1.5))
        if near.size == 0:
            out[a:a + 512] = rest
            continue
        tau = c[near][None, :] - tc[:, None]                 # (tc, k) > 0 before centre
        dist = np.maximum(np.abs(tau) - half[near][None, :], 0.0)
        theta = np.where(tau >= 0, th[near, 0][None, :], th[near, 1][None, :])
        dom = alpha[near][None, :, :] * np.exp(-theta * dist)[:, :, None]   # (tc, k, p)
        num = np.einsum("tkp,kp->tp", dom, tgt[near]) + 1e-6 * rest
        out[a:a + 512] = num / (dom.sum(axis=1) + 1e-6)
        # bilabials / labiodentals: max over their segments of a flat-topped window
        o = out[a:a + 512]
        for segs, rule in forced:
            bl = np.intersect1d(near, segs)
            if bl.size == 0:
                continue
            w = 0.5 * core * (s1[bl] - s0[bl])
            edge = np.maximum(0.5 * (s1[bl] - s0[bl]) - w, 0.0) + edge0
            d = np.abs(tc[:, None] - c[bl][None, :]) - w[None, :]
            env = np.clip(1.0 - np.maximum(d, 0.0) / edge[None, :], 0.0, 1.0)
            env = (env * env * (3 - 2 * env)).max(axis=1)
            target = tgt[bl[0]]  # one viseme: every segment has the same target
            for name in rule["max"]:
                j = pidx[name]
                o[:, j] = np.maximum(o[:, j], env * target[j])
            for name in rule["zero"]:
                o[:, pidx[name]] *= 1.0 - env
            jb = rule["jaw_blend"] * env
            o[:, 0] = (1 - jb) * o[:, 0] + jb * target[0]
    if rate_limit and t.size > 1:
        dt = float(t[1] - t[0])
        out[:, 0] = _rate_limit(out[:, 0], data["jaw_rate_per_s"] * dt)
    return np.clip(out, 0.0, 1.0)


def articulation_to_muscles(params: np.ndarray, *, intensity: float = 1.0
                            ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Muscle activations and jaw degrees for articulatory parameters.

    Parameters
    ----------
    params : (t, 8) float64, PARAMS order
    intensity : float    overall gain (1 = normal articulation)

    Returns
    -------
    muscles : dict name -> (t,) float64 (only muscles the table uses)
    jaw : (t,) float64, degrees
    """
    table = load_viseme_data()["articulation"]
    p = np.asarray(params, np.float64) * intensity
    muscles: dict[str, np.ndarray] = {}
    jaw = np.zeros(p.shape[0])
    for j, name in enumerate(PARAMS):
        for target, w in table.get(name, {}).items():
            if target == "jaw":
                jaw = jaw + w * p[:, j]
                continue
            for m in expand_muscle(target):
                muscles[m] = muscles.get(m, 0.0) + w * p[:, j]
    return {m: np.clip(v, 0.0, 1.0) for m, v in muscles.items()}, jaw


def speech_activity(visemes: PhoneTimeline, times: np.ndarray, *, ramp: float = 0.15
                    ) -> np.ndarray:
    """(t,) float64 in [0, 1]: 1 inside non-silent segments, ramping over ``ramp`` s."""
    t = np.asarray(times, np.float64)
    act = np.zeros(t.size)
    for s, e, lab in zip(visemes.starts, visemes.ends, visemes.labels):
        if lab == "sil":
            continue
        d = np.maximum(np.maximum(s - t, t - e), 0.0)
        act = np.maximum(act, np.clip(1.0 - d / ramp, 0.0, 1.0))
    return act


def make_speech(source: str | PhoneTimeline, *, start: float = 0.0, lead: float = 0.04,
                intensity: float = 1.0, words_per_minute: float | None = None,
                alphabet: str = "auto", rate: float = 120.0,
                audio: str | os.PathLike | None = None) -> Speech:
    """Speech tracks from text or a phone timeline.

    Parameters
    ----------
    source : str (text to speak) or PhoneTimeline (e.g. from :mod:`.timing`)
    start : float, seconds    text: time of the first phone; timeline: added to its times
    lead : float, seconds     visual lead over the audio, 0.02-0.06 typical
    intensity : float         articulation gain
    words_per_minute : float, optional   text only
    rate : float, Hz          internal sampling rate of the generated tracks
    audio : path of a WAV, optional
        The line's recording. Text: the duration-model phones are aligned to the speech
        found in the file (:func:`~.audio.speech_segments`, :func:`~.audio.align_timeline`)
        and ``start`` is where its speech onset falls, so the file plays from
        ``start - onset``. Timeline: its times are taken as times in the file, which plays
        from ``start``. Requires ``lead`` in 0.02..0.06.
    """
    if not 0.0 <= lead <= 0.2:
        raise AnimationError(f"speech lead: expected 0..0.2 seconds, got {lead}")
    if audio is not None and not 0.02 <= lead <= 0.06:
        raise AnimationError(f"speech lead: expected 0.02..0.06 seconds with audio, got {lead}")
    ref = None
    if isinstance(source, str):
        phones = text_to_timeline(source, start=start, words_per_minute=words_per_minute)
        if audio is not None and len(phones):
            seg = speech_segments(audio)
            aligned = align_timeline(phones, seg)
            shift = start - float(seg[0, 0])
            phones = PhoneTimeline(aligned.starts + shift, aligned.ends + shift,
                                   aligned.labels, aligned.source)
            ref = AudioRef(os.fspath(audio), shift)
    else:
        phones = PhoneTimeline(source.starts + start, source.ends + start, source.labels,
                               source.source)
        if audio is not None:
            ref = AudioRef(os.fspath(audio), float(start))
    vis, scale = to_visemes(phones, alphabet=alphabet)
    if len(vis) == 0:
        t = np.array([start, start + 1.0])
    else:
        t = np.arange(vis.starts[0] - 0.5, vis.ends[-1] + 0.5, 1.0 / rate)
    params = coarticulate(vis, t, dominance_scale=scale, lead=lead)
    muscles, jaw = articulation_to_muscles(params, intensity=intensity)
    tracks = [sample_track(f"muscle:{m}", t, muscles[m]) for m in MUSCLE_NAMES if m in muscles]
    tracks.append(sample_track("jaw", t, jaw))
    act = sample_track("speech:activity", t, speech_activity(vis, t + lead))
    return Speech(tuple(tracks), act, phones, vis, ref)
