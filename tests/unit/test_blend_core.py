"""Blend-shape core (no pxr): shapes vs the exact bake, inbetweens, correctives, names, solve."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lw_usd.blend import (
    RigOptions,
    Shape,
    build_rig,
    deform,
    make_recipes,
    rig_points,
    segment_coefficients,
    solve_weights,
)
from lw_usd.blend.correct import corrective_profile, corrective_weights, fit_correctives
from lw_usd.blend.sets import alias_name
from lw_usd.blend.shapes import bake_shapes
from lw_usd.errors import UsageError
from lw_usd.face.evaluate import make_head_evaluator
from lw_usd.face.model import Bones, Head
from lw_usd.hbspline import make_hierarchy
from lw_usd.muscles.model import make_muscle


def _torus(nu=18, nv=4, major=10.0, minor=4.0):
    u = np.arange(nu) * (2 * np.pi / nu)
    v = np.arange(nv) * (2 * np.pi / nv)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    ring = major + minor * np.cos(vv)
    return np.stack([ring * np.cos(uu), minor * np.sin(vv), ring * np.sin(uu)], -1)


def make_blend_head(samples: int = 5) -> Head:
    """3 overlapping muscles, a jaw region and a neck blend on an 18x4 torus (3 levels)."""
    hs = make_hierarchy(_torus(), levels=3, periodic=(True, True),
                        offset_levels=[1, 2], offset_indices=[[3, 2], [20, 9]],
                        offset_values=[[0.1, 0.0, 0.5], [0.0, 0.0, 0.25]])
    muscles = (
        make_muscle("ZygomaticMajor_L", "fan", contraction="typeI", level=1,
                    attachment_level=0, attachment=(2.0, 1.0), insertion=(3.5, 1.25),
                    angle=35.0, width=0.3, length=1.4, skin_thickness=0.6),
        make_muscle("Risorius_L", "fan", contraction="typeI", level=1, attachment_level=0,
                    attachment=(4.5, 1.0), insertion=(3.2, 1.2), angle=30.0, width=0.3,
                    length=1.2, skin_thickness=0.4),
        make_muscle("OrbicularisOculiPalpebral_L", "sphincter", contraction="typeII", level=2,
                    attachment_level=0, attachment=(5.0, 2.0), insertion=(5.5, 2.0),
                    width=0.6, length=1.5, foci=((5.0, 2.0), (6.0, 2.25))),
    )
    jw = np.zeros((18, 4))
    jw[0:4, :] = 1.0
    jw[4, :] = 0.5
    nw = np.ones((18, 4))
    nw[:, 0] = 0.0
    nw[:, 1] = 0.5
    bones = Bones(jaw_weights=jw, neck_weights=nw, jaw_pivot=np.array([0.0, -2.0, -3.0]),
                  jaw_axis=np.array([1.0, 0.0, 0.0]), jaw_forward=0.25,
                  neck_pivot=np.array([0.0, -8.0, -2.0]),
                  eye_centers=np.array([[3.0, 4.0, 9.0], [-3.0, 4.0, 9.0]]))
    return Head(name="blend", surface=hs, muscles=muscles, landmarks={}, bones=bones,
                parts=(), samples_per_patch=samples)


def make_blend_anim(frames: int = 12, neck: float = 0.0) -> dict:
    f = np.arange(frames, dtype=np.float64)
    t = f / max(frames - 1, 1)
    return {"fps": 24.0, "frames": f,
            "muscles": {"ZygomaticMajor_L": t, "Risorius_L": 0.5 + 0.5 * np.sin(6 * t),
                        "OrbicularisOculiPalpebral_L": 1.0 - t},
            "jaw": 20.0 * t * (1 - t) * 4, "neck": neck * np.stack([t, -t, 0.5 * t], -1),
            "gaze": np.stack([5.0 * t, -2.0 * t], -1)}


@pytest.fixture(scope="module")
def head():
    return make_blend_head()


@pytest.fixture(scope="module")
def ev(head):
    return make_head_evaluator(head)


def _exact(ev, acts, jaw):
    f = len(jaw)
    return ev.evaluate(acts, jaw, np.zeros((f, 3)), np.zeros((f, 2)))


def test_zero_weights_give_neutral(head, ev):
    rig, _ = build_rig(head, make_blend_anim(), options=RigOptions(), evaluator=ev)
    p = deform(rig.neutral, rig.shapes, np.zeros((1, len(rig.shapes))))
    assert np.array_equal(p[0].astype(np.float32), rig.neutral)
    z = _exact(ev, np.zeros((1, 3)), np.zeros(1)).points[0]
    assert np.abs(rig.neutral - z).max() == 0.0


def test_single_muscle_shapes_equal_exact_bake(head, ev):
    recipes = make_recipes("muscles", ev.muscle_names)
    shapes = bake_shapes(ev, recipes, tolerance=0.01)
    neutral = _exact(ev, np.zeros((1, 3)), np.zeros(1)).points[0]
    for j, s in enumerate(shapes[:3]):
        w = np.zeros((1, len(shapes)))
        w[0, j] = 1.0
        a = np.zeros((1, 3))
        a[0, j] = 1.0
        exact = _exact(ev, a, np.zeros(1)).points[0]
        assert np.abs(deform(neutral, shapes, w)[0] - exact).max() < 2e-4
        for wk, off in zip(s.weights, s.offsets[:-1]):   # and at every inbetween
            ex = _exact(ev, a * wk, np.zeros(1)).points[0]
            got = neutral.astype(np.float64)
            got[s.point_indices] += off
            assert np.abs(got - ex).max() < 2e-4
    jaw = shapes[-1]
    assert jaw.name == "jawOpen" and jaw.n_inbetweens >= 1    # a rotation is not linear


def test_inbetween_weights_valid_and_tolerance_met(head, ev):
    tol = 0.01
    shapes = bake_shapes(ev, make_recipes("muscles", ev.muscle_names), tolerance=tol,
                         max_inbetweens=15)
    neutral = _exact(ev, np.zeros((1, 3)), np.zeros(1)).points[0]
    a_rec = np.eye(3)
    for j, s in enumerate(shapes):
        assert np.all((s.weights > 0) & (s.weights < 1))
        assert np.all(np.diff(s.weights) > 0)
        t = np.linspace(0, 1, 17)
        acts = np.zeros((17, 3)) if j == 3 else a_rec[j] * t[:, None]
        jaw = t * 30.0 if j == 3 else np.zeros(17)
        ex = _exact(ev, acts, jaw).points
        w = np.zeros((17, len(shapes)))
        w[:, j] = t
        err = np.linalg.norm(deform(neutral, shapes, w) - ex, axis=-1).max()
        assert err < 2.5 * tol   # dyadic bisection checks midpoints only
    fixed = bake_shapes(ev, make_recipes("muscles", ev.muscle_names), inbetweens=3)
    assert all(np.allclose(s.weights, [0.25, 0.5, 0.75]) for s in fixed)


def test_segment_coefficients_follow_usdskel():
    c = segment_coefficients(np.array([0.25]), np.array([0.0, 0.125, 0.25, 0.625, 1.0, -0.25,
                                                          1.5]))
    assert np.allclose(c, [[0, 0], [0.5, 0], [1, 0], [0.5, 0.5], [0, 1], [-1, 0],
                           [-2 / 3, 5 / 3]])


def test_animation_reconstruction_within_tolerance(head, ev):
    anim = make_blend_anim()
    rig, rep = build_rig(head, anim, options=RigOptions(tolerance=0.05), evaluator=ev)
    acts = ev.activation_matrix(anim["muscles"], 12)
    exact = ev.evaluate(acts, anim["jaw"], anim["neck"], anim["gaze"]).points
    err = np.linalg.norm(rig_points(rig) - exact, axis=-1).max()
    assert err <= 0.05 + 1e-6
    assert abs(err - rep["max_error_cm"]) < 1e-4
    assert rep["without_correctives"]["max_cm"] > rep["with_correctives"]["max_cm"]
    assert rep["correctives"] >= 1
    corr = [s for s in rig.shapes if s.drivers]
    names = rig.shape_names
    for s in corr:     # driven by the product of two (or, with the jaw, three) shapes' weights
        assert 2 <= len(s.drivers) <= 3
        prod = np.prod([rig.weights[:, names.index(d)] for d in s.drivers], axis=0)
        assert np.allclose(rig.weights[:, names.index(s.name)], prod, atol=1e-6)
    big = max(float(np.abs(s.offsets).max()) for s in corr)
    assert big < 20 * rep["without_correctives"]["max_cm"]     # well-conditioned offsets
    off, _ = build_rig(head, anim, options=RigOptions(correctives="off"), evaluator=ev)
    assert not any(s.drivers for s in off.shapes)


def test_neck_motion_is_skinned(head, ev):
    anim = make_blend_anim(neck=3.0)
    rig, rep = build_rig(head, anim, options=RigOptions(), evaluator=ev)
    assert 0.0 <= rig.neck_weights.min() and rig.neck_weights.max() <= 1.0
    acts = ev.activation_matrix(anim["muscles"], 12)
    exact = ev.evaluate(acts, anim["jaw"], anim["neck"], anim["gaze"]).points
    err = np.linalg.norm(rig_points(rig) - exact, axis=-1).max()
    assert abs(err - rep["max_error_cm"]) < 1e-4 and err < 0.2
    necks = [n for n in rig.shape_names if n.startswith("neck")]
    assert set(necks) == {"neckPitchPos", "neckYawNeg", "neckRollPos"}
    k = rig.shape_names.index("neckYawNeg")
    assert np.allclose(rig.weights[:, k], np.clip(-anim["neck"][:, 1] / 3.0, 0, 1), atol=1e-6)


def test_arkit_names_exact_and_aliases():
    from lw_usd.anim.arkit import ARKIT_NAMES
    from lw_usd.anim.channels import MUSCLE_NAMES

    rec = make_recipes("arkit", MUSCLE_NAMES)
    assert tuple(r.name for r in rec) == ARKIT_NAMES and len(rec) == 52
    assert {r.name for r in rec if r.null} >= {"eyeLookUpLeft", "tongueOut", "jawLeft"}
    jaw = next(r for r in rec if r.name == "jawOpen")
    assert jaw.jaw == 30.0 and not jaw.null
    blink = next(r for r in rec if r.name == "eyeBlinkLeft")
    assert blink.activations == {"OrbicularisOculiPalpebral_L": 1.0}
    suffix = [r.name for r in make_recipes("arkit", MUSCLE_NAMES, style="suffix")]
    assert "eyeBlink_L" in suffix and "mouthUpperUp_R" in suffix and "jawOpen" in suffix
    pascal = [r.name for r in make_recipes("arkit", MUSCLE_NAMES, style="pascal")]
    assert "EyeBlinkLeft" in pascal and "JawOpen" in pascal
    assert alias_name("browInnerUp", "suffix") == "browInnerUp"


def test_facs_and_viseme_sets():
    from lw_usd.anim.channels import MUSCLE_NAMES, VISEMES

    facs = make_recipes("facs", MUSCLE_NAMES)
    au12 = next(r for r in facs if r.name == "AU12")
    assert au12.activations == {"ZygomaticMajor_L": 1.0, "ZygomaticMajor_R": 1.0}
    assert next(r for r in facs if r.name == "AU26").jaw == 12.0
    vis = make_recipes("visemes", MUSCLE_NAMES)
    assert [r.name for r in vis] == [f"viseme_{v}" for v in VISEMES]
    assert vis[0].null and not vis[1].null           # sil is the neutral
    with pytest.raises(UsageError, match="--set"):
        make_recipes("blender", MUSCLE_NAMES)
    with pytest.raises(UsageError, match="--names"):
        make_recipes("arkit", MUSCLE_NAMES, style="camel")


def _random_shapes(rng, n=200, s=4):
    shapes = []
    for j in range(s):
        idx = np.sort(rng.choice(n, 60, replace=False)).astype(np.int32)
        ws = np.array([0.5]) if j % 2 else np.zeros(0)
        base = rng.normal(size=(60, 3))
        offs = np.stack([0.7 * base, base]) if j % 2 else base[None]
        shapes.append(Shape(f"s{j}", idx, ws, offs.astype(np.float32),
                            np.zeros_like(offs, np.float32)))
    return shapes


def test_solve_recovers_known_weights():
    rng = np.random.default_rng(3)
    neutral = rng.normal(size=(200, 3))
    shapes = _random_shapes(rng)
    w = rng.uniform(0, 1, (9, 4))
    w[0] = 0
    w[1, 2] = 1.0
    pts = deform(neutral, shapes, w)
    got = solve_weights(neutral, shapes, pts)
    assert np.abs(got - w).max() < 1e-6
    noisy = pts + rng.normal(scale=1e-3, size=pts.shape)
    assert np.abs(solve_weights(neutral, shapes, noisy, smoothing=1e-3) - w).max() < 0.02
    over = deform(neutral, shapes, np.clip(w * 1.5, 0, 1.5))
    assert solve_weights(neutral, shapes, over).max() <= 1.0


def test_bad_options_raise(head, ev):
    with pytest.raises(UsageError, match="--tolerance"):
        build_rig(head, None, options=RigOptions(tolerance=0), evaluator=ev)
    with pytest.raises(UsageError, match="--correctives"):
        build_rig(head, None, options=RigOptions(correctives="on"), evaluator=ev)
    with pytest.raises(UsageError, match="--corrective-inbetweens: expected auto or 0"):
        build_rig(head, None, options=RigOptions(corrective_inbetweens=2), evaluator=ev)
    for bad in (0, -3, 2.5, True):
        with pytest.raises(UsageError, match="--fit-frames: expected an integer >= 1"):
            build_rig(head, None, options=RigOptions(fit_frames=bad), evaluator=ev)


def test_corrective_profile_nodes_and_hold():
    nodes, hold = corrective_profile(0.3)
    assert hold and np.allclose(nodes, [0.0333, 0.1333, 0.3])        # sqrt steps, rounded
    nodes, hold = corrective_profile(0.97)                       # the peak is about 1 anyway
    assert not hold and np.allclose(nodes, [0.1078, 0.4311])
    nodes, hold = corrective_profile(0.3, ())
    assert not hold and len(nodes) == 0                          # linear
    assert all(np.all((n > 0) & (n < 1)) and np.all(np.diff(n) > 0)
               for n, _ in map(corrective_profile, np.linspace(0.01, 1.0, 50)))


def _degree_one_case(nf: int = 40):
    """Two drivers rising and falling together (an expression at varying intensity, their
    ratio drifting) and a miss ``min(w_a, 1.2 w_b) * c`` like the interaction rule's."""
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 1.0, nf)
    s = np.sin(np.pi * t) ** 2
    w = np.stack([0.6 * s, 0.5 * s * (0.8 + 0.2 * t), 0.3 * t], 1)
    c = rng.normal(scale=0.1, size=(30, 3))
    miss = np.minimum(w[:, 0], 1.2 * w[:, 1])[:, None, None] * c[None]
    return w, miss, c


