"""Animation layer: curves, script format, periodic actions, speech, emotions, capture.

Pure numpy/scipy (never pxr). Everything produces a :class:`Performance`: per-frame muscle
activations (46 names), jaw degrees, neck and gaze angles, and an optional audio reference.
"""

from lw_usd.anim.arkit import ARKIT_NAMES, canonical_arkit_name, retarget_take, retarget_weights
from lw_usd.anim.capture import CaptureTake, read_arkit_csv
from lw_usd.anim.channels import EMOTIONS, MUSCLE_BASES, MUSCLE_NAMES, VISEMES, parse_channel
from lw_usd.anim.curves import Track, evaluate_track, evaluate_tracks, make_track
from lw_usd.anim.performance import AudioRef, Performance
from lw_usd.anim.resolve import make_resolver
from lw_usd.anim.script import check_script, compile_script, tracks_to_performance
from lw_usd.anim.shortcut import make_performance, parse_emotion_option
from lw_usd.anim.speech import make_speech
from lw_usd.anim.timing import PhoneTimeline, read_timeline

__all__ = [
    "ARKIT_NAMES",
    "EMOTIONS",
    "MUSCLE_BASES",
    "MUSCLE_NAMES",
    "VISEMES",
    "AudioRef",
    "CaptureTake",
    "Performance",
    "PhoneTimeline",
    "Track",
    "canonical_arkit_name",
    "check_script",
    "compile_script",
    "evaluate_track",
    "evaluate_tracks",
    "make_performance",
    "make_resolver",
    "make_speech",
    "make_track",
    "parse_channel",
    "parse_emotion_option",
    "read_arkit_csv",
    "read_timeline",
    "retarget_take",
    "retarget_weights",
    "tracks_to_performance",
]
