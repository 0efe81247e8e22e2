"""Hierarchical least-squares fitting (Forsey & Bartels 1995 / Forsey & Wong style).

Level 0 is fitted to the whole target; then, level by level, the residual is fitted with the
vertices of the next level *only where it exceeds the tolerance*, so offsets appear only
where the target has detail the coarser levels cannot carry.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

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

__all__ = ["FitReport", "fit_hierarchy", "sample_grid"]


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


def _solve(a: sp.csr_matrix, r: np.ndarray, damping: float) -> np.ndarray:
    """Damped least squares ``min |a x - r|^2 + lam |x|^2`` via the normal equations."""
    import scipy.sparse.linalg as spla  # here: keeps `import lw_usd.hbspline` light

    ata = (a.T @ a).tocsc()
    lam = damping * max(float(ata.diagonal().mean()), 1e-30)
    ata = ata + lam * sp.identity(ata.shape[0], format="csc")
    return spla.splu(ata).solve(np.asarray(a.T @ r))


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
    base = _solve(b0, pts, damping).reshape(bases[0][0].n_cv, bases[0][1].n_cv, 3)
    hs = make_hierarchy(base, levels=levels, periodic=periodic)
    dense = hs.dense_offsets()
    surf = b0 @ base.reshape(-1, 3)
    res = pts - surf
    maxe = [float(np.abs(res).max())]
    rmse = [float(np.sqrt(np.mean(np.sum(res * res, 1))))]
    stored = [0]
    ops = make_operators(hs, all_active=True)
    total = 0
    for k in range(1, levels):
        bk = _design(bases, k, uv)
        err = np.linalg.norm(res, axis=1)
        # a vertex is activated when the residual somewhere in its support exceeds tol
        worst = np.zeros(bk.shape[1])
        coo = bk.tocoo()
        np.maximum.at(worst, coo.col, err[coo.row])
        act = np.flatnonzero(worst > tol)
        if max_offsets is not None:
            room = max(max_offsets - total, 0)
            if len(act) > room:
                act = act[np.argsort(-worst[act], kind="stable")[:room]]
                act.sort()
        if len(act):
            a = bk[:, act]
            rows = np.flatnonzero(a.getnnz(axis=1))
            d = _solve(a[rows], res[rows], damping)                 # world displacements
            nets = push_down(ops, hs.base_points,
                             offsets=[x.reshape(-1, 3) for x in dense], stop=k - 1)
            fr = local_frames(ops, k - 1, nets[k - 1]).reshape(-1, 3, 3)
            o = np.einsum("mab,ma->mb", fr[act], d)
            keep = np.linalg.norm(o, axis=1) > min_offset
            flat = dense[k].reshape(-1, 3)
            flat[act[keep]] = o[keep]
            total += int(keep.sum())
        stored.append(int(np.count_nonzero(np.linalg.norm(dense[k], axis=-1) > 0)))
        nets = push_down(ops, hs.base_points, offsets=[x.reshape(-1, 3) for x in dense],
                         stop=k)
        surf = bk @ nets[k].reshape(-1, 3)
        res = pts - surf
        maxe.append(float(np.abs(res).max()))
        rmse.append(float(np.sqrt(np.mean(np.sum(res * res, 1)))))
    out = hs.with_dense_offsets(dense)
    return out, FitReport(tuple(maxe), tuple(rmse), tuple(stored), len(uv))
