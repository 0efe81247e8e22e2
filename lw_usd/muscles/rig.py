"""The precomputed muscle rig: poses the bones, runs the muscles level by level, pushes down.

Per frame (vectorized over a batch of frames, no Python loop over vertices):

1. pose the level-0 control vertices (:func:`lw_usd.muscles.pose.pose_base_points`);
2. for k = 0 .. L-1: refine level k-1, add the level-k offsets in the frames of the (posed,
   contracted) level k-1 surface (the levels up to ``BONE_LEVEL`` are posed rigidly with the
   refined bone weights: when no muscle acts below them they are the posed neutral nets of
   :func:`lw_usd.muscles.pose.pose_levels`, else the refined levels plus the corrections of
   :func:`lw_usd.muscles.pose.bone_corrections`), then apply the level-k muscles: every
   muscle is evaluated at the nodes of its level's control vertices (surface points and
   frames of the *current* level-k surface there), its ends are the current surface points of
   their levels, and the displacements of all muscles of the level are combined by the
   interaction rule and added to the control vertices;
3. the finest net is returned (or tessellated).

Nets are point-major, ``(n_k, F * 3)``: the frames of a batch side by side, so every sparse
product serves the whole batch; the push-down step is :func:`lw_usd.hbspline.refine_level`
(the hierarchy's own), and a level's muscles are restricted to those active in the batch
(:func:`lw_usd.muscles.contract.subset_plan`; a muscle at rest displaces nothing). Every frame
takes the same arithmetic whatever the batch, so a frame's values never depend on the frames
evaluated with it.

Interaction (paper §2.3.3): at a vertex with per-muscle displacements ``d_m`` the result has the
direction of ``sum d_m`` and the length ``min(max |d_m|, |sum d_m|)``.

Normalization (paper §2.3.4): activation 1 shortens a muscle to 75% of its rest length ``L``
(measured on the neutral surface between the attachment and insertion surface points): the
gain of every muscle is calibrated once so that the surface point at its insertion (on its
level's surface) is pulled ``0.25 L a`` (see ``docs/muscles.md`` for the other kinds). The
Type I bulge at the insertion is ``skin_thickness * L * (0.25 a / (1 - 0.25 a))``: constant
volume with the width held by the surrounding tissue, so the thickness grows as ``1/length``.
"""

from __future__ import annotations

import threading
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from lw_usd import errors
from lw_usd.errors import MuscleError, SurfaceError
from lw_usd.hbspline import HierarchicalSurface, LevelOperators, make_operators, refine_level
from lw_usd.hbspline.hierarchy import sized_buffers
from lw_usd.hbspline.portable import norm
from lw_usd.muscles.bones import Bones
from lw_usd.muscles.contract import (
    LevelPlan,
    basis_rows,
    build_level_plan,
    calibrate_level,
    interact,
    level_displacements,
    plan_workspace,
    subset_plan,
    workspace_views,
)
from lw_usd.muscles.fields import MuscleField, make_field
from lw_usd.muscles.model import Muscle
from lw_usd.muscles.pose import (
    BONE_LEVEL,
    bone_corrections,
    bone_hook,
    pose_base_points,
    pose_eyes,
    pose_levels,
)

if TYPE_CHECKING:   # scipy is imported where a sparse matrix is made (it costs ~0.13 s)
    import scipy.sparse as sp

__all__ = [
    "MuscleWarning",
    "MuscleRig",
    "make_muscle_rig",
]


_CACHE_LOCK = threading.Lock()
_MAX_SUBPLANS = 32            # cached plans of subsets of a level's muscles (active sets)


class MuscleWarning(errors.LangwidereWarning):
    """Recoverable muscle input, e.g. activations outside [0, 1] that were clamped."""


