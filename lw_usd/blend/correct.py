"""Corrective (combination) shapes: where the sum of single shapes misses the exact result.

The muscles combine by a non-linear interaction rule (paper §2.3.3) and act on the posed,
already-deformed surface, so the sum of single-muscle shapes is not the exact bake of a
combination. A corrective shape ``C_ij`` is driven by the product of two shape weights
``w_i * w_j`` (what Maya's ``combinationShape``, a Blender driver ``var_i * var_j`` or a Houdini
channel expression compute; the rig's SkelAnimation carries the product baked as the corrective's
own weight, so plain UsdSkel plays it).

Greedy selection (orthogonal matching pursuit over frames): with the residual ``R (F, 3p)``
of the animation, the candidate drivers ``d = w_i * w_j`` of every pair of shapes active in
the same frames are scored by the residual energy they remove,
``|R^T q|^2`` with ``q`` the driver orthonormalized against the chosen ones (computed for every
candidate at once from the frame Gram matrix ``R R^T``); the best is added, until the largest
error over the animation is within the tolerance or the budget of shapes is spent. The
offsets of the chosen correctives are then the joint least-squares fit of ``R`` on their drivers
(with a small ridge term; candidates whose driver never reaches 0.05 or that are nearly
collinear with the chosen ones are skipped, so offsets stay well-conditioned).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from lw_usd.blend.shapes import Shape, sparse_support

__all__ = ["CorrectiveFit", "fit_correctives", "corrective_name", "corrective_weights",
           "DEFAULT_BUDGET"]

#: most corrective shapes added by default
DEFAULT_BUDGET = 64
#: corrective offsets shorter than this fraction of the tolerance are dropped
CORRECTIVE_EPS = 0.005
#: a candidate's driver must reach this value in some frame (weaker ones would need huge,
#: ill-conditioned offsets)
MIN_DRIVER = 0.05
#: and keep this fraction of its squared norm after projection on the chosen drivers
MIN_NEW = 0.01
#: ridge weight of the final fit, relative to the mean squared driver norm
RIDGE = 1e-3


@dataclass(frozen=True)
class CorrectiveFit:
    """Result of :func:`fit_correctives`.

    shapes : tuple of Shape   (drivers set; no inbetweens)
    pairs : (k, 3) int        indices of the driving shapes (-1: no third driver)
    frame_max : (F,) float64, cm   largest point error per frame afterwards (the given points)
    frame_sq : (F,) float64, cm^2  sum of squared point errors per frame afterwards
    residual : (F, 3p) float32, cm  the residual afterwards
    """

    shapes: tuple[Shape, ...]
    pairs: np.ndarray = field(repr=False)
    frame_max: np.ndarray = field(repr=False)
    frame_sq: np.ndarray = field(repr=False)
    residual: np.ndarray = field(repr=False)


def corrective_name(*drivers: str) -> str:
    """Prim/token name of the corrective driven by ``drivers`` (``a_x_b``, ``a_x_b_x_c``)."""
    return "_x_".join(drivers)


def corrective_weights(weights: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Driver values ``(F, k)``: the products of the drivers' weights.

    pairs : (k, 2) or (k, 3) int, shape indices; a third index of -1 means none
    """
    w = np.asarray(weights, np.float64)
    p = np.asarray(pairs, np.int64)
    p = p.reshape(-1, p.shape[-1] if p.size else 3)
    out = w[:, p[:, 0]] * w[:, p[:, 1]]
    if p.shape[1] > 2:
        third = p[:, 2]
        out = out * np.where(third >= 0, w[:, np.maximum(third, 0)], 1.0)
    return out


