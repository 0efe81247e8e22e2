"""Hierarchical B-spline surfaces: reference + offset control vertices over levels.

Every level-k+1 control vertex is ``R + o1 t_u + o2 t_v + o3 n`` where ``R`` is the refined
level-k net (midpoint refinement, so a zero offset reproduces the coarser surface exactly) and
``(t_u, t_v, n)`` is the orthonormal frame of the level-k *surface* at the vertex's node
(Forsey & Bartels 1988; paper §2.1). Only non-zero offsets are stored, as
``(level, i, j, offset)`` rows.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from lw_usd.errors import SurfaceError
from lw_usd.hbspline.basis import UniformBasis, make_basis

__all__ = [
    "HierarchicalSurface",
    "make_hierarchy",
    "LevelOperators",
    "make_operators",
    "push_down",
    "local_frames",
    "surface_frames",
    "frames_from_derivatives",
    "apply_sparse",
    "flatten_net",
    "evaluate_net",
    "level_bases",
]

_EPS = 1e-12


def level_bases(patch_dims: tuple[int, int], periodic: tuple[bool, bool],
                levels: int) -> list[tuple[UniformBasis, UniformBasis]]:
    """The (u, v) bases of levels ``0 .. levels-1``."""
    bu = make_basis(patch_dims[0], periodic=periodic[0])
    bv = make_basis(patch_dims[1], periodic=periodic[1])
    out = [(bu, bv)]
    for _ in range(1, levels):
        bu, bv = bu.refined(), bv.refined()
        out.append((bu, bv))
    return out


@dataclass(frozen=True)
class HierarchicalSurface:
    """A hierarchical bicubic B-spline surface (build with :func:`make_hierarchy`).

    Attributes
    ----------
    base_points : (nu0, nv0, 3) float64, cm      level-0 control vertices
    levels : int                                  number of levels (0 .. levels-1)
    periodic : (bool, bool)                       closed in u, in v
    offset_levels : (m,) int32                    level of each stored offset, 1 .. levels-1
    offset_indices : (m, 2) int32                 (i, j) on that level's CV grid
    offset_values : (m, 3) float64, cm            (along t_u, along t_v, along n)
    """

    base_points: np.ndarray = field(repr=False)
    levels: int
    periodic: tuple[bool, bool]
    offset_levels: np.ndarray = field(repr=False)
    offset_indices: np.ndarray = field(repr=False)
    offset_values: np.ndarray = field(repr=False)

    @property
    def patch_dims(self) -> tuple[int, int]:
        """Level-0 patch counts (18, 4) for the default torus."""
        nu, nv = self.base_points.shape[:2]
        return (nu if self.periodic[0] else nu - 3, nv if self.periodic[1] else nv - 3)

    @cached_property
    def bases(self) -> list[tuple[UniformBasis, UniformBasis]]:
        return level_bases(self.patch_dims, self.periodic, self.levels)

    def grid_shape(self, k: int) -> tuple[int, int]:
        """CV grid ``(nu_k, nv_k)`` of level ``k``."""
        if not 0 <= k < self.levels:
            raise SurfaceError(f"level must be in 0..{self.levels - 1}, got {k}")
        bu, bv = self.bases[k]
        return (bu.n_cv, bv.n_cv)

    @property
    def offset_total(self) -> int:
        return int(len(self.offset_levels))

    def offset_count(self, k: int) -> int:
        """Number of stored (non-zero) offsets at level ``k``."""
        return int(np.count_nonzero(self.offset_levels == k))

    def dense_offsets(self) -> list[np.ndarray]:
        """Per-level offset grids ``(nu_k, nv_k, 3)``; level 0 is all zeros."""
        out = [np.zeros((*self.grid_shape(k), 3)) for k in range(self.levels)]
        for k in range(1, self.levels):
            sel = self.offset_levels == k
            ij = self.offset_indices[sel]
            out[k][ij[:, 0], ij[:, 1]] = self.offset_values[sel]
        return out

    def with_dense_offsets(self, dense: Sequence[np.ndarray], *, atol: float = 0.0
                           ) -> HierarchicalSurface:
        """A copy whose offsets are the non-zero entries (``|o| > atol``) of ``dense``."""
        lv, ij, vals = [], [], []
        for k in range(1, self.levels):
            d = np.asarray(dense[k], dtype=np.float64)
            if d.shape != (*self.grid_shape(k), 3):
                raise SurfaceError(
                    f"level {k} offsets must have shape {(*self.grid_shape(k), 3)}, got {d.shape}"
                )
            nz = np.argwhere(np.linalg.norm(d, axis=-1) > atol)
            lv.append(np.full(len(nz), k))
            ij.append(nz)
            vals.append(d[nz[:, 0], nz[:, 1]])
        return make_hierarchy(self.base_points, levels=self.levels, periodic=self.periodic,
                              offset_levels=np.concatenate(lv), offset_indices=np.concatenate(ij),
                              offset_values=np.concatenate(vals))

    def with_base_points(self, base_points: np.ndarray) -> HierarchicalSurface:
        """A copy with other level-0 control vertices (the offsets are kept)."""
        return make_hierarchy(base_points, levels=self.levels, periodic=self.periodic,
                              offset_levels=self.offset_levels,
                              offset_indices=self.offset_indices,
                              offset_values=self.offset_values)


def make_hierarchy(base_points: np.ndarray, *, levels: int = 5,
                   periodic: tuple[bool, bool] = (True, True),
                   offset_levels: np.ndarray | None = None,
                   offset_indices: np.ndarray | None = None,
                   offset_values: np.ndarray | None = None) -> HierarchicalSurface:
    """Validate and build a :class:`HierarchicalSurface`.

    Offsets are stored sorted by (level, i, j); zero rows are dropped; duplicates are an error.
    """
    bp = np.array(base_points, dtype=np.float64)
    if bp.ndim != 3 or bp.shape[2] != 3:
        raise SurfaceError(f"base points must have shape (nu, nv, 3), got {bp.shape}")
    if not np.all(np.isfinite(bp)):
        raise SurfaceError("base points must be finite")
    periodic = (bool(periodic[0]), bool(periodic[1]))
    for axis, (n, per) in enumerate(zip(bp.shape[:2], periodic)):
        if n < (3 if per else 4):
            raise SurfaceError(
                f"direction {'uv'[axis]} needs at least {3 if per else 4} control vertices, got {n}"
            )
    if not isinstance(levels, (int, np.integer)) or not 1 <= levels <= 8:
        raise SurfaceError(f"levels must be an integer in 1..8, got {levels!r}")
    if offset_levels is None:
        lv = np.zeros(0, np.int32)
        ij = np.zeros((0, 2), np.int32)
        vals = np.zeros((0, 3))
    else:
        lv = np.asarray(offset_levels).astype(np.int64).ravel()
        ij = np.asarray(offset_indices).astype(np.int64).reshape(-1, 2)
        vals = np.asarray(offset_values, dtype=np.float64).reshape(-1, 3)
        if not (len(lv) == len(ij) == len(vals)):
            raise SurfaceError(
                f"offset arrays disagree in length: levels {len(lv)}, indices {len(ij)}, "
                f"values {len(vals)}"
            )
        if not np.all(np.isfinite(vals)):
            raise SurfaceError("offset values must be finite")
    hs = HierarchicalSurface(bp, int(levels), periodic, lv, ij, vals)
    if len(lv):
        if lv.min() < 1 or lv.max() >= levels:
            raise SurfaceError(f"offset levels must be in 1..{levels - 1}, got "
                               f"[{lv.min()}, {lv.max()}]")
        shapes = np.array([hs.grid_shape(k) for k in range(levels)])
        lim = shapes[lv]
        bad = (ij < 0) | (ij >= lim)
        if bad.any():
            r = int(np.argwhere(bad.any(1))[0, 0])
            raise SurfaceError(
                f"offset {r}: index {ij[r].tolist()} outside level {lv[r]} grid "
                f"{tuple(shapes[lv[r]])}"
            )
        keep = np.linalg.norm(vals, axis=1) > 0
        lv, ij, vals = lv[keep], ij[keep], vals[keep]
        order = np.lexsort((ij[:, 1], ij[:, 0], lv))
        lv, ij, vals = lv[order], ij[order], vals[order]
        key = np.stack([lv, ij[:, 0], ij[:, 1]], 1)
        dup = np.all(key[1:] == key[:-1], axis=1)
        if dup.any():
            r = int(np.argwhere(dup)[0, 0]) + 1
            raise SurfaceError(f"offset {key[r].tolist()} (level, i, j) is stored twice")
    object.__setattr__(hs, "offset_levels", lv.astype(np.int32))
    object.__setattr__(hs, "offset_indices", ij.astype(np.int32))
    object.__setattr__(hs, "offset_values", vals)
    return hs


def apply_sparse(m: sp.spmatrix, x: np.ndarray) -> np.ndarray:
    """``m @ x`` over the point axis of ``x`` of shape ``(n, 3)`` or ``(..., n, 3)``."""
    if x.ndim == 2:
        return m @ x
    lead = x.shape[:-2]
    n = x.shape[-2]
    xt = np.moveaxis(x.reshape(-1, n, 3), 1, 0).reshape(n, -1)
    y = (m @ xt).reshape(m.shape[0], -1, 3)
    return np.moveaxis(y, 0, 1).reshape(*lead, m.shape[0], 3)


def flatten_net(hs: HierarchicalSurface, k: int, net: np.ndarray) -> np.ndarray:
    """A level-k net as flat ``(..., n_k, 3)``, whether given flat or as ``(..., nu, nv, 3)``."""
    net = np.asarray(net)
    nu, nv = hs.grid_shape(k)
    if net.ndim >= 3 and net.shape[-3:-1] == (nu, nv):
        return net.reshape(*net.shape[:-3], nu * nv, 3)
    if net.shape[-2] != nu * nv:
        raise SurfaceError(f"level {k} net must have {nu}x{nv} control vertices, got {net.shape}")
    return net


def frames_from_derivatives(su: np.ndarray, sv: np.ndarray) -> np.ndarray:
    """Orthonormal frames ``(..., 3, 3)`` (last axis: t_u, t_v, n) from surface derivatives."""
    tu = su / np.maximum(np.linalg.norm(su, axis=-1, keepdims=True), _EPS)
    n = np.cross(su, sv)
    n = n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), _EPS)
    tv = np.cross(n, tu)
    return np.stack([tu, tv, n], axis=-1)


@dataclass(frozen=True)
class LevelOperators:
    """Precomputed sparse operators of a hierarchy (build with :func:`make_operators`).

    For every level k: ``refine[k]`` maps the level-k net to level k+1 (``k < L-1``);
    ``node_pos[k]``, ``node_du[k]``, ``node_dv[k]`` evaluate the level-k surface and its
    derivatives at the nodes of level k; for k >= 1, ``active[k]`` are the flat indices of the
    stored offsets of level k, ``offsets[k]`` their values, and ``frame_du[k]``/``frame_dv[k]``
    the derivatives of the level-(k-1) surface at those nodes as operators on the level-(k-1)
    net (only the rows where offsets exist: frames are computed only there).
    """

    surface: HierarchicalSurface = field(repr=False)
    refine: tuple[sp.csr_matrix, ...] = field(repr=False)
    node_pos: tuple[sp.csr_matrix, ...] = field(repr=False)
    node_du: tuple[sp.csr_matrix, ...] = field(repr=False)
    node_dv: tuple[sp.csr_matrix, ...] = field(repr=False)
    active: tuple[np.ndarray, ...] = field(repr=False)
    offsets: tuple[np.ndarray, ...] = field(repr=False)
    frame_du: tuple[sp.csr_matrix | None, ...] = field(repr=False)
    frame_dv: tuple[sp.csr_matrix | None, ...] = field(repr=False)

    @property
    def levels(self) -> int:
        return self.surface.levels


def _tensor(bu: UniformBasis, bv: UniformBasis, du: int, dv: int) -> sp.csr_matrix:
    mu = bu.design(bu.nodes(), du)
    mv = bv.design(bv.nodes(), dv)
    return sp.kron(mu, mv, format="csr")


def make_operators(hs: HierarchicalSurface, *, all_active: bool = False) -> LevelOperators:
    """Precompute refinement operators, node stencils and the offset frames of ``hs``.

    With ``all_active`` every vertex of every level gets a frame operator, so
    :func:`push_down` accepts arbitrary dense ``offsets`` (editing and fitting use this).
    """
    L = hs.levels
    bases = hs.bases
    refine, pos, du, dv = [], [], [], []
    for k in range(L):
        bu, bv = bases[k]
        pos.append(_tensor(bu, bv, 0, 0))
        du.append(_tensor(bu, bv, 1, 0))
        dv.append(_tensor(bu, bv, 0, 1))
        if k < L - 1:
            refine.append(sp.kron(bu.refinement_matrix(), bv.refinement_matrix(), format="csr"))
    active, offs, fdu, fdv = [np.zeros(0, np.int64)], [np.zeros((0, 3))], [None], [None]
    for k in range(1, L):
        sel = hs.offset_levels == k
        ij = hs.offset_indices[sel].astype(np.int64)
        nu, nv = hs.grid_shape(k)
        flat = ij[:, 0] * nv + ij[:, 1]
        vals = hs.offset_values[sel]
        if all_active:
            dense = np.zeros((nu * nv, 3))
            dense[flat] = vals
            flat, vals = np.arange(nu * nv), dense
        active.append(flat)
        offs.append(vals)
        if len(flat):
            fdu.append((du[k][flat] @ refine[k - 1]).tocsr())
            fdv.append((dv[k][flat] @ refine[k - 1]).tocsr())
        else:
            fdu.append(None)
            fdv.append(None)
    return LevelOperators(hs, tuple(refine), tuple(pos), tuple(du), tuple(dv), tuple(active),
                          tuple(offs), tuple(fdu), tuple(fdv))


def push_down(ops: LevelOperators, base_points: np.ndarray | None = None,
              hook: Callable[[int, np.ndarray], np.ndarray] | None = None,
              *, stop: int | None = None, grid: bool = True,
              offsets: Sequence[np.ndarray] | None = None) -> list[np.ndarray]:
    """Evaluate every level's net, coarse to fine.

    Parameters
    ----------
    ops : LevelOperators
    base_points : (nu0, nv0, 3) or (F, nu0, nv0, 3) float64, optional
        Level-0 control vertices (default: the surface's own); a leading batch axis evaluates
        several frames at once.
    hook : callable ``(k, net_k) -> net_k``, optional
        Called with the flat level-k net ``(n_k, 3)`` or ``(F, n_k, 3)`` before it is refined
        (bones move level 0, muscles move the CVs of their level).
    stop : int, optional
        Last level to compute (default: the finest).
    grid : bool
        Return nets shaped ``(..., nu_k, nv_k, 3)`` (default) or flat ``(..., n_k, 3)``.
    offsets : list of arrays, optional
        Replacement offsets per level, each ``(len(ops.active[k]), 3)`` (or a full grid when
        the operators were made with ``all_active``); default: the surface's own.

    Returns
    -------
    list of ndarray, one net per level 0..stop.
    """
    hs = ops.surface
    stop = hs.levels - 1 if stop is None else stop
    bp = hs.base_points if base_points is None else np.asarray(base_points, dtype=np.float64)
    lead = bp.shape[:-3]
    net = bp.reshape(*lead, -1, 3)
    nets = []
    for k in range(stop + 1):
        if k > 0:
            prev = net
            net = apply_sparse(ops.refine[k - 1], prev)
            act = ops.active[k]
            if len(act):
                fr = frames_from_derivatives(apply_sparse(ops.frame_du[k], prev),
                                             apply_sparse(ops.frame_dv[k], prev))
                o = ops.offsets[k] if offsets is None else np.asarray(offsets[k]).reshape(-1, 3)
                net[..., act, :] += np.einsum("...ab,...b->...a", fr, o)
        if hook is not None:
            net = hook(k, net)
        nets.append(net)
    if grid:
        return [n.reshape(*lead, *hs.grid_shape(k), 3) for k, n in enumerate(nets)]
    return nets


def local_frames(ops: LevelOperators, k: int, net_k: np.ndarray) -> np.ndarray:
    """Frames of the level-k surface at the nodes of level k+1 (the offset frames of k+1).

    Returns ``(..., nu_{k+1}, nv_{k+1}, 3, 3)``; the last axis holds t_u, t_v, n.
    """
    hs = ops.surface
    flat = flatten_net(hs, k, net_k)
    fine = apply_sparse(ops.refine[k], flat)
    fr = frames_from_derivatives(apply_sparse(ops.node_du[k + 1], fine),
                                 apply_sparse(ops.node_dv[k + 1], fine))
    return fr.reshape(*fr.shape[:-3], *hs.grid_shape(k + 1), 3, 3)


def surface_frames(ops: LevelOperators, k: int, net_k: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Surface points and frames of the level-k surface at its own nodes.

    Parameters
    ----------
    net_k : (..., n_k, 3) or (..., nu_k, nv_k, 3) level-k net

    Returns
    -------
    points : (..., n_k, 3)
    frames : (..., n_k, 3, 3)  last axis t_u, t_v, n
    """
    net_k = flatten_net(ops.surface, k, net_k)
    p = apply_sparse(ops.node_pos[k], net_k)
    fr = frames_from_derivatives(apply_sparse(ops.node_du[k], net_k),
                                 apply_sparse(ops.node_dv[k], net_k))
    return p, fr


def evaluate_net(net: np.ndarray, uv: np.ndarray, *, periodic: tuple[bool, bool] = (True, True),
                 level: int = 0, deriv: tuple[int, int] = (0, 0)) -> np.ndarray:
    """Evaluate the B-spline surface of one net at scattered parameters.

    Parameters
    ----------
    net : (nu_k, nv_k, 3) float64   control net of level ``level``
    uv : (n, 2) float64             parameters, level-0 patch units
    deriv : (du, dv)                derivative orders (0..2 each)

    Returns
    -------
    (n, 3) float64
    """
    net = np.asarray(net, dtype=np.float64)
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    h = 2.0 ** -level
    bu = UniformBasis(net.shape[0], periodic[0], h) if periodic[0] else \
        make_basis((net.shape[0] - 3), periodic=False, h=h)
    bv = UniformBasis(net.shape[1], periodic[1], h) if periodic[1] else \
        make_basis((net.shape[1] - 3), periodic=False, h=h)
    iu, wu = bu.locate(uv[:, 0], deriv[0])
    iv, wv = bv.locate(uv[:, 1], deriv[1])
    g = net[iu[:, :, None], iv[:, None, :]]            # (n, 4, 4, 3)
    return np.einsum("na,nb,nabc->nc", wu, wv, g)