@dataclass(frozen=True)
class MuscleRig:
    """A head's muscles, precomputed for fast batched evaluation (build: :func:`make_muscle_rig`).

    Attributes
    ----------
    surface : HierarchicalSurface     the neutral skin
    operators : LevelOperators        its push-down operators
    muscles : tuple of Muscle
    muscle_names : tuple of str       column order of the activations
    bones : Bones or None             without bones, jaw and neck must stay 0
    rest_lengths : (M,) float64, cm   L of every muscle on the neutral surface
    gains : (M,) float64, cm          calibrated pull gain (0.25 L travel at the reference point)
    bulge_gains : (M,) float64, cm    Type I bulge per unit thickening at the insertion
    weights : tuple of csr_matrix     per level k, ``(M, n_k)`` influence weights in [0, 1]
                                      (rows of muscles on other levels are empty)
    """

    surface: HierarchicalSurface = field(repr=False)
    operators: LevelOperators = field(repr=False)
    muscles: tuple[Muscle, ...] = field(repr=False)
    muscle_names: tuple[str, ...]
    bones: Bones | None = field(repr=False)
    rest_lengths: np.ndarray = field(repr=False)
    gains: np.ndarray = field(repr=False)
    bulge_gains: np.ndarray = field(repr=False)
    weights: tuple[sp.csr_matrix, ...] = field(repr=False)
    _plans: tuple[LevelPlan | None, ...] = field(repr=False)
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __getstate__(self) -> dict:
        """Pickled with the plans of the sets of active muscles met so far but without the
        per-thread workspaces (a worker makes its own)."""
        state = dict(self.__dict__)
        state["_cache"] = {k: v for k, v in self._cache.items() if k[0] == "sub"}
        return state

    # ----------------------------------------------------------------- inputs
    def activation_matrix(self, values: Mapping[str, object], frames: int | None = None
                          ) -> np.ndarray:
        """``(F, M)`` activations from ``{muscle name: float or (F,)}`` (others are 0)."""
        unknown = sorted(set(values) - set(self.muscle_names))
        if unknown:
            raise MuscleError(f"unknown muscle(s) {', '.join(map(repr, unknown))}; valid: "
                              f"{', '.join(self.muscle_names)}")
        cols = {n: np.atleast_1d(np.asarray(v, dtype=np.float64)) for n, v in values.items()}
        lens = {len(c) for c in cols.values()} - {1}
        if len(lens) > 1 or (frames is not None and lens and lens != {frames}):
            raise MuscleError(f"activation tracks disagree in frames: {sorted(lens)}")
        nf = frames if frames is not None else (lens.pop() if lens else 1)
        out = np.zeros((nf, len(self.muscles)))
        for j, name in enumerate(self.muscle_names):
            if name in cols:
                out[:, j] = cols[name]
        return out

    def check_activations(self, activations: np.ndarray) -> np.ndarray:
        """``(F, M)`` activations as the rig evaluates them: NaN raises :class:`MuscleError`,
        values outside [0, 1] are clamped with one :class:`MuscleWarning` (a caller that
        evaluates a take block by block checks it whole first, to warn once)."""
        return self._activations(np.asarray(activations, dtype=np.float64).reshape(
            -1, len(self.muscles)))[0]

    def _activations(self, activations) -> tuple[np.ndarray, bool]:
        m = len(self.muscles)
        if activations is None:
            return np.zeros((1, m)), False
        if isinstance(activations, Mapping):
            a = self.activation_matrix(activations)
            batched = True
        else:
            a = np.asarray(activations, dtype=np.float64)
            batched = a.ndim == 2
            if a.shape[-1:] != (m,) or a.ndim > 2:
                raise MuscleError(f"activations must be (M,) or (F, M) with M = {m} "
                                  f"({', '.join(self.muscle_names)}), got shape {a.shape}")
            a = a.reshape(-1, m) if m else np.zeros((len(a) if a.ndim == 2 else 1, 0))
        bad = np.isnan(a).any(axis=0)
        if bad.any():
            names = [n for n, b in zip(self.muscle_names, bad) if b]
            raise MuscleError(f"activation of muscle(s) {', '.join(names)} is NaN")
        out = (a < 0.0) | (a > 1.0)
        if out.any():
            cols = out.any(axis=0)
            names = [n for n, b in zip(self.muscle_names, cols) if b]
            warnings.warn(f"activations outside [0, 1] clamped for muscle(s) "
                          f"{', '.join(names)} (range seen [{a.min():g}, {a.max():g}])",
                          MuscleWarning, stacklevel=3)
            a = np.clip(a, 0.0, 1.0)
        return a, batched

    def pose(self, jaw=None, neck=None) -> np.ndarray:
        """Posed level-0 control vertices ``(F, nu0, nv0, 3)`` (bones only, no muscles)."""
        hs = self.surface
        jaw_a = np.atleast_1d(np.asarray(0.0 if jaw is None else jaw, dtype=np.float64))
        neck_a = np.asarray(np.zeros(3) if neck is None else neck, dtype=np.float64)
        if self.bones is None:
            if np.any(jaw_a != 0) or np.any(neck_a != 0):
                raise MuscleError("this rig has no bones: jaw and neck must be 0")
            nf = max(len(jaw_a), len(neck_a.reshape(-1, 3)))
            return np.broadcast_to(hs.base_points, (nf, *hs.base_points.shape))
        return pose_base_points(self.bones, hs.base_points, jaw_a,
                                neck_a.reshape(-1, 3))

    def bone_corrections(self, jaw=None, neck=None) -> list[np.ndarray] | None:
        """Per-level bone corrections ``(F, n_k, 3)`` of the pose (None without bones)."""
        if self.bones is None:
            return None
        return bone_corrections(self.bones, self.operators, *_pose_angles(jaw, neck))

    def _bone_pose(self, jaw, neck) -> tuple[str, list[np.ndarray]] | None:
        """How the push-down poses the bone levels ``1 .. BONE_LEVEL`` (None without bones).

        ``("posed", levels)``: no muscle acts below them, so they are the rigidly posed neutral
        nets themselves (:func:`~lw_usd.muscles.pose.pose_levels`; exactly what a push-down
        plus the bone corrections gives, without refining them); else ``("corr", corrections)``
        (:func:`~lw_usd.muscles.pose.bone_corrections`) added to the refined levels, so the
        displacements of muscles below are refined on top. The choice is the rig's, never the
        batch's, so a frame's values do not depend on the frames evaluated with it.
        """
        if self.bones is None:
            return None
        if all(m.level >= min(BONE_LEVEL, self.surface.levels - 1) for m in self.muscles):
            return "posed", pose_levels(self.bones, self.operators, *_pose_angles(jaw, neck))
        return "corr", self.bone_corrections(jaw, neck)

    def eye_transforms(self, gaze=None, neck=None) -> np.ndarray:
        """Per-eye 4x4 transforms ``(F, 2, 4, 4)`` (see :func:`pose_eyes`)."""
        if self.bones is None:
            raise MuscleError("this rig has no bones: no eye centres to rotate about")
        return pose_eyes(self.bones, np.reshape(np.zeros(2) if gaze is None else gaze, (-1, 2)),
                         np.reshape(np.zeros(3) if neck is None else neck, (-1, 3)))

    # ----------------------------------------------------------------- evaluation
    def evaluate(self, activations=None, jaw=None, neck=None, gaze=None, *,
                 out: np.ndarray | None = None, all_levels: bool = False):
        """The posed, contracted finest control nets.

        Parameters
        ----------
        activations : (M,) or (F, M) float64 in [0, 1], or {name: float or (F,)}, optional
            Columns in :attr:`muscle_names` order; outside [0, 1] clamped with one
            :class:`MuscleWarning`; NaN raises :class:`MuscleError`.
        jaw : float or (F,) float64, degrees, optional
        neck : (3,) or (F, 3) float64, degrees (pitch, yaw, roll), optional
        gaze : (2,) or (F, 2) float64, degrees, optional
            Validated only: gaze turns the eyes (:meth:`eye_transforms`), not the skin.
        out : (F, nu, nv, 3) float64, optional   preallocated result (finest level)
        all_levels : bool   return the list of every level's nets instead

        Returns
        -------
        (F, nu, nv, 3) float64, cm, or (nu, nv, 3) when no input has a frame axis.
        """
        act, batched = self._activations(activations)
        if gaze is not None:
            g = np.asarray(gaze, dtype=np.float64)
            if g.shape[-1:] != (2,) or g.ndim > 2 or not np.all(np.isfinite(g)):
                raise MuscleError(f'"gaze" must be finite (2,) or (F, 2) degrees, got {g.shape}')
        jb = jaw is not None and np.ndim(jaw) == 1
        nb = neck is not None and np.ndim(neck) == 2
        base = self.pose(jaw, neck)
        nf = max(len(base), len(act))
        if len(base) not in (1, nf) or len(act) not in (1, nf):
            raise MuscleError(f"activations ({len(act)} frames) and pose ({len(base)} frames) "
                              "disagree")
        single = not (batched or jb or nb)
        if out is not None:
            shape = (nf, *self.surface.grid_shape(self.surface.levels - 1), 3)
            if out.shape not in (shape, shape[1:] if nf == 1 else shape) \
                    or out.dtype != np.float64 or not out.flags.c_contiguous:
                raise MuscleError(f"out must be a C-contiguous float64 array of shape {shape}, "
                                  f"got {out.shape} {out.dtype}")
        target = out.reshape(nf, *out.shape[-3:]) if out is not None else None
        nets = self._run(np.broadcast_to(base, (nf, *base.shape[1:])),
                         np.broadcast_to(act, (nf, act.shape[1])), target, all_levels,
                         self._bone_pose(jaw, neck))
        if not single:
            if out is not None:
                return nets[:-1] + [out] if all_levels else out
            return nets
        if all_levels:
            return [n[0] for n in nets[:-1]] + [out if out is not None else nets[-1][0]]
        return out if out is not None and out.ndim == 3 else nets[0]

    def points(self, activations=None, jaw=None, neck=None, *, tessellation, dtype=np.float64
               ) -> np.ndarray:
        """Tessellated surface points ``(F, n, 3)`` (see :meth:`evaluate`)."""
        return tessellation.points(self.evaluate(activations, jaw, neck), dtype=dtype)

    def points_and_normals(self, activations=None, jaw=None, neck=None, *, tessellation,
                           dtype=np.float64, out=None) -> tuple[np.ndarray, np.ndarray]:
        """Tessellated points and unit normals, each ``(F, n, 3)`` (or ``(n, 3)``)."""
        return tessellation.evaluate(self.evaluate(activations, jaw, neck), dtype=dtype,
                                     out=out)

    def muscle_hook(self, activations, jaw=None, neck=None
                    ) -> Callable[[int, np.ndarray], np.ndarray]:
        """A ``hook(k, net_k)`` for :func:`lw_usd.hbspline.push_down` applying the bones'
        corrections of the pose ``(jaw, neck)`` (:func:`~lw_usd.muscles.pose.bone_hook`) and
        then the muscles.

        ``push_down(rig.operators, rig.pose(jaw, neck), hook=rig.muscle_hook(a, jaw, neck))``
        gives the same nets as ``rig.evaluate(a, jaw, neck, all_levels=True)`` to rounding
        (slower: it allocates). The hook must see the levels in order 0, 1, ... (as
        ``push_down`` calls it).
        """
        act, _ = self._activations(activations)
        seen: dict[int, np.ndarray] = {}

        def muscles(k: int, net: np.ndarray) -> np.ndarray:
            batched = net.ndim == 3
            flat = net if batched else net[None]
            nf, n = flat.shape[:2]
            x = np.ascontiguousarray(flat.transpose(1, 0, 2)).reshape(n, nf * 3)
            seen[k] = x
            self._apply_muscles(k, seen, np.broadcast_to(act, (nf, act.shape[1])), None)
            res = x.reshape(n, nf, 3).transpose(1, 0, 2)
            return np.ascontiguousarray(res if batched else res[0])

        if self.bones is None:
            return muscles
        return bone_hook(self.bones, self.operators, jaw, neck, then=muscles)

    def influence(self, name: str) -> tuple[int, np.ndarray, np.ndarray]:
        """``(level, vertices (e,), weights (e,))`` of one muscle's area of influence."""
        if name not in self.muscle_names:
            raise MuscleError(f"unknown muscle {name!r}; valid: {', '.join(self.muscle_names)}")
        j = self.muscle_names.index(name)
        k = self.muscles[j].level
        row = self.weights[k].getrow(j)
        return k, row.indices.astype(np.int64), row.data.copy()

    def evaluate_point_major(self, activations: np.ndarray, jaw: np.ndarray,
                             neck: np.ndarray) -> np.ndarray:
        """The finest nets of a batch, point-major: ``(n, F * 3)`` float64, cm.

        Frame ``f``'s control vertex ``i`` (row-major on the finest grid) is
        ``x[i, 3 f : 3 f + 3]``. ``activations (F, M)`` in rig order (clamped to [0, 1] with a
        :class:`MuscleWarning`), ``jaw (F,)`` and ``neck (F, 3)`` degrees. The result is a
        per-thread workspace, overwritten by the next call on this thread: this is the
        bake's path (:meth:`evaluate` gives the same values, as fresh arrays).
        """
        act, _ = self._activations(activations)
        base = self.pose(np.asarray(jaw, dtype=np.float64).reshape(-1),
                         np.asarray(neck, dtype=np.float64).reshape(-1, 3))
        nf = max(len(base), len(act))
        if len(base) not in (1, nf) or len(act) not in (1, nf):
            raise MuscleError(f"activations ({len(act)} frames) and pose ({len(base)} frames) "
                              "disagree")
        bone = self._bone_pose(np.asarray(jaw, dtype=np.float64).reshape(-1),
                               np.asarray(neck, dtype=np.float64).reshape(-1, 3))
        return self._push(np.broadcast_to(base, (nf, *base.shape[1:])),
                          np.broadcast_to(act, (nf, act.shape[1])), bone)[-1]

    # ----------------------------------------------------------------- internals
    def _workspace(self, nf: int) -> dict:
        """Buffers for a batch of ``nf`` frames, per thread (reused; two batch sizes are kept
        per thread, as a bake alternates between its block and a shorter last one)."""
        key = (threading.get_ident(), nf)
        ws = self._cache.get(key)
        if ws is None:
            with _CACHE_LOCK:
                ws = sized_buffers(self._cache, key, lambda: self._make_workspace(nf))
        return ws

    def _make_workspace(self, nf: int) -> dict:
        hs = self.surface
        ws = {"X": [np.empty((hs.grid_shape(k)[0] * hs.grid_shape(k)[1], nf * 3))
                    for k in range(hs.levels)]}
        for p in self._plans:
            if p is not None:
                ws[("plan", p.level)] = plan_workspace(p, nf)
        return ws

    def _push(self, base: np.ndarray, act: np.ndarray,
              bone: tuple[str, Sequence[np.ndarray]] | None = None) -> list[np.ndarray]:
        """Every level's net of a batch, point-major ``(n_k, F * 3)`` (workspace arrays).

        Level 0 is posed, then each level is refined with its offsets
        (:func:`lw_usd.hbspline.refine_level`, the push-down of the hierarchy itself) and moved
        by its muscles. ``bone`` (from :meth:`_bone_pose`; arrays ``(F or 1, n_k, 3)``) poses
        the bone levels: ``("posed", levels)`` replaces them by the posed nets,
        ``("corr", corrections)`` adds the corrections to the refined levels; None: the
        level-0 pose only. Every frame takes the batched arithmetic, so a frame's values do
        not depend on the frames evaluated with it.
        """
        hs = self.surface
        ops = self.operators
        nf = base.shape[0]
        ws = self._workspace(nf)
        xs = ws["X"]
        n0 = base.shape[1] * base.shape[2]
        xs[0].reshape(n0, nf, 3)[...] = base.reshape(nf, n0, 3).transpose(1, 0, 2)
        self._apply_muscles(0, xs, act, ws)
        kind, arrays = bone if bone is not None else (None, ())
        for k in range(1, hs.levels):
            n = xs[k].shape[0]
            if kind == "posed" and k < len(arrays):
                xs[k].reshape(n, nf, 3)[...] = np.broadcast_to(
                    arrays[k], (nf, n, 3)).transpose(1, 0, 2)
            else:
                refine_level(ops, k, xs[k - 1], nf, out=xs[k], single_fast=False)
                if kind == "corr" and k < len(arrays):
                    xs[k].reshape(n, nf, 3)[...] += np.broadcast_to(
                        arrays[k], (nf, n, 3)).transpose(1, 0, 2)
            self._apply_muscles(k, xs, act, ws)
        return xs

    def _run(self, base: np.ndarray, act: np.ndarray, out, all_levels: bool, bone=None):
        hs = self.surface
        nf = base.shape[0]
        xs = self._push(base, act, bone)
        levels = range(hs.levels) if all_levels else [hs.levels - 1]
        res = []
        for k in levels:
            nu, nv = hs.grid_shape(k)
            dst = out if (out is not None and k == hs.levels - 1) else \
                np.empty((nf, nu, nv, 3))
            dst.reshape(nf, nu * nv, 3)[...] = xs[k].reshape(nu * nv, nf, 3).transpose(1, 0, 2)
            res.append(dst)
        return res if all_levels else res[0]

    def _level_plan(self, k: int, on: np.ndarray, nf: int, ws: dict | None):
        """The plan of level k restricted to the muscles ``on`` and its buffers."""
        plan = self._plans[k]
        if on.all():
            return plan, (plan_workspace(plan, nf) if ws is None else ws[("plan", k)])
        tag = ("sub", k, on.tobytes())
        sub = self._cache.get(tag)
        if sub is None:
            with _CACHE_LOCK:
                subs = [c for c in self._cache if c[0] == "sub"]
                if len(subs) >= _MAX_SUBPLANS:
                    for c in subs:
                        del self._cache[c]
                sub = self._cache[tag] = subset_plan(plan, on)
        if ws is None:
            return sub, plan_workspace(sub, nf)
        pws = ws.get(tag)
        if pws is None:
            subs = [c for c in ws if c[0] == "sub"]
            if len(subs) >= _MAX_SUBPLANS:
                for c in subs:
                    del ws[c]
            pws = ws[tag] = workspace_views(ws[("plan", k)], sub)
        return sub, pws

    def _apply_muscles(self, k: int, xs, act: np.ndarray, ws: dict | None) -> None:
        plan = self._plans[k]
        if plan is None:
            return
        a = act[:, plan.muscles]
        on = a.any(axis=0)                  # inactive muscles displace nothing: left out
        if not on.any():
            return
        nf = act.shape[0]
        plan, pws = self._level_plan(k, on, nf, ws)
        a = a[:, on].T                                              # (Mk, F)
        d = level_displacements(plan, xs, a, self.gains[plan.muscles],
                                self.bulge_gains[plan.muscles], pws, nf)
        xk = xs[k].reshape(-1, nf, 3)
        xk[plan.vertices] += interact(d, plan.starts, pws)


