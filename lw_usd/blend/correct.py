"""Corrective (combination) shapes: where the sum of single shapes misses the exact result.

The muscles combine by a non-linear interaction rule (paper §2.3.3) and act on the posed,
already-deformed surface, so the sum of single-muscle shapes is not the exact bake of a
combination. A corrective shape ``C_ij`` is driven by the product of two shape weights
``w_i * w_j`` (or three: ``w_i * w_j * w_jawOpen``), what Maya's ``combinationShape``, a Blender
driver ``var_i * var_j`` or a Houdini channel expression compute; the rig's SkelAnimation
carries the product baked as the corrective's own weight, so plain UsdSkel plays it.

**Response profile.** The interaction rule keeps the direction of the summed displacements and
the length ``min(max |d_m|, |sum d_m|)``: scaling every activation by ``s`` scales its miss by
``s`` (degree 1), while a product of two weights scales by ``s^2``. A corrective linear in its
driver therefore needs huge offsets to follow a miss at low activations. So every corrective is a
UsdSkel BlendShape *with inbetweens*: its response to the product ``p`` is piecewise linear
with nodes at ``PROFILE`` times the driver's peak ``p_max`` over the animation (``p_max / 9``,
``4 p_max / 9``, ``p_max``: equal steps of ``sqrt(p)``, the shape of a degree-1 response), and
its offsets at weight 1 equal those at ``p_max`` (it holds its last value beyond the range the
animation exercised; for ``p_max`` near 1 the last node is weight 1 itself). The offsets at the
nodes are free: each corrective contributes ``m = 3`` columns (the hat functions of ``p`` on its
nodes) to a linear least-squares fit.

**Selection** (group orthogonal matching pursuit over frames, aimed at the largest error): with
the residual ``R (F, 3p)`` of the animation projected off the chosen columns, every candidate
(every pair of live shapes that overlap, :func:`shape_overlap`, and every such pair times the
jaw weight; identical driver curves once) is
scored by the residual energy its three columns remove at the *hot* points (those whose largest
error exceeds half the aim), and the best is added, until every point's largest error is within
``AIM`` times the tolerance or the budget of shapes is spent. Only points whose residual norm
over all frames exceeds the aim are tracked: a projection in frame space never lengthens a
point's residual, so the others can never exceed it. The offsets are then the joint
ridge-regularized least-squares fit of ``R`` on the chosen columns, made sparse (offsets under
``CORRECTIVE_EPS`` times the tolerance are dropped); if the largest error is still over the
tolerance the aim is lowered and the selection resumes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from lw_usd.blend.shapes import Shape, segment_coefficients

__all__ = ["CorrectiveFit", "fit_correctives", "corrective_name", "corrective_weights",
           "corrective_profile", "shape_overlap", "DEFAULT_BUDGET", "PROFILE"]

#: most corrective shapes added by default
DEFAULT_BUDGET = 64
#: nodes of a corrective's response, as fractions of its driver's peak over the animation
PROFILE = (1.0 / 9.0, 4.0 / 9.0, 1.0)
#: a driver peaking at or above this has its last node at weight 1 (no hold)
FULL_PEAK = 0.95
#: corrective offsets shorter than this fraction of the tolerance are dropped
CORRECTIVE_EPS = 0.005
#: a candidate's driver must reach this value in some frame
MIN_DRIVER = 0.01
#: a candidate must keep this fraction of its squared norm after projection on the chosen
#: columns (else it adds nothing new and would need huge, ill-conditioned offsets)
MIN_NEW = 0.01
#: ridge weight of the selection score and of the final fit, relative to the mean squared
#: column norm
SELECT_RIDGE = 1e-2
RIDGE = 1e-4
#: the selection stops once every tracked point is within this fraction of the tolerance
AIM = 0.9
#: ... and, if the fitted rig still misses the tolerance, resumes with the aim scaled by this
AIM_STEP = 0.75
MAX_ROUNDS = 4
#: the hot points of the selection score are chosen again after this many selections
REGRAM = 4
#: correctives are fitted at the points whose largest error exceeds half this fraction of the
#: tolerance
ACT = 0.2


@dataclass(frozen=True)
class CorrectiveFit:
    """Result of :func:`fit_correctives`.

    shapes : tuple of Shape   (drivers set; inbetweens per :func:`corrective_profile`)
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


