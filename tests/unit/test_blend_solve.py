"""The weight solve: blocks of projections, and the smoothed problem at its optimum."""

from __future__ import annotations

import numpy as np
from test_blend_core import _random_shapes

from lw_usd.blend import deform
from lw_usd.blend.solve import WeightSolver, _bounded, _regularized, solve_weights


def _kkt_gap(gs, bs, lo, hi, s, x):
    """Largest violation of the optimality conditions of the smoothed bounded problem."""
    f, n = bs.shape
    g = np.stack([_regularized(gs[min(i, len(gs) - 1)]) @ x[i] - bs[i] for i in range(f)])
    dx = np.diff(x, axis=0)
    g[:-1] -= s * dx
    g[1:] += s * dx
    return np.abs(x - np.clip(x - g, lo, hi)).max() / np.abs(bs).max()


def test_smoothed_solve_reaches_the_optimum_and_is_stable():
    """The trust-region solver this replaced stopped at its iteration limit; a 1e-12 change
    of the data moved its weights by up to 0.09 on the default head."""
    rng = np.random.default_rng(11)
    n, f = 6, 40
    a = rng.normal(size=(30, n))
    a[:, 5] = a[:, 4] + 1e-3 * rng.normal(size=30)           # two near-collinear shapes
    gs = [a.T @ a]
    bs = (a.T @ (a @ rng.uniform(-0.3, 1.3, (n, f)))).T         # optima outside the bounds
    lo, hi = np.zeros(n), np.ones(n)
    x = _bounded(gs, bs, lo, hi, 5.0)
    assert _kkt_gap(gs, bs, lo, hi, 5.0, x) < 1e-9
    assert (x == 0).any() and (x == 1).any()                  # bounds are held
    y = _bounded(gs, bs * (1 + 1e-12), lo, hi, 5.0)
    assert np.abs(y - x).max() < 1e-6


def test_weight_solver_in_blocks_is_solve_weights():
    rng = np.random.default_rng(3)
    neutral = rng.normal(size=(200, 3))
    shapes = _random_shapes(rng)
    y = deform(neutral, shapes, rng.uniform(0, 1, (30, 4))) + rng.normal(scale=1e-3,
                                                                         size=(30, 200, 3))
    s = WeightSolver(neutral, shapes)
    b = np.concatenate([s.project(y[i:i + 7]) for i in range(0, 30, 7)])
    for smoothing in (0.0, 1e-3):
        assert np.abs(s.solve(b, smoothing=smoothing)
                      - solve_weights(neutral, shapes, y, smoothing=smoothing)).max() < 1e-9


def test_an_unfinished_smoothed_solve_says_so(monkeypatch):
    import pytest

    import lw_usd.blend.solve as solve
    from lw_usd.errors import LangwidereWarning

    rng = np.random.default_rng(11)
    a = rng.normal(size=(30, 6))
    gs, bs = [a.T @ a], (a.T @ (a @ rng.uniform(-0.3, 1.3, (6, 40)))).T
    monkeypatch.setattr(solve, "SMOOTH_MAX_ITER", 0)
    with pytest.warns(LangwidereWarning, match="stopped after 0 steps"):
        x = _bounded(gs, bs, np.zeros(6), np.ones(6), 5.0)
    assert x.min() >= 0 and x.max() <= 1


def test_the_per_frame_active_set_is_bvls_optimum(monkeypatch):
    """Frames solved alone: the active-set steps reach bvls's optimum (which stays the
    fallback), on problems with bounds held at both ends and near-collinear shapes."""
    import lw_usd.blend.solve as solve

    rng = np.random.default_rng(4)
    for trial in range(60):
        n = int(rng.integers(3, 30))
        a = rng.normal(size=(int(rng.integers(n, 3 * n)), n))
        if trial % 3 == 0:
            a[:, -1] = a[:, 0] + 1e-3 * rng.normal(size=len(a))
        gs = [a.T @ a]
        bs = (a.T @ (a @ rng.uniform(-0.5, 1.5, (n, 5)))).T
        lo, hi = np.zeros(n), rng.uniform(0.2, 1.0, n)
        got = _bounded(gs, bs, lo, hi, 0.0)
        monkeypatch.setattr(solve, "BLOCK_STEPS", 0)              # one at a time only
        one = _bounded(gs, bs, lo, hi, 0.0)
        monkeypatch.setattr(solve, "ACTIVE_SET_STEPS", -1)        # every frame by bvls
        ref = _bounded(gs, bs, lo, hi, 0.0)
        monkeypatch.undo()
        assert np.abs(one - got).max() < 1e-6
        g = _regularized(gs[0])
        for x, y, b in zip(got, ref, bs):
            assert np.all(x >= lo) and np.all(x <= hi)
            fx, fy = 0.5 * x @ g @ x - b @ x, 0.5 * y @ g @ y - b @ y
            assert fx <= fy + 1e-9 * max(1.0, abs(fy))
