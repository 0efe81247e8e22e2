"""Sparse blend shapes with inbetweens: baking them from the exact head, and evaluating them.

A :class:`Shape` follows UsdSkel's rules exactly: its offsets at weight 1 and at each
inbetween weight (strictly inside (0, 1), ascending) apply to the same sparse point indices;
weight 0 is the neutral. Between neighbouring weights the offset is interpolated linearly;
outside [0, 1] the first or last segment is extrapolated (UsdSkel is unbounded).

Inbetweens (``auto``): the response ``r(t) = P(t * recipe) - P(0)`` of the exact bake is
sampled at t = 0.5 and 1; a shape whose midpoint deviates from the straight line by more than
the tolerance at any point is sampled at ``k / 16`` (``k / 32`` with the jaw) and gets,
greedily, the sample worst reproduced by piecewise-linear interpolation as an inbetween until
every sample is within the tolerance (at most ``max_inbetweens`` per shape).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from lw_usd.blend.sets import Recipe, recipe_matrix

__all__ = ["Shape", "segment_coefficients", "shape_offsets", "deform", "bake_shapes",
           "offset_matrix", "coefficient_matrix",
           "sparse_support", "MAX_INBETWEENS", "SUPPORT_EPS"]

#: the most inbetweens ``auto`` adds to one shape
MAX_INBETWEENS = 8
#: ... and to a jaw-only shape (``jawOpen``: a rotation carried through every level)
MAX_JAW_INBETWEENS = 15
#: responses that bend are sampled at k / DENSE to choose their inbetweens (the jaw's, a
#: rotation, at k / DENSE_JAW)
DENSE = 16
DENSE_JAW = 32
#: offsets shorter than this (cm) are left out of a shape's point indices
SUPPORT_EPS = 1e-4


@dataclass(frozen=True)
class Shape:
    """One UsdSkel BlendShape.

    Parameters
    ----------
    name : str                         token in ``skel:blendShapes`` and the prim name
    point_indices : (k,) int32         sparse skin points (ascending, unique)
    weights : (K,) float64             inbetween weights, strictly inside (0, 1), ascending
    offsets : (K + 1, k, 3) float32    cm, at each inbetween weight, then at weight 1
    normal_offsets : (K + 1, k, 3) float32
    drivers : tuple of str             a corrective: the shapes whose weights' product drives it
    null : bool                        no skin response (kept so the set's names all exist)
    """

    name: str
    point_indices: np.ndarray = field(repr=False)
    weights: np.ndarray = field(repr=False)
    offsets: np.ndarray = field(repr=False)
    normal_offsets: np.ndarray = field(repr=False)
    drivers: tuple[str, ...] = ()
    null: bool = False

    @property
    def n_inbetweens(self) -> int:
        return int(len(self.weights))


def segment_coefficients(inbetweens: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Coefficients ``(F, K + 1)`` of a shape's K + 1 offset arrays at weights ``w (F,)``.

    UsdSkel's piecewise-linear rule over the nodes ``0, inbetweens..., 1`` (node 0 is the
    neutral and has no offsets); weights outside [0, 1] extrapolate the end segments.
    """
    grid = np.concatenate([[0.0], np.asarray(inbetweens, np.float64), [1.0]])
    w = np.asarray(w, np.float64).reshape(-1)
    k1 = len(grid) - 1
    s = np.clip(np.searchsorted(grid, w, side="right") - 1, 0, k1 - 1)
    a = (w - grid[s]) / (grid[s + 1] - grid[s])
    coef = np.zeros((len(w), k1 + 1))
    rows = np.arange(len(w))
    coef[rows, s] = 1.0 - a
    coef[rows, s + 1] += a
    return coef[:, 1:]


def shape_offsets(shape: Shape, w: np.ndarray, normals: bool = False) -> np.ndarray:
    """Offsets ``(F, k, 3)`` float64 of one shape at weights ``w (F,)``."""
    coef = segment_coefficients(shape.weights, w)
    arr = shape.normal_offsets if normals else shape.offsets
    k = len(shape.point_indices)
    out = coef @ arr.reshape(len(arr), k * 3).astype(np.float64)
    return out.reshape(len(coef), k, 3)


def offset_matrix(shapes: Sequence[Shape], n_points: int,
                  points: np.ndarray | None = None, normals: bool = False) -> sp.csr_matrix:
    """Sparse ``(T, 3p)`` stack of every shape's offset arrays (``T = sum(K_s + 1)``).

    Rows follow :func:`coefficient_matrix`; columns are ``3 * point + axis`` of the skin, or of
    ``points`` (``(p,)`` indices) when given (offsets elsewhere are dropped).
    """
    pos = None
    if points is not None:
        pos = np.full(n_points, -1, np.int64)
        pos[np.asarray(points)] = np.arange(len(points))
    width = 3 * (n_points if points is None else len(points))
    rows, cols, vals = [], [], []
    r = 0
    for s in shapes:
        arr = s.normal_offsets if normals else s.offsets
        idx = np.asarray(s.point_indices, np.int64)
        keep = slice(None)
        if pos is not None:
            idx = pos[idx]
            keep = idx >= 0
            idx = idx[keep]
        c = (3 * idx[:, None] + np.arange(3)[None]).reshape(-1)
        for k in range(len(arr)):
            if s.null:
                continue
            rows.append(np.full(len(c), r + k))
            cols.append(c)
            vals.append(np.asarray(arr[k][keep], np.float64).reshape(-1))
        r += len(arr)
    if not rows:
        return sp.csr_matrix((r, width))
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(r, width))


