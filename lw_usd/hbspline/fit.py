"""Hierarchical least-squares fitting (Forsey & Bartels 1995 / Forsey & Wong style).

Level 0 is fitted to the whole target; then, level by level, the residual is fitted with the
vertices of the next level *only where it exceeds the tolerance*, so offsets appear only
where the target has detail the coarser levels cannot carry.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from lw_usd.errors import SurfaceError
from lw_usd.hbspline.basis import design_matrix
from lw_usd.hbspline.hierarchy import (
    HierarchicalSurface,
    level_bases,
    local_frames,
    make_hierarchy,
    make_operators,
    push_down,
)

if TYPE_CHECKING:   # scipy is imported where a sparse matrix is made (it costs ~0.13 s)
    import scipy.sparse as sp

__all__ = ["FitReport", "fit_hierarchy", "sample_grid", "damped_solve", "support_max",
           "store_offsets"]


@dataclass(frozen=True)
class FitReport:
    """What the fit did, level by level.

    Attributes
    ----------
    max_error, rms_error : tuple of float, cm   residual after fitting each level
    offsets : tuple of int                      stored offsets per level
    samples : int                               number of target samples
    """

    max_error: tuple[float, ...]
    rms_error: tuple[float, ...]
    offsets: tuple[int, ...]
    samples: int

    @property
    def total_offsets(self) -> int:
        return int(sum(self.offsets))


def sample_grid(patch_dims: tuple[int, int], periodic: tuple[bool, bool], per_patch: int
                ) -> np.ndarray:
    """A regular parameter grid ``(n, 2)`` with ``per_patch`` samples per level-0 patch."""
    axes = []
    for n, per in zip(patch_dims, periodic):
        k = n * per_patch
        axes.append(np.arange(k) / per_patch if per else np.arange(k + 1) / per_patch)
    uu, vv = np.meshgrid(*axes, indexing="ij")
    return np.stack([uu.ravel(), vv.ravel()], -1)


def _design(bases, level: int, uv: np.ndarray) -> sp.csr_matrix:
    return design_matrix(*bases[level], uv)


def damped_solve(a: sp.csr_matrix, r: np.ndarray, damping: float,
                 smooth: sp.csr_matrix | None = None, smoothing: float = 0.0) -> np.ndarray:
    """Damped least squares ``min |a x - r|^2 + lam |x|^2 (+ mu |smooth x|^2)`` via the normal
    equations, ``lam = damping * s`` and ``mu = smoothing * s`` relative to the mean diagonal
    ``s`` of ``a^T a``; ``r`` may have several columns."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla  # here: keeps `import lw_usd.hbspline` light

    ata = (a.T @ a).tocsc()
    scale = max(float(ata.diagonal().mean()), 1e-30)
    ata = ata + damping * scale * sp.identity(ata.shape[0], format="csc")
    if smooth is not None and smoothing > 0:
        ata = ata + (smoothing * scale) * (smooth.T @ smooth).tocsc()
    return spla.splu(ata.tocsc()).solve(np.asarray(a.T @ r))


def support_max(b: sp.csr_matrix, err: np.ndarray) -> np.ndarray:
    """Per basis function (column of the design matrix ``b``), the largest ``err`` of the
    samples in its support: a vertex whose support sees more than the tolerance is activated."""
    worst = np.zeros(b.shape[1])
    coo = b.tocoo()
    np.maximum.at(worst, coo.col, err[coo.row])
    return worst


def store_offsets(ops, base_points: np.ndarray, offsets: list[np.ndarray], k: int,
                  act: np.ndarray, d: np.ndarray, min_offset: float) -> int:
    """Store world displacements ``d (m, 3)`` of the level-k vertices ``act`` as offsets in
    the frames of the level-(k-1) surface into ``offsets[k]`` (flat ``(n_k, 3)``); offsets
    shorter than ``min_offset`` are not stored. Returns how many were."""
    nets = push_down(ops, base_points, offsets=offsets, stop=k - 1)
    fr = local_frames(ops, k - 1, nets[k - 1]).reshape(-1, 3, 3)
    o = np.einsum("mab,ma->mb", fr[act], d)
    keep = np.linalg.norm(o, axis=1) > min_offset
    offsets[k][act[keep]] = o[keep]
    return int(keep.sum())