def test_correctives_follow_a_degree_one_miss():
    w, miss, c = _degree_one_case()
    names = ["a", "b", "c"]
    fit = fit_correctives(miss, np.arange(30), w, names, tolerance=0.02, budget=1)
    assert len(fit.shapes) == 1
    s = fit.shapes[0]
    assert s.drivers == ("a", "b") and s.name == "a_x_b"
    peak = float((w[:, 0] * w[:, 1]).max())
    assert np.allclose(s.weights, corrective_profile(peak)[0])
    assert np.array_equal(s.offsets[-1], s.offsets[-2])          # holds from the peak to 1
    assert fit.frame_max.max() <= 0.02 < np.linalg.norm(miss, axis=-1).max() / 5
    # the rig plays it: UsdSkel's piecewise-linear rule on the product of the weights
    rig_w = np.concatenate([np.zeros((len(w), 3)),
                            corrective_weights(w, fit.pairs)], 1)
    shapes = [Shape(n, np.zeros(1, np.int32), np.zeros(0), np.zeros((1, 1, 3), np.float32),
                    np.zeros((1, 1, 3), np.float32), null=True) for n in names]
    got = deform(np.zeros((30, 3)), [*shapes, s], rig_w)
    assert np.abs(got - miss).max() <= 0.02
    # a corrective linear in the product cannot follow it
    lin = fit_correctives(miss, np.arange(30), w, names, tolerance=0.02, budget=1, profile=())
    assert lin.shapes[0].n_inbetweens == 0 and lin.frame_max.max() > 2 * fit.frame_max.max()