def _pose_angles(jaw, neck) -> tuple[np.ndarray, np.ndarray]:
    """``jaw (F,)`` and ``neck (F, 3)`` degrees float64 (None: zero)."""
    jaw_a = np.atleast_1d(np.asarray(0.0 if jaw is None else jaw, dtype=np.float64))
    neck_a = np.asarray(np.zeros(3) if neck is None else neck, dtype=np.float64)
    return jaw_a, neck_a.reshape(-1, 3)


def _check_inputs(surface, muscles, bones) -> tuple[Muscle, ...]:
    if not isinstance(surface, HierarchicalSurface):
        raise MuscleError(f"surface must be a HierarchicalSurface, got {type(surface).__name__}")
    ms = tuple(muscles)
    seen: set[str] = set()
    for m in ms:
        if not isinstance(m, Muscle):
            raise MuscleError(f"muscles must be Muscle objects, got {type(m).__name__}")
        if m.name in seen:
            raise MuscleError(f"muscle {m.name!r} is defined twice")
        seen.add(m.name)
        top = surface.levels - 1
        if m.level > top:
            raise MuscleError(f'muscle {m.name!r}: "level" must be in 0..{top}, got {m.level}')
        if m.attachment_level > m.level:
            raise MuscleError(f'muscle {m.name!r}: "attachment_level" must be <= "level" '
                              f"({m.level}): bones are coarser levels; got {m.attachment_level}")
    if bones is not None:
        if not isinstance(bones, Bones):
            raise MuscleError(f"bones must be a Bones object, got {type(bones).__name__}")
        shape = surface.base_points.shape[:2]
        for p in ("jaw_weights", "neck_weights"):
            w = np.asarray(getattr(bones, p), dtype=np.float64)
            if w.shape != shape or not np.all(np.isfinite(w)):
                raise MuscleError(f'bones: "{p}" must be finite with shape {shape}, '
                                  f"got {w.shape}")
        if not np.linalg.norm(np.asarray(bones.jaw_axis, dtype=np.float64)) > 0:
            raise MuscleError('bones: "jaw_axis" must be a non-zero vector')
    return ms


