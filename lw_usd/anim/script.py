"""The animation script format (TOML or JSON) and its compiler.

A script is checked against ``data/script.schema.json`` (by :mod:`.schema`, no third-party
validator) and then semantically (channel names, key order, vector widths, files). Every
error is an :class:`~lw_usd.errors.AnimationError` naming ``@file@``, the key path
(``track[1].keys[2]``, indices from 0) and what was expected and got. See
``docs/animation.md`` for the format; a minimal script::

    fps = 24
    duration = 3.0
    seed = 1
    [blink]
    [speech]
    text = "Hello there."
    [[emotion]]
    name = "happiness"
    intensity = 0.6
    [[track]]
    channel = "au:2"
    keys = [[0.0, 0.0], [1.0, 0.8, "ease"], [2.0, 0.0]]

:func:`compile_script` turns it into a :class:`~.performance.Performance`. ``au:*``,
``emotion:*`` and ``viseme:*`` channels go through a *resolver*
(``resolver(channels) -> (muscles, jaw_degrees)``, default :func:`.resolve.make_resolver`);
``muscle:*`` and ``jaw`` tracks then layer on top of what the resolver produced.
"""

from __future__ import annotations

import json
import math
import os
import tomllib
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from lw_usd.anim.audio import find_espeak, synthesize_speech
from lw_usd.anim.channels import MUSCLE_BASES, MUSCLE_NAMES, POSE_CHANNELS, parse_channel
from lw_usd.anim.curves import Track, evaluate_track, evaluate_tracks, make_track
from lw_usd.anim.emotion import (
    emotion_cue,
    emotion_track,
    split_face_regions,
    valence_arousal_tracks,
)
from lw_usd.anim.performance import AudioRef, Performance, make_frames, make_performance_data
from lw_usd.anim.periodic import (
    BlinkParams,
    blink_track,
    breathing_tracks,
    saccade_track,
    sample_blinks,
    sample_swallows,
    swallow_tracks,
    talking_spans,
)
from lw_usd.anim.phonemes import load_phone_data
from lw_usd.anim.resolve import make_resolver
from lw_usd.anim.schema import check_schema
from lw_usd.anim.speech import Speech, make_speech
from lw_usd.anim.timing import AnimationWarning, read_textgrid, read_timeline
from lw_usd.errors import AnimationError, OutputError

__all__ = ["Resolver", "load_script", "check_script", "compile_script", "tracks_to_performance",
           "Performance", "AudioRef"]

#: ``resolver(channels) -> (muscles, jaw_degrees)``
Resolver = Callable[[Mapping[str, np.ndarray]], tuple[Mapping[str, np.ndarray], np.ndarray]]
_SYMBOLIC = ("au", "emotion", "viseme")


def load_script(source: str | Path | Mapping) -> tuple[dict, str, Path]:
    """Parse a script file (``.toml`` or ``.json``) or take a dict.

    Returns
    -------
    doc : dict
    where : str     ``@path@`` (or ``@<dict>@``) for messages
    base_dir : Path  directory relative paths in the script refer to
    """
    if isinstance(source, Mapping):
        doc = dict(source)
        _check_finite(doc, "", "@<dict>@")
        return doc, "@<dict>@", Path.cwd()
    path = Path(source)
    where = f"@{path}@"
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise AnimationError(f"{where}: expected a readable script file, got {exc.strerror}"
                             ) from None
    text = raw.decode("utf-8", errors="replace")
    if path.suffix.lower() == ".json":
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise AnimationError(f"{where}:{exc.lineno}: expected JSON, got {exc.msg}") from None
    else:
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise AnimationError(f"{where}: expected TOML, got {exc}") from None
    if not isinstance(doc, dict):
        raise AnimationError(f"{where}: expected a table at the top level, got {_kind(doc)}")
    _check_finite(doc, "", where)
    return doc, where, path.parent


def _check_finite(node, path: str, where: str) -> None:
    """Every number of a script is finite (TOML and Python's JSON read ``nan`` and ``inf``,
    which no key means): else an error naming the key, e.g. ``speech.start``."""
    if isinstance(node, dict):
        for k, v in node.items():
            _check_finite(v, f"{path}.{k}" if path else str(k), where)
    elif isinstance(node, list):
        for i, v in enumerate(node):
            _check_finite(v, f"{path}[{i}]", where)
    elif isinstance(node, float) and not math.isfinite(node):
        raise AnimationError(f"{where}: {path}: expected a finite number, got {node}")