def test_corrective_candidates_need_overlapping_shapes():
    w, miss, _ = _degree_one_case()
    overlap = np.array([[1, 0, 1], [0, 1, 1], [1, 1, 1]], bool)      # a and b never meet
    fit = fit_correctives(miss, np.arange(30), w, ["a", "b", "c"], tolerance=0.02, budget=2,
                          overlap=overlap)
    assert fit.shapes and all(set(s.drivers) != {"a", "b"} for s in fit.shapes)


def test_rig_without_animation(head, ev):
    rig, rep = build_rig(dataclasses.replace(head), None, options=RigOptions(), evaluator=ev)
    assert rep["frames"] == 1 and rep["correctives"] == 0
    assert rig.weights.shape == (1, 4) and not rig.weights.any()


def test_skinning_inverse_and_quaternions(head):
    from lw_usd.blend.skel import (
        joint_local_transforms,
        matrices_to_quaternions,
        skin_points,
        skinning_transforms,
        unpose_points,
    )
    from lw_usd.muscles.pose import euler_matrices

    rng = np.random.default_rng(1)
    pts = rng.normal(scale=5.0, size=(1, 50, 3))
    nw = rng.uniform(0, 1, 50)
    nw[:5] = 1.0
    nw[5:10] = 0.0
    pose = joint_local_transforms(head.bones, np.array([8.0]), np.array([[5.0, -7.0, 3.0]]),
                                  np.array([[4.0, 2.0]]))
    xf = skinning_transforms(head.bones, pose)
    posed = skin_points(pts, nw, xf)
    assert np.abs(unpose_points(posed, nw, xf) - pts).max() < 1e-9
    r = euler_matrices(np.array([[10.0, 20.0, -30.0], [0.0, 179.0, 0.0]]))
    q = matrices_to_quaternions(r)
    w, x, y, z = q.T
    back = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)
    assert np.abs(back - r).max() < 1e-12
