"""Direct-manipulation editing (Forsey & Bartels "edit points") and overlay masks."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lw_usd.errors import SurfaceError
from lw_usd.hbspline.basis import evaluate_net
from lw_usd.hbspline.hierarchy import (
    HierarchicalSurface,
    local_frames,
    make_operators,
    push_down,
)

__all__ = ["edit_point", "edit_points", "overlay_mask", "support_weights"]


def overlay_mask(hs: HierarchicalSurface, level: int,
                 rects: Sequence[tuple[int, int, int, int]]) -> np.ndarray:
    """Editable vertices of ``level`` for overlays on rectangles of parent patches.

    Each rectangle ``(a, b, c, d)`` covers level-(k-1) patches ``[a, b) x [c, d)`` (periodic
    indices may wrap). A fine vertex is editable when its whole support lies inside the
    overlay (Forsey & Bartels): ``2a+2 <= i <= 2b-2`` per direction, i.e. ``2m-3`` of the
    ``2m+3`` vertices the overlay refines along a side of ``m`` patches.

    Returns
    -------
    (nu_k, nv_k) bool
    """
    if not 1 <= level < hs.levels:
        raise SurfaceError(f"overlays exist on levels 1..{hs.levels - 1}, got {level}")
    nu, nv = hs.grid_shape(level)
    mask = np.zeros((nu, nv), bool)
    for a, b, c, d in rects:
        if b - a < 2 or d - c < 2:
            raise SurfaceError(
                f"an overlay needs at least 2x2 parent patches to have an editable vertex, "
                f"got {(a, b, c, d)}"
            )
        iu = np.arange(2 * a + 2, 2 * b - 1)
        jv = np.arange(2 * c + 2, 2 * d - 1)
        if hs.periodic[0]:
            iu = iu % nu
        if hs.periodic[1]:
            jv = jv % nv
        iu = iu[(iu >= 0) & (iu < nu)]
        jv = jv[(jv >= 0) & (jv < nv)]
        mask[np.ix_(iu, jv)] = True
    return mask


def support_weights(hs: HierarchicalSurface, level: int, uv: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Flat indices ``(n, 16)`` and tensor weights ``(n, 16)`` of the level-k CVs at ``uv``."""
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    bu, bv = hs.bases[level]
    iu, wu = bu.locate(uv[:, 0])
    iv, wv = bv.locate(uv[:, 1])
    nv = bv.n_cv
    idx = (iu[:, :, None] * nv + iv[:, None, :]).reshape(len(uv), 16)
    w = (wu[:, :, None] * wv[:, None, :]).reshape(len(uv), 16)
    return idx, w


def edit_point(hs: HierarchicalSurface, uv, delta, level: int, *,
               mask: np.ndarray | None = None, tol: float = 1e-10,
               max_iterations: int = 8) -> HierarchicalSurface:
    """Move the surface point at ``uv`` by ``delta`` using the vertices of ``level``.

    The minimum-norm change of the level's vertices (restricted to ``mask`` if given) that
    moves the point, ``d_r = w_r * delta / sum(w_s**2)``, is stored as offsets in the frames of
    the coarser surface (level 0 moves the base points directly). Because finer detail rides
    on those frames, the step is repeated on the remaining error until the point has moved
    by ``delta`` to within ``tol`` (cm).

    Parameters
    ----------
    uv : (2,) float64              surface parameter, level-0 patch units
    delta : (3,) float64, cm       world-space displacement of that surface point
    level : int                    0 .. levels-1
    mask : (nu_k, nv_k) bool       editable vertices (see :func:`overlay_mask`)
    """
    return edit_points(hs, np.reshape(uv, (1, 2)), np.reshape(delta, (1, 3)), level,
                       mask=mask, tol=tol, max_iterations=max_iterations)


def edit_points(hs: HierarchicalSurface, uv: np.ndarray, delta: np.ndarray, level: int, *,
                mask: np.ndarray | None = None, tol: float = 1e-10,
                max_iterations: int = 8) -> HierarchicalSurface:
    """Move several surface points at once (minimum-norm over the union of their vertices).

    Parameters
    ----------
    uv : (n, 2) float64; delta : (n, 3) float64, cm; see :func:`edit_point`.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    delta = np.asarray(delta, dtype=np.float64).reshape(-1, 3)
    if len(uv) != len(delta):
        raise SurfaceError(f"{len(uv)} edit points but {len(delta)} displacements")
    if not np.all(np.isfinite(delta)):
        raise SurfaceError("edit displacements must be finite")
    if not 0 <= level < hs.levels:
        raise SurfaceError(f"edit level must be in 0..{hs.levels - 1}, got {level}")
    idx, w = support_weights(hs, level, uv)
    if mask is not None:
        m = np.asarray(mask, bool).reshape(-1)
        w = np.where(m[idx], w, 0.0)
    if np.any(np.sum(w * w, axis=1) == 0):
        raise SurfaceError(f"no editable level-{level} vertex influences the edit point(s)")
    # minimum-norm solution of A d = delta, A (n, m) over the union of columns
    cols, inv = np.unique(idx, return_inverse=True)
    inv = inv.reshape(idx.shape)
    a = np.zeros((len(uv), len(cols)))
    np.add.at(a, (np.repeat(np.arange(len(uv)), 16), inv.ravel()), w.ravel())
    pinv = np.linalg.pinv(a)                                        # (m, n)
    ops = make_operators(hs, all_active=True)
    dense = [d.reshape(-1, 3) for d in hs.dense_offsets()]
    base = hs.base_points.reshape(-1, 3).copy()
    L = hs.levels

    def surface_points(base, dense):
        nets = push_down(ops, base.reshape(hs.base_points.shape), offsets=dense)
        return nets, evaluate_net(nets[-1], uv, periodic=hs.periodic, level=L - 1)

    nets, p0 = surface_points(base, dense)
    target = p0 + delta
    for _ in range(max_iterations):
        err = target - surface_points(base, dense)[1] if _ else delta
        if np.max(np.abs(err)) <= tol:
            break
        d = pinv @ err                                              # (m, 3) world
        if level == 0:
            base[cols] += d
        else:
            nets = push_down(ops, base.reshape(hs.base_points.shape), offsets=dense)
            fr = local_frames(ops, level - 1, nets[level - 1]).reshape(-1, 3, 3)
            dense[level][cols] += np.einsum("mab,ma->mb", fr[cols], d)
    shaped = [dense[k].reshape(*hs.grid_shape(k), 3) for k in range(L)]
    out = hs.with_base_points(base.reshape(hs.base_points.shape))
    return out.with_dense_offsets(shaped)