def _kind(v) -> str:
    return type(v).__name__


def _keys(raw: Sequence, channel: str, where: str, path: str, fps: float, frames: bool
          ) -> list[tuple]:
    width = POSE_CHANNELS.get(channel, 1)
    out = []
    for i, k in enumerate(raw):
        v = k[1]
        got = len(v) if isinstance(v, list) else 1
        if got != width or (width > 1) != isinstance(v, list):
            what = f"a list of {width} numbers" if width > 1 else "a number"
            raise AnimationError(f"{where}: {path}[{i}][1]: expected {what} for channel "
                                 f"{channel!r}, got {v!r}")
        t = k[0] / fps if frames else k[0]
        out.append((t, v, *k[2:]))
    for i in range(1, len(out)):
        if out[i][0] <= out[i - 1][0]:
            raise AnimationError(f"{where}: {path}[{i}][0]: expected a time after "
                                 f"{raw[i - 1][0]}, got {raw[i][0]}")
    return out


def check_script(source: str | Path | Mapping) -> dict:
    """Check a script (schema, then semantics) and return the parsed document.

    Raises
    ------
    AnimationError
        Naming the file, the key path, what was expected and what was got.
    """
    doc, where, base = load_script(source)
    _check_doc(doc, where, base)
    return doc


def _check_doc(doc: dict, where: str, base: Path) -> None:
    check_schema(doc, where=where)
    fps = float(doc.get("fps", 24.0))
    if "duration" in doc and "frames" in doc:
        raise AnimationError(f"{where}: frames: expected either duration or frames, got both")
    if "frames" in doc and doc["frames"][1] < doc["frames"][0]:
        raise AnimationError(f"{where}: frames: expected [first, last] with first <= last, "
                             f"got {doc['frames']}")
    for i, tr in enumerate(doc.get("track", [])):
        path = f"track[{i}]"
        parse_channel(tr["channel"], where=f"{where}: {path}.channel")
        _keys(tr["keys"], tr["channel"], where, f"{path}.keys", fps, tr.get("units") == "frames")
    for path, sp in _speech_tables(doc):
        if ("text" in sp) == ("timing" in sp):
            raise AnimationError(f"{where}: {path}: expected exactly one of 'text' or 'timing', "
                                 f"got {'both' if 'text' in sp else 'neither'}")
        if "timing" in sp and not (base / sp["timing"]).is_file():
            raise AnimationError(f"{where}: {path}.timing: expected an existing file, got "
                                 f"@{base / sp['timing']}@")
        if sp.get("audio", "none") not in ("auto", "none"):
            if not (base / sp["audio"]).is_file():
                raise AnimationError(f"{where}: {path}.audio: expected 'auto', 'none' or an "
                                     f"existing WAV file, got @{base / sp['audio']}@")
        if _wants_audio(sp) and not 0.02 <= sp.get("lead", 0.04) <= 0.06:
            raise AnimationError(f"{where}: {path}.lead: expected 0.02..0.06 seconds with "
                                 f"audio = {sp['audio']!r}, got {sp['lead']}")
    voiced = [p for p, sp in _speech_tables(doc) if _wants_audio(sp)]
    if len(voiced) > 1 or (voiced and "audio" in doc):
        got = ", ".join(f"{p}.audio" for p in voiced) + (", audio" if "audio" in doc else "")
        raise AnimationError(f"{where}: {voiced[-1]}.audio: expected one sound track (top-level "
                             f"'audio' or one speech line's 'audio'), got {got}")
    for i, em in enumerate(doc.get("emotion", [])):
        path = f"emotion[{i}]"
        va = "valence" in em or "arousal" in em
        if va and not ("valence" in em and "arousal" in em):
            raise AnimationError(f"{where}: {path}: expected both 'valence' and 'arousal', got "
                                 f"only {'valence' if 'valence' in em else 'arousal'}")
        if va == ("name" in em):
            raise AnimationError(f"{where}: {path}: expected 'name' or 'valence'+'arousal', got "
                                 f"{'both' if va else 'neither'}")
        if "name" in em and ("keys" in em) == ("intensity" in em):
            raise AnimationError(f"{where}: {path}: expected exactly one of 'keys' or "
                                 f"'intensity', got {'both' if 'keys' in em else 'neither'}")
        for name in ("keys", "valence", "arousal"):
            if name in em:
                _keys(em[name], "emotion", where, f"{path}.{name}", fps, False)
        if "end" in em and em["end"] <= em.get("start", 0.0):
            raise AnimationError(f"{where}: {path}.end: expected > start "
                                 f"({em.get('start', 0.0)}), got {em['end']}")