def _errors(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame largest point error and sum of squares of a residual ``(F, 3p)``."""
    sq = np.square(r[:, 0::3])
    sq += np.square(r[:, 1::3])
    sq += np.square(r[:, 2::3])
    return (np.sqrt(sq.max(axis=1, initial=0.0)).astype(np.float64),
            sq.sum(axis=1, dtype=np.float64))


def fit_correctives(residual: np.ndarray, points: np.ndarray, weights: np.ndarray,
                    names: Sequence[str], *, tolerance: float, budget: int = DEFAULT_BUDGET,
                    other_max: np.ndarray | None = None, active: np.ndarray | None = None,
                    modulator: int | None = None) -> CorrectiveFit:
    """Choose and fit corrective shapes for an animation.

    Parameters
    ----------
    residual : (F, p, 3) float, cm   exact minus rig (rest space) at ``points``
    points : (p,) int                skin point indices of the residual columns
    weights : (F, S) float64         the animation's shape weights
    names : S str                    shape names (for the correctives' names and drivers)
    tolerance : float, cm            stop once every frame's largest error is within it
    budget : int                     most correctives to add
    other_max : (F,) float64, optional   largest error of points outside ``points`` (they
        count for the stopping rule but no corrective can change them)
    active : (S,) bool, optional     shapes that may drive correctives (default: all)
    modulator : int, optional        a shape (the jaw) that also modulates every pair: the
        candidates then include the triple products ``w_i * w_j * w_modulator``
    """
    r = np.array(residual, np.float32).reshape(len(residual), -1)
    nf = len(r)
    w = np.asarray(weights, np.float64)
    other = np.zeros(nf) if other_max is None else np.asarray(other_max, np.float64)
    cur_max, cur_sq = _errors(r)
    ok = np.ones(w.shape[1], bool) if active is None else np.asarray(active, bool)
    live = np.flatnonzero(ok & (np.abs(w).max(axis=0) > 1e-6))
    ii, jj = np.triu_indices(len(live), 1)
    pairs_all = np.stack([live[ii], live[jj], np.full(len(ii), -1)], 1)
    if modulator is not None and modulator in live:
        rest = live[live != modulator]
        i3, j3 = np.triu_indices(len(rest), 1)
        triples = np.stack([rest[i3], rest[j3], np.full(len(i3), modulator)], 1)
        pairs_all = np.concatenate([pairs_all, triples])
    d_all = corrective_weights(w, pairs_all)                        # (F, C)
    # correctives are fitted where the residual is not already small (> tolerance / 10)
    act_cols = _hot_columns(r, 0.2 * tolerance)
    idle = np.ones(r.shape[1], bool)
    idle[act_cols] = False
    idle_max = _errors(r[:, idle])[0] if idle.any() else np.zeros(nf)
    other = np.maximum(other, idle_max)
    ra = np.ascontiguousarray(r[:, act_cols])
    keep = np.abs(d_all).max(axis=0, initial=0.0) >= MIN_DRIVER
    pairs_all, d_all = pairs_all[keep], d_all[:, keep]
    chosen: list[int] = []
    q = np.zeros((nf, 0))
    if budget > 0 and len(pairs_all) and max(cur_max.max(), other.max()) > tolerance:
        gram = _gram(ra)                                            # (F, F)
        # only the residual at the "hot" points (error > tolerance / 2) is kept up to date;
        # the full residual r - Q Q^T r is formed when they all look within the tolerance
        hot = _hot_columns(ra, tolerance)
        rh = np.ascontiguousarray(ra[:, hot])
        worst = np.inf
        dp = d_all.copy()                                 # candidates orthogonalized to q
        gdp = gram @ dp
        d_norm2 = np.einsum("fc,fc->c", d_all, d_all)
        norm2 = d_norm2.copy()
        while len(chosen) < min(budget, nf):
            if worst < 2 * tolerance or len(chosen) % 4 == 0:   # cheap most of the time
                watch = _errors(rh)[0] if len(hot) else np.zeros(nf)
                worst = float(np.maximum(watch, other).max())
            if worst <= tolerance:
                full = ra - (q @ (q.T @ ra)).astype(np.float32)
                cur_max, cur_sq = _errors(full)           # full check of every point
                if np.maximum(cur_max, other).max() <= tolerance:
                    break
                hot = _hot_columns(full, tolerance)
                rh = np.ascontiguousarray(full[:, hot])
                del full
            valid = norm2 > MIN_NEW * d_norm2
            if chosen:
                valid[chosen] = False
            if not valid.any():
                break
            score = np.where(valid, np.einsum("fc,fc->c", gdp, dp) /
                             np.where(valid, norm2, 1.0), -np.inf)
            best = int(np.argmax(score))
            if not score[best] > 1e-12:
                break
            qn = dp[:, best] / np.sqrt(norm2[best])
            chosen.append(best)
            q = np.concatenate([q, qn[:, None]], 1)
            proj = qn @ dp                                # Gram-Schmidt, all candidates at once
            dp -= np.outer(qn, proj)
            gdp -= np.outer(gram @ qn, proj)
            norm2 = np.einsum("fc,fc->c", dp, dp)
            if len(hot):
                _rank1(rh, qn.astype(np.float32))
    pairs = pairs_all[chosen] if chosen else np.zeros((0, 3), np.int64)
    shapes = []
    if chosen:
        drv = d_all[:, chosen]
        dtd = drv.T @ drv                                 # ridge-regularized least squares
        dtd += RIDGE * np.trace(dtd) / len(dtd) * np.eye(len(dtd))
        coef = np.linalg.solve(dtd, (ra.T @ drv).T.astype(np.float64))
        coef = coef.astype(np.float32).reshape(len(chosen), -1, 3)
        pts = np.asarray(points, np.int64)[act_cols[0::3] // 3]
        for drv_idx, c in zip(pairs, coef):
            dn = tuple(names[int(x)] for x in drv_idx if x >= 0)
            sup = sparse_support(c, CORRECTIVE_EPS * tolerance)
            if len(sup) == 0:
                sup = np.zeros(1, np.int32)
            drop = np.ones(len(c), bool)
            drop[sup] = False
            c[drop] = 0.0                     # what the sparse shape leaves out
            off = c[sup].astype(np.float32)[None]
            shapes.append(Shape(corrective_name(*dn), pts[sup].astype(np.int32), np.zeros(0),
                                off, np.zeros_like(off), drivers=dn))
        ra -= (drv @ coef.reshape(len(chosen), -1)).astype(np.float32)
        r[:, act_cols] = ra
    cur_max, cur_sq = _errors(r)
    return CorrectiveFit(tuple(shapes), pairs, cur_max, cur_sq, r)



def _hot_columns(r: np.ndarray, tolerance: float) -> np.ndarray:
    """Columns ``(3h,)`` of the points whose error exceeds half the tolerance in any frame."""
    sq = np.square(r[:, 0::3])
    sq += np.square(r[:, 1::3])
    sq += np.square(r[:, 2::3])
    pts = np.flatnonzero(sq.max(axis=0, initial=0.0) > (0.5 * tolerance) ** 2)
    return (3 * pts[:, None] + np.arange(3)[None]).reshape(-1)


def _gram(r: np.ndarray) -> np.ndarray:
    """``r @ r.T`` ``(F, F)`` float64 of a C-ordered float32 ``r (F, m)`` (BLAS syrk)."""
    if r.shape[1] == 0:
        return np.zeros((len(r), len(r)))
    from scipy.linalg.blas import ssyrk

    g = ssyrk(1.0, r.T, trans=1).astype(np.float64)   # upper triangle of r r^T
    return np.triu(g) + np.triu(g, 1).T


def _rank1(r: np.ndarray, q: np.ndarray) -> None:
    """In place: ``r -= q (q^T r)`` for C-ordered ``r (F, m)`` float32 and unit ``q (F,)``."""
    y = q @ r
    if r.flags.c_contiguous:
        from scipy.linalg.blas import sger

        sger(-1.0, y, q, a=r.T, overwrite_a=1)   # r.T is Fortran-ordered: updated in place
    else:  # pragma: no cover - callers pass contiguous arrays
        r -= np.outer(q, y)