def fit_hierarchy(target: Callable[[np.ndarray], np.ndarray] | tuple[np.ndarray, np.ndarray],
                  *, base_dims: tuple[int, int] = (18, 4), levels: int = 5,
                  periodic: tuple[bool, bool] = (True, True), tol: float = 0.05,
                  samples_per_patch: int | None = None, damping: float = 1e-6,
                  max_offsets: int | None = None, min_offset: float | None = None,
                  ) -> tuple[HierarchicalSurface, FitReport]:
    """Fit a hierarchical surface to a target, adding detail only where it is needed.

    Parameters
    ----------
    target : callable ``f(uv (n, 2)) -> (n, 3)`` cm, or a tuple ``(uv (n, 2), points (n, 3))``
        The surface to reproduce as a function of the parameter (level-0 patch units).
    base_dims : (int, int)     level-0 patches (18, 4 for the Langwidere torus)
    levels : int
    tol : float, cm            residual below which no finer vertex is activated
    samples_per_patch : int    grid density for a callable target (default: 2 per finest span)
    damping : float            relative Tikhonov damping of each level's solve
    max_offsets : int          stop adding offsets once this many are stored
    min_offset : float, cm     offsets shorter than this are dropped (default ``tol / 10``)

    Returns
    -------
    surface : HierarchicalSurface
    report : FitReport
    """
    if not tol > 0:
        raise SurfaceError(f"fit tolerance must be > 0 cm, got {tol}")
    bases = level_bases(tuple(base_dims), tuple(periodic), levels)
    if callable(target):
        spp = samples_per_patch or 2 * 2 ** (levels - 1)
        uv = sample_grid(tuple(base_dims), tuple(periodic), spp)
        pts = np.asarray(target(uv), dtype=np.float64)
    else:
        uv, pts = (np.asarray(x, dtype=np.float64) for x in target)
    if pts.shape != (len(uv), 3) or uv.shape[-1] != 2:
        raise SurfaceError(f"target must give (n, 3) points for (n, 2) parameters, got "
                           f"{pts.shape} for {uv.shape}")
    if not np.all(np.isfinite(pts)):
        raise SurfaceError("target points must be finite")
    min_offset = tol / 10 if min_offset is None else min_offset
    b0 = _design(bases, 0, uv)
    base = damped_solve(b0, pts, damping).reshape(bases[0][0].n_cv, bases[0][1].n_cv, 3)
    hs = make_hierarchy(base, levels=levels, periodic=periodic)
    dense = hs.dense_offsets()
    flat = [x.reshape(-1, 3) for x in dense]           # views: offsets are stored through them
    surf = b0 @ base.reshape(-1, 3)
    res = pts - surf
    maxe = [float(np.abs(res).max())]
    rmse = [float(np.sqrt(np.mean(np.sum(res * res, 1))))]
    stored = [0]
    ops = make_operators(hs, all_active=True)
    total = 0
    for k in range(1, levels):
        bk = _design(bases, k, uv)
        worst = support_max(bk, np.linalg.norm(res, axis=1))
        act = np.flatnonzero(worst > tol)
        if max_offsets is not None:
            room = max(max_offsets - total, 0)
            if len(act) > room:
                act = act[np.argsort(-worst[act], kind="stable")[:room]]
                act.sort()
        if len(act):
            a = bk[:, act]
            rows = np.flatnonzero(a.getnnz(axis=1))
            d = damped_solve(a[rows], res[rows], damping)          # world displacements
            total += store_offsets(ops, hs.base_points, flat, k, act, d, min_offset)
        stored.append(int(np.count_nonzero(np.linalg.norm(dense[k], axis=-1) > 0)))
        nets = push_down(ops, hs.base_points, offsets=flat, stop=k)
        surf = bk @ nets[k].reshape(-1, 3)
        res = pts - surf
        maxe.append(float(np.abs(res).max()))
        rmse.append(float(np.sqrt(np.mean(np.sum(res * res, 1)))))
    out = hs.with_dense_offsets(dense)
    return out, FitReport(tuple(maxe), tuple(rmse), tuple(stored), len(uv))
