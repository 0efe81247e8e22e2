"""A small synthetic head for the USD adapter tests (no dependency on lw_usd.face builders)."""

from __future__ import annotations

import numpy as np

from lw_usd.face.model import Bones, Head, MeshPart
from lw_usd.hbspline import make_hierarchy
from lw_usd.muscles.model import make_muscle


def torus_points(nu: int = 18, nv: int = 4, major: float = 10.0, minor: float = 4.0
                 ) -> np.ndarray:
    """(nu, nv, 3) control vertices on a torus about Y, cm."""
    u = np.arange(nu) * (2 * np.pi / nu)
    v = np.arange(nv) * (2 * np.pi / nv)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    ring = major + minor * np.cos(vv)
    return np.stack([ring * np.cos(uu), minor * np.sin(vv), ring * np.sin(uu)], -1)


def small_part(name: str, centre, binding: str, color) -> MeshPart:
    """A tetrahedron (4 points, 4 triangles) with a per-vertex colour."""
    base = np.array([[0, 0, 1], [0.9428, 0, -0.3333], [-0.4714, 0.8165, -0.3333],
                     [-0.4714, -0.8165, -0.3333]], np.float64)
    pts = base * 0.5 + np.asarray(centre, np.float64)
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]], np.int32)
    colors = np.tile(np.asarray(color, np.float32), (4, 1))
    return MeshPart(name=name, points=pts, face_vertex_counts=np.full(4, 3, np.int32),
                    face_vertex_indices=faces.ravel(), colors=colors, binding=binding)


def make_small_head(*, name: str = "tiny", samples_per_patch: int = 2) -> Head:
    """18x4 torus, 3 levels, 5 offsets, 2 muscles, 2 landmarks, 4 parts."""
    surface = make_hierarchy(
        torus_points(), levels=3, periodic=(True, True),
        offset_levels=[1, 1, 2, 2, 2],
        offset_indices=[[3, 2], [10, 5], [7, 1], [20, 9], [35, 15]],
        offset_values=[[0.1, 0.0, 0.5], [0.0, -0.2, 0.3], [0.05, 0.05, -0.1],
                       [0.0, 0.0, 0.25], [0.125, -0.0625, 0.2]])
    muscles = (
        make_muscle("ZygomaticMajor_L", "fan", contraction="typeI", level=1,
                    attachment_level=0, attachment=(2.0, 1.0), insertion=(3.5, 1.25),
                    angle=35.0, width=0.3, length=1.4, skin_thickness=0.6),
        make_muscle("OrbicularisOculi_L", "sphincter", contraction="typeII", level=2,
                    attachment_level=0, attachment=(5.0, 2.0), insertion=(5.5, 2.0),
                    width=0.6, length=1.5, foci=((5.0, 2.0), (6.0, 2.25))),
    )
    landmarks = {"MouthCorner_L": np.array([1.5, 0.25]), "NoseTip": np.array([9.0, 1.5])}
    bones = Bones(jaw_weights=np.zeros((18, 4)), neck_weights=np.ones((18, 4)),
                  jaw_pivot=np.array([0.0, -2.0, -3.0]), jaw_axis=np.array([1.0, 0.0, 0.0]),
                  jaw_forward=0.25, neck_pivot=np.array([0.0, -8.0, -2.0]),
                  eye_centers=np.array([[3.0, 4.0, 9.0], [-3.0, 4.0, 9.0]]))
    parts = (
        small_part("EyeL", (3.0, 4.0, 9.0), "eye_L", (0.9, 0.9, 0.9)),
        small_part("EyeR", (-3.0, 4.0, 9.0), "eye_R", (0.9, 0.9, 0.9)),
        small_part("TeethUpper", (0.0, 0.5, 8.0), "skull", (1.0, 0.97, 0.9)),
        small_part("TeethLower", (0.0, -0.5, 8.0), "jaw", (1.0, 0.97, 0.9)),
    )
    return Head(name=name, surface=surface, muscles=muscles, landmarks=landmarks, bones=bones,
                parts=parts, samples_per_patch=samples_per_patch)


def make_small_performance(frames: int = 5, fps: float = 24.0) -> dict:
    """A mapping-like performance for the two muscles of :func:`make_small_head`."""
    f = np.arange(frames, dtype=np.float64)
    t = f / max(frames - 1, 1)
    return {
        "fps": fps,
        "frames": f,
        "muscles": {"ZygomaticMajor_L": t, "OrbicularisOculi_L": 1.0 - t},
        "jaw": 10.0 * t,
        "neck": np.stack([t, -t, 0.5 * t], -1),
        "gaze": np.stack([5.0 * t, -2.0 * t], -1),
    }
