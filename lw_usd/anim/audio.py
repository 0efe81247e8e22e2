"""Speech audio: synthesis with espeak-ng, speech detection in WAV files, alignment.

Pure python and numpy (``subprocess``, ``wave``; never ``pxr``).

- :func:`synthesize_speech` runs the ``espeak-ng`` program (no shell; text on stdin) and
  writes a WAV atomically (a temporary file beside the target, renamed on success).
- :func:`read_wav` reads PCM WAV (8/16/24/32-bit integer, any channel count, mixed to mono).
- :func:`speech_segments` finds the voiced chunks of a WAV from its amplitude envelope
  (5 ms RMS frames; threshold relative to the peak and the noise floor; gaps shorter than
  ``min_gap`` are bridged, blips shorter than ``min_voiced`` dropped), and
  :func:`speech_span` the onset of the first and offset of the last.
- :func:`align_timeline` maps a duration-model phone timeline onto those chunks: each
  phrase (phones between pauses) is stretched onto one voiced chunk when the pauses of the
  text can be matched to the longest silent gaps of the audio, otherwise the whole line is
  stretched linearly so its first and last phones match the speech span.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import wave
from pathlib import Path

import numpy as np

from lw_usd.anim.performance import AudioRef
from lw_usd.anim.timing import PhoneTimeline
from lw_usd.errors import AnimationError
from lw_usd.procs import create_temporary

__all__ = [
    "ESPEAK_PROGRAM",
    "find_espeak",
    "synthesize_speech",
    "read_wav",
    "wav_duration",
    "speech_segments",
    "speech_span",
    "align_timeline",
    "relocate_audio",
]

#: name of the synthesizer program looked up on PATH
ESPEAK_PROGRAM = "espeak-ng"
_WPM_RANGE = (80.0, 450.0)  # what espeak-ng accepts for -s


def find_espeak(espeak: str | os.PathLike | None = None) -> str | None:
    """The espeak-ng executable: ``espeak`` if given (a path or a name on PATH), else
    ``espeak-ng`` on PATH; None when not found."""
    return shutil.which(os.fspath(espeak) if espeak is not None else ESPEAK_PROGRAM)


def synthesize_speech(text: str, wav_path: str | os.PathLike, *, voice: str = "en-us",
                      words_per_minute: float = 210.0,
                      espeak: str | os.PathLike | None = None) -> Path:
    """Speak ``text`` into a WAV file with espeak-ng (mono 16-bit PCM, 22050 Hz).

    The same text, voice, rate and espeak-ng build give the same bytes. The file appears
    only complete: espeak-ng writes a temporary file beside ``wav_path`` that is renamed
    over it on success and removed on failure.

    Parameters
    ----------
    text : str                  the line (UTF-8; passed on stdin, never through a shell)
    wav_path : path             the WAV to write (its folder must exist)
    voice : str                 espeak-ng voice (``-v``), e.g. ``en-us``, ``en-gb``
    words_per_minute : float    speaking rate (``-s``), 80..450
    espeak : path, optional     the executable (default ``espeak-ng`` on PATH)

    Returns
    -------
    Path   ``wav_path``

    Raises
    ------
    AnimationError
        espeak-ng missing, failing (the command and its first error line) or producing no
        audio; bad rate, voice or empty text; unwritable folder.
    """
    out = Path(wav_path)
    if not text or not text.strip():
        raise AnimationError(f"@{out}@: expected text to speak, got {text!r}")
    wpm = float(words_per_minute)
    if not _WPM_RANGE[0] <= wpm <= _WPM_RANGE[1]:
        raise AnimationError(f"@{out}@: words_per_minute: expected {_WPM_RANGE[0]:g}.."
                             f"{_WPM_RANGE[1]:g} for espeak-ng, got {wpm:g}")
    if not voice or voice.startswith("-") or any(c.isspace() for c in voice):
        raise AnimationError(f"@{out}@: voice: expected an espeak-ng voice name such as "
                             f"'en-us', got {voice!r}")
    exe = find_espeak(espeak)
    if exe is None:
        raise AnimationError(f"@{out}@: expected the {espeak or ESPEAK_PROGRAM!r} program to "
                             f"synthesize speech, got none on PATH (install espeak-ng, or "
                             f"use audio 'none' for duration-model timing)")
    if not out.parent.is_dir():
        raise AnimationError(f"@{out}@: expected an existing output folder, got none")
    try:
        tmp = create_temporary(out, ".wav")
    except OSError as exc:
        raise AnimationError(f"@{out}@: expected a writable folder, got {exc.strerror}"
                             ) from None
    cmd = [exe, "-b", "1", "-v", voice, "-s", str(int(round(wpm))), "-w", str(tmp)]
    shown = " ".join([ESPEAK_PROGRAM if espeak is None else os.fspath(espeak), "-b", "1",
                      "-v", voice, "-s", str(int(round(wpm))), "-w", str(out)])
    try:
        try:
            run = subprocess.run(cmd, input=text.encode("utf-8"), capture_output=True,
                                 timeout=300, check=False)
        except (OSError, subprocess.SubprocessError) as exc:
            raise AnimationError(f"@{out}@: `{shown}` failed: {exc}") from None
        msg = _first_line(run.stderr) or _first_line(run.stdout)
        if run.returncode != 0:
            raise AnimationError(f"@{out}@: `{shown}` exited with status {run.returncode}: "
                                 f"{msg or 'no message'}")
        if msg.lower().startswith("error"):  # some failures still exit 0
            raise AnimationError(f"@{out}@: `{shown}` failed: {msg}")
        try:
            with wave.open(str(tmp), "rb") as w:
                frames = w.getnframes()
        except (wave.Error, EOFError, OSError) as exc:
            raise AnimationError(f"@{out}@: `{shown}`: expected a WAV file, got {exc}"
                                 ) from None
        if frames == 0:
            raise AnimationError(f"@{out}@: `{shown}`: expected audio, got an empty WAV")
        try:
            os.replace(tmp, out)
        except OSError as exc:
            raise AnimationError(f"@{out}@: expected a writable WAV path, got "
                                 f"{exc.strerror}") from None
    finally:
        if tmp.exists():
            tmp.unlink()
    return out


def _first_line(data: bytes) -> str:
    for line in data.decode("utf-8", errors="replace").splitlines():
        if line.strip():
            return line.strip()
    return ""


def read_wav(wav_path: str | os.PathLike) -> tuple[np.ndarray, float]:
    """Samples of a PCM WAV file, mixed to mono.

    Returns
    -------
    samples : (n,) float64 in [-1, 1]
    rate : float, Hz

    Raises
    ------
    AnimationError  missing file, not a PCM WAV (compressed or float WAVs are refused)
    """
    path = Path(wav_path)
    try:
        with wave.open(str(path), "rb") as w:
            ch, width, rate, n = w.getnchannels(), w.getsampwidth(), w.getframerate(), \
                w.getnframes()
            raw = w.readframes(n)
    except FileNotFoundError:
        raise AnimationError(f"@{path}@: expected a WAV file, got no such file") from None
    except (wave.Error, EOFError, OSError) as exc:
        raise AnimationError(f"@{path}@: expected a PCM WAV file, got {exc}") from None
    n = len(raw) // (width * ch)
    if width == 1:
        x = (np.frombuffer(raw, np.uint8, n * ch).astype(np.float64) - 128.0) / 128.0
    elif width in (2, 4):
        x = np.frombuffer(raw, f"<i{width}", n * ch).astype(np.float64) / 2.0 ** (8 * width - 1)
    elif width == 3:
        b = np.frombuffer(raw, np.uint8, n * ch * 3).reshape(-1, 3).astype(np.int32)
        v = b[:, 0] | (b[:, 1] << 8) | (b[:, 2] << 16)
        x = np.where(v >= 1 << 23, v - (1 << 24), v).astype(np.float64) / 2.0 ** 23
    else:
        raise AnimationError(f"@{path}@: expected 8, 16, 24 or 32-bit PCM, got "
                             f"{8 * width}-bit samples")
    return x.reshape(n, ch).mean(axis=1), float(rate)


def wav_duration(wav_path: str | os.PathLike) -> float:
    """Length of a WAV file in seconds (header only)."""
    path = Path(wav_path)
    try:
        with wave.open(str(path), "rb") as w:
            return w.getnframes() / float(w.getframerate())
    except FileNotFoundError:
        raise AnimationError(f"@{path}@: expected a WAV file, got no such file") from None
    except (wave.Error, EOFError, OSError) as exc:
        raise AnimationError(f"@{path}@: expected a PCM WAV file, got {exc}") from None


def _runs(mask: np.ndarray) -> np.ndarray:
    """(k, 2) int [first, end) of the True runs of a boolean vector."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return np.stack([np.flatnonzero(d == 1), np.flatnonzero(d == -1)], axis=1)


