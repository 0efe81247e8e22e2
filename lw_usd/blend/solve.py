"""Blend-shape weights for any point animation: bounded least squares with temporal smoothing.

Given the rest-space skin points of frames ``y_f (n, 3)`` and a rig's shapes, find weights
``w_f`` in [0, 1] minimizing ``sum_f |deform(w_f) - y_f|^2 + smoothing * sum_f |w_f - w_{f-1}|^2``.

Shapes with inbetweens are piecewise linear in their weight. The solve first works in the
*segment basis* (one column per segment, ``x_{s,k}`` in ``[0, width_k]``, ``w_s = sum_k x_{s,k}``),
then refines: with the weights of the previous pass each shape is linearized on the segment
that holds its weight and the bounded problem is solved again (exact once no weight changes
segment). Each pass reduces to small per-frame normal equations (Gram matrices of the shape
columns over the points the shapes move), each frame's a small bound-constrained quadratic
program solved by an active-set method (``scipy.optimize.lsq_linear``'s ``bvls`` the
fallback); with smoothing the frames form one such program with a block-tridiagonal Hessian,
solved by projected Newton steps from the frames solved alone.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp
from scipy.optimize import lsq_linear
from scipy.sparse.linalg import splu

from lw_usd.blend.shapes import Shape
from lw_usd.errors import LangwidereWarning

__all__ = ["solve_weights", "support_points", "WeightSolver", "REFINE_PASSES"]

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


def _regularized(g: np.ndarray) -> np.ndarray:
    """A Gram matrix with the small ridge that makes it positive definite."""
    n = len(g)
    ridge = 1e-10 * max(float(np.trace(g)) / max(n, 1), 1e-12)
    return g + ridge * np.eye(n) + 1e-14 * np.eye(n)


def _bounded(gs: list[np.ndarray], bs: np.ndarray, lo: np.ndarray, hi: np.ndarray,
             smoothing: float) -> np.ndarray:
    """argmin sum_f 1/2 x^T G_f x - b_f^T x + smoothing/2 |x_f - x_{f-1}|^2, lo <= x <= hi.

    gs : per-frame Gram (n, n) (one shared matrix when len 1); bs : (F, n)
    """
    f, n = bs.shape
    regs = [_regularized(g) for g in gs]
    ls = [np.linalg.cholesky(r) for r in regs]            # lower factors
    rhs = np.stack([np.linalg.solve(ls[min(i, len(ls) - 1)], bs[i]) for i in range(f)])
    out = np.empty((f, n))
    for i in range(f):
        lt = ls[min(i, len(ls) - 1)].T
        x = np.linalg.solve(lt, rhs[i])
        if np.all(x >= lo - 1e-12) and np.all(x <= hi + 1e-12):
            out[i] = np.clip(x, lo, hi)
            continue
        got = _active_set(regs[min(i, len(regs) - 1)], bs[i], lo, hi, x)
        out[i] = got if got is not None else lsq_linear(lt, rhs[i], bounds=(lo, hi),
                                                        method="bvls").x
    if smoothing <= 0 or f == 1:
        return out
    return _smoothed(regs, bs, lo, hi, smoothing, out)


#: block steps of :func:`_active_set` before its one-at-a-time steps
BLOCK_STEPS = 8
#: one-at-a-time steps of :func:`_active_set`, per weight, before a frame is left to ``bvls``
ACTIVE_SET_STEPS = 4


def _subspace(g, b, lo, hi, held_lo, held_hi, x):
    """The minimum over the free weights with the held ones at their bounds (the free ones
    of ``x`` are not used)."""
    y = np.where(held_lo, lo, np.where(held_hi, hi, x))
    free = ~(held_lo | held_hi)
    if free.any():
        f, h = np.flatnonzero(free), np.flatnonzero(~free)
        y[f] = np.linalg.solve(g[np.ix_(f, f)], b[f] - g[np.ix_(f, h)] @ y[h])
    return y, free


def _active_set(g: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                x: np.ndarray) -> np.ndarray | None:
    """argmin 1/2 x^T g x - b^T x, lo <= x <= hi, from the unconstrained solution ``x``;
    None when it takes too many steps (the caller then uses ``bvls``: scipy's, in Python,
    3.4-14 ms a frame, most of a solved set's time; a step here is one small solve).

    First, block steps: every weight past a bound is held at it and the others solved for,
    every held weight whose gradient pulls it inside is released, until the optimality
    conditions hold (to 1e-9 of the data); most frames take one to three. A frame where
    that cycles gets a primal active-set method (as Lawson-Hanson's, on the Gram matrix):
    from the feasible clipped point, a step to the free weights' minimum if that is
    feasible, then the weight pulled inside the most is released; else as far towards it as
    the bounds allow, holding the weight that stops it."""
    tol = 1e-9 * max(1.0, float(np.abs(b).max(initial=0.0)))
    at_lo, at_hi = x < lo, x > hi
    for _ in range(BLOCK_STEPS):
        y, free = _subspace(g, b, lo, hi, at_lo, at_hi, x)
        grad = g @ y - b
        out_lo, out_hi = free & (y < lo), free & (y > hi)
        wrong = (at_lo & (grad < -tol)) | (at_hi & (grad > tol))
        if not (out_lo.any() or out_hi.any() or wrong.any()):
            return np.clip(y, lo, hi)
        at_lo = (at_lo & ~wrong) | out_lo
        at_hi = (at_hi & ~wrong) | out_hi
    x = np.clip(x, lo, hi)
    held_lo, held_hi = x <= lo, x >= hi
    for _ in range(ACTIVE_SET_STEPS * len(b) + 1):
        y, free = _subspace(g, b, lo, hi, held_lo, held_hi, x)
        over = free & ((y < lo) | (y > hi))
        if over.any():                  # as far towards y as the bounds allow
            d = y - x
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(over, np.where(y < lo, (lo - x) / d, (hi - x) / d), np.inf)
            k = int(np.argmin(t))
            x = np.clip(x + max(float(t[k]), 0.0) * d, lo, hi)
            if y[k] < lo[k]:
                held_lo[k], x[k] = True, lo[k]
            else:
                held_hi[k], x[k] = True, hi[k]
            continue
        x = y
        grad = g @ x - b
        pull = np.where(held_lo, -grad, 0.0) + np.where(held_hi, grad, 0.0)
        k = int(np.argmax(pull))
        if not pull[k] > tol:
            return np.clip(x, lo, hi)
        held_lo[k] = held_hi[k] = False
    return None


#: the smoothed solve stops when the projected gradient is this small relative to the data
SMOOTH_TOL = 1e-10
SMOOTH_MAX_ITER = 100


def _smoothed(regs: list[np.ndarray], bs: np.ndarray, lo: np.ndarray, hi: np.ndarray,
              smoothing: float, start: np.ndarray) -> np.ndarray:
    """The smoothed problem of :func:`_bounded` (``regs``: its regularized Gram matrices,
    one per frame or one shared), a bound-constrained convex quadratic program
    with a block-tridiagonal Hessian, by projected Newton steps (Bertsekas 1982) from
    ``start`` (the frames solved alone, each a good guess of which weights the bounds hold;
    from the clipped unconstrained solutions it took 151 steps, not 12): on the variables not
    held at a bound by the gradient, the exact Newton step (a sparse LU of the Hessian's block),
    projected onto the bounds with a backtracking (Armijo) line search. Once the held set is
    the solution's, one step is exact; it takes a few dozen steps at most. (``lsq_linear``'s
    trust-region solver stopped at its iteration limit far from the optimum, and a change of
    1e-12 in the data moved its weights by 0.09.)"""
    f, n = bs.shape
    h = sp.block_diag([regs[min(i, len(regs) - 1)] for i in range(f)], format="csr")
    d = sp.kron(sp.diags([np.ones(f - 1), -np.ones(f - 1)], [1, 0], shape=(f - 1, f)),
                sp.eye(n), format="csr")
    h = (h + smoothing * (d.T @ d)).tocsr()
    c = bs.reshape(-1)
    lo_all, hi_all = np.tile(lo, f), np.tile(hi, f)
    x = np.clip(start.reshape(-1), lo_all, hi_all)
    scale = max(1.0, float(np.abs(c).max(initial=0.0)))

    def objective(v):
        return 0.5 * (v @ (h @ v)) - c @ v

    for it in range(SMOOTH_MAX_ITER + 1):
        g = h @ x - c
        gap = float(np.abs(x - np.clip(x - g, lo_all, hi_all)).max(initial=0.0))
        if gap <= SMOOTH_TOL * scale:
            break
        if it == SMOOTH_MAX_ITER:
            warnings.warn(LangwidereWarning(
                f"--smoothing: the smoothed weight solve stopped after {SMOOTH_MAX_ITER} "
                f"steps, its projected gradient {gap / scale:.1e} of the data from the "
                f"optimum (weights valid, not optimal)"), stacklevel=2)
            break
        eps = min(1e-8, gap)
        held = ((x <= lo_all + eps) & (g > 0)) | ((x >= hi_all - eps) & (g < 0))
        free = np.flatnonzero(~held)
        step = np.zeros_like(x)
        if len(free):
            # natural order: the block-tridiagonal band is already the least fill
            step[free] = splu(h[free][:, free].tocsc(),
                              permc_spec="NATURAL").solve(-g[free])
        f0, a = objective(x), 1.0
        while True:
            xn = np.clip(x + a * step, lo_all, hi_all)
            if objective(xn) <= f0 + 1e-4 * (g @ (xn - x)) or a < 1e-12:
                break
            a *= 0.5
        x = xn
    return x.reshape(f, n)


class WeightSolver:
    """:func:`solve_weights` in two steps, so a long take need not be in memory at once:
    :meth:`project` each block of frames (the data term's right-hand sides, ``(b, T)``), then
    :meth:`solve` all of them. ``solve(concatenated projections)`` is ``solve_weights``."""

    def __init__(self, neutral: np.ndarray, shapes: Sequence[Shape]) -> None:
        self.shapes = tuple(shapes)
        self.points = support_points(self.shapes)
        self.base = np.asarray(neutral, np.float64)[self.points]
        self.a, self.info = (_segments(self.shapes, self.points) if len(self.points)
                             else (np.zeros((0, 0)), []))

    @property
    def width(self) -> int:
        """Columns of a projection (segments of every shape)."""
        return self.a.shape[1]

    def project(self, targets: np.ndarray) -> np.ndarray:
        """Right-hand sides ``(F, T)`` of frames ``targets`` (as for :func:`solve_weights`)."""
        y = np.asarray(targets, np.float64)
        if len(self.points) == 0:
            return np.zeros((len(y), 0))
        if y.shape[1] != len(self.points):
            y = y[:, self.points]
        return (y - self.base).reshape(len(y), -1) @ self.a

    def solve(self, b: np.ndarray, *, smoothing: float = 0.0,
              passes: int = REFINE_PASSES) -> np.ndarray:
        """Weights ``(F, S)`` in [0, 1] from the projections ``b (F, T)`` of every frame."""
        nf = len(b)
        out = np.zeros((nf, len(self.shapes)))
        if len(self.points) == 0 or nf == 0:
            return out
        info = self.info
        g = self.a.T @ self.a
        live = np.array([not s.null for s in self.shapes])
        # pass 0: segment basis
        seg_live = np.concatenate([np.full(len(w), lv) for lv, (_, _, w) in zip(live, info)])
        widths = np.concatenate([w for _, _, w in info])
        sel = np.flatnonzero(seg_live)
        x = np.zeros((nf, len(widths)))
        x[:, sel] = _bounded([g[np.ix_(sel, sel)]], b[:, sel], np.zeros(len(sel)),
                             widths[sel], smoothing)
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
    solver = WeightSolver(neutral, shapes)
    return solver.solve(solver.project(targets), smoothing=smoothing, passes=passes)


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

