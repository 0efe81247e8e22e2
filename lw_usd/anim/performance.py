"""The animation result every producer returns: :class:`Performance`."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from lw_usd import MAX_FRAMES
from lw_usd.anim.channels import MUSCLE_NAMES
from lw_usd.errors import AnimationError

__all__ = ["AudioRef", "Performance", "make_frames", "make_performance_data", "JAW_MAX_DEGREES"]

#: jaw opening is clipped to [0, JAW_MAX_DEGREES]
JAW_MAX_DEGREES = 40.0


@dataclass(frozen=True)
class AudioRef:
    """A sound file played with the performance.

    Parameters
    ----------
    path : str        as written in the script (relative paths are relative to the script)
    offset : float    seconds; the sound starts at ``offset`` on the performance clock
    """

    path: str
    offset: float = 0.0


@dataclass(frozen=True)
class Performance:
    """Per-frame values of every animated quantity of a head.

    Parameters
    ----------
    fps : float                      frames per second (USD timeCodesPerSecond)
    frames : (f,) float64            frame numbers (USD time codes); seconds = frames / fps
    muscles : dict str -> (f,) float64 in [0, 1]
        One entry for each of the 46 names in :data:`lw_usd.anim.channels.MUSCLE_NAMES`.
    jaw : (f,) float64, degrees      jaw opening, in [0, JAW_MAX_DEGREES]
    neck : (f, 3) float64, degrees   pitch, yaw, roll
    gaze : (f, 2) float64, degrees   yaw (> 0 toward the character's left), pitch (> 0 up)
    audio : AudioRef or None
    """

    fps: float
    frames: np.ndarray = field(repr=False)
    muscles: dict = field(repr=False)
    jaw: np.ndarray = field(repr=False)
    neck: np.ndarray = field(repr=False)
    gaze: np.ndarray = field(repr=False)
    audio: AudioRef | None = None

    @property
    def times(self) -> np.ndarray:
        """(f,) float64, seconds: ``frames / fps``."""
        return self.frames / self.fps

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.frames.size)

    def activation_matrix(self, names: tuple[str, ...] = MUSCLE_NAMES) -> np.ndarray:
        """(f, len(names)) float64 activations in the order of ``names``."""
        return np.stack([self.muscles[n] for n in names], axis=1)




def make_frames(fps: float, *, duration: float | None = None,
                frame_range: tuple[int, int] | None = None) -> np.ndarray:
    """Frame numbers for a duration (frames ``0 .. round(duration * fps)``) or an inclusive
    frame range ``(first, last)``; at most :data:`MAX_FRAMES`.

    Returns
    -------
    (f,) float64
    """
    if fps <= 0:
        raise AnimationError(f"fps: expected > 0, got {fps}")
    if frame_range is not None:
        a, b = frame_range
        if b < a:
            raise AnimationError(f"frames: expected first <= last, got {a}..{b}")
        _check_count(b - a + 1, f"frames {a}..{b}")
        return np.arange(a, b + 1, dtype=np.float64)
    if duration is None or not duration > 0:
        raise AnimationError(f"duration: expected > 0 seconds, got {duration}")
    _check_count(duration * fps + 1, f"duration {duration:g} s at {fps:g} fps")
    return np.arange(0, int(round(duration * fps)) + 1, dtype=np.float64)


def _check_count(n: float, what: str) -> None:
    if not n <= MAX_FRAMES:
        raise AnimationError(f"{what}: expected at most {MAX_FRAMES:,} frames, got {n:,.0f}; "
                             "split a take that long into several")


def make_performance_data(
    fps: float,
    frames: np.ndarray,
    muscles: Mapping[str, np.ndarray],
    jaw: np.ndarray | None = None,
    neck: np.ndarray | None = None,
    gaze: np.ndarray | None = None,
    audio: AudioRef | None = None,
) -> Performance:
    """Assemble a :class:`Performance`: fill missing muscles with 0, clip activations to
    [0, 1] and the jaw to [0, JAW_MAX_DEGREES], make every array float64 and read-only.

    Raises
    ------
    AnimationError
        Unknown muscle names, wrong array lengths or non-finite values.
    """
    frames = np.asarray(frames, np.float64)
    f = frames.size
    unknown = sorted(set(muscles) - set(MUSCLE_NAMES))
    if unknown:
        raise AnimationError(f"expected muscle names from MUSCLE_NAMES, got {unknown[:3]}")

    def arr(x, shape, name, lo=None, hi=None) -> np.ndarray:
        a = np.zeros(shape) if x is None else np.asarray(x, np.float64)
        if a.shape != shape:
            a = np.broadcast_to(a, shape) if a.ndim == 0 else a
        if a.shape != shape:
            raise AnimationError(f"{name}: expected shape {shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise AnimationError(f"{name}: expected finite values, got NaN or infinity")
        if lo is not None:
            a = np.clip(a, lo, hi)
        a = np.array(a, np.float64)
        a.setflags(write=False)
        return a

    ms = {n: arr(muscles.get(n), (f,), f"muscle {n}", 0.0, 1.0) for n in MUSCLE_NAMES}
    frames = arr(frames, (f,), "frames")
    return Performance(float(fps), frames, ms, arr(jaw, (f,), "jaw", 0.0, JAW_MAX_DEGREES),
                       arr(neck, (f, 3), "neck"), arr(gaze, (f, 2), "gaze"), audio)
