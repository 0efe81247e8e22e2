"""Hierarchical B-spline surfaces: reference + offset control vertices over levels.

Every level-k+1 control vertex is ``R + o1 t_u + o2 t_v + o3 n`` where ``R`` is the refined
level-k net (midpoint refinement, so a zero offset reproduces the coarser surface exactly) and
``(t_u, t_v, n)`` is the orthonormal frame of the level-k *surface* at the vertex's node
(Forsey & Bartels 1988; paper §2.1). Only non-zero offsets are stored, as
``(level, i, j, offset)`` rows.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from lw_usd import kernels_turned_off
from lw_usd.errors import SurfaceError
from lw_usd.hbspline.basis import UniformBasis, make_basis

if TYPE_CHECKING:   # scipy is imported where a sparse matrix is made (it costs ~0.13 s)
    import scipy.sparse as sp

try:  # the compiled kernels (optional: built by `pip install` where a C compiler is;
    # LW_KERNELS=off uses the numpy/scipy paths, which give the same bits)
    if kernels_turned_off():
        raise ImportError("LW_KERNELS=off")
    from lw_usd.hbspline import _kernels
except ImportError:  # pragma: no cover
    _kernels = None

__all__ = [
    "HierarchicalSurface",
    "make_hierarchy",
    "LevelOperators",
    "make_operators",
    "push_down",
    "refine_level",
    "spmm",
    "local_frames",
    "surface_frames",
    "frames_from_derivatives",
    "apply_sparse",
    "flatten_net",
    "level_bases",
]

_EPS = 1e-12
_MAX_WORKSPACES = 4           # per LevelOperators: (thread, dtype) pairs with scratch arrays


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
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __getstate__(self) -> dict:
        """Pickled with what is derived once (grid shapes, refinement plans, the bone
        levels) but without the per-thread workspaces (a worker makes its own)."""
        state = dict(self.__dict__)
        state["_cache"] = {k: v for k, v in self._cache.items()
                           if k[0] in ("grids", "plans", "bone_levels")}
        return state

    @property
    def levels(self) -> int:
        return self.surface.levels


def _tensor(bu: UniformBasis, bv: UniformBasis, du: int, dv: int) -> sp.csr_matrix:
    import scipy.sparse as sp

    mu = bu.design(bu.nodes(), du)
    mv = bv.design(bv.nodes(), dv)
    return sp.kron(mu, mv, format="csr")


def make_operators(hs: HierarchicalSurface, *, all_active: bool = False) -> LevelOperators:
    """Precompute refinement operators, node stencils and the offset frames of ``hs``.

    With ``all_active`` every vertex of every level gets a frame operator, so
    :func:`push_down` accepts arbitrary dense ``offsets`` (editing and fitting use this).
    """
    import scipy.sparse as sp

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
              offsets: Sequence[np.ndarray] | None = None,
              dtype: type | np.dtype = np.float64,
              single_fast: bool = True) -> list[np.ndarray]:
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
    dtype : {float64, float32}
        Arithmetic and result type. float64 (default) is exact to rounding; float32 halves the
        memory traffic of a per-frame push-down whose nets are only tessellated (about 1e-6
        relative error).
    single_fast : bool
        A single frame of a periodic surface takes the block-window path (default; faster,
        its products are BLAS's, so its last bits depend on the CPU); False gives it the
        bits of the batched path, the same on every machine (:func:`refine_level`).

    Returns
    -------
    list of ndarray, one net per level 0..stop (fresh arrays; level 0 may be a view of
    ``base_points``).

    Notes
    -----
    A single frame of a periodic surface refines with two batched products on block windows
    (no sparse matrices), takes the frame derivatives from a 3x3 stencil of the refined net at
    the offset nodes only, and adds ``o1 t_u + o2 t_v + o3 n`` as a combination of ``S_u``,
    ``S_v`` and ``S_u x S_v`` (see :func:`_offset_vectors`); scratch arrays are reused between
    calls (per thread). Batches and clamped directions use the sparse operators of ``ops``.
    """
    hs = ops.surface
    stop = hs.levels - 1 if stop is None else stop
    dt = np.dtype(dtype)
    if dt not in (np.dtype(np.float64), np.dtype(np.float32)):
        raise SurfaceError(f"dtype must be float64 or float32, got {dt}")
    bp = hs.base_points if base_points is None else np.asarray(base_points)
    bp = np.asarray(bp, dtype=dt)
    lead = bp.shape[:-3]
    nf = math.prod(lead)
    net = bp.reshape(*lead, -1, 3)
    nets = []
    x = None                                   # the current net as (n_k, nf * 3)
    plans = _plans(ops, dt) if stop > 0 else []
    for k in range(stop + 1):
        if k > 0:
            x = _refine_level(ops, plans[k], x, nf, dt, offsets, single_fast=single_fast)
            net = x.reshape(-1, 3) if nf == 1 and not lead else \
                np.ascontiguousarray(x.reshape(-1, nf, 3).transpose(1, 0, 2)).reshape(
                    *lead, -1, 3)
        if hook is not None:
            net = hook(k, net)
            x = None
        nets.append(net)
        if k < stop and x is None:
            x = _point_major(net, lead, nf, dt)
    if grid:
        shapes = ops._cache.get(("grids",))
        if shapes is None:
            shapes = ops._cache[("grids",)] = [hs.grid_shape(k) for k in range(hs.levels)]
        return [n.reshape(*lead, *shapes[k], 3) for k, n in enumerate(nets)]
    return nets