def _toggle(doc: dict, name: str) -> dict | None:
    v = doc.get(name)
    if v is None or v is False:
        return None
    if v is True:
        return {}
    return None if v.get("enabled", True) is False else v


def _expand_sides(track: Track) -> list[Track]:
    c = track.channel
    if c.startswith("muscle:") and c[7:] in MUSCLE_BASES:
        return [replace(track, channel=f"{c}_{s}") for s in ("L", "R")]
    return [track]


def tracks_to_performance(tracks: Sequence[Track], fps: float, frames: np.ndarray, *,
                          resolver: Resolver | None = None, speaking: np.ndarray | None = None,
                          lower_face_gain: float = 0.35, audio: AudioRef | None = None
                          ) -> Performance:
    """Evaluate tracks on frames, resolve symbolic channels and assemble a Performance.

    Parameters
    ----------
    tracks : sequence of Track (``speech:*`` tracks are ignored)
    fps : float
    frames : (f,) float64 frame numbers
    resolver : callable, optional     default :func:`.resolve.make_resolver` ``()``
    speaking : (f,) float64 in [0, 1], optional   speech activity (emotion attenuation)
    lower_face_gain : float           see :func:`.emotion.split_face_regions`
    audio : AudioRef, optional
    """
    frames = np.asarray(frames, np.float64)
    times = frames / fps
    symbolic = [t for t in tracks if t.channel.split(":")[0] in _SYMBOLIC]
    direct = [x for t in tracks if t.channel.split(":")[0] in ("muscle", *POSE_CHANNELS)
              for x in _expand_sides(t)]
    ch = {k: np.clip(v, 0.0, 1.0) for k, v in evaluate_tracks(symbolic, times).items()}
    ch = split_face_regions(ch, speaking, lower_face_gain=lower_face_gain)
    base: dict[str, np.ndarray] = {}
    if ch:
        muscles, jaw = (resolver or make_resolver())(ch)
        base = {f"muscle:{m}": np.asarray(v, np.float64) for m, v in muscles.items()}
        base["jaw"] = np.asarray(jaw, np.float64)
    out = evaluate_tracks(direct, times, base=base, widths=POSE_CHANNELS)
    muscles = {m: out[f"muscle:{m}"] for m in MUSCLE_NAMES if f"muscle:{m}" in out}
    return make_performance_data(fps, frames, muscles, out.get("jaw"), out.get("neck"),
                                 out.get("gaze"), audio)


def _speech_tables(doc: dict) -> list[tuple[str, dict]]:
    sp = doc.get("speech")
    if sp is None:
        return []
    if isinstance(sp, dict):
        return [("speech", sp)]
    return [(f"speech[{i}]", x) for i, x in enumerate(sp)]


def _wants_audio(sp: dict) -> bool:
    """Whether a speech line may carry a sound track (a file, or 'auto' for text)."""
    mode = sp.get("audio", "none")
    return mode not in ("auto", "none") or (mode == "auto" and "text" in sp)


def _inputs(doc: dict, source, base: Path) -> list[Path]:
    files = [Path(source)] if isinstance(source, str | Path) else []
    if isinstance(doc.get("audio"), str | dict):
        a = doc["audio"]
        files.append(base / (a if isinstance(a, str) else a["path"]))
    for _, sp in _speech_tables(doc):
        files += [base / sp[k] for k in ("timing", "audio")
                  if sp.get(k, "none") not in ("auto", "none")]
    return files


def _line_audio(sp: dict, path: str, where: str, dest: Path | None, inputs: list[Path]
                ) -> Path | None:
    """The WAV of a speech line: its file, a synthesized one ('auto'), or None."""
    mode = sp.get("audio", "none")
    if mode not in ("auto", "none"):
        return None  # resolved by the caller (relative to the script)
    if not _wants_audio(sp):
        return None
    if dest is None:
        warnings.warn(f"{where}: {path}.audio: 'auto' has no WAV to write (pass audio_path); "
                      f"speech timing from the duration model", AnimationWarning, stacklevel=3)
        return None
    if find_espeak() is None:
        warnings.warn(f"{where}: {path}.audio: espeak-ng not found; speech timing from the "
                      f"duration model, no audio", AnimationWarning, stacklevel=3)
        return None
    for src in inputs:
        if src.resolve() == dest.resolve():
            raise OutputError(f"{where}: {path}.audio: refusing to overwrite the input @{src}@ "
                              f"with synthesized speech")
    wpm = sp.get("words_per_minute") or load_phone_data()["words_per_minute"]
    return synthesize_speech(sp["text"], dest, voice=sp.get("voice", "en-us"),
                             words_per_minute=wpm)


