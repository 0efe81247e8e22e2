"""Economical hierarchical fit of the head target (budgeted, region-weighted, point-to-plane).

:func:`lw_usd.hbspline.fit.fit_hierarchy` activates every vertex whose support sees an error
above the tolerance and, under a budget, the worst ones first. For a face that spends the
budget on the tangential (parameter) misfit of smooth regions. This fitter keeps the
reference + offset scheme and the frames of the core, and differs in three ways:

* each level has its own budget and tolerance;
* the activation error is the *normal* distance to the coarser surface, weighted per sample
  (the face counts more than the throat), so vertices appear where the shape needs detail;
* from ``plane_from`` on, a level fits the normal part of the residual and only a fraction
  of its tangential part, i.e. it moves the surface more than its parameterization.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from lw_usd.hbspline import (
    HierarchicalSurface,
    design_matrix,
    level_bases,
    make_hierarchy,
    make_operators,
    push_down,
)
from lw_usd.hbspline.fit import damped_solve, store_offsets, support_max

if TYPE_CHECKING:   # scipy is imported where a sparse matrix is made (it costs ~0.13 s)
    import scipy.sparse as sp

__all__ = ["HeadFitReport", "fit_head_surface"]


@dataclass(frozen=True)
class HeadFitReport:
    """Residuals and stored offsets per level.

    Attributes
    ----------
    rms_error, max_normal_error : tuple of float, cm   after each level (normal distance)
    offsets : tuple of int                              stored offsets per level (0 for level 0)
    """

    rms_error: tuple[float, ...]
    max_normal_error: tuple[float, ...]
    offsets: tuple[int, ...]

    @property
    def total_offsets(self) -> int:
        return int(sum(self.offsets))


def _design(bases, k: int, uv: np.ndarray, du: int = 0, dv: int = 0) -> sp.csr_matrix:
    return design_matrix(*bases[k], uv, (du, dv))


def _normals(bases, k: int, uv: np.ndarray, net: np.ndarray) -> np.ndarray:
    flat = net.reshape(-1, 3)
    su = _design(bases, k, uv, 1, 0) @ flat
    sv = _design(bases, k, uv, 0, 1) @ flat
    n = np.cross(su, sv)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def _laplacian(nu: int, nv: int) -> sp.csr_matrix:
    """Periodic 5-point grid Laplacian ``(nu*nv, nu*nv)`` (row-major i*nv + j)."""
    import scipy.sparse as sp

    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    me = (i * nv + j).ravel()
    steps = ((1, 0), (-1, 0), (0, 1), (0, -1))
    nb = [(((i + a) % nu) * nv + (j + b) % nv).ravel() for a, b in steps]
    rows = np.concatenate([me] * 5)
    cols = np.concatenate([me, *nb])
    vals = np.concatenate([np.full(me.size, 4.0), *[np.full(me.size, -1.0)] * 4])
    return sp.csr_matrix((vals, (rows, cols)), shape=(nu * nv, nu * nv))


def fit_head_surface(uv: np.ndarray, points: np.ndarray, *, patch_dims: tuple[int, int] = (18, 4),
                     levels: int = 5, budgets: Sequence[int] = (0, 288, 1000, 850, 300),
                     tols: Sequence[float] = (0.0, 0.05, 0.06, 0.05, 0.04),
                     weights: np.ndarray | None = None, plane_from: int = 2,
                     tangential: float | np.ndarray = 0.3,
                     smoothing: float | Sequence[float] = 0.02,
                     coarse_points: np.ndarray | None = None, coarse_until: int = 2,
                     base_smoothing: float = 0.0,
                     damping: float = 1e-4, min_offset: float = 0.005,
                     ) -> tuple[HierarchicalSurface, HeadFitReport]:
    """Fit a periodic hierarchical surface to samples of the head target.

    Parameters
    ----------
    uv : (n, 2) float64                 sample parameters, level-0 patch units
    points : (n, 3) float64, cm         target points
    budgets : per level, int            most offsets stored on each level (index 0 unused)
    tols : per level, float, cm         weighted normal error that activates a vertex
    weights : (n,) float64              importance of each sample (default 1)
    plane_from : int                    first level whose fit target is mostly normal
    tangential : float or (n,) float64  weight of the tangential residual from that level on
    damping : float                     relative Tikhonov damping of every solve
    smoothing : float or per level      relative weight of the grid-Laplacian of each level's
                                        displacements (inactive neighbours count as zero);
                                        a sequence gives one weight per level (index 0 unused)
    min_offset : float, cm              shorter offsets are not stored
    base_smoothing : float              grid-Laplacian weight of the level-0 solve (smoother
                                        base net, better conditioned frames for posing)
    coarse_points : (n, 3) float64, cm  a smoother target for levels 0..coarse_until (e.g.
                                        without the eye sockets), so the coarse levels do
                                        not ring around features only fine levels can carry

    Returns
    -------
    surface : HierarchicalSurface
    report : HeadFitReport
    """
    uv = np.asarray(uv, dtype=np.float64)
    fine_pts = np.asarray(points, dtype=np.float64)
    coarse = fine_pts if coarse_points is None else np.asarray(coarse_points, dtype=np.float64)
    pts = coarse
    w = np.ones(len(uv)) if weights is None else np.asarray(weights, dtype=np.float64)
    smooth_k = np.broadcast_to(np.asarray(smoothing, dtype=np.float64), (levels,))
    tang = np.broadcast_to(np.asarray(tangential, dtype=np.float64), (len(uv),))
    bases = level_bases(tuple(patch_dims), (True, True), levels)
    b0 = _design(bases, 0, uv)
    lap0 = _laplacian(bases[0][0].n_cv, bases[0][1].n_cv)
    base = damped_solve(b0, pts, damping, lap0, base_smoothing)
    base = base.reshape(bases[0][0].n_cv, bases[0][1].n_cv, 3)
    hs = make_hierarchy(base, levels=levels, periodic=(True, True))
    ops = make_operators(hs, all_active=True)
    dense = [d.reshape(-1, 3) for d in hs.dense_offsets()]
    net = base
    rms, mx, stored = [], [], [0]

    def record(k: int, net_k: np.ndarray) -> np.ndarray:
        res = pts - _design(bases, k, uv) @ net_k.reshape(-1, 3)
        nrm = _normals(bases, k, uv, net_k)
        dn = np.abs(np.einsum("ij,ij->i", res, nrm))
        rms.append(float(np.sqrt(np.mean(dn * dn))))
        mx.append(float(dn.max()))
        return res, nrm, dn

    res, nrm, dn = record(0, net)
    for k in range(1, levels):
        if k == coarse_until + 1 and pts is not fine_pts:
            pts = fine_pts
            rms.pop()
            mx.pop()
            res, nrm, dn = record(k - 1, net)
        bk = _design(bases, k, uv)
        worst = support_max(bk, dn * w)
        act = np.flatnonzero(worst > tols[k])
        if len(act) > budgets[k]:
            act = np.sort(act[np.argsort(-worst[act], kind="stable")[: budgets[k]]])
        if len(act):
            a = bk[:, act]
            rows = np.flatnonzero(a.getnnz(axis=1))
            r = res[rows]
            if k >= plane_from:
                rn = np.einsum("ij,ij->i", r, nrm[rows])[:, None] * nrm[rows]
                r = rn + tang[rows, None] * (r - rn)
            lap = _laplacian(*hs.grid_shape(k))[:, act]
            d = damped_solve(a[rows], r, damping, lap, float(smooth_k[k]))
            store_offsets(ops, hs.base_points, dense, k, act, d, min_offset)
        stored.append(int(np.count_nonzero(np.linalg.norm(dense[k], axis=1) > 0)))
        net = push_down(ops, hs.base_points, offsets=dense, stop=k)[k]
        res, nrm, dn = record(k, net)
    grids = [d.reshape(*hs.grid_shape(k), 3) for k, d in enumerate(dense)]
    out = hs.with_dense_offsets(grids)
    return out, HeadFitReport(tuple(rms), tuple(mx), tuple(stored))