def corrective_profile(peak: float, profile: Sequence[float] = PROFILE
                       ) -> tuple[np.ndarray, bool]:
    """Inbetween weights ``(K,)`` of a corrective whose driver peaks at ``peak`` in (0, 1].

    Returns the weights (``profile * peak`` rounded to 1e-4, strictly inside (0, 1), ascending)
    and ``hold``: whether the offsets at weight 1 repeat those of the last inbetween (the peak).
    An empty ``profile`` gives a linear corrective (no inbetweens).
    """
    peak = float(peak)
    hold = peak < FULL_PEAK
    fr = np.asarray(profile if hold else profile[:-1], np.float64)
    nodes = np.round(fr * peak, 4)
    nodes = np.unique(nodes[(nodes > 0.0) & (nodes < 1.0)])
    return nodes, hold and len(nodes) > 0


def _profile_columns(p: np.ndarray, nodes: np.ndarray, hold: bool) -> np.ndarray:
    """Coefficients ``(F, m)`` of a corrective's free node offsets at driver values ``p``."""
    c = segment_coefficients(nodes, p)                   # (F, K + 1): inbetweens, then 1
    if hold:
        c[:, -2] += c[:, -1]
        c = c[:, :-1]
    return c


def _errors(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame largest point error and sum of squares of a residual ``(F, 3p)``."""
    sq = _point_sq(r)
    return (np.sqrt(sq.max(axis=1, initial=0.0)).astype(np.float64),
            sq.sum(axis=1, dtype=np.float64))


def _point_sq(r: np.ndarray) -> np.ndarray:
    """Squared point errors ``(F, p)`` of a residual ``(F, 3p)``."""
    sq = np.square(r[:, 0::3])
    sq += np.square(r[:, 1::3])
    sq += np.square(r[:, 2::3])
    return sq


def _candidates(w: np.ndarray, ok: np.ndarray, modulator: int | None,
                overlap: np.ndarray | None) -> np.ndarray:
    """Driver index triples ``(C, 3)`` of every pair of live shapes (and pair x modulator)
    whose shapes overlap (every two of the three)."""
    live = np.flatnonzero(ok & (np.abs(w).max(axis=0) > 1e-6))
    ii, jj = np.triu_indices(len(live), 1)
    out = [np.stack([live[ii], live[jj], np.full(len(ii), -1)], 1)]
    if modulator is not None and modulator in live:
        rest = live[live != modulator]
        i3, j3 = np.triu_indices(len(rest), 1)
        out.append(np.stack([rest[i3], rest[j3], np.full(len(i3), modulator)], 1))
    cand = np.concatenate(out).astype(np.int64)
    if overlap is not None:
        ov = np.asarray(overlap, bool)
        a, b, c = cand[:, 0], cand[:, 1], np.maximum(cand[:, 2], 0)
        third = cand[:, 2] >= 0
        cand = cand[ov[a, b] & (~third | (ov[a, c] & ov[b, c]))]
    return cand


def shape_overlap(shapes: Sequence[Shape], n_points: int, eps: float) -> np.ndarray:
    """``(S, S)`` bool: the shapes that move a common point by more than ``eps`` (cm)."""
    sup = np.zeros((len(shapes), n_points), np.float32)
    for j, s in enumerate(shapes):
        if not s.null:
            mag = np.sqrt(np.einsum("kpi,kpi->kp", s.offsets, s.offsets)).max(axis=0)
            sup[j, s.point_indices[mag > eps]] = 1.0
    return (sup @ sup.T) > 0


def fit_correctives(residual: np.ndarray, points: np.ndarray, weights: np.ndarray,
                    names: Sequence[str], *, tolerance: float, budget: int = DEFAULT_BUDGET,
                    other_max: np.ndarray | None = None, active: np.ndarray | None = None,
                    modulator: int | None = None,
                    overlap: np.ndarray | None = None,
                    profile: Sequence[float] = PROFILE) -> CorrectiveFit:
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
        count for the reported errors but no corrective can change them)
    active : (S,) bool, optional     shapes that may drive correctives (default: all)
    modulator : int, optional        a shape (the jaw) that also modulates every pair: the
        candidates then include the triple products ``w_i * w_j * w_modulator``
    overlap : (S, S) bool, optional  shapes that may combine (:func:`shape_overlap`): a
        candidate's drivers must overlap two by two (default: any pair)
    profile : fractions of the driver's peak where a corrective has inbetweens
        (:func:`corrective_profile`); empty: linear correctives
    """
    r = np.array(residual, np.float32).reshape(len(residual), -1)
    nf = len(r)
    w = np.asarray(weights, np.float64)
    other = np.zeros(nf) if other_max is None else np.asarray(other_max, np.float64)
    ok = np.ones(w.shape[1], bool) if active is None else np.asarray(active, bool)
    pairs_all = _candidates(w, ok, modulator, overlap)
    d_all = corrective_weights(w, pairs_all)                        # (F, C)
    keep = np.abs(d_all).max(axis=0, initial=0.0) >= MIN_DRIVER
    pairs_all, d_all = pairs_all[keep], d_all[:, keep]
    if d_all.shape[1]:                    # identical drivers (a symmetric animation) once
        first = np.sort(np.unique(d_all.T, axis=0, return_index=True)[1])
        pairs_all, d_all = pairs_all[first], d_all[:, first]
    # correctives are fitted where the residual is not already small (> tolerance / 10)
    act_cols = _hot_columns(r, ACT * tolerance)
    idle = np.ones(r.shape[1], bool)
    idle[act_cols] = False
    idle_max = _errors(r[:, idle])[0] if idle.any() else np.zeros(nf)
    other = np.maximum(other, idle_max)
    ra = np.ascontiguousarray(r[:, act_cols])
    cur_max, _ = _errors(ra)
    chosen: list[int] = []
    cols = fit = None
    if (budget > 0 and d_all.shape[1] and ra.shape[1]
            and np.maximum(cur_max, other).max() > tolerance):
        profiles = [corrective_profile(pk, profile) for pk in d_all.max(axis=0)]
        cols = np.stack([_profile_columns(d_all[:, c], *profiles[c])
                         for c in range(d_all.shape[1])], 1)         # (F, C, m)
        q = np.zeros((nf, 0))
        aim = AIM * tolerance
        for _ in range(MAX_ROUNDS):
            n_before = len(chosen)
            q = _select(ra, cols, q, chosen, aim, budget)
            if not chosen or (len(chosen) == n_before and fit is not None):
                break
            fit = _fit(ra, cols[:, chosen], tolerance)
            cur_max, _ = _errors(fit[1])
            if (np.maximum(cur_max, other).max() <= tolerance or len(chosen) >= budget
                    or len(chosen) == n_before):
                break
            aim *= AIM_STEP
    shapes = []
    if chosen:
        coef, ra = fit
        pts = np.asarray(points, np.int64)[act_cols[0::3] // 3]
        m = cols.shape[2]
        for k, c in enumerate(chosen):
            dn = tuple(names[int(x)] for x in pairs_all[c] if x >= 0)
            nodes, hold = profiles[c]
            off = coef[k * m:(k + 1) * m].reshape(m, -1, 3)
            sup = np.flatnonzero(np.abs(off).max(axis=(0, 2)) > 0).astype(np.int32)
            if len(sup) == 0:
                sup = np.zeros(1, np.int32)
            off = off[:, sup]
            if hold:
                off = np.concatenate([off, off[-1:]], 0)
            off = off.astype(np.float32)
            shapes.append(Shape(corrective_name(*dn), pts[sup].astype(np.int32), nodes,
                                off, np.zeros_like(off), drivers=dn))
        r[:, act_cols] = ra
    pairs = pairs_all[chosen] if chosen else np.zeros((0, 3), np.int64)
    cur_max, cur_sq = _errors(r)
    return CorrectiveFit(tuple(shapes), pairs, cur_max, cur_sq, r)


def _select(ra: np.ndarray, cols: np.ndarray, q: np.ndarray, chosen: list[int], aim: float,
            budget: int) -> np.ndarray:
    """Greedy group selection (appends to ``chosen``); returns the orthonormal basis ``q``.

    ra : (F, 3a) float32 residual at the active points; cols : (F, C, m) candidate columns;
    q : (F, j) orthonormal basis of the columns chosen so far.
    """
    nf, nc, m = cols.shape
    flat = cols.reshape(nf, -1)
    # points whose residual norm over the frames exceeds the aim: only they can exceed it
    full = ra - (q @ (q.T @ ra)).astype(np.float32) if q.shape[1] else ra
    watch = np.flatnonzero(_point_sq(full).sum(axis=0) > aim * aim)
    wcols = (3 * watch[:, None] + np.arange(3)[None]).reshape(-1)
    rw = np.ascontiguousarray(full[:, wcols])
    del full
    norm0 = np.einsum("fcm,fcm->c", cols, cols) / m                  # mean squared column
    eye = np.eye(m)
    dp = flat - q @ (q.T @ flat) if q.shape[1] else flat.copy()      # orthogonal to q
    g = gdp = rh = None
    pending: list[np.ndarray] = []       # bases chosen since ``rw`` was last brought up to date
    since, check = 0, True
    while len(chosen) < budget and q.shape[1] < nf and rw.shape[1]:
        if check or since >= REGRAM:
            if pending:
                ub = np.concatenate(pending, 1).astype(np.float32)
                rw -= ub @ (ub.T @ rw)
                pending = []
            worst = _point_sq(rw).max(axis=0)
            if not worst.max() > aim * aim:
                break
            # energy of the hot points (largest error over half the aim); for a fixed set of
            # points a projection in frame space updates it exactly: g <- P g P
            hot = np.flatnonzero(worst > 0.25 * aim * aim)
            hc = (3 * hot[:, None] + np.arange(3)[None]).reshape(-1)
            rh = np.ascontiguousarray(rw[:, hc])
            g = _gram(rh)                                             # (F, F)
            gdp = g @ dp
            since, check = 0, False
        dp3 = dp.reshape(nf, nc, m)
        dpt = dp3.transpose(1, 2, 0)                                  # (C, m, F)
        a = dpt @ dpt.transpose(0, 2, 1)
        new = np.trace(a, axis1=1, axis2=2) / m
        valid = new > MIN_NEW * norm0
        valid[chosen] = False
        if not valid.any():
            break
        a += (SELECT_RIDGE * norm0)[:, None, None] * eye
        b = dpt @ gdp.reshape(nf, nc, m).transpose(1, 0, 2)
        score = np.where(valid, np.trace(np.linalg.solve(a, b), axis1=1, axis2=2), -np.inf)
        best = int(np.argmax(score))
        if not score[best] > 1e-12:
            break
        u, s, _ = np.linalg.svd(dp3[:, best], full_matrices=False)
        u = u[:, s * s > MIN_NEW * norm0[best]][:, :nf - q.shape[1]]
        chosen.append(best)
        q = np.concatenate([q, u], 1)
        udp = u.T @ dp
        dp -= u @ udp
        gu = g @ u
        t = gdp - gu @ udp                                            # g @ dp (new dp)
        gdp = t - u @ (u.T @ t)                                       # P g P @ dp
        g += u @ (u.T @ gu) @ u.T - gu @ u.T - u @ gu.T
        uf = u.astype(np.float32)
        rh -= uf @ (uf.T @ rh)
        pending.append(u)
        since += 1
        check = not _point_sq(rh).max(initial=0.0) > aim * aim
    return q


def _fit(ra: np.ndarray, cols: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Ridge least-squares node offsets ``(k m, 3a)`` of the chosen correctives, made sparse,
    and the residual ``(F, 3a)`` float32 they leave."""
    nf = len(ra)
    drv = cols.reshape(nf, -1)
    dtd = drv.T @ drv
    dtd += RIDGE * np.trace(dtd) / len(dtd) * np.eye(len(dtd))
    coef = np.linalg.solve(dtd, (ra.T @ drv).T.astype(np.float64))   # (k m, 3a)
    m = cols.shape[2]
    c4 = coef.reshape(cols.shape[1], m, -1, 3)
    small = np.sqrt(np.einsum("kmpi,kmpi->kmp", c4, c4)).max(axis=1) <= (CORRECTIVE_EPS
                                                                          * tolerance)
    c4[np.broadcast_to(small[:, None, :, None], c4.shape)] = 0.0     # what sparse shapes omit
    coef = coef.astype(np.float32)
    res = ra - (drv.astype(np.float32) @ coef)
    return coef, res


def _hot_columns(r: np.ndarray, tolerance: float) -> np.ndarray:
    """Columns ``(3h,)`` of the points whose error exceeds half the tolerance in any frame."""
    pts = np.flatnonzero(_point_sq(r).max(axis=0, initial=0.0) > (0.5 * tolerance) ** 2)
    return (3 * pts[:, None] + np.arange(3)[None]).reshape(-1)


def _gram(r: np.ndarray) -> np.ndarray:
    """``r @ r.T`` ``(F, F)`` float64 of a C-ordered float32 ``r (F, m)`` (BLAS syrk)."""
    if r.shape[1] == 0:
        return np.zeros((len(r), len(r)))
    from scipy.linalg.blas import ssyrk

    g = ssyrk(1.0, r.T, trans=1).astype(np.float64)   # upper triangle of r r^T
    return np.triu(g) + np.triu(g, 1).T