def speech_segments(wav: str | os.PathLike | tuple[np.ndarray, float], *,
                    frame: float = 0.005, min_gap: float = 0.08, min_voiced: float = 0.02,
                    range_db: float = 40.0) -> np.ndarray:
    """Voiced chunks of a recording from its amplitude envelope.

    The envelope is the RMS of ``frame``-second blocks in dB. A block is voiced when it is
    above ``min(peak - 12, max(peak - range_db, floor + 12))`` dB (floor = the 10th
    percentile, so steady background noise does not count as speech). Silent runs shorter
    than ``min_gap`` inside speech (stop closures) are bridged; voiced runs shorter than
    ``min_voiced`` (clicks) are dropped.

    Parameters
    ----------
    wav : path of a WAV file, or ``(samples (n,) float64, rate Hz)``
    frame, min_gap, min_voiced : float, seconds
    range_db : float    how far below the loudest block speech may be, dB

    Returns
    -------
    (k, 2) float64, seconds from the start of the file: [onset, offset] per chunk

    Raises
    ------
    AnimationError  no sound above the threshold (silent file)
    """
    if isinstance(wav, tuple):
        x, rate = np.asarray(wav[0], np.float64).reshape(-1), float(wav[1])
        where = "audio"
    else:
        x, rate = read_wav(wav)
        where = f"@{wav}@"
    h = max(1, int(round(rate * frame)))
    nb = -(-x.size // h)
    pad = np.zeros(nb * h)
    pad[:x.size] = x
    rms = np.sqrt(np.mean(pad.reshape(nb, h) ** 2, axis=1)) if nb else np.zeros(0)
    db = 20.0 * np.log10(np.maximum(rms, 1e-9))
    if nb == 0 or db.max() < -80.0:
        raise AnimationError(f"{where}: expected speech (sound above -80 dBFS), got silence")
    peak, floor = float(db.max()), float(np.percentile(db, 10))
    thr = min(peak - 12.0, max(peak - range_db, floor + 12.0))
    runs = _runs(db > thr)
    gap = int(round(min_gap / (h / rate)))
    if len(runs) > 1:  # bridge short silences
        keep = np.concatenate([[True], runs[1:, 0] - runs[:-1, 1] >= gap])
        starts = runs[keep, 0]
        ends = np.concatenate([runs[np.flatnonzero(keep)[1:] - 1, 1], [runs[-1, 1]]])
        runs = np.stack([starts, ends], axis=1)
    long = runs[:, 1] - runs[:, 0] >= max(1, int(round(min_voiced / (h / rate))))
    if long.any():
        runs = runs[long]
    return runs.astype(np.float64) * (h / rate)


def speech_span(wav_path: str | os.PathLike | tuple[np.ndarray, float], **kwargs
                ) -> tuple[float, float]:
    """``(onset_s, offset_s)``: where speech starts and ends in a WAV, in seconds from the
    start of the file, ignoring leading and trailing silence (see :func:`speech_segments`,
    whose keyword arguments it takes)."""
    seg = speech_segments(wav_path, **kwargs)
    return float(seg[0, 0]), float(seg[-1, 1])


def _phrases(timeline: PhoneTimeline) -> np.ndarray:
    """(m, 2) [start, end] seconds of the runs of non-``sil`` segments."""
    runs = _runs(np.array([lab != "sil" for lab in timeline.labels]))
    return np.stack([timeline.starts[runs[:, 0]], timeline.ends[runs[:, 1] - 1]], axis=1)


def align_timeline(timeline: PhoneTimeline, segments: np.ndarray, *,
                   max_phrase_ratio: float = 2.0) -> PhoneTimeline:
    """Move and stretch a phone timeline onto the voiced chunks of its recording.

    The phrases of the timeline (runs of non-``sil`` phones) are matched to voiced chunks
    when the text's pauses can be matched to the longest silent gaps of the audio: with
    ``m`` phrases the ``m - 1`` longest gaps split the chunks into ``m`` groups; each phrase
    is then stretched linearly onto its group, provided no phrase's stretch differs from the
    whole line's by more than ``max_phrase_ratio``. Otherwise (or with one phrase) the whole
    timeline is stretched linearly so its first phone starts at the first onset and its last
    phone ends at the last offset. Times outside the phrases (leading or trailing ``sil``)
    move with the nearest phrase, unstretched.

    Parameters
    ----------
    timeline : PhoneTimeline     e.g. from :func:`~.phonemes.text_to_timeline`
    segments : (k, 2) float64, seconds   from :func:`speech_segments`

    Returns
    -------
    PhoneTimeline   same labels, times on the clock of ``segments``
    """
    seg = np.asarray(segments, np.float64).reshape(-1, 2)
    if seg.shape[0] == 0:
        raise AnimationError("align: expected at least one voiced segment, got none")
    if len(timeline) == 0 or all(lab == "sil" for lab in timeline.labels):
        return timeline
    ph = _phrases(timeline)
    src = np.array([ph[0, 0], ph[-1, 1]])
    dst = np.array([seg[0, 0], seg[-1, 1]])
    m = ph.shape[0]
    if m > 1 and seg.shape[0] >= m:
        gaps = seg[1:, 0] - seg[:-1, 1]
        cut = np.sort(np.argsort(-gaps, kind="stable")[:m - 1])   # split after these chunks
        first = np.concatenate([[0], cut + 1])
        last = np.concatenate([cut, [seg.shape[0] - 1]])
        groups = np.stack([seg[first, 0], seg[last, 1]], axis=1)
        ratio = (groups[:, 1] - groups[:, 0]) / np.maximum(ph[:, 1] - ph[:, 0], 1e-9)
        whole = (dst[1] - dst[0]) / max(src[1] - src[0], 1e-9)
        if np.all(ratio / whole <= max_phrase_ratio) and np.all(whole / ratio
                                                                <= max_phrase_ratio):
            src, dst = ph.reshape(-1), groups.reshape(-1)

    def move(t: np.ndarray) -> np.ndarray:
        y = np.interp(t, src, dst)
        y = np.where(t < src[0], dst[0] + (t - src[0]), y)
        return np.where(t > src[-1], dst[-1] + (t - src[-1]), y)

    return PhoneTimeline(move(timeline.starts), move(timeline.ends), timeline.labels,
                         timeline.source)


def relocate_audio(audio: AudioRef | None, from_dir: str | os.PathLike,
                   to_dir: str | os.PathLike) -> AudioRef | None:
    """An :class:`AudioRef` whose path, absolute or relative to ``from_dir`` (e.g. the
    script's folder), is rewritten relative to ``to_dir`` (e.g. the layer's folder; kept
    absolute only across drives). None passes through."""
    if audio is None:
        return audio
    target = os.path.abspath(os.path.join(os.fspath(from_dir), audio.path))
    try:
        rel = os.path.relpath(target, os.path.abspath(os.fspath(to_dir)))
    except ValueError:  # another drive (Windows)
        rel = target
    return AudioRef(Path(rel).as_posix(), audio.offset)
