"""The bake's numerical path: batched, point-major, restricted to the active muscles.

A baked frame must not depend on the frames evaluated with it (chunks and blocks differ
between an inline bake, a chunked one and a resumed one), and the fast path must give what the
plain per-frame evaluation gives.
"""

from __future__ import annotations

import pickle
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "usd"))

from usd_fixtures import make_small_head  # noqa: E402

from lw_usd.errors import MuscleError  # noqa: E402
from lw_usd.face.evaluate import make_head_evaluator  # noqa: E402
from lw_usd.hbspline import tessellate as tessmod  # noqa: E402
from lw_usd.muscles.contract import (  # noqa: E402
    level_displacements,
    plan_workspace,
    subset_plan,
    workspace_views,
)


@pytest.fixture(scope="module")
def evaluator():
    return make_head_evaluator(make_small_head(samples_per_patch=3))


def _inputs(ev, nf: int, seed: int = 5):
    rng = np.random.default_rng(seed)
    acts = rng.uniform(0.0, 1.0, (nf, len(ev.muscle_names)))
    acts[rng.uniform(size=acts.shape) < 0.4] = 0.0           # muscles often at rest
    return acts, rng.uniform(-8, 8, nf), rng.uniform(-10, 10, (nf, 3)), np.zeros((nf, 2))


def test_a_frame_does_not_depend_on_its_batch(evaluator):
    acts, jaw, neck, gaze = _inputs(evaluator, 9)
    whole = evaluator.evaluate(acts, jaw, neck, gaze)
    for lo, hi in ((0, 1), (1, 4), (4, 9), (6, 7)):
        part = evaluator.evaluate(acts[lo:hi], jaw[lo:hi], neck[lo:hi], gaze[lo:hi])
        assert np.array_equal(part.points, whole.points[lo:hi])
        assert np.array_equal(part.normals, whole.normals[lo:hi])
        assert np.array_equal(part.extent, whole.extent[lo:hi])


def test_fast_path_matches_the_plain_evaluation(evaluator):
    """Point-major rig + batched tessellation against rig.evaluate + per-frame tessellation."""
    acts, jaw, neck, _ = _inputs(evaluator, 6)
    block = evaluator.evaluate(acts, jaw, neck, np.zeros((6, 2)))
    nets = evaluator.rig.evaluate(acts, jaw, neck)                      # (F, nu, nv, 3)
    x = evaluator.rig.evaluate_point_major(acts, jaw, neck)
    assert np.array_equal(x.reshape(-1, 6, 3).transpose(1, 0, 2),
                          nets.reshape(6, -1, 3))
    pts, nrm = evaluator.tessellation.evaluate(nets, dtype=np.float64)
    assert np.abs(block.points - pts).max() < 2e-5 * max(1.0, np.abs(pts).max())
    assert np.abs(block.normals - nrm).max() < 1e-4


def test_inactive_muscles_are_left_out_exactly(evaluator):
    """A plan restricted to the active muscles gives the same displacements."""
    rig = evaluator.rig
    acts, jaw, neck, _ = _inputs(evaluator, 4)
    xs = rig._push(rig.pose(jaw, neck), np.zeros_like(acts))          # rest nets, point-major
    for plan in (p for p in rig._plans if p is not None):
        keep = np.zeros(len(plan.muscles), bool)
        keep[0] = True
        a = np.zeros((len(plan.muscles), 4))
        a[0] = [0.2, 0.5, 0.0, 1.0]
        full = level_displacements(plan, xs, a, rig.gains[plan.muscles],
                                   rig.bulge_gains[plan.muscles], plan_workspace(plan, 4),
                                   4).copy()
        sub = subset_plan(plan, keep)
        part = level_displacements(sub, xs, a[keep], rig.gains[sub.muscles],
                                   rig.bulge_gains[sub.muscles], plan_workspace(sub, 4), 4)
        mine = keep[plan.ent_muscle]
        assert np.array_equal(part, full[mine])
        assert not np.any(full[~mine])
        # the subset's buffers may be the leading rows of the full plan's (what a bake does)
        shared = plan_workspace(plan, 4)
        views = workspace_views(shared, sub)
        again = level_displacements(sub, xs, a[keep], rig.gains[sub.muscles],
                                    rig.bulge_gains[sub.muscles], views, 4)
        assert np.array_equal(again, part)
        assert all(np.shares_memory(views[k], shared[k]) for k in views)
        short = dict(shared, pull=shared["pull"][:-1])
        with pytest.raises(MuscleError, match="pull"):        # too small a workspace: refused
            workspace_views(short, plan)


def test_evaluator_pickles_without_its_workspaces(evaluator):
    acts, jaw, neck, gaze = _inputs(evaluator, 3)
    ref = evaluator.evaluate(acts, jaw, neck, gaze)
    from lw_usd.hbspline import csr

    for copy in (pickle.loads(pickle.dumps(evaluator)), pickle.loads(csr.dumps(evaluator))):
        # what is derived once travels (plans, programs, bone levels), no per-thread buffer
        assert {k[0] for k in copy.rig._cache} <= {"sub"}
        assert {k[0] for k in copy.tessellation._cache} <= {"kprog", "sep"}
        assert {k[0] for k in copy.rig.operators._cache} <= {"grids", "plans", "bone_levels"}
        if tessmod._kernels is not None:       # the compiled kernel's programs travel too
            assert ("kprog",) in copy.tessellation._cache
        got = copy.evaluate(acts, jaw, neck, gaze)
        assert np.array_equal(got.points, ref.points)
        assert np.array_equal(got.normals, ref.normals)