def make_muscle_rig(surface: HierarchicalSurface, muscles: Sequence[Muscle],
                    bones: Bones | None = None, *,
                    operators: LevelOperators | None = None) -> MuscleRig:
    """Precompute the influence, rest lengths and calibrated gains of ``muscles``.

    Parameters
    ----------
    surface : HierarchicalSurface   the neutral skin
    muscles : sequence of Muscle    unique names; ``attachment_level <= level < levels``
    bones : Bones, optional         needed to pose the jaw and the neck
    operators : LevelOperators, optional   reuse operators made by ``make_operators(surface)``

    Raises
    ------
    MuscleError
        Naming the muscle and parameter: bad level, an area of influence that holds no
        control vertex of its level, ends outside a clamped domain, coincident ends.
    """
    import scipy.sparse as sp

    ms = _check_inputs(surface, muscles, bones)
    ops = make_operators(surface) if operators is None else operators
    bare = MuscleRig(surface, ops, (), (), None, np.zeros(0), np.zeros(0), np.zeros(0), (),
                     (None,) * surface.levels)
    neutral = [n[0] for n in bare._run(surface.base_points[None], np.zeros((1, 0)), None, True)]
    hs = surface
    nm = len(ms)
    fields: list[MuscleField | None] = []
    lengths = np.zeros(nm)
    for i, m in enumerate(ms):
        try:
            f = make_field(hs, neutral[m.level], m,
                           None if bones is None else bones.eye_centers)
            pts = [basis_rows(hs, lev, uv[None]) @ neutral[lev].reshape(-1, 3)
                   for lev, uv in zip(f.ends_level, f.ends_uv)]
        except SurfaceError as exc:
            raise MuscleError(f"muscle {m.name!r}: ends outside the surface: {exc}") from None
        if m.kind == "sphincter":
            foci = basis_rows(hs, m.level, m.foci) @ neutral[m.level].reshape(-1, 3)
            lengths[i] = m.length * norm(foci[1] - foci[0])
        else:
            lengths[i] = norm(pts[1] - pts[0])
        if not lengths[i] > 1e-9:
            raise MuscleError(f'muscle {m.name!r}: "attachment" and "insertion" are the same '
                              "point on the surface (rest length 0)")
        if len(f.vertices) == 0:
            raise MuscleError(f"muscle {m.name!r}: its area of influence holds no control "
                              f"vertex of level {m.level}; enlarge it or use a finer level")
        fields.append(f)
    plans: list[LevelPlan | None] = []
    gains = np.ones(nm)
    bulge_gains = np.zeros(nm)
    weights = []
    for k in range(hs.levels):
        idx = [i for i, m in enumerate(ms) if m.level == k]
        n_k = int(np.prod(hs.grid_shape(k)))
        rows = [np.full(len(fields[i].vertices), i) for i in idx]
        weights.append(sp.csr_matrix(
            (np.concatenate([fields[i].weight for i in idx]) if idx else np.zeros(0),
             (np.concatenate(rows) if idx else np.zeros(0, int),
              np.concatenate([fields[i].vertices for i in idx]) if idx else np.zeros(0, int))),
            shape=(nm, n_k)))
        if not idx:
            plans.append(None)
            continue
        plan = build_level_plan(hs, k, idx, ms, [fields[i] for i in idx], lengths)
        g, bg = calibrate_level(hs, plan, neutral, [ms[i] for i in idx],
                                [fields[i] for i in idx], lengths[idx])
        gains[idx] = g
        bulge_gains[idx] = bg
        plans.append(plan)
    return MuscleRig(hs, ops, ms, tuple(m.name for m in ms), bones, lengths, gains,
                     bulge_gains, tuple(weights), tuple(plans))