def _speech(sp: dict, base: Path, fps: float, wav: Path | None = None) -> Speech:
    opts = {k: sp[k] for k in ("lead", "intensity") if k in sp}
    if sp.get("audio", "none") not in ("auto", "none"):
        wav = base / sp["audio"]
    if "text" in sp:
        speech = make_speech(sp["text"], start=sp.get("start", 0.0),
                             words_per_minute=sp.get("words_per_minute"), audio=wav, **opts)
    else:
        path = base / sp["timing"]
        if path.suffix.lower() == ".textgrid" and "tier" in sp:
            timeline = read_textgrid(path, tier=sp["tier"])
        else:
            timeline = read_timeline(path, fps=fps)
        speech = make_speech(timeline, start=sp.get("start", 0.0),
                             alphabet=sp.get("alphabet", "auto"), audio=wav, **opts)
    if speech.audio is not None:  # AudioRef paths are relative to the script
        rel = sp["audio"] if sp["audio"] != "auto" else Path(os.path.relpath(
            os.path.abspath(wav), os.path.abspath(base))).as_posix()
        speech = replace(speech, audio=AudioRef(rel, speech.audio.offset))
    return speech


def _idle_tracks(doc: dict, t0: float, t1: float, spans: tuple, seed: int) -> list[Track]:
    """Blinks, swallows, breathing and saccades the script asks for (one rng stream each)."""

    def rng(k: int) -> np.random.Generator:
        return np.random.default_rng([seed, k])

    final: list[Track] = []
    state = doc.get("state", "rest")
    if (b := _toggle(doc, "blink")) is not None:
        params = BlinkParams(**{k: b[k] for k in ("double_probability", "incomplete_probability")
                                if k in b})
        ev = sample_blinks(t0, t1, rng=rng(1), state=state, spans=spans, params=params,
                           rate_scale=b.get("rate_scale", 1.0))
        final.append(blink_track(ev))
    if (s := _toggle(doc, "swallow")) is not None:
        on, du = sample_swallows(t0, t1, rng=rng(2), spans=spans,
                                 mean_interval=s.get("mean_interval", 60.0))
        final += swallow_tracks(on, du, strength=s.get("strength", 1.0))
    if (br := _toggle(doc, "breathing")) is not None:
        final += breathing_tracks(t0, t1, rng=rng(3), rate_per_min=br.get("rate", 15.0),
                                  amplitude=br.get("amplitude", 1.0))
    if (sc := _toggle(doc, "saccades")) is not None:
        final.append(saccade_track(t0, t1, rng=rng(4), state=state, spans=spans,
                                   amplitude=sc.get("amplitude", 4.0)))
    return final


