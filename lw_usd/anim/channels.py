"""Channel names shared by the animation layer: muscles, AUs, emotions, visemes, pose.

A *channel* is a string naming one animated quantity:

``muscle:<Name>_L`` / ``muscle:<Name>_R``
    a muscle activation in [0, 1]; ``muscle:<Name>`` (no side) means both sides.
``au:<n>`` / ``au:<n>:L`` / ``au:<n>:R``
    a FACS action unit intensity in [0, 1], both sides or one side.
``emotion:<name>`` (and ``emotion:<name>:upper`` / ``:lower``, see :mod:`.emotion`)
    an emotion intensity in [0, 1].
``viseme:<name>``
    one of the 15 Meta visemes, weight in [0, 1].
``jaw``
    jaw opening in degrees (0 closed .. about 35).
``neck``
    head rotation (pitch, yaw, roll) in degrees; a 3-vector channel.
``gaze``
    eye direction (yaw, pitch) in degrees; a 2-vector channel. Yaw > 0 looks toward the
    character's left (+X), pitch > 0 looks up.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from lw_usd.errors import AnimationError
from lw_usd.face.names import MUSCLE_BASES, MUSCLE_NAMES

__all__ = [
    "MUSCLE_BASES",
    "MUSCLE_NAMES",
    "UPPER_FACE_BASES",
    "EMOTIONS",
    "VISEMES",
    "POSE_CHANNELS",
    "Channel",
    "parse_channel",
    "expand_muscle",
    "channel_width",
]


#: muscles of the upper face (brows, lids, nose); the rest belong to the mouth / lower face
UPPER_FACE_BASES: frozenset[str] = frozenset(
    {
        "FrontalisMedial",
        "FrontalisLateral",
        "CorrugatorSupercilii",
        "Procerus",
        "LevatorPalpebrae",
        "OrbicularisOculiOrbital",
        "OrbicularisOculiPalpebral",
        "LevatorLabiiSuperiorisAlaequeNasi",
        "CompressorNaris",
        "DilatorNaris",
    }
)

#: basic emotions (Ekman) accepted by ``emotion:<name>``
EMOTIONS: tuple[str, ...] = (
    "happiness",
    "sadness",
    "surprise",
    "fear",
    "anger",
    "disgust",
    "contempt",
)

#: the 15 Meta / OVRLipSync visemes, in their fixed order
VISEMES: tuple[str, ...] = (
    "sil", "PP", "FF", "TH", "DD", "kk", "CH", "SS", "nn", "RR", "aa", "E", "ih", "oh", "ou",
)

#: pose channels and their widths (number of components)
POSE_CHANNELS: dict[str, int] = {"jaw": 1, "neck": 3, "gaze": 2}

_AU_RE = re.compile(r"^au:(\d{1,2})(?::([LR]))?$")
_EMO_RE = re.compile(r"^emotion:([a-z]+)(?::(upper|lower))?$")


@dataclass(frozen=True)
class Channel:
    """A parsed channel name.

    Parameters
    ----------
    kind : {"muscle", "au", "emotion", "viseme", "jaw", "neck", "gaze"}
    name : str     muscle name (with or without side), AU number as text, emotion or viseme
    side : {"L", "R", None}   AU side, or None for both
    region : {"upper", "lower", None}  emotion face region, None for the whole face
    """

    kind: str
    name: str = ""
    side: str | None = None
    region: str | None = None


def parse_channel(channel: str, *, where: str = "") -> Channel:
    """Parse and check a channel name.

    Parameters
    ----------
    channel : str   e.g. ``"muscle:ZygomaticMajor_L"``, ``"au:12:L"``, ``"jaw"``
    where : str     prefix for error messages (file and key path)

    Raises
    ------
    AnimationError
        The channel is not one of the documented forms (the message lists them).
    """
    pre = f"{where}: " if where else ""
    if channel in POSE_CHANNELS:
        return Channel(channel)
    kind, _, rest = channel.partition(":")
    if kind == "muscle":
        if rest in MUSCLE_NAMES or rest in MUSCLE_BASES:
            return Channel("muscle", rest)
        raise AnimationError(
            f"{pre}expected a muscle name (one of {', '.join(MUSCLE_BASES)}, optionally "
            f"with _L or _R), got {rest!r}"
        )
    if kind == "au":
        m = _AU_RE.match(channel)
        if m:
            return Channel("au", str(int(m.group(1))), m.group(2))
        raise AnimationError(f"{pre}expected 'au:<number>' or 'au:<number>:L|R', got {channel!r}")
    if kind == "emotion":
        m = _EMO_RE.match(channel)
        if m and m.group(1) in EMOTIONS:
            return Channel("emotion", m.group(1), None, m.group(2))
        raise AnimationError(
            f"{pre}expected 'emotion:<name>' with name one of {', '.join(EMOTIONS)}, "
            f"got {channel!r}"
        )
    if kind == "viseme":
        if rest in VISEMES:
            return Channel("viseme", rest)
        raise AnimationError(
            f"{pre}expected 'viseme:<name>' with name one of {', '.join(VISEMES)}, got {channel!r}"
        )
    raise AnimationError(
        f"{pre}expected a channel 'muscle:<Name>', 'au:<n>[:L|R]', 'emotion:<name>', "
        f"'viseme:<name>', 'jaw', 'neck' or 'gaze', got {channel!r}"
    )


def expand_muscle(name: str) -> tuple[str, ...]:
    """Full muscle names for ``name``: itself if sided, else ``(<name>_L, <name>_R)``."""
    if name in MUSCLE_NAMES:
        return (name,)
    if name in MUSCLE_BASES:
        return (f"{name}_L", f"{name}_R")
    raise AnimationError(f"expected a muscle name, got {name!r}")


def channel_width(channel: str) -> int:
    """Number of components of a channel's value: 3 for ``neck``, 2 for ``gaze``, else 1."""
    return POSE_CHANNELS.get(channel, 1)