def coefficient_matrix(shapes: Sequence[Shape], weights: np.ndarray) -> np.ndarray:
    """``(F, T)`` coefficients of every shape's offset arrays at ``weights (F, S)``."""
    w = np.atleast_2d(np.asarray(weights, np.float64))
    parts = [segment_coefficients(s.weights, w[:, j]) for j, s in enumerate(shapes)]
    return np.concatenate(parts, 1) if parts else np.zeros((len(w), 0))


def deform(neutral: np.ndarray, shapes: Sequence[Shape], weights: np.ndarray,
           points: np.ndarray | None = None, normals: bool = False) -> np.ndarray:
    """Skin points ``(F, n, 3)`` float64 of the blend shapes at ``weights (F, S)``.

    ``points`` restricts the result to those point indices ``(p,)`` (columns of the output);
    with ``normals`` the normal offsets are applied (to ``neutral`` normals, not renormalized).
    """
    w = np.atleast_2d(np.asarray(weights, np.float64))
    base = np.asarray(neutral, np.float64)
    n = len(base)
    if points is not None:
        base = base[np.asarray(points)]
    m = offset_matrix(shapes, n, points, normals)
    coef = coefficient_matrix(shapes, w)
    delta = np.asarray((m.T @ coef.T).T)                      # (F, 3p)
    return delta.reshape(len(w), -1, 3) + base[None]


def sparse_support(offsets: np.ndarray, eps: float = SUPPORT_EPS) -> np.ndarray:
    """Point indices ``(k,)`` where any of ``offsets (T, n, 3)`` is longer than ``eps``."""
    o = np.asarray(offsets)
    return np.flatnonzero(np.sqrt(np.einsum("tni,tni->n", o, o) if o.ndim == 3 else
                                  np.einsum("ni,ni->n", o, o)) > eps).astype(np.int32)