def compile_script(source: str | Path | Mapping, resolver: Resolver | None = None, *,
                   au_table: Mapping | None = None, emotion_table: Mapping | None = None,
                   audio_path: str | os.PathLike | None = None) -> Performance:
    """Compile a script into a :class:`Performance`.

    Parameters
    ----------
    source : path of a ``.toml`` / ``.json`` script, or the parsed dict
    resolver : callable ``(channels) -> (muscles, jaw)``, optional
        Default: ``make_resolver(au_table, emotion_table=emotion_table)``.
    au_table, emotion_table : optional tables for the default resolver
    audio_path : path, optional
        Where a speech line with ``audio = "auto"`` is synthesized (when espeak-ng is on
        PATH); default ``<script stem>.wav`` beside a script file. Without espeak-ng, or
        for a dict without ``audio_path``, such a line keeps duration-model timing and an
        :class:`~.timing.AnimationWarning` says so.

    Raises
    ------
    AnimationError
        Invalid script (file, key path, expected vs got), unreadable timing or WAV file,
        espeak-ng failing.
    OutputError
        The synthesized WAV would overwrite one of the script's inputs.
    """
    doc, where, base = load_script(source)
    _check_doc(doc, where, base)
    if audio_path is not None:
        dest: Path | None = Path(audio_path)
    else:
        dest = base / f"{Path(source).stem}.wav" if isinstance(source, str | Path) else None
    fps = float(doc.get("fps", 24.0))
    seed = int(doc.get("seed", 0))
    user: list[Track] = []  # [[track]] entries layer last, over every generator
    for i, tr in enumerate(doc.get("track", [])):
        keys = _keys(tr["keys"], tr["channel"], where, f"track[{i}].keys", fps,
                     tr.get("units") == "frames")
        user.append(make_track(tr["channel"], keys, interp=tr.get("interp", "linear"),
                               mode=tr.get("mode", "add"), weight=tr.get("weight", 1.0),
                               extrapolate=tr.get("extrapolate", "hold")))
    tracks: list[Track] = []
    inputs = _inputs(doc, source, base)
    speeches = [_speech(sp, base, fps, _line_audio(sp, p, where, dest, inputs))
                for p, sp in _speech_tables(doc)]
    spans: tuple = ()
    for speech in speeches:
        tracks += speech.tracks
        spans += talking_spans(speech.visemes)
    for em in doc.get("emotion", []):
        if "name" in em and "keys" in em:
            tracks.append(emotion_track(em["name"], em["keys"], interp=em.get("interp", "smooth")))
    if "frames" in doc:
        frames = make_frames(fps, frame_range=tuple(doc["frames"]))
    else:
        duration = doc.get("duration")
        if duration is None:
            ends = [float(t.times[-1]) for t in tracks + user]
            ends += [float(e["end"]) for e in doc.get("emotion", []) if "end" in e]
            ends += [float(sp.visemes.ends[-1]) + 0.5 for sp in speeches if len(sp.visemes)]
            if not ends or max(ends) <= 0:
                raise AnimationError(f"{where}: duration: expected 'duration' or 'frames' "
                                     f"(nothing to infer it from), got none")
            duration = max(ends)
        frames = make_frames(fps, duration=duration)
    times = frames / fps
    t0, t1 = float(times[0]), float(times[-1])
    for k, sp in enumerate(speeches):     # speech past the last frame would be cut unsaid
        said = [i for i, lab in enumerate(sp.visemes.labels) if lab != "sil"]
        end = float(sp.visemes.ends[said[-1]]) if said else t0
        if end > t1 + 0.5 / fps:
            line = f"speech line {k + 1}" if len(speeches) > 1 else "the speech"
            at = "" if where == "@<dict>@" else f"{where}: "   # a shortcut: no file
            warnings.warn(f"{at}{line} ends at {end:.2f} s, after the last frame "
                          f"({t1:.2f} s): its last {end - t1:.2f} s are cut (a longer "
                          f"duration keeps them)", AnimationWarning, stacklevel=2)
    final = list(tracks)
    for em in doc.get("emotion", []):
        if "intensity" in em:  # a cue; without 'end' it lasts past the last frame
            final.append(emotion_cue(em["name"], float(em.get("start", 0.0)),
                                     float(em.get("end", t1 + 1.0)), em["intensity"],
                                     attack=em.get("attack", 0.4), release=em.get("release", 0.6)))
        elif "valence" in em:
            final += valence_arousal_tracks(em["valence"], em["arousal"], times)
    final += _idle_tracks(doc, t0, t1, spans, seed)
    audio = doc.get("audio")
    if isinstance(audio, str):
        audio = AudioRef(audio, 0.0)
    elif isinstance(audio, dict):
        audio = AudioRef(audio["path"], float(audio.get("offset", 0.0)))
    audio = next((sp.audio for sp in speeches if sp.audio is not None), audio)
    speaking = None
    if speeches:
        speaking = np.max([evaluate_track(sp.activity, times) for sp in speeches], axis=0)
    if resolver is None:
        resolver = make_resolver(au_table, emotion_table=emotion_table)
    gains = [sp["lower_face_gain"] for _, sp in _speech_tables(doc) if "lower_face_gain" in sp]
    gain = gains[0] if gains else 0.35
    try:
        return tracks_to_performance(final + user, fps, frames, resolver=resolver,
                                     speaking=speaking, lower_face_gain=gain, audio=audio)
    except AnimationError as exc:  # resolver errors (unknown AU, ...) gain the file name
        if str(exc).startswith(where):
            raise
        raise AnimationError(f"{where}: {exc}") from exc
