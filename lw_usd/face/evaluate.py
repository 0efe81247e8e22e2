"""Evaluate a head under a performance: the numerical heart of a bake (numpy only).

``make_head_evaluator(head)`` precomputes the muscle rig and the tessellation once;
``evaluate(...)`` turns a block of frames (activations, jaw, neck, gaze) into skin points,
normals and extents and the rigid transforms of the eyes and teeth.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from lw_usd.errors import FaceError
from lw_usd.face.bones import pose_parts
from lw_usd.face.colors import skin_colors
from lw_usd.face.model import Head
from lw_usd.hbspline import Tessellation, cage_topology, make_tessellation
from lw_usd.muscles import make_muscle_rig

__all__ = ["HeadEvaluator", "make_head_evaluator", "FrameBlock", "FORMS"]

FORMS = ("mesh", "cage")


@dataclass(frozen=True)
class FrameBlock:
    """Baked values of consecutive frames.

    points : (F, n, 3) float32, cm; normals : (F, n, 3) float32 or None (cage);
    extent : (F, 2, 3) float32; transforms : part prim name -> (F, 4, 4) float64
    (column-vector convention: ``p' = T @ [p, 1]``).
    """

    points: np.ndarray
    normals: np.ndarray | None
    extent: np.ndarray
    transforms: dict


@dataclass(frozen=True)
class HeadEvaluator:
    """A head's precomputed rig and tessellation (build with :func:`make_head_evaluator`)."""

    head: Head = field(repr=False)
    rig: object = field(repr=False)
    tessellation: Tessellation | None = field(repr=False)
    form: str

    @property
    def muscle_names(self) -> tuple[str, ...]:
        return tuple(self.rig.muscle_names)

    @property
    def n_points(self) -> int:
        if self.form == "cage":
            nu, nv = self.head.surface.grid_shape(self.head.surface.levels - 1)
            return nu * nv
        return self.tessellation.n_points

    def activation_matrix(self, muscles: Mapping[str, np.ndarray], n_frames: int) -> np.ndarray:
        """(F, M) activations in the rig's muscle order; muscles not given are 0.

        Names the head does not have are ignored (an animation may drive muscles a stylized
        character lacks).
        """
        out = np.zeros((n_frames, len(self.muscle_names)))
        for j, name in enumerate(self.muscle_names):
            if name in muscles:
                a = np.asarray(muscles[name], dtype=np.float64)
                if a.shape != (n_frames,):
                    raise FaceError(f"muscle {name!r}: expected {n_frames} activations, "
                                    f"got shape {a.shape}")
                out[:, j] = a
        return out

    def evaluate(self, activations: np.ndarray, jaw: np.ndarray, neck: np.ndarray,
                 gaze: np.ndarray) -> FrameBlock:
        """Bake a block of frames.

        Parameters
        ----------
        activations : (F, M) float64 in [0, 1], rig order
        jaw : (F,) degrees; neck : (F, 3) degrees; gaze : (F, 2) degrees
        """
        jaw = np.asarray(jaw, dtype=np.float64).reshape(-1)
        neck = np.asarray(neck, dtype=np.float64).reshape(-1, 3)
        gaze = np.asarray(gaze, dtype=np.float64).reshape(-1, 2)
        if not np.all(np.isfinite(gaze)):
            raise FaceError(f'"gaze" must be finite (F, 2) degrees, got shape {gaze.shape}')
        x = self.rig.evaluate_point_major(activations, jaw, neck)   # (n, F * 3), float64
        f = x.shape[1] // 3
        if self.form == "cage":
            pts = np.empty((f, x.shape[0], 3), np.float32)
            pts[...] = x.reshape(-1, f, 3).transpose(1, 0, 2)
            nrm = None
        else:
            n = self.tessellation.n_points
            pts = np.empty((f, n, 3), np.float32)
            nrm = np.empty((f, n, 3), np.float32)
            ext = np.empty((f, 2, 3), np.float32)
            self.tessellation.evaluate_point_major(x, f, (pts, nrm), dtype=np.float32,
                                                   extent=ext)
        if nrm is None:
            ext = _extents(pts)
        return FrameBlock(pts, nrm, ext, self.part_transforms(jaw, neck, gaze))

    def part_transforms(self, jaw: np.ndarray, neck: np.ndarray, gaze: np.ndarray) -> dict:
        """Rigid transforms ``(F, 4, 4)`` of every separate part, by its binding."""
        return pose_parts(self.head, np.atleast_1d(jaw), np.atleast_2d(neck),
                          np.atleast_2d(gaze))

    def cage_topology(self) -> dict[str, np.ndarray]:
        """Topology of the finest net as a Catmull–Clark cage, with its node parameters, its
        neutral points and its display colours (``None``: one skin colour)."""
        hs = self.head.surface
        counts, idx = cage_topology(hs)
        nu, nv = hs.grid_shape(hs.levels - 1)
        h = 2.0 ** -(hs.levels - 1)
        i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
        st = np.stack([i.ravel() * h / hs.patch_dims[0], j.ravel() * h / hs.patch_dims[1]], 1)
        neutral = self.rig.evaluate(np.zeros(len(self.muscle_names)))
        return {"faceVertexCounts": counts, "faceVertexIndices": idx, "st": st,
                "points": neutral.reshape(-1, 3),
                "displayColor": skin_colors(st, hs.patch_dims)}

    def mesh_topology(self) -> dict[str, np.ndarray]:
        """Topology of this evaluator's tessellation (its own density), with its texture
        coordinates, neutral points and display colours: what a shot baked at another
        density than the head asset's ``lw:hbs:samplesPerPatch`` must author over the
        asset's skin."""
        if self.tessellation is None:
            raise FaceError("a cage evaluator has no tessellation")
        tess = self.tessellation
        # the neutral frame as a bake writes its frames: the same bits on any machine
        # (Tessellation.points' dense products are BLAS's, whose rounding depends on the CPU)
        rest = self.evaluate(np.zeros((1, len(self.muscle_names))), np.zeros(1),
                             np.zeros((1, 3)), np.zeros((1, 2)))
        return {"faceVertexCounts": tess.face_vertex_counts,
                "faceVertexIndices": tess.face_vertex_indices, "st": tess.st,
                "points": rest.points[0].astype(np.float64), "subdivisionScheme": "none",
                "displayColor": skin_colors(tess.st, self.head.surface.patch_dims)}


def _extents(pts: np.ndarray) -> np.ndarray:
    """(F, 2, 3) per-frame bounds of (F, n, 3) points (one strided pass per component: far
    faster in numpy than a reduction over the middle axis)."""
    f = pts.shape[0]
    ext = np.empty((f, 2, 3), pts.dtype)
    for c in range(3):
        comp = pts[:, :, c]
        np.min(comp, axis=1, out=ext[:, 0, c])
        np.max(comp, axis=1, out=ext[:, 1, c])
    return ext


def make_head_evaluator(head: Head, *, form: str = "mesh",
                        samples_per_patch: int | None = None) -> HeadEvaluator:
    """Precompute everything a bake of ``head`` needs (rig, tessellation)."""
    if form not in FORMS:
        raise FaceError(f"form: expected one of {', '.join(FORMS)}, got {form!r}")
    rig = make_muscle_rig(head.surface, head.muscles, head.bones)
    tess = None
    if form == "mesh":
        tess = make_tessellation(head.surface, samples_per_patch or head.samples_per_patch)
    ev = HeadEvaluator(head, rig, tess, form)
    # the operators a bake derives on its first block (refinement plans, bone levels, the
    # tessellation's programs) are made now, so they travel with a pickled evaluator: one
    # loaded from the cache folder, or handed to a pool process, makes none (and needs no
    # scipy, see lw_usd.hbspline.csr)
    m = len(ev.muscle_names)
    ev.evaluate(np.zeros((2, m)), np.zeros(2), np.zeros((2, 3)), np.zeros((2, 2)))
    return ev