def _sampler(evaluator, a_rec: np.ndarray, jaw_rec: np.ndarray, neck_rec: np.ndarray,
             block: int, unpose: Callable | None) -> Callable:
    """``run(pairs) -> (P, N)``: exact skin points and normals ``(len, n, 3)`` float32 of
    recipes ``ri`` at weights ``t`` for ``pairs`` [(ri, t)], evaluated in blocks."""

    def run(pairs):
        n_pts = evaluator.n_points
        pts = np.empty((len(pairs), n_pts, 3), np.float32)
        nrm = np.empty((len(pairs), n_pts, 3), np.float32)
        for s in range(0, len(pairs), block):
            chunk = pairs[s:s + block]
            ri = np.array([p[0] for p in chunk])
            t = np.array([p[1] for p in chunk])
            f = len(chunk)
            neck = neck_rec[ri] * t[:, None]
            fb = evaluator.evaluate(a_rec[ri] * t[:, None], jaw_rec[ri] * t, neck,
                                    np.zeros((f, 2)))
            if unpose is not None and np.any(neck):
                pts[s:s + f], nrm[s:s + f] = unpose(fb.points, fb.normals, neck)
            else:
                pts[s:s + f] = fb.points
                nrm[s:s + f] = fb.normals
        return pts, nrm
    return run


