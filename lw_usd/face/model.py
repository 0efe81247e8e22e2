"""The head as a character: the data every head asset carries, independent of USD.

A :class:`Head` is what ``lw head new`` builds and what :mod:`lw_usd.usd` writes and reads:
the hierarchical skin surface, its muscles, its landmarks, the bone regions of the coarse
level (skull, jaw, neck) and the separate rigid parts (eyes, teeth).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lw_usd.hbspline import HierarchicalSurface
from lw_usd.muscles.bones import Bones
from lw_usd.muscles.model import Muscle

__all__ = ["Head", "Bones", "MeshPart", "PART_BINDINGS"]

#: what a rigid part follows: the skull (head rotation), the jaw, or one eye's gaze
PART_BINDINGS = ("skull", "jaw", "eye_L", "eye_R")


@dataclass(frozen=True)
class MeshPart:
    """A separate rigid mesh (eye, teeth) in the head's neutral pose.

    Parameters
    ----------
    name : str            prim name, e.g. ``EyeL``, ``TeethUpper``
    points : (n, 3) float64, cm
    face_vertex_counts : (f,) int32
    face_vertex_indices : (sum(counts),) int32
    colors : (n, 3) float32 in [0, 1]  per-vertex display colour (iris/pupil/sclera)
    binding : one of PART_BINDINGS
    """

    name: str
    points: np.ndarray = field(repr=False)
    face_vertex_counts: np.ndarray = field(repr=False)
    face_vertex_indices: np.ndarray = field(repr=False)
    colors: np.ndarray = field(repr=False)
    binding: str = "skull"


@dataclass(frozen=True)
class Head:
    """A complete character.

    Parameters
    ----------
    name : str                       character / variant name
    surface : HierarchicalSurface    the skin (one closed surface incl. mouth interior)
    muscles : tuple of Muscle
    landmarks : dict str -> (2,) float64   (u, v) of named surface points, level-0 units
    bones : Bones
    parts : tuple of MeshPart        eyes and teeth
    samples_per_patch : int          tessellation density of the baked mesh: vertices per
                                     level-0 patch along each direction (18x4 base, 16 ->
                                     288 x 64 = 18,432 vertices)
    """

    name: str
    surface: HierarchicalSurface
    muscles: tuple[Muscle, ...]
    landmarks: dict[str, np.ndarray]
    bones: Bones
    parts: tuple[MeshPart, ...] = ()
    samples_per_patch: int = 16
