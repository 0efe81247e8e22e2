"""Blend-shape weights for any point animation: bounded least squares with temporal smoothing.

Given the rest-space skin points of frames ``y_f (n, 3)`` and a rig's shapes, find weights
``w_f`` in [0, 1] minimizing ``sum_f |deform(w_f) - y_f|^2 + smoothing * sum_f |w_f - w_{f-1}|^2``.

Shapes with inbetweens are piecewise linear in their weight. The solve first works in the
*segment basis* (one column per segment, ``x_{s,k}`` in ``[0, width_k]``, ``w_s = sum_k x_{s,k}``),
then refines: with the weights of the previous pass each shape is linearized on the segment
that holds its weight and the bounded problem is solved again (exact once no weight changes
segment). Each pass reduces to small per-frame normal equations (Gram matrices of the shape
columns over the points the shapes move), solved with ``scipy.optimize.lsq_linear``; with
smoothing the frames are stacked into one sparse bounded least-squares system.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp
from scipy.optimize import lsq_linear

from lw_usd.blend.shapes import Shape

__all__ = ["solve_weights", "support_points", "REFINE_PASSES"]

#: linearize-and-resolve passes after the segment-basis solve
REFINE_PASSES = 2


def support_points(shapes: Sequence[Shape]) -> np.ndarray:
    """Sorted union ``(p,)`` of the point indices of the non-null shapes."""
    idx = [s.point_indices for s in shapes if not s.null]
    return np.unique(np.concatenate(idx)) if idx else np.zeros(0, np.int64)


def _segments(shapes: Sequence[Shape], points: np.ndarray
              ) -> tuple[np.ndarray, list[tuple[int, np.ndarray, np.ndarray]]]:
    """Dense segment columns ``(3p, T)`` and, per shape, (first column, grid, widths)."""
    pos = np.full(int(points.max(initial=-1)) + 1, -1, np.int64)
    pos[points] = np.arange(len(points))
    cols, info, c = [], [], 0
    for s in shapes:
        grid = np.concatenate([[0.0], s.weights, [1.0]])
        width = np.diff(grid)
        info.append((c, grid, width))
        if s.null:
            c += len(width)
            cols.extend([None] * len(width))
            continue
        nodes = np.concatenate([np.zeros((1, *s.offsets.shape[1:])), s.offsets], 0)
        for k in range(len(width)):
            col = np.zeros((len(points), 3))
            col[pos[s.point_indices]] = (nodes[k + 1] - nodes[k]) / width[k]
            cols.append(col.reshape(-1))
        c += len(width)
    a = np.zeros((3 * len(points), c))
    for j, col in enumerate(cols):
        if col is not None:
            a[:, j] = col
    return a, info


def _factor(g: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of a (regularized) Gram matrix."""
    n = len(g)
    ridge = 1e-10 * max(float(np.trace(g)) / max(n, 1), 1e-12)
    return np.linalg.cholesky(g + ridge * np.eye(n) + 1e-14 * np.eye(n))


def _bounded(gs: list[np.ndarray], bs: np.ndarray, lo: np.ndarray, hi: np.ndarray,
             smoothing: float) -> np.ndarray:
    """argmin sum_f 1/2 x^T G_f x - b_f^T x + smoothing/2 |x_f - x_{f-1}|^2, lo <= x <= hi.

    gs : per-frame Gram (n, n) (one shared matrix when len 1); bs : (F, n)
    """
    f, n = bs.shape
    ls = [_factor(g) for g in gs]
    rhs = np.stack([np.linalg.solve(ls[min(i, len(ls) - 1)], bs[i]) for i in range(f)])
    if smoothing <= 0 or f == 1:
        out = np.empty((f, n))
        for i in range(f):
            lt = ls[min(i, len(ls) - 1)].T
            x = np.linalg.solve(lt, rhs[i])
            if np.all(x >= lo - 1e-12) and np.all(x <= hi + 1e-12):
                out[i] = np.clip(x, lo, hi)
            else:
                out[i] = lsq_linear(lt, rhs[i], bounds=(lo, hi), method="bvls").x
        return out
    blocks = [sp.csr_matrix(ls[min(i, len(ls) - 1)].T) for i in range(f)]
    data = sp.block_diag(blocks, format="csr")
    d = sp.diags([np.ones(f - 1), -np.ones(f - 1)], [1, 0], shape=(f - 1, f))
    smooth = np.sqrt(smoothing) * sp.kron(d, sp.eye(n), format="csr")
    a = sp.vstack([data, smooth], format="csr")
    b = np.concatenate([rhs.reshape(-1), np.zeros((f - 1) * n)])
    res = lsq_linear(a, b, bounds=(np.tile(lo, f), np.tile(hi, f)), method="trf",
                     lsmr_tol="auto", tol=1e-10, max_iter=200)
    return res.x.reshape(f, n)


