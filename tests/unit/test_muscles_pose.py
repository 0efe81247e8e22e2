"""Bones: jaw, neck and eye posing, and muscles that follow the posed bone levels."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_fixtures import torus_base

from lw_usd.errors import MuscleError
from lw_usd.hbspline import evaluate_net, make_hierarchy, make_tessellation
from lw_usd.muscles import (
    Bones,
    head_transform,
    jaw_transform,
    make_muscle,
    make_muscle_rig,
    part_transforms,
    pose_base_points,
    pose_eyes,
)


def bones_for(base: np.ndarray, jaw_w=None, neck_w=None) -> Bones:
    shape = base.shape[:2]
    return Bones(jaw_weights=np.zeros(shape) if jaw_w is None else jaw_w,
                 neck_weights=np.ones(shape) if neck_w is None else neck_w,
                 jaw_pivot=np.array([0.0, 2.0, -3.0]), jaw_axis=np.array([1.0, 0.0, 0.0]),
                 jaw_forward=0.5, neck_pivot=np.array([0.0, -8.0, -1.0]),
                 eye_centers=np.array([[3.0, 4.0, 6.0], [-3.0, 4.0, 6.0]]))


def apply(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ t[:3, :3].T + t[:3, 3]


def test_zero_pose_is_identity_and_batched():
    base = torus_base()
    b = bones_for(base, jaw_w=np.full(base.shape[:2], 0.5))
    np.testing.assert_allclose(pose_base_points(b, base, 0.0, (0, 0, 0)), base, atol=1e-12)
    out = pose_base_points(b, base, np.array([0.0, 10.0, 20.0]), np.zeros((3, 3)))
    assert out.shape == (3, *base.shape)
    np.testing.assert_allclose(out[0], base, atol=1e-12)
    single = pose_base_points(b, base, 20.0, (0, 0, 0))
    np.testing.assert_allclose(out[2], single, atol=1e-12)


def test_jaw_rotates_by_weight_times_angle_and_slides_forward():
    base = torus_base()
    w = np.zeros(base.shape[:2])
    w[:9] = 1.0
    w[9:12] = 0.5
    b = bones_for(base, jaw_w=w, neck_w=np.zeros_like(w))
    posed = pose_base_points(b, base, 30.0)
    np.testing.assert_allclose(posed[12:], base[12:], atol=1e-12)      # weight 0: unmoved
    t = jaw_transform(b, 30.0)
    np.testing.assert_allclose(posed[:9], apply(t, base[:9]), atol=1e-12)
    np.testing.assert_allclose(posed[9:12], apply(jaw_transform(b, 15.0), base[9:12]),
                               atol=1e-12)
    # the hinge rotation plus the forward slide of jaw_forward at 30 degrees
    rot = t[:3, :3]
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(np.degrees(np.arccos(rot[1, 1])), 30.0)
    shift = t[:3, 3] - (b.jaw_pivot - rot @ b.jaw_pivot)
    np.testing.assert_allclose(shift, [0.0, 0.0, 0.5], atol=1e-12)
    # positive rotation about +X takes the chin (front, -Y of the pivot) down and back
    chin = np.array([0.0, -3.0, 5.0])
    assert apply(jaw_transform(b, 20.0), chin)[1] < chin[1]


def test_neck_rotates_about_the_pivot_by_weight():
    base = torus_base()
    wn = np.linspace(0, 1, base.shape[0])[:, None] * np.ones(base.shape[:2])
    b = bones_for(base, neck_w=wn)
    neck = np.array([10.0, 25.0, -5.0])
    posed = pose_base_points(b, base, 0.0, neck)
    h = head_transform(b, neck)
    np.testing.assert_allclose(posed[-1], apply(h, base[-1]), atol=1e-12)
    np.testing.assert_allclose(posed[0], base[0], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(posed - b.neck_pivot, axis=-1),
                               np.linalg.norm(base - b.neck_pivot, axis=-1), atol=1e-12)
    # yaw turns the face (+Z) towards the character's left (+X)
    assert apply(head_transform(b, (0.0, 30.0, 0.0)), b.neck_pivot + [0, 0, 1])[0] > b.neck_pivot[0]


def test_jaw_then_head():
    base = torus_base()
    b = bones_for(base, jaw_w=np.ones(base.shape[:2]))
    posed = pose_base_points(b, base, 12.0, (5.0, -10.0, 3.0))
    t = jaw_transform(b, 12.0, neck_deg=(5.0, -10.0, 3.0))
    np.testing.assert_allclose(posed, apply(t, base), atol=1e-12)


def test_eyes_rotate_about_their_centres_then_follow_the_head():
    base = torus_base()
    b = bones_for(base)
    t = pose_eyes(b, (0.0, 0.0), (0.0, 0.0, 0.0))
    np.testing.assert_allclose(t, np.broadcast_to(np.eye(4), (2, 4, 4)), atol=1e-12)
    t = pose_eyes(b, (20.0, 0.0))
    for e in range(2):
        np.testing.assert_allclose(apply(t[e], b.eye_centers[e]), b.eye_centers[e], atol=1e-12)
        front = apply(t[e], b.eye_centers[e] + [0, 0, 1]) - b.eye_centers[e]
        assert front[0] > 0.3                                         # looks to the left (+X)
    tb = pose_eyes(b, np.array([[0.0, 10.0], [5.0, 0.0]]), np.array([[0, 0, 0], [0, 30, 0]]))
    assert tb.shape == (2, 2, 4, 4)
    h = head_transform(b, (0, 30, 0))
    np.testing.assert_allclose(apply(tb[1, 0], b.eye_centers[0]), apply(h, b.eye_centers[0]),
                               atol=1e-12)
    assert apply(tb[0, 1], b.eye_centers[1] + [0, 0, 1])[1] < b.eye_centers[1][1]  # pitch down


def test_part_transforms_are_the_three_transforms_with_one_head_turn():
    """The batch's skull, jaw and eye transforms (the bake's path) carry the bits of
    head_transform, jaw_transform (with the neck) and pose_eyes; one frame of any input
    stands for every frame; frame counts that disagree are an error."""
    b = bones_for(torus_base())
    rng = np.random.default_rng(7)
    jaw = rng.uniform(-5.0, 25.0, 6)
    neck = rng.uniform(-20.0, 20.0, (6, 3))
    gaze = rng.uniform(-30.0, 30.0, (6, 2))
    skull, lower, eyes = part_transforms(b, jaw, neck, gaze)
    assert skull.shape == lower.shape == (6, 4, 4) and eyes.shape == (6, 2, 4, 4)
    assert np.array_equal(skull, head_transform(b, neck))
    assert np.array_equal(lower, jaw_transform(b, jaw, neck))
    assert np.array_equal(eyes, pose_eyes(b, gaze, neck))
    skull1, lower1, eyes1 = part_transforms(b, jaw, neck[:1], gaze[:1])
    assert np.array_equal(skull1, np.broadcast_to(head_transform(b, neck[0]), (6, 4, 4)))
    assert np.array_equal(lower1, jaw_transform(b, jaw, neck[:1]))
    assert np.array_equal(eyes1, np.broadcast_to(pose_eyes(b, gaze[0], neck[0]), (6, 2, 4, 4)))
    with pytest.raises(MuscleError, match="disagree in frames: 6, 2 and 6"):
        part_transforms(b, jaw, neck[:2], gaze)


def test_bad_pose_input():
    base = torus_base()
    b = bones_for(base)
    with pytest.raises(MuscleError, match='"neck"'):
        pose_base_points(b, base, 0.0, (1.0, 2.0))
    with pytest.raises(MuscleError, match='"jaw" must be finite'):
        pose_base_points(b, base, np.nan)
    with pytest.raises(MuscleError, match="disagree"):
        pose_base_points(b, base, np.zeros(3), np.zeros((2, 3)))


def _jaw_rig(contraction: str = "typeIII"):
    base = torus_base()
    hs = make_hierarchy(base, levels=4)
    w = np.zeros(base.shape[:2])
    w[2:7] = 1.0                                  # the "jaw": level-0 CVs with u in 2..6
    b = bones_for(base, jaw_w=w, neck_w=np.ones_like(w))
    b = Bones(jaw_weights=w, neck_weights=np.ones_like(w), jaw_pivot=np.zeros(3),
              jaw_axis=np.array([0.0, 0.0, 1.0]), jaw_forward=0.0,
              neck_pivot=b.neck_pivot, eye_centers=b.eye_centers)
    m = make_muscle("Jaw_L", "fan", contraction=contraction, level=2, attachment_level=0,
                    attachment=(4.0, 0.0), insertion=(8.0, 0.3), angle=60.0, length=1.3)
    return hs, b, make_muscle_rig(hs, [m], b)


def test_a_muscle_attached_to_the_jaw_follows_it():
    hs, b, rig = _jaw_rig()
    ins = np.array([[8.0, 0.3]])
    att = np.array([[4.0, 0.0]])
    for jaw in (0.0, 25.0):
        rest, moved = (rig.evaluate(np.array([a]), jaw=jaw, all_levels=True) for a in (0, 1))
        p_ins = evaluate_net(rest[2], ins, level=2)[0]
        p_att = evaluate_net(rest[0], att, level=0)[0]
        pull = evaluate_net(moved[2], ins, level=2)[0] - p_ins
        to_att = p_att - p_ins
        n = np.cross(evaluate_net(rest[2], ins, level=2, deriv=(1, 0))[0],
                     evaluate_net(rest[2], ins, level=2, deriv=(0, 1))[0])
        n /= np.linalg.norm(n)
        tangent = to_att - (to_att @ n) * n
        cos = pull @ tangent / np.linalg.norm(pull) / np.linalg.norm(tangent)
        assert cos > 0.99, (jaw, cos)
        if jaw == 0.0:
            neutral_att = p_att
        else:
            assert np.linalg.norm(p_att - neutral_att) > 1.0          # the jaw moved it
    # the muscle keeps working with the head turned: the pull turns with the head
    nets = [rig.evaluate(np.array([a]), neck=(0.0, 40.0, 0.0)) for a in (0.0, 1.0)]
    nets0 = [rig.evaluate(np.array([a])) for a in (0.0, 1.0)]
    h = head_transform(b, (0.0, 40.0, 0.0))[:3, :3]
    np.testing.assert_allclose(nets[1] - nets[0], (nets0[1] - nets0[0]) @ h.T, atol=1e-9)


def test_points_and_normals_batch():
    hs, b, rig = _jaw_rig("typeI")
    tess = make_tessellation(hs, 3)
    p, n = rig.points_and_normals(np.array([[0.0], [1.0]]), np.array([0.0, 10.0]),
                                  tessellation=tess)
    assert p.shape == (2, tess.n_points, 3) and n.shape == p.shape
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-9)
    pts = rig.points(np.array([1.0]), 10.0, tessellation=tess)
    np.testing.assert_allclose(pts, p[1], atol=1e-12)
    eyes = rig.eye_transforms((10.0, 0.0), (0.0, 5.0, 0.0))
    assert eyes.shape == (1, 2, 4, 4)


def _offset_torus(levels, values):
    """A 4-level torus with four offsets at the given levels, and a jaw weight map (rows 2-6)."""
    base = torus_base()
    ij = np.array([[3, 1], [10, 4], [17, 2], [30, 9]])
    hs = make_hierarchy(base, levels=4, offset_levels=np.array(levels), offset_indices=ij,
                        offset_values=np.array(values, dtype=np.float64))
    w = np.zeros(base.shape[:2])
    w[2:7] = 1.0
    return base, hs, w


def test_push_down_hook_matches_the_rig():
    from lw_usd.hbspline import push_down

    base, hs, w = _offset_torus([1, 2, 2, 3], [[0.1, 0.0, 0.3], [0.0, 0.1, -0.2],
                                               [0.05, 0.05, 0.1], [0.0, 0.0, 0.1]])
    b = bones_for(base, jaw_w=w)
    ms = [make_muscle("F", "fan", contraction="typeI", level=2, attachment_level=0,
                      attachment=(4.0, 0.0), insertion=(8.0, 0.3), angle=60.0),
          make_muscle("S", "sphincter", contraction="typeII", level=3, attachment_level=1,
                      foci=((8.0, 2.0), (9.0, 2.2)), length=1.5),
          make_muscle("P", "floating", contraction="typeIII", level=1, attachment_level=1,
                      attachment=(12.0, 0.5), insertion=(14.0, 0.9))]
    rig = make_muscle_rig(hs, ms, b)
    act = np.array([[0.9, 0.5, 1.0], [0.2, 1.0, 0.4]])
    jaw, neck = np.array([5.0, 20.0]), np.array([[0, 10, 0], [5, 0, -3]])
    ref = push_down(rig.operators, rig.pose(jaw, neck), hook=rig.muscle_hook(act, jaw, neck))
    got = rig.evaluate(act, jaw, neck, all_levels=True)
    for k in range(hs.levels):
        np.testing.assert_allclose(got[k], ref[k], atol=1e-10)
    assert np.abs(got[-1] - rig.evaluate(np.zeros(3), jaw, neck)).max() > 0.1


def test_activation_mapping_weights_and_threads():
    from concurrent.futures import ThreadPoolExecutor

    hs, b, rig = _jaw_rig("typeI")
    a = rig.activation_matrix({"Jaw_L": [0.0, 0.5, 1.0]})
    assert a.shape == (3, 1)
    np.testing.assert_allclose(rig.evaluate({"Jaw_L": [0.0, 0.5, 1.0]}), rig.evaluate(a))
    w = rig.weights[2]
    assert w.shape == (1, int(np.prod(hs.grid_shape(2)))) and w.nnz > 20
    assert rig.weights[1].nnz == 0 and w.max() <= 1.0
    with pytest.raises(MuscleError, match='"gaze"'):
        rig.evaluate(np.zeros(1), gaze=(1.0, 2.0, 3.0))
    with pytest.raises(MuscleError, match="unknown muscle 'Nope'"):
        rig.influence("Nope")
    acts = [np.array([[x]]) for x in np.linspace(0, 1, 6)]
    serial = [rig.evaluate(x, np.array([10.0])) for x in acts]
    with ThreadPoolExecutor(3) as pool:
        threaded = list(pool.map(lambda x: rig.evaluate(x, np.array([10.0])), acts))
    for s, t in zip(serial, threaded):
        np.testing.assert_array_equal(s, t)


def test_evaluate_into_a_preallocated_net():
    hs, b, rig = _jaw_rig("typeI")
    shape = hs.grid_shape(hs.levels - 1)
    ref = rig.evaluate(np.array([[0.5], [1.0]]), np.array([0.0, 10.0]))
    out = np.empty((2, *shape, 3))
    got = rig.evaluate(np.array([[0.5], [1.0]]), np.array([0.0, 10.0]), out=out)
    assert got is out
    np.testing.assert_array_equal(out, ref)
    one = np.empty((*shape, 3))
    assert rig.evaluate(np.array([1.0]), 10.0, out=one) is one
    np.testing.assert_array_equal(one, ref[1])
    with pytest.raises(MuscleError, match="out must be"):
        rig.evaluate(np.array([1.0]), out=np.empty((3, 3, 3)))


def test_bone_levels_are_posed_rigidly_with_refined_weights():
    from lw_usd.hbspline import make_operators, push_down
    from lw_usd.muscles.pose import BONE_LEVEL, bone_corrections, bone_hook, pose_levels

    base, hs, w = _offset_torus([1, 1, 2, 3], [[0.4, 0.0, 0.9], [0.0, 0.3, -0.6],
                                               [0.05, 0.05, 0.1], [0.0, 0.0, 0.1]])
    w[7] = 0.5
    b = bones_for(base, jaw_w=w, neck_w=np.full(base.shape[:2], 0.7))
    ops = make_operators(hs)
    jaw, neck = np.array([0.0, 25.0]), np.array([[0.0, 0.0, 0.0], [5.0, -10.0, 3.0]])
    nets = push_down(ops, pose_base_points(b, base, jaw, neck), grid=False,
                     hook=bone_hook(b, ops, jaw, neck))
    # the bone levels start from the batched path's neutral nets (the same bits on any CPU)
    neutral = push_down(ops, grid=False, single_fast=False)
    wj, wn = w.reshape(-1), np.full(w.size, 0.7)
    posed = pose_levels(b, ops, jaw, neck)
    assert len(posed) == BONE_LEVEL + 1
    np.testing.assert_allclose(posed[0].reshape(2, *base.shape),
                               pose_base_points(b, base, jaw, neck), atol=1e-12)
    for k in range(1, BONE_LEVEL + 1):
        wj, wn = ops.refine[k - 1] @ wj, ops.refine[k - 1] @ wn
        want = pose_base_points(Bones(wj.reshape(-1, 1), wn.reshape(-1, 1), b.jaw_pivot,
                                      b.jaw_axis, b.jaw_forward, b.neck_pivot, b.eye_centers),
                                neutral[k].reshape(-1, 1, 3), jaw, neck)
        np.testing.assert_allclose(nets[k], want.reshape(2, -1, 3), atol=1e-10)
        np.testing.assert_allclose(posed[k], want.reshape(2, -1, 3), atol=1e-12)
        np.testing.assert_array_equal(posed[k][0], neutral[k])       # unposed frame: neutral
    corr = bone_corrections(b, ops, jaw, neck)
    assert not np.any(corr[1][0]) and np.abs(corr[1][1]).max() > 0.01   # unposed frame: zeros
    # one pose for a batch of frames (e.g. several activations under one jaw): every frame
    one = pose_base_points(b, base, 25.0, neck[1])
    both = push_down(ops, np.stack([one, one]), grid=False,
                     hook=bone_hook(b, ops, 25.0, neck[1]))
    for k in range(hs.levels):
        np.testing.assert_array_equal(both[k][0], both[k][1])
        np.testing.assert_allclose(both[k][1], nets[k][1], atol=1e-12)
    # the rig pushes down the same way (no muscles active)
    rig = make_muscle_rig(hs, [make_muscle("F", "fan", contraction="typeI", level=2,
                                           attachment_level=0, attachment=(4.0, 0.0),
                                           insertion=(8.0, 0.3), angle=60.0)], b)
    got = rig.evaluate(np.zeros(1), jaw, neck, all_levels=True)
    for k in range(hs.levels):
        np.testing.assert_allclose(got[k].reshape(2, -1, 3), nets[k], atol=1e-10)