def _point_major(net: np.ndarray, lead: tuple, nf: int, dt: np.dtype) -> np.ndarray:
    """A net ``(..., n, 3)`` as a C-contiguous ``(n, nf * 3)`` array (frames side by side)."""
    net = np.asarray(net)
    if not lead:
        return np.ascontiguousarray(net.reshape(-1, 3), dtype=dt)
    flat = net.reshape(nf, -1, 3)
    return np.ascontiguousarray(flat.transpose(1, 0, 2), dtype=dt).reshape(flat.shape[1], -1)


def spmm(m: sp.csr_matrix, x: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``out[...] = m @ x`` for C-contiguous 2-D ``x`` and ``out`` (no temporaries).

    float64 with int32 indices goes to the compiled kernel where it is built (the same sums in
    the same order as scipy's, without zero-filling ``out`` first), otherwise to scipy."""
    if (_kernels is not None and m.dtype == np.float64 and x.dtype == np.float64
            and out.dtype == np.float64 and m.indices.dtype == np.int32
            and m.indptr.dtype == np.int32):
        _kernels.csr_matmul(m.shape[0], m.shape[1], x.shape[1], m.indptr, m.indices, m.data,
                            x, out)
        return out
    return _spmm_scipy(m, x, out)


def _spmm_scipy(m: sp.csr_matrix, x: np.ndarray, out: np.ndarray) -> np.ndarray:
    """:func:`spmm` by scipy (zero-fill, then its accumulating product)."""
    try:  # scipy's kernel for csr @ dense that accumulates into a given output
        from scipy.sparse._sparsetools import csr_matvecs
    except ImportError:  # pragma: no cover - scipy without the private kernel
        from lw_usd.hbspline.csr import Csr

        out[...] = (m.scipy() if isinstance(m, Csr) else m) @ x
        return out
    out.fill(0)
    csr_matvecs(m.shape[0], m.shape[1], x.shape[1], m.indptr, m.indices, m.data, x.ravel(),
                out.ravel())
    return out


def _periodic_blocks(r: np.ndarray) -> tuple[int, int, np.ndarray] | None:
    """Block form ``(b, pad, w (2b, b + 2 pad))`` of a periodic refinement matrix ``r (2n, n)``.

    Fine rows ``2bp .. 2bp+2b-1`` depend only on coarse CVs ``bp-pad .. bp+b-1+pad``
    (cyclically, ``pad = 1``) with the same weights ``w`` for every block ``p``; a short axis
    is one dense block (``b = n``, ``pad = 0``). ``None`` if ``r`` is not like that.
    """
    n = r.shape[1]
    if r.shape[0] != 2 * n:
        return None
    b = max(d for d in range(1, min(n, 12) + 1) if n % d == 0)
    if b + 2 > n or b < 4:
        return (n, 0, r.copy())
    cols = (np.arange(n // b)[:, None] * b - 1 + np.arange(b + 2)) % n
    rows = np.arange(2 * n).reshape(n // b, 2 * b)
    w = r[rows[0][:, None], cols[0]]
    back = np.zeros_like(r)
    back[rows[:, :, None], cols[:, None, :]] = w
    return (b, 1, w) if np.array_equal(back, r) else None


def _plans(ops: LevelOperators, dt: np.dtype) -> list:
    """Cached per-level operators of :func:`_refine_level` (index k, for k >= 1)."""
    key = ("plans", dt.str)
    plans = ops._cache.get(key)
    if plans is None:
        plans = [None] + [_level_plan(ops, k, dt) for k in range(1, ops.levels)]
        ops._cache[key] = plans
    return plans


def _level_plan(ops: LevelOperators, k: int, dt: np.dtype) -> dict:
    import scipy.sparse as sp

    hs = ops.surface
    act = ops.active[k]
    (bu, bv), (fu, fv) = hs.bases[k - 1], hs.bases[k]
    plan = {"k": k, "refine": ops.refine[k - 1].astype(dt), "act": act,
            "coarse": (bu.n_cv, bv.n_cv),
            "act3": (act[:, None] * 3 + np.arange(3)).ravel()}
    # separable form of the refinement for batches: along v, then along u (2.5 + 2.5 weights
    # per fine CV instead of 6.25 for the tensor product)
    ru, rv = bu.refinement_matrix(), bv.refinement_matrix()
    plan["refine_v"] = sp.kron(sp.identity(bu.n_cv, format="csr"), rv, format="csr").astype(dt)
    plan["refine_u"] = sp.kron(ru, sp.identity(fv.n_cv, format="csr"), format="csr").astype(dt)
    for name in ("refine_v", "refine_u"):
        plan[name].eliminate_zeros()
        plan[name].sort_indices()
    blk_u = _periodic_blocks(bu.refinement_matrix().toarray()) if bu.periodic else None
    blk_v = _periodic_blocks(bv.refinement_matrix().toarray()) if bv.periodic else None
    if blk_u is not None and blk_v is not None:
        # separable: v by a batched product on windows of the interleaved rows (the 3
        # components ride along through kron(w_v^T, I_3)), then u on windows of rows
        plan["u"] = (blk_u[0], blk_u[1], blk_u[2].astype(dt))
        plan["v"] = (blk_v[0], blk_v[1], np.kron(blk_v[2].T, np.eye(3)).astype(dt))
    if len(act):
        d = sp.vstack([ops.node_du[k][act], ops.node_dv[k][act]], format="csr")
        plan["deriv"] = d.astype(dt)
        plan["offsets"] = np.ascontiguousarray(ops.offsets[k].T, dtype=dt)
        st = _node_stencil(fu, fv, act)
        plan["stencil"] = None if st is None else (st[0], st[1].astype(dt))
    return plan


def _node_stencil(bu: UniformBasis, bv: UniformBasis, act: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray] | None:
    """Node indices ``(s * m,)`` and weights ``(2, s)`` of the (S_u, S_v) stencil
    of a periodic level at the nodes ``act`` (``None`` unless both directions are periodic)."""
    if not (bu.periodic and bv.periodic):
        return None
    t = []
    for b in (bu, bv):
        d0 = b.design(b.nodes()[:1], 0).toarray()[0]
        d1 = b.design(b.nodes()[:1], 1).toarray()[0]
        off = (np.arange(b.n_cv) + b.n_cv // 2) % b.n_cv - b.n_cv // 2
        keep = (d0 != 0) | (d1 != 0)
        t.append((off[keep], d0[keep], d1[keep]))
    (ou, u0, u1), (ov, v0, v1) = t
    du = np.outer(u1, v0).ravel()
    dv = np.outer(u0, v1).ravel()
    keep = (du != 0) | (dv != 0)
    di = np.repeat(ou, len(ov))[keep]
    dj = np.tile(ov, len(ou))[keep]
    i, j = act // bv.n_cv, act % bv.n_cv
    node = ((i[None] + di[:, None]) % bu.n_cv) * bv.n_cv + (j[None] + dj[:, None]) % bv.n_cv
    return node.ravel(), np.stack([du[keep], dv[keep]])


def _strided(base: np.ndarray, offset: int, shape: tuple, strides: tuple) -> np.ndarray:
    """A view of the C-contiguous ``base`` (offset and strides in elements; bounds-checked)."""
    isz = base.itemsize
    return np.ndarray(shape, base.dtype, buffer=base, offset=offset * isz,
                      strides=tuple(st * isz for st in strides))


def _workspace(ops: LevelOperators, plan: dict, dt: np.dtype) -> dict:
    """Per-thread scratch arrays (and window views on them) of one level, reused between calls
    and never returned."""
    key = ("ws", threading.get_ident(), plan["k"], dt.str)
    ws = ops._cache.get(key)
    if ws is None:
        keys = [c for c in list(ops._cache) if c[0] == "ws"]
        owners = list(dict.fromkeys((c[1], c[3]) for c in keys))
        if (key[1], key[3]) not in owners and len(owners) >= _MAX_WORKSPACES:
            for c in keys:                     # bounded: threads come and go
                if (c[1], c[3]) == owners[0]:
                    ops._cache.pop(c, None)
        m = len(plan["act"])
        st = plan.get("stencil")
        ws = {name: np.empty(shape, dt) for name, shape in (
            ("g", (3, 5, m)), ("r", (3, m)), ("coef", (3, m)), ("world", (3, m)),
            ("nb", (len(st[0]) if st is not None else 0, 3)))}
        if "u" in plan:
            nu, nv = plan["coarse"]
            bu, pu, _ = plan["u"]
            bv, pv, kv = plan["v"]
            cols = (nv + 2 * pv) * 3
            row = 2 * nv * 3
            xv = ws["xv"] = np.empty((nu, cols), dt)
            yu = ws["yu"] = np.empty((nu + 2 * pu, row), dt)
            ws["winv"] = _strided(xv, 0, (nv // bv, nu, kv.shape[0]), (bv * 3, cols, 1))
            ws["dstv"] = _strided(yu, pu * row, (nv // bv, nu, 2 * bv * 3), (2 * bv * 3, row, 1))
            ws["winu"] = _strided(yu, 0, (nu // bu, bu + 2 * pu, row), (bu * row, row, 1))
        ops._cache[key] = ws
    return ws


def refine_level(ops: LevelOperators, k: int, x: np.ndarray, nf: int, *,
                 out: np.ndarray | None = None, dtype: type | np.dtype = np.float64,
                 offsets: Sequence[np.ndarray] | None = None,
                 single_fast: bool = True) -> np.ndarray:
    """One push-down step: the level-k net from the level-(k-1) net, point-major.

    Parameters
    ----------
    x : (n_{k-1}, nf * 3) C-contiguous, ``dtype``   frames side by side (frame f's point i is
        ``x[i, 3 f : 3 f + 3]``)
    out : (n_k, nf * 3), optional   where to write the result (else a fresh array)
    offsets : as in :func:`push_down`
    single_fast : a single frame of a periodic surface takes the block-window path (faster,
        different rounding, and BLAS's products, whose last bits depend on the CPU); ``False``
        gives every frame the bits of the batched path, whatever the batch and the machine (a
        bake needs that: a frame must not depend on the frames baked with it, nor on where)

    Returns
    -------
    (n_k, nf * 3) ``dtype``: the refined net plus the level-k offsets in the frames of the
    level-(k-1) surface.
    """
    dt = np.dtype(dtype)
    plan = _plans(ops, dt)[k]
    return _refine_level(ops, plan, x, nf, dt, offsets, out, single_fast)


def _refine_level(ops: LevelOperators, plan: dict, x: np.ndarray, nf: int, dt: np.dtype,
                  offsets: Sequence[np.ndarray] | None, y: np.ndarray | None = None,
                  single_fast: bool = True) -> np.ndarray:
    """Level-k net ``(n_k, nf * 3)``: refined level k-1 plus the offsets in their frames."""
    k = plan["k"]
    act = plan["act"]
    m = len(act)
    single = nf == 1 and single_fast
    if y is None:
        y = np.empty((plan["refine"].shape[0], x.shape[1]), dt)
    if single and "u" in plan:
        _refine_periodic(x, plan, _workspace(ops, plan, dt), y)
    elif single:
        spmm(plan["refine"], x, y)
    else:
        ws = _batch_workspace(ops, plan, dt, nf)
        spmm(plan["refine_u"], spmm(plan["refine_v"], x, ws["half"]), y)
    if not m:
        return y
    if single:
        ws = _workspace(ops, plan, dt)
        st = plan["stencil"]
    else:
        st = None
    if st is not None:
        nb = ws["nb"]
        np.take(y, st[0], axis=0, out=nb)
        sd = np.matmul(st[1], nb.reshape(len(st[1][0]), -1))
    else:
        sd = spmm(plan["deriv"], y, ws["sd"]) if not single else \
            spmm(plan["deriv"], y, np.empty((2 * m, x.shape[1]), dt))
    if offsets is None:
        o = plan["offsets"] if nf == 1 else ws["o"]
    else:
        o = np.asarray(offsets[k], dtype=dt).reshape(-1, 3).T
        if nf > 1:
            o = np.repeat(o, nf, axis=1)
    world = _offset_vectors(sd.reshape(2, m * nf, 3), o, ws)
    if nf == 1:
        y.reshape(-1)[plan["act3"]] += world.T.ravel()
    else:
        y3 = y.reshape(-1, nf, 3)
        y3[act] += world.T.reshape(m, nf, 3)
    return y


def sized_buffers(cache: dict, key: tuple, make, sizes: int = 2):
    """``cache[key]``, made by ``make()`` the first time; ``key`` is ``(kind, thread, ...,
    size)`` and a thread keeps ``sizes`` sizes of a kind (a bake alternates between its block
    and a shorter last one), so the oldest other sizes are dropped first."""
    got = cache.get(key)
    if got is None:
        mine = [k for k in list(cache) if k[:-1] == key[:-1]]
        for k in mine[: max(0, len(mine) - (sizes - 1))]:
            cache.pop(k, None)
        got = cache[key] = make()
    return got


def _batch_workspace(ops: LevelOperators, plan: dict, dt: np.dtype, nf: int) -> dict:
    """Per-thread scratch arrays of the batched step of one level for ``nf`` frames (a few
    batch sizes are kept per thread: a bake alternates between its block and a last one)."""
    key = ("bws", threading.get_ident(), plan["k"], dt.str, nf)
    if key not in ops._cache:
        owners = list(dict.fromkeys(c[1] for c in ops._cache if c[0] == "bws"))
        if key[1] not in owners and len(owners) >= _MAX_WORKSPACES:
            for c in [c for c in list(ops._cache) if c[0] == "bws" and c[1] == owners[0]]:
                ops._cache.pop(c, None)

    def make() -> dict:
        m = len(plan["act"])
        p = m * nf
        ws = {name: np.empty(shape, dt) for name, shape in (
            ("g", (3, 5, p)), ("r", (3, p)), ("coef", (3, p)), ("world", (3, p)),
            ("sd", (2 * m, nf * 3)), ("half", (plan["refine_v"].shape[0], nf * 3)))}
        if m:
            ws["o"] = np.ascontiguousarray(np.repeat(plan["offsets"], nf, axis=1))
        return ws

    return sized_buffers(ops._cache, key, make, sizes=4)


def _refine_periodic(x: np.ndarray, plan: dict, ws: dict, y: np.ndarray) -> None:
    """Midpoint refinement of a periodic net ``x (nu * nv, 3)`` into ``y (4 nu nv, 3)``.

    Two batched products on block windows of padded copies: along v (rows of interleaved
    CVs), then along u; only the few weights of each block are multiplied.
    """
    nu, nv = plan["coarse"]
    bu, pu, wu = plan["u"]
    _, pv, kv = plan["v"]
    x2 = x.reshape(nu, nv * 3)
    xv, yu = ws["xv"], ws["yu"]
    if pv:
        xv[:, 3:-3] = x2
        xv[:, :3] = x2[:, -3:]
        xv[:, -3:] = x2[:, :3]
        np.matmul(ws["winv"], kv, out=ws["dstv"])
    else:
        np.matmul(x2, kv, out=yu[pu:nu + pu])
    if pu:
        yu[0] = yu[-2]
        yu[-1] = yu[1]
    np.matmul(wu, ws["winu"], out=y.reshape(nu // bu, 2 * bu, -1))


def _offset_vectors(sd: np.ndarray, o: np.ndarray, ws: dict | None = None) -> np.ndarray:
    """World vectors ``(3, p)`` (component-major) of offsets ``o (3, p)`` in the frames of
    ``S_u, S_v = sd (2, p, 3)``.

    With ``n = S_u x S_v``, ``t_u = S_u / |S_u|``, ``n' = n / |n|`` and
    ``t_v = n' x t_u = (|S_u|^2 S_v - (S_u . S_v) S_u) / (|n| |S_u|)``, the vector
    ``o1 t_u + o2 t_v + o3 n'`` is ``alpha S_u + beta S_v + gamma n`` with
    ``alpha = (o1 - o2 (S_u . S_v) / |n|) / |S_u|``, ``beta = o2 |S_u| / |n|`` and
    ``gamma = o3 / |n|`` (norms clamped below at 1e-12 as in
    :func:`frames_from_derivatives`); no 3x3 frames are built.
    """
    p = sd.shape[1]
    if ws is None:
        ws = {name: np.empty(shape, sd.dtype) for name, shape in
              (("g", (3, 5, p)), ("r", (3, p)), ("coef", (3, p)), ("world", (3, p)))}
    g = ws["g"]                                # S_u, S_v, n component-major; rows 3, 4 wrap
    g[:2, :3] = sd.transpose(0, 2, 1)
    g[:2, 3:] = g[:2, :2]
    u, v, n = g[0], g[1], g[2, :3]
    r, coef = ws["r"], ws["coef"]              # r: |S_u|^2, S_u . S_v, |n|^2
    np.multiply(u[2:5], v[1:4], out=coef)
    np.multiply(u[1:4], v[2:5], out=n)
    n -= coef
    np.einsum("kcj,cj->kj", g[:2, :3], u[:3], out=r[:2])
    np.einsum("cj,cj->j", n, n, out=r[2])
    qn = r[0::2]
    np.maximum(qn, _EPS * _EPS, out=qn)
    np.sqrt(qn, out=qn)                        # |S_u|, |n|
    su, d, nn = r
    np.divide(o[1], nn, out=coef[2])
    np.multiply(coef[2], su, out=coef[1])
    np.multiply(coef[2], d, out=coef[0])
    np.subtract(o[0], coef[0], out=coef[0])
    coef[0] /= su
    np.divide(o[2], nn, out=coef[2])
    return np.einsum("kj,kcj->cj", coef, g[:, :3], out=ws["world"])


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