def solve_weights(neutral: np.ndarray, shapes: Sequence[Shape], targets: np.ndarray, *,
                  smoothing: float = 0.0, passes: int = REFINE_PASSES) -> np.ndarray:
    """Weights ``(F, S)`` in [0, 1] whose deformation best matches ``targets``.

    Parameters
    ----------
    neutral : (n, 3) rest skin points, cm
    shapes : sequence of S Shape (null shapes get weight 0; correctives are treated as
        independent shapes)
    targets : (F, n, 3) rest-space skin points of the frames to match, cm (or
        ``(F, p, 3)`` at :func:`support_points` of ``shapes``)
    smoothing : float >= 0   weight of ``|w_f - w_{f-1}|^2`` (per frame, in cm^2 units of
        the data term); 0 solves every frame alone
    passes : int   linearize-and-resolve refinements after the segment-basis solve

    Returns
    -------
    (F, S) float64 in [0, 1]
    """
    shapes = tuple(shapes)
    pts = support_points(shapes)
    y = np.asarray(targets, np.float64)
    nf = len(y)
    out = np.zeros((nf, len(shapes)))
    if len(pts) == 0 or nf == 0:
        return out
    base = np.asarray(neutral, np.float64)[pts]
    if y.shape[1] != len(pts):
        y = y[:, pts]
    resid = (y - base).reshape(nf, -1)
    a, info = _segments(shapes, pts)
    g = a.T @ a
    b = resid @ a                                          # (F, T)
    live = np.array([not s.null for s in shapes])
    # pass 0: segment basis
    seg_live = np.concatenate([np.full(len(w), lv) for lv, (_, _, w) in zip(live, info)])
    widths = np.concatenate([w for _, _, w in info])
    sel = np.flatnonzero(seg_live)
    x = np.zeros((nf, len(widths)))
    x[:, sel] = _bounded([g[np.ix_(sel, sel)]], b[:, sel], np.zeros(len(sel)), widths[sel],
                         smoothing)
    for j, (c, _, w) in enumerate(info):
        out[:, j] = x[:, c:c + len(w)].sum(axis=1)
    out = np.clip(out, 0.0, 1.0)
    for _ in range(passes):
        out_new = _refine(out, info, live, g, b, smoothing)
        if np.allclose(out_new, out, atol=1e-9):
            out = out_new
            break
        out = out_new
    return np.clip(out, 0.0, 1.0)


def _refine(w: np.ndarray, info, live: np.ndarray, g: np.ndarray, b: np.ndarray,
            smoothing: float) -> np.ndarray:
    """One linearize-and-resolve pass (see the module docstring)."""
    nf, ns = w.shape
    idx = np.flatnonzero(live)
    cols = np.empty((nf, len(idx)), np.int64)
    z = np.zeros((nf, g.shape[0]))
    for jj, j in enumerate(idx):
        c, grid, width = info[j]
        s = np.clip(np.searchsorted(grid, w[:, j], side="right") - 1, 0, len(width) - 1)
        cols[:, jj] = c + s
        xk = np.clip(w[:, j][:, None] - grid[:-1][None], 0.0, width[None])   # (F, K+1)
        z[:, c:c + len(width)] = xk
        z[np.arange(nf), c + s] -= w[:, j]
    gs, bs = [], np.empty((nf, len(idx)))
    for f in range(nf):
        cf = cols[f]
        gs.append(g[np.ix_(cf, cf)])
        bs[f] = b[f, cf] - g[cf] @ z[f]
    out = np.zeros_like(w)
    out[:, idx] = _bounded(gs, bs, np.zeros(len(idx)), np.ones(len(idx)), smoothing)
    return out

