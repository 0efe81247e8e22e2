"""Performances without a script: what ``lw anim --duration S [--blink] [--say TEXT]
[--emotion NAME:INTENSITY] [--seed N]`` builds.

:func:`make_performance` writes the equivalent script document
(:func:`shortcut_script`) and compiles it, so a shortcut and the script it prints give the
same :class:`~.performance.Performance`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

from lw_usd.anim.channels import EMOTIONS
from lw_usd.anim.performance import Performance
from lw_usd.anim.script import Resolver, compile_script
from lw_usd.errors import AnimationError

__all__ = ["make_performance", "shortcut_script", "parse_emotion_option"]


def parse_emotion_option(text: str) -> tuple[str, float]:
    """``"happiness:0.7"`` -> ``("happiness", 0.7)``; intensity defaults to 1.

    Raises
    ------
    AnimationError
        Unknown emotion or an intensity outside [0, 1].
    """
    name, _, value = text.partition(":")
    name = name.strip().lower()
    if name not in EMOTIONS:
        raise AnimationError(f"--emotion: expected NAME[:INTENSITY] with NAME one of "
                             f"{', '.join(EMOTIONS)}, got {text!r}")
    try:
        intensity = float(value) if value else 1.0
    except ValueError:
        raise AnimationError(f"--emotion: expected a number after ':', got {value!r}") from None
    if not 0.0 <= intensity <= 1.0:
        raise AnimationError(f"--emotion: expected an intensity in [0, 1], got {intensity}")
    return name, intensity


def shortcut_script(duration: float, *, fps: float = 24.0, blink: bool = True,
                    say: str | None = None, emotions: Sequence[tuple[str, float]] = (),
                    seed: int = 0, state: str = "rest", saccades: bool = True,
                    breathing: bool = True, swallow: bool = True, speech_start: float = 0.3,
                    lead: float = 0.04, words_per_minute: float | None = None,
                    audio: str | None = None, speech_audio: str | None = None,
                    voice: str | None = None) -> dict:
    """The script document equivalent to :func:`make_performance`'s arguments."""
    doc: dict = {"version": 1, "fps": float(fps), "duration": float(duration), "seed": int(seed),
                 "state": state}
    if blink:
        doc["blink"] = {}
    if saccades:
        doc["saccades"] = {}
    if breathing:
        doc["breathing"] = {}
    if swallow:
        doc["swallow"] = {}
    if say:
        doc["speech"] = {"text": say, "start": float(speech_start), "lead": float(lead)}
        if words_per_minute is not None:
            doc["speech"]["words_per_minute"] = float(words_per_minute)
        if speech_audio is not None:
            doc["speech"]["audio"] = os.fspath(speech_audio)
        if voice is not None:
            doc["speech"]["voice"] = voice
    if emotions:
        doc["emotion"] = [{"name": n, "intensity": float(i), "start": 0.0} for n, i in emotions]
    if audio:
        doc["audio"] = {"path": audio, "offset": float(speech_start) if say else 0.0}
    return doc


def make_performance(duration: float, fps: float = 24.0, blink: bool = True,
                     say: str | None = None, emotions: Sequence[tuple[str, float]] = (),
                     seed: int = 0, *, state: str = "rest", saccades: bool = True,
                     breathing: bool = True, swallow: bool = True, speech_start: float = 0.3,
                     lead: float = 0.04, words_per_minute: float | None = None,
                     audio: str | None = None, resolver: Resolver | None = None,
                     au_table: Mapping | None = None, speech_audio: str | None = None,
                     voice: str | None = None, audio_path: str | os.PathLike | None = None
                     ) -> Performance:
    """A Performance of ``duration`` seconds with idle motion, optional speech and emotions.

    Parameters
    ----------
    duration : float, seconds      frames 0 .. round(duration * fps)
    fps : float
    blink : bool                   spontaneous blinks (rate depends on state and speech)
    say : str, optional            text spoken from ``speech_start`` seconds
    emotions : sequence of (name, intensity)   held for the whole shot (0.4 s attack)
    seed : int                     seed of all randomness
    state : {"rest", "reading"}    behaviour outside speech
    saccades, breathing, swallow : bool   other idle motion
    lead : float, seconds          visemes lead the audio
    words_per_minute : float, optional
    audio : str, optional          sound file; offset = ``speech_start`` when ``say``
    resolver, au_table : see :func:`~.script.compile_script`
    speech_audio : {"auto", "none"} or a WAV path, optional
        The spoken line's sound (``[speech] audio``; default none: duration-model timing):
        ``"auto"`` synthesizes it with espeak-ng into ``audio_path`` when espeak-ng is
        installed, a WAV path (relative to the current folder) is aligned to.
    voice : str, optional          espeak-ng voice (default en-us)
    audio_path : path, optional    where ``"auto"`` writes the WAV
    """
    for name, intensity in emotions:
        parse_emotion_option(f"{name}:{intensity}")
    doc = shortcut_script(duration, fps=fps, blink=blink, say=say, emotions=emotions, seed=seed,
                          state=state, saccades=saccades, breathing=breathing, swallow=swallow,
                          speech_start=speech_start, lead=lead,
                          words_per_minute=words_per_minute, audio=audio,
                          speech_audio=speech_audio, voice=voice)
    return compile_script(doc, resolver, au_table=au_table, audio_path=audio_path)
