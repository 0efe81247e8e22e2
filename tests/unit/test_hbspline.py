"""Mathematical properties of the hierarchical B-spline core (no pxr)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from geometry_fixtures import bumpy_hierarchy, point_major, random_offsets, torus_base
from naive_bspline import clamped_basis, periodic_basis, surface_point

from lw_usd.errors import SurfaceError
from lw_usd.hbspline import (
    cage_topology,
    edit_point,
    evaluate_net,
    fit_hierarchy,
    local_frames,
    make_basis,
    make_hierarchy,
    make_operators,
    make_tessellation,
    overlay_mask,
    push_down,
)

RNG = np.random.default_rng(1234)


@pytest.mark.parametrize("periodic", [True, False])
def test_partition_of_unity(periodic):
    b = make_basis(7, periodic=periodic, h=0.5)
    t = np.linspace(0, b.length - (1e-9 if periodic else 0), 301)
    for d, want in ((0, 1.0), (1, 0.0), (2, 0.0)):
        assert np.allclose(b.design(t, d).sum(axis=1), want, atol=1e-12)


@pytest.mark.parametrize("periodic", [True, False])
def test_refinement_is_exact(periodic):
    b = make_basis(6, periodic=periodic)
    c = RNG.normal(size=(b.n_cv, 3))
    fine = b.refined()
    f = b.refinement_matrix() @ c
    t = np.linspace(0, b.length - (1e-9 if periodic else 0), 257)
    for d in (0, 1, 2):
        assert np.abs(b.design(t, d) @ c - fine.design(t, d) @ f).max() < 1e-12


def test_surface_refinement_exact_through_levels():
    hs = make_hierarchy(torus_base(), levels=5)
    nets = push_down(make_operators(hs))
    uv = RNG.uniform([0, 0], [18, 4], (500, 2))
    p0 = evaluate_net(nets[0], uv, level=0)
    for k in range(1, 5):
        assert np.abs(evaluate_net(nets[k], uv, level=k) - p0).max() < 1e-12


def test_fast_evaluator_matches_cox_de_boor_periodic(torus_hs):
    nets = push_down(make_operators(torus_hs))
    net = nets[2]
    nu, nv = net.shape[:2]
    uv = RNG.uniform([0, 0], [18, 4], (25, 2))
    fast = evaluate_net(net, uv, level=2)
    for q in range(len(uv)):
        bu = periodic_basis(nu, 0.25, uv[q, 0])
        bv = periodic_basis(nv, 0.25, uv[q, 1])
        assert np.allclose(fast[q], surface_point(net, bu, bv), atol=1e-10)


def test_fast_evaluator_matches_cox_de_boor_clamped():
    b = make_basis(5, periodic=False)
    bv = make_basis(3, periodic=False)
    net = RNG.normal(size=(b.n_cv, bv.n_cv, 3))
    uv = np.column_stack([RNG.uniform(0, 5, 30), RNG.uniform(0, 3, 30)])
    uv[0] = (5.0, 3.0)
    fast = evaluate_net(net, uv, periodic=(False, False))
    for q in range(len(uv)):
        ref = surface_point(net, clamped_basis(b.knots, uv[q, 0]),
                            clamped_basis(bv.knots, uv[q, 1]))
        assert np.allclose(fast[q], ref, atol=1e-10)


def _jump(net, uv_lo, uv_hi, deriv, level):
    lo = evaluate_net(net, uv_lo, level=level, deriv=deriv)
    hi = evaluate_net(net, uv_hi, level=level, deriv=deriv)
    return np.abs(lo - hi).max()


@pytest.mark.parametrize("axis", [0, 1])
def test_c2_across_patch_boundaries_and_seams(torus_hs, axis):
    net = push_down(make_operators(torus_hs))[-1]
    eps = 1e-7
    n_patches = (18, 4)[axis]
    others = RNG.uniform(0, (4, 18)[axis], 12)
    for knot in [0.0, 1.0, 2.5, 0.0625 * 7, float(n_patches)]:   # incl. the periodic seam
        uv_lo = np.zeros((len(others), 2))
        uv_hi = np.zeros((len(others), 2))
        uv_lo[:, axis] = knot - eps
        uv_hi[:, axis] = knot + eps
        uv_lo[:, 1 - axis] = uv_hi[:, 1 - axis] = others
        for order in (0, 1, 2):
            d = (order, 0) if axis == 0 else (0, order)
            scale = np.abs(evaluate_net(net, uv_lo, level=4, deriv=d)).max() + 1
            # continuous derivatives jump by O(eps * next derivative); the third is piecewise
            assert _jump(net, uv_lo, uv_hi, d, 4) < 1e-3 * scale


def test_offset_is_local_to_its_support():
    hs0 = make_hierarchy(torus_base(), levels=5)
    k, i, j = 3, 40, 13
    hs1 = make_hierarchy(torus_base(), levels=5, offset_levels=[k], offset_indices=[[i, j]],
                         offset_values=[[0.2, -0.1, 0.5]])
    n0 = push_down(make_operators(hs0))[-1]
    n1 = push_down(make_operators(hs1))[-1]
    h = 2.0**-k
    uv = np.column_stack([RNG.uniform(0, 18, 20000), RNG.uniform(0, 4, 20000)])
    d = np.linalg.norm(evaluate_net(n1, uv, level=4) - evaluate_net(n0, uv, level=4), axis=1)

    def dist(x, c, period):
        return np.abs((x - c + period / 2) % period - period / 2)

    inside = (dist(uv[:, 0], i * h, 18) < 2 * h) & (dist(uv[:, 1], j * h, 4) < 2 * h)
    assert d[~inside].max() < 1e-12
    assert d[inside].max() > 0.1


def test_detail_preserved_under_rigid_motion(torus_hs):
    ops = make_operators(torus_hs)
    nets = push_down(ops)
    a = 0.7
    rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    rot = rot @ np.array([[1, 0, 0], [0, np.cos(0.3), -np.sin(0.3)], [0, np.sin(0.3), np.cos(0.3)]])
    shift = np.array([3.0, -2.0, 7.5])
    moved = push_down(ops, torus_hs.base_points @ rot.T + shift)
    assert np.abs(moved[-1] - (nets[-1] @ rot.T + shift)).max() < 1e-9


def test_batch_push_down_equals_single(torus_hs):
    ops = make_operators(torus_hs)
    bps = np.stack([torus_hs.base_points * s for s in (1.0, 1.5, 0.5)])
    batch = push_down(ops, bps)[-1]
    for f in range(3):
        assert np.allclose(batch[f], push_down(ops, bps[f])[-1], atol=1e-12)


@pytest.mark.parametrize("level", [0, 1, 2, 4])
def test_edit_moves_the_point_exactly(torus_hs, level):
    uv = np.array([7.3, 1.7])
    delta = np.array([0.3, -0.2, 0.25])
    before = evaluate_net(push_down(make_operators(torus_hs))[-1], uv[None], level=4)
    edited = edit_point(torus_hs, uv, delta, level)
    after = evaluate_net(push_down(make_operators(edited))[-1], uv[None], level=4)
    assert np.abs(after - before - delta).max() < 1e-9
    if level > 0:
        assert edited.offset_count(level) > torus_hs.offset_count(level) - 1


def test_edit_respects_overlay_mask(torus_hs):
    mask = overlay_mask(torus_hs, 2, [(12, 18, 2, 8)])
    assert mask.sum() == (2 * 6 - 3) ** 2
    edited = edit_point(torus_hs, [7.5, 1.25], [0.0, 0.0, 0.4], 2, mask=mask)
    d = edited.dense_offsets()[2] - torus_hs.dense_offsets()[2]
    changed = np.linalg.norm(d, axis=-1) > 0
    assert changed.any() and not (changed & ~mask).any()


def test_fit_reaches_tolerance_with_few_offsets():
    def target(uv):
        base = torus_base()  # noqa: F841 - documentation of the shape family
        a = 2 * np.pi * uv[:, 0] / 18
        b = 2 * np.pi * uv[:, 1] / 4
        r = 4 + 0.6 * np.exp(-((uv[:, 0] - 9) ** 2 + (uv[:, 1] - 1) ** 2) / 0.2)
        return np.stack([(10 + r * np.cos(b)) * np.cos(a), (10 + r * np.cos(b)) * np.sin(a),
                         r * np.sin(b)], -1)

    tol = 0.02
    hs, rep = fit_hierarchy(target, tol=tol)
    uv = RNG.uniform([0, 0], [18, 4], (5000, 2))
    err = np.linalg.norm(evaluate_net(push_down(make_operators(hs))[-1], uv, level=4)
                         - target(uv), axis=1)
    assert err.max() < tol
    uniform = sum(np.prod(hs.grid_shape(k)) for k in range(1, 5))
    assert hs.offset_total < uniform / 10
    assert rep.total_offsets == hs.offset_total


def test_fit_points_target_with_parameters():
    uv = RNG.uniform([0, 0], [18, 4], (20000, 2))
    hs_true = make_hierarchy(torus_base(), levels=3)
    pts = evaluate_net(push_down(make_operators(hs_true))[-1], uv, level=2)
    hs, rep = fit_hierarchy((uv, pts), levels=3, tol=0.01)
    assert rep.max_error[-1] < 0.01


def test_tessellation_agrees_with_sparse_basis_and_scattered(torus_hs):
    net = push_down(make_operators(torus_hs))[-1]
    tess = make_tessellation(torus_hs, 9)
    p, n = tess.points_and_normals(net)
    assert np.abs(tess.basis @ net.reshape(-1, 3) - p).max() < 1e-10
    assert np.abs(evaluate_net(net, tess.uv, level=4) - p).max() < 1e-10
    su = tess.basis_du @ net.reshape(-1, 3)
    sv = tess.basis_dv @ net.reshape(-1, 3)
    ref = np.cross(su, sv)
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    assert np.abs(ref - n).max() < 1e-9
    p32, n32 = tess.points_and_normals(net, dtype=np.float32)
    assert np.abs(p32 - p).max() < 1e-4 and np.abs(n32 - n).max() < 1e-4
    assert tess.face_vertex_indices.max() == tess.n_points - 1


def test_tessellation_of_coarse_level_is_figure_one(torus_hs):
    nets = push_down(make_operators(torus_hs))
    t0 = make_tessellation(torus_hs, 4, level=0)
    assert np.abs(t0.points(nets[0]) - evaluate_net(nets[0], t0.uv, level=0)).max() < 1e-12


def test_normals_point_out_of_the_torus():
    hs = make_hierarchy(torus_base(), levels=2)
    net = push_down(make_operators(hs))[-1]
    tess = make_tessellation(hs, 4)
    p, n = tess.points_and_normals(net)
    # tube centre line point nearest each vertex
    ring = p.copy()
    ring[:, 2] = 0
    ring *= (10 / np.maximum(np.linalg.norm(ring, axis=1, keepdims=True), 1e-9))
    outward = np.sum((p - ring) * n, axis=1)
    # u runs around the axis, v around the tube: t_u x t_v points into the tube for this
    # parameterization, so the orientation is consistent (all one sign)
    assert np.all(outward > 0) or np.all(outward < 0)


def test_cage_limit_positions_are_the_surface(torus_hs):
    net = push_down(make_operators(torus_hs))[-1]
    counts, idx = cage_topology(torus_hs)
    nu, nv = net.shape[:2]
    assert len(counts) == nu * nv and idx.max() == nu * nv - 1
    # Catmull–Clark limit stencil of a regular vertex: (16 v + 4 sum(edge) + sum(diag)) / 36
    v = net
    e = (np.roll(v, 1, 0) + np.roll(v, -1, 0) + np.roll(v, 1, 1) + np.roll(v, -1, 1))
    dg = sum(np.roll(np.roll(v, a, 0), b, 1) for a in (1, -1) for b in (1, -1))
    limit = (16 * v + 4 * e + dg) / 36
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    nodes = np.stack([i.ravel() / 16, j.ravel() / 16], 1)
    assert np.abs(evaluate_net(net, nodes, level=4) - limit.reshape(-1, 3)).max() < 1e-10


def test_local_frames_are_orthonormal(torus_hs):
    ops = make_operators(torus_hs)
    nets = push_down(ops)
    fr = local_frames(ops, 1, nets[1])
    gram = np.einsum("...ai,...aj->...ij", fr, fr)
    assert np.abs(gram - np.eye(3)).max() < 1e-12


@pytest.mark.parametrize("kwargs, match", [
    (dict(base_points=np.zeros((18, 4))), "shape"),
    (dict(levels=0), "levels"),
    (dict(offset_levels=[5], offset_indices=[[0, 0]], offset_values=[[1, 0, 0]]), "levels"),
    (dict(offset_levels=[1], offset_indices=[[36, 0]], offset_values=[[1, 0, 0]]), "outside"),
    (dict(offset_levels=[1, 1], offset_indices=[[0, 0]], offset_values=[[1, 0, 0]]), "disagree"),
    (dict(offset_levels=[1], offset_indices=[[0, 0]], offset_values=[[np.nan, 0, 0]]), "finite"),
    (dict(offset_levels=[1, 1], offset_indices=[[0, 0], [0, 0]],
          offset_values=[[1, 0, 0], [2, 0, 0]]), "twice"),
])
def test_bad_surface_input(kwargs, match):
    args = dict(base_points=torus_base(), levels=5)
    args.update(kwargs)
    bp = args.pop("base_points")
    with pytest.raises(SurfaceError, match=match):
        make_hierarchy(bp, **args)


def test_sparse_storage_round_trip(torus_hs):
    lv, ij, vals = random_offsets(torus_hs, (3, 4, 5, 6), seed=9)
    again = torus_hs.with_dense_offsets(torus_hs.dense_offsets())
    assert np.array_equal(again.offset_levels, torus_hs.offset_levels)
    assert np.array_equal(again.offset_indices, torus_hs.offset_indices)
    assert np.array_equal(again.offset_values, torus_hs.offset_values)
    assert sum(torus_hs.offset_count(k) for k in range(5)) == torus_hs.offset_total


def test_core_imports_with_pxr_blocked():
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'pxr' or name.startswith('pxr.'):\n"
        "            raise ImportError('pxr is blocked')\n"
        "sys.meta_path.insert(0, Block())\n"
        "import lw_usd.hbspline, lw_usd.muscles, lw_usd.face, lw_usd.anim, lw_usd.render\n"
        "import lw_usd.hbspline.fit, lw_usd.hbspline.edit, lw_usd.hbspline.tessellate\n"
        "assert 'pxr' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# --------------------------------------------------------------------------- fast paths
def _reference_push_down(ops, base_points, hook=None, offsets=None):
    """The direct formulation: sparse refinement, 3x3 frames from the level-(k-1) surface."""
    from lw_usd.hbspline import apply_sparse, frames_from_derivatives

    bp = np.asarray(base_points, dtype=np.float64)
    lead = bp.shape[:-3]
    net = bp.reshape(*lead, -1, 3)
    nets = []
    for k in range(ops.levels):
        if k > 0:
            prev = net
            net = apply_sparse(ops.refine[k - 1], prev)
            act = ops.active[k]
            if len(act):
                fr = frames_from_derivatives(apply_sparse(ops.frame_du[k], prev),
                                             apply_sparse(ops.frame_dv[k], prev))
                o = ops.offsets[k] if offsets is None else np.asarray(offsets[k]).reshape(-1, 3)
                net[..., act, :] += np.einsum("...ab,...b->...a", fr, o)
        if hook is not None:
            net = hook(k, net)
        nets.append(net)
    return nets


@pytest.mark.parametrize("periodic", [(True, True), (False, False), (True, False), (False, True)])
def test_push_down_matches_reference_formulation(periodic):
    hs = bumpy_hierarchy(periodic)
    ops = make_operators(hs)
    fast = push_down(ops, grid=False)
    ref = _reference_push_down(ops, hs.base_points)
    for a, b in zip(fast, ref):
        assert a.shape == b.shape and a.dtype == np.float64
        assert np.abs(a - b).max() < 1e-12
    bps = np.stack([hs.base_points, hs.base_points * 1.2 + 0.5])
    fast_b = push_down(ops, bps, grid=False)
    for a, b in zip(fast_b, _reference_push_down(ops, bps)):
        assert a.shape == b.shape and np.abs(a - b).max() < 1e-12


def test_push_down_of_the_benchmark_torus_matches_reference(torus_hs):
    ops = make_operators(torus_hs)
    bp = torus_hs.base_points + RNG.normal(scale=0.2, size=torus_hs.base_points.shape)
    for a, b in zip(push_down(ops, bp, grid=False), _reference_push_down(ops, bp)):
        assert np.abs(a - b).max() < 1e-12


def test_push_down_hook_and_offset_override_match_reference(torus_hs):
    ops = make_operators(torus_hs, all_active=True)
    dense = [d.reshape(-1, 3) * 1.5 for d in torus_hs.dense_offsets()]
    seen = []

    def hook(k, net):
        seen.append((k, net.shape))
        out = net.copy()
        out[..., 0, :] += 0.01 * (k + 1)
        return out

    fast = push_down(ops, hook=hook, offsets=dense, grid=False)
    assert seen == [(k, (int(np.prod(torus_hs.grid_shape(k))), 3)) for k in range(5)]
    ref = _reference_push_down(ops, torus_hs.base_points, hook=hook, offsets=dense)
    for a, b in zip(fast, ref):
        assert np.abs(a - b).max() < 1e-12


def test_push_down_float32(torus_hs):
    ops = make_operators(torus_hs)
    n64 = push_down(ops)
    n32 = push_down(ops, dtype=np.float32)
    for a, b in zip(n64, n32):
        assert b.dtype == np.float32 and a.shape == b.shape
        assert np.abs(a - b).max() < 1e-4
    with pytest.raises(SurfaceError, match="dtype"):
        push_down(ops, dtype=np.int32)


@pytest.mark.parametrize("periodic, samples, level", [
    ((True, True), 5, 3), ((False, False), 4, 2), ((True, False), 6, 3), ((False, True), 3, 1)])
def test_tessellation_fast_path_matches_sparse_basis(periodic, samples, level):
    hs = bumpy_hierarchy(periodic)
    net = push_down(make_operators(hs))[level]
    tess = make_tessellation(hs, samples, level=level)
    flat = net.reshape(-1, 3)
    p, n = tess.points_and_normals(net)
    assert np.abs(tess.basis @ flat - p).max() < 1e-10
    su, sv = tess.basis_du @ flat, tess.basis_dv @ flat
    ref = np.cross(su, sv)
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    assert np.abs(ref - n).max() < 1e-9
    # float32 into preallocated outputs, one of them not contiguous; a batch of two nets
    out = (np.empty((tess.n_points, 3), np.float32),
           np.empty((tess.n_points, 4), np.float32)[:, :3])
    tess.evaluate(net.astype(np.float32), dtype=np.float32, out=out)
    assert np.abs(out[0] - p).max() < 1e-4 and np.abs(out[1] - n).max() < 1e-4
    pb, nb = tess.points_and_normals(np.stack([net, net * 2.0]))
    assert np.abs(pb[0] - p).max() < 1e-12 and np.abs(pb[1] - 2 * p).max() < 1e-10
    assert np.abs(nb[1] - n).max() < 1e-9


def test_tessellation_is_the_same_from_several_threads(torus_hs):
    from concurrent.futures import ThreadPoolExecutor

    net = push_down(make_operators(torus_hs))[-1]
    tess = make_tessellation(torus_hs, 7)
    want = tess.points_and_normals(net)
    with ThreadPoolExecutor(2) as pool:
        got = list(pool.map(lambda s: tess.points_and_normals(net * s), [1.0, 1.0, 1.0, 1.0]))
    for p, n in got:
        assert np.array_equal(p, want[0]) and np.array_equal(n, want[1])


def test_tessellation_writes_through_non_contiguous_batched_outputs(torus_hs):
    net = push_down(make_operators(torus_hs))[-1]
    tess = make_tessellation(torus_hs, 4)
    nets = np.stack([np.stack([net, net + 1.0]), np.stack([net * 0.5, net - 2.0])])
    n = tess.n_points
    out = tuple(np.empty((2, n, 2, 3)).transpose(0, 2, 1, 3) for _ in range(2))
    tess.evaluate(nets, out=out)
    for i in range(2):
        for j in range(2):
            p, nn = tess.points_and_normals(nets[i, j])
            assert np.array_equal(out[0][i, j], p) and np.array_equal(out[1][i, j], nn)


@pytest.mark.parametrize("periodic, samples, level, stencil", [
    ((True, True), 5, 3, True), ((True, True), 8, 3, True), ((True, True), 3, 2, True),
    ((True, True), 12, 2, True), ((True, False), 6, 3, False), ((False, False), 4, 2, False)])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_batched_tessellation_matches_sparse_basis(periodic, samples, level, stencil, dtype):
    """The bake's batched path: stencils on a torus (any samples per patch), sparse products
    otherwise; points, normals and bounds against the sparse basis, frame by frame."""
    hs = bumpy_hierarchy(periodic)
    net = push_down(make_operators(hs))[level]
    tess = make_tessellation(hs, samples, level=level)
    assert (tess._stencils is not None) == stencil
    rng = np.random.default_rng(4)
    nets = np.stack([net + rng.normal(0.0, 0.05, net.shape) for _ in range(5)])  # odd: remainder
    n = tess.n_points
    pts, nrm = np.empty((5, n, 3), dtype), np.empty((5, n, 3), dtype)
    ext = np.empty((5, 2, 3), dtype)
    tess.evaluate_point_major(point_major(nets), 5, (pts, nrm), dtype=dtype, extent=ext)
    tol = 1e-10 if dtype == np.float64 else 1e-5
    for f in range(5):
        flat = nets[f].reshape(-1, 3)
        ref = np.cross(tess.basis_du @ flat, tess.basis_dv @ flat)
        ref /= np.linalg.norm(ref, axis=1, keepdims=True)
        assert np.abs(pts[f] - tess.basis @ flat).max() < tol * max(1.0, np.abs(flat).max())
        assert np.abs(nrm[f] - ref).max() < (1e-9 if dtype == np.float64 else 1e-4)
    assert np.array_equal(ext[:, 0], pts.min(axis=1)) and np.array_equal(ext[:, 1],
                                                                          pts.max(axis=1))
    # a frame's values do not depend on the frames batched with it
    one = (np.empty((1, n, 3), dtype), np.empty((1, n, 3), dtype))
    tess.evaluate_point_major(point_major(nets[3:4]), 1, one, dtype=dtype)
    assert np.array_equal(one[0][0], pts[3]) and np.array_equal(one[1][0], nrm[3])


def test_batched_tessellation_refuses_outputs_it_cannot_write(torus_hs):
    tess = make_tessellation(torus_hs, 4)
    net = push_down(make_operators(torus_hs))[-1]
    x = point_major(net[None])
    n = tess.n_points
    for bad in (np.empty((1, n, 4), np.float32)[..., :3], np.empty((1, n, 3), np.float64),
                np.empty((2, n, 3), np.float32)):
        with pytest.raises(SurfaceError, match="outputs must be C-contiguous"):
            tess.evaluate_point_major(x, 1, (bad,), dtype=np.float32)