def bake_shapes(evaluator, recipes: Sequence[Recipe], *, tolerance: float = 0.025,
                inbetweens: str | int = "auto", max_inbetweens: int = MAX_INBETWEENS,
                neutral: tuple[np.ndarray, np.ndarray] | None = None, block: int = 24,
                progress: Callable[[int], None] | None = None,
                unpose: Callable | None = None) -> tuple[Shape, ...]:
    """Bake one sparse shape per recipe from the exact head (neck and gaze at rest).

    Parameters
    ----------
    evaluator : lw_usd.face.evaluate.HeadEvaluator (form "mesh")
    recipes : sequence of Recipe
    tolerance : float, cm      inbetween rule: the most linear interpolation may deviate
    inbetweens : "auto" or int N (N inbetweens at k / (N + 1))
    neutral : (points, normals) (n, 3) of the neutral skin, computed when None
    progress : called with the number of exact frames evaluated
    unpose : ``unpose(points, normals, neck) -> (points, normals)`` (F, n, 3), optional:
        maps the exact skin of recipes with a neck rotation into the skin's rest space

    Returns
    -------
    tuple of Shape, in recipe order
    """
    muscles = tuple(evaluator.muscle_names)
    a_rec, jaw_rec = recipe_matrix(tuple(recipes), muscles)
    neck_rec = np.array([r.neck for r in recipes], np.float64).reshape(-1, 3)
    run = _sampler(evaluator, a_rec, jaw_rec, neck_rec, block, unpose)
    if neutral is None:
        p0, n0 = run([(0, 0.0)])
        neutral = (p0[0], n0[0])
    p0 = np.asarray(neutral[0], np.float32)
    n0 = np.asarray(neutral[1], np.float32)
    live = [i for i, r in enumerate(recipes) if not r.null]
    samples: dict[int, dict[float, tuple[np.ndarray, np.ndarray]]] = {i: {} for i in live}
    support: dict[int, np.ndarray] = {}
    fixed = None if inbetweens == "auto" else int(inbetweens)
    first = [1.0, 0.5] if fixed is None else [(k + 1) / (fixed + 1) for k in range(fixed + 1)]
    # first round: dense, recipe by recipe in blocks, sparsified at once
    step = max(1, block // len(first))
    for s in range(0, len(live), step):
        ids = live[s:s + step]
        pairs = [(i, t) for i in ids for t in first]
        pts, nrm = run(pairs)
        if progress:
            progress(len(pairs))
        for j, i in enumerate(ids):
            sl = slice(j * len(first), (j + 1) * len(first))
            off = pts[sl] - p0
            sup = sparse_support(off)
            support[i] = sup
            for t, o, nn in zip(first, off, nrm[sl] - n0):
                samples[i][t] = (o[sup], nn[sup])
    kept: dict[int, list] = {i: [] for i in live}
    if fixed is None:
        zero = {i: np.zeros((len(support[i]), 3), np.float32) for i in live}
        bent = []
        for i in live:
            dev = samples[i][0.5][0] - 0.5 * samples[i][1.0][0]
            if np.sqrt(np.einsum("ni,ni->n", dev, dev)).max(initial=0.0) > tolerance:
                bent.append(i)
        for i in bent:                       # dense samples of the responses that bend
            dense = DENSE_JAW if jaw_rec[i] != 0 or neck_rec[i].any() else DENSE
            grid = [k / dense for k in range(1, dense) if k * 2 != dense]
            pts, nrm = run([(i, t) for t in grid])
            if progress:
                progress(len(grid))
            off = pts - p0
            extra = np.setdiff1d(sparse_support(off), support[i])
            if len(extra):                   # points that move only between 0.5 and 1
                sup = np.union1d(support[i], extra).astype(np.int32)
                where = np.searchsorted(sup, support[i])
                for t, (o, nn) in list(samples[i].items()):
                    o2 = np.zeros((len(sup), 3), np.float32)
                    n2 = np.zeros((len(sup), 3), np.float32)
                    o2[where], n2[where] = o, nn
                    samples[i][t] = (o2, n2)
                support[i] = sup
            sup = support[i]
            for t, o, nn in zip(grid, off, nrm - n0):
                samples[i][t] = (o[sup], nn[sup])
            most = max_inbetweens if a_rec[i].any() else max(max_inbetweens, MAX_JAW_INBETWEENS)
            kept[i] = _greedy_inbetweens(samples[i], len(sup), tolerance, most)
        del zero
    shapes = []
    for i, r in enumerate(recipes):
        if r.null or len(support.get(i, ())) == 0:
            shapes.append(_null_shape(r.name))
            continue
        if fixed is None:
            ws = kept[i]
        else:
            ws = first[:-1]
        offs = np.stack([samples[i][t][0] for t in [*ws, 1.0]]).astype(np.float32)
        noffs = np.stack([samples[i][t][1] for t in [*ws, 1.0]]).astype(np.float32)
        shapes.append(Shape(r.name, support[i], np.asarray(ws, np.float64), offs, noffs))
    return tuple(shapes)


def _greedy_inbetweens(samples: dict, k: int, tolerance: float, most: int) -> list[float]:
    """Inbetween weights chosen from sampled responses ``{t: (offsets (k, 3), ...)}``.

    Starting from the straight line 0 -> 1, the sample worst reproduced by piecewise-linear
    interpolation between the chosen weights is added until every sample is within
    ``tolerance`` or ``most`` are chosen.
    """
    ts = np.array(sorted(t for t in samples if 0 < t < 1))
    vals = np.stack([samples[t][0] for t in ts]).astype(np.float64)          # (D, k, 3)
    one = samples[1.0][0].astype(np.float64)
    chosen: list[float] = []
    while len(chosen) < most:
        nodes = np.array([0.0, *sorted(chosen), 1.0])
        node_vals = [np.zeros((k, 3)), *(samples[t][0] for t in sorted(chosen)), one]
        node_vals = np.stack(node_vals).astype(np.float64)
        s = np.clip(np.searchsorted(nodes, ts, side="right") - 1, 0, len(nodes) - 2)
        a = ((ts - nodes[s]) / (nodes[s + 1] - nodes[s]))[:, None, None]
        interp = (1 - a) * node_vals[s] + a * node_vals[s + 1]
        err = np.sqrt(np.einsum("dki,dki->dk", vals - interp, vals - interp)).max(axis=1)
        worst = int(np.argmax(err))
        if err[worst] <= tolerance:
            break
        chosen.append(float(ts[worst]))
    return sorted(chosen)


def _null_shape(name: str) -> Shape:
    """A shape with no skin response: one zero offset at point 0 (importers reject empty)."""
    z = np.zeros((1, 1, 3), np.float32)
    return Shape(name, np.zeros(1, np.int32), np.zeros(0), z, z.copy(), null=True)
