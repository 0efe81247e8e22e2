"""The default Langwidere head and its variants: geometry, parts, bones, landmarks (no pxr)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from lw_usd.errors import FaceError
from lw_usd.face import build, shape
from lw_usd.face.bones import pose_base_points, pose_parts, posed_nets
from lw_usd.face.landmarks import LANDMARK_NAMES, landmark_points
from lw_usd.face.variants import VARIANTS, make_variant, variant_edits
from lw_usd.hbspline import evaluate_net, make_operators, push_down
from lw_usd.muscles.pose import BONE_LEVEL, bone_corrections

SPP = 12  # tessellation density of the geometric checks (vertices per patch and direction)


@pytest.fixture(scope="module")
def head():
    return build.build_default_head()


@pytest.fixture(scope="module")
def variants(head):
    return {name: make_variant(head, name) for name in VARIANTS}


# --- helpers ---------------------------------------------------------------------------
def grid_uv(per_patch: int) -> np.ndarray:
    uu, vv = np.meshgrid(np.arange(18 * per_patch) / per_patch,
                         np.arange(4 * per_patch) / per_patch, indexing="ij")
    return np.stack([uu.ravel(), vv.ravel()], -1)


def skin(hs, base_points=None, per_patch: int = SPP, net=None):
    """Points and unit normals of the finest surface (or of the finest ``net``) on a regular
    parameter grid."""
    uv = grid_uv(per_patch)
    net = push_down(make_operators(hs), base_points)[-1] if net is None else net
    p = evaluate_net(net, uv, level=hs.levels - 1)
    n = np.cross(evaluate_net(net, uv, level=hs.levels - 1, deriv=(1, 0)),
                 evaluate_net(net, uv, level=hs.levels - 1, deriv=(0, 1)))
    return uv, p, n / np.linalg.norm(n, axis=1, keepdims=True)


def grid_triangles(nu: int, nv: int):
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = i * nv + j
    b = ((i + 1) % nu) * nv + j
    c = ((i + 1) % nu) * nv + (j + 1) % nv
    d = i * nv + (j + 1) % nv
    tris = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                           np.stack([a, c, d], -1).reshape(-1, 3)])
    cell = np.stack([i, j], -1).reshape(-1, 2)
    return tris, np.concatenate([cell, cell])


def segment_hits_triangle(p0, p1, a, b, c):
    """Vectorized Moeller-Trumbore: does segment p0-p1 cross triangle abc (interiors)?"""
    d = p1 - p0
    e1, e2 = b - a, c - a
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > 1e-14
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = p0 - a
    u = np.einsum("ij,ij->i", s, h) * inv
    q = np.cross(s, e1)
    v = np.einsum("ij,ij->i", d, q) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    eps = 1e-9
    return ok & (u > eps) & (v > eps) & (u + v < 1 - eps) & (t > eps) & (t < 1 - eps)


def self_intersections(points: np.ndarray, per_patch: int = SPP, ring: int = 2) -> int:
    """Number of intersecting triangle pairs that are not grid neighbours (within ``ring``)."""
    nu, nv = 18 * per_patch, 4 * per_patch
    tris, cell = grid_triangles(nu, nv)
    t = points[tris]
    cen = t.mean(1)
    rad = np.linalg.norm(t - cen[:, None], axis=2).max(1)
    lists = cKDTree(cen).query_ball_point(cen, 2.0 * rad)
    counts = np.fromiter((len(x) for x in lists), int, len(lists))
    i = np.repeat(np.arange(len(cen)), counts)
    j = np.concatenate(lists).astype(int)
    pairs = np.unique(np.sort(np.stack([i, j], 1)[i != j], axis=1), axis=0)
    i, j = pairs[:, 0], pairs[:, 1]
    keep = np.linalg.norm(cen[i] - cen[j], axis=1) < rad[i] + rad[j]
    i, j = i[keep], j[keep]
    du = np.abs(cell[i, 0] - cell[j, 0])
    dv = np.abs(cell[i, 1] - cell[j, 1])
    far = (np.minimum(du, nu - du) > ring) | (np.minimum(dv, nv - dv) > ring)
    i, j = i[far], j[far]
    a, b = t[i], t[j]
    hit = np.zeros(len(i), bool)
    for k in range(3):
        hit |= segment_hits_triangle(a[:, k], a[:, (k + 1) % 3], b[:, 0], b[:, 1], b[:, 2])
        hit |= segment_hits_triangle(b[:, k], b[:, (k + 1) % 3], a[:, 0], a[:, 1], a[:, 2])
    return int(hit.sum())


def clearance(points: np.ndarray, skin_p: np.ndarray, skin_n: np.ndarray) -> np.ndarray:
    """Distance to the nearest skin sample, negative when on the flesh side of it."""
    d, i = cKDTree(skin_p).query(points)
    side = np.einsum("ij,ij->i", points - skin_p[i], skin_n[i])
    return np.where(side >= 0, d, -d)


def lm(head, hs=None):
    return landmark_points(head.surface if hs is None else hs, head.landmarks)


# --- the helper itself ----------------------------------------------------------------
def test_self_intersection_check_finds_a_crossing():
    rng = np.random.default_rng(7)
    uv = grid_uv(4)
    theta = 2 * np.pi * uv[:, 0] / 18
    phi = 2 * np.pi * uv[:, 1] / 4
    torus = np.stack([(3 + np.cos(phi)) * np.cos(theta), (3 + np.cos(phi)) * np.sin(theta),
                      np.sin(phi)], 1)
    assert self_intersections(torus, per_patch=4) == 0
    pinched = torus.copy()
    sel = (uv[:, 0] > 4) & (uv[:, 0] < 6)
    pinched[sel, 2] *= -1.6  # turn a band inside out through its neighbours
    pinched += 1e-6 * rng.standard_normal(pinched.shape)
    assert self_intersections(pinched, per_patch=4) > 0


# --- the surface ----------------------------------------------------------------------
def test_closed_periodic_torus(head):
    hs = head.surface
    assert hs.periodic == (True, True)
    assert hs.patch_dims == (18, 4)
    assert hs.levels == 5
    net = push_down(make_operators(hs))[-1]
    a = evaluate_net(net, np.array([[0.0, 0.7], [3.0, 0.0], [17.999999, 2.0]]), level=4)
    b = evaluate_net(net, np.array([[18.0, 0.7], [3.0, 4.0], [-1e-6, 2.0]]), level=4)
    np.testing.assert_allclose(a, b, atol=1e-4)


def test_real_scale_head_height(head):
    p = lm(head)
    uv, pts, _ = skin(head.surface, per_patch=24)
    chin = (uv[:, 1] < shape.V_RIM) & (np.abs(pts[:, 0]) < 1.0) & (pts[:, 2] > 6.0)
    menton = pts[chin, 1].min()               # the lowest point of the chin
    assert menton < p["Chin"][1]
    height = p["Crown"][1] - menton
    assert 21.0 <= height <= 26.0
    width = np.ptp(pts[:, 0])
    assert 13.0 < width < 19.0


def test_offsets_economy(head):
    hs = head.surface
    assert hs.offset_count(0) == 0
    assert hs.offset_total <= 2500
    for k, budget in enumerate(build.FIT_BUDGETS):
        assert hs.offset_count(k) <= max(budget, 0)


def test_neck_base_keeps_its_level_2_shape_and_is_symmetric(head):
    """The detail levels carry no offsets on the neck base, where they made a fin under the
    chin and a seam down the neck on one side only (2.3 cm of left-right asymmetry)."""
    hs = head.surface
    lo, hi = build._PLAIN_NECK_V
    for k in range(build._DETAIL_FROM, hs.levels):
        nv = hs.grid_shape(k)[1]
        v = np.arange(nv) * (shape.NV / nv)
        neck = np.linalg.norm(hs.dense_offsets()[k][:, (v >= lo) & (v <= hi)], axis=-1)
        assert not neck.any(), f"level {k} has offsets on the neck base"
    net = push_down(make_operators(hs))[-1]
    nu, nv = hs.grid_shape(hs.levels - 1)
    x = net.reshape(nu, nv, 3)
    mirrored = x[-np.arange(nu) % nu] * [-1.0, 1.0, 1.0]    # vertex i mirrors to -i
    v = np.arange(nv) * (shape.NV / nv)
    band = (v > 2.5) & (v < 3.5)
    assert np.abs(mirrored - x)[:, band].max() < 0.01


def test_landmarks_anatomy(head):
    assert set(head.landmarks) == set(LANDMARK_NAMES)
    p = lm(head)
    np.testing.assert_allclose(head.landmarks["MouthCorner_L"], [4.5, 0.0])
    assert p["MouthCorner_L"][0] > p["UpperLipMid"][0] + 1.5 > p["MouthCorner_R"][0] + 3.0
    assert p["UpperLipMid"][1] > p["LowerLipMid"][1]
    assert p["Chin"][1] < p["LowerLipMid"][1] - 2.0
    assert p["Philtrum"][1] > p["UpperLipMid"][1]
    assert p["NoseTip"][1] > p["Philtrum"][1]
    for side, sign in (("_L", 1.0), ("_R", -1.0)):
        assert p["UpperEyelid" + side][1] > p["LowerEyelid" + side][1] > p["NoseTip"][1]
        assert p["InnerBrow" + side][1] > p["UpperEyelid" + side][1]
        assert sign * p["OuterBrow" + side][0] > sign * p["InnerBrow" + side][0] > 0.0
        assert sign * p["Cheek" + side][0] > 2.0
        assert sign * p["Nostril" + side][0] > 0.0
        assert p["Nostril" + side][1] < p["NoseTip"][1]
        assert sign * p["Ear" + side][0] > 6.0
        assert sign * p["MouthCorner" + side][0] > 1.5
    for name in LANDMARK_NAMES:
        if name.endswith("_L"):
            q = p[name[:-2] + "_R"]
            np.testing.assert_allclose(p[name] * [-1, 1, 1], q, atol=0.05)
    assert p["Palate"][1] > p["Tongue"][1]
    assert p["Crown"][1] > p["Forehead"][1] > p["Glabella"][1] > p["NoseBridge"][1]


def test_nose_tip_is_the_most_forward_point(head):
    uv, pts, _ = skin(head.surface, per_patch=24)
    outer = uv[:, 1] < shape.V_RIM
    tip = lm(head)["NoseTip"]
    assert tip[2] >= pts[outer, 2].max() - 0.05


def test_nose_stands_out_in_profile(head):
    p = lm(head)
    assert p["NoseTip"][2] > p["Philtrum"][2] + 1.4
    assert p["NoseTip"][2] > p["Glabella"][2] + 1.8
    assert p["NoseBridge"][2] > p["Glabella"][2]


def test_lips_meet(head):
    sep = build.lip_separation(head.surface, np.linspace(0.0, 4.0, 13))     # midline too
    assert sep.max() < 0.1                     # closed mouth, a tiny gap
    np.testing.assert_allclose(sep[:9], 0.06, atol=0.025)


def test_mouth_is_level_at_rest(head):
    # the contact line's corners stand level with its middle (the plain Moebius map of
    # shape.py dropped them 0.4 cm: a frown at rest)
    net = push_down(make_operators(head.surface))[-1]
    uv = np.array([[0.0, 0.0], [9.0, 0.0], [4.5, 0.0], [13.5, 0.0]])
    y = evaluate_net(net, uv, level=head.surface.levels - 1)[:, 1]
    middle = 0.5 * (y[0] + y[1])
    assert np.all(np.abs(y[2:] - middle) < 0.2)


def test_no_self_intersection_neutral(head):
    _, pts, _ = skin(head.surface)
    assert self_intersections(pts) == 0


@pytest.mark.parametrize("jaw", [10.0, 20.0, 30.0])
def test_no_self_intersection_jaw_open(head, jaw):
    # posing level 0 alone folded the floor of the mouth (1316 crossing pairs at 30 degrees)
    _, pts, _ = skin(head.surface, net=posed_nets(head, jaw)[-1])
    assert self_intersections(pts) == 0


def test_posed_nets_neutral_is_the_surface(head):
    ops = make_operators(head.surface)
    corr = bone_corrections(head.bones, ops, np.array([0.0, 0.0]), np.zeros((2, 3)))
    assert len(corr) == BONE_LEVEL + 1 and not any(np.any(c) for c in corr)   # exact zeros
    for a, b in zip(posed_nets(head, 0.0, np.zeros(3), ops=ops), push_down(ops)):
        np.testing.assert_allclose(a, b, atol=1e-12)


def _largest_step(head, jaw, neck=None) -> float:
    """Largest movement (cm) of any tessellated skin point between consecutive poses."""
    uv = grid_uv(6)
    nets = posed_nets(head, jaw, neck)[-1]
    pts = np.array([evaluate_net(n, uv, level=head.surface.levels - 1) for n in nets])
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=2).max())


def test_jaw_response_is_smooth(head):
    # 0.25 degrees about the hinge moves a point 12 cm away by 0.05 cm; the skin (throat and
    # mouth cavity included) must follow without frame flips (it once jumped 1.4 cm)
    assert _largest_step(head, np.arange(0.0, 30.01, 0.25)) < 0.1


@pytest.mark.parametrize("axis", [0, 1], ids=["pitch", "yaw"])
def test_neck_response_is_smooth(head, axis):
    # 0.5 degrees about the neck pivot moves the crown (about 16 cm away) by 0.14 cm
    ang = np.arange(-20.0, 20.01, 0.5)
    neck = np.zeros((len(ang), 3))
    neck[:, axis] = ang
    assert _largest_step(head, np.zeros(len(ang)), neck) < 0.2


def test_eyes_and_teeth_clear_the_skin(head):
    uv, pts, nrm = skin(head.surface, per_patch=24)
    names = [p.name for p in head.parts]
    assert names == ["EyeL", "EyeR", "TeethUpper", "TeethLower"]
    for part, c in zip(head.parts[:2], head.bones.eye_centers):
        r = np.linalg.norm(part.points - c, axis=1)
        assert 0.9 < r.max() <= 1.2 + 1e-9
        assert np.linalg.norm(pts - c, axis=1).min() > r.max()
        assert part.binding in ("eye_L", "eye_R")
        # the eye looks down +Z: the pupil (darkest vertices) is in front
        dark = part.colors.sum(1) < 0.3
        assert np.all(part.points[dark, 2] > c[2] + 0.9 * r.max())
    for part in head.parts[2:]:
        assert clearance(part.points, pts, nrm).min() > 0.0
    assert head.parts[2].binding == "skull" and head.parts[3].binding == "jaw"
    assert head.parts[2].points[:, 1].mean() > head.parts[3].points[:, 1].mean()


def test_build_is_deterministic(head):
    again = build.build_default_head()
    np.testing.assert_array_equal(again.surface.base_points, head.surface.base_points)
    np.testing.assert_array_equal(again.surface.offset_values, head.surface.offset_values)
    np.testing.assert_array_equal(again.surface.offset_indices, head.surface.offset_indices)
    for a, b in zip(again.parts, head.parts):
        np.testing.assert_array_equal(a.points, b.points)
    assert again.landmarks.keys() == head.landmarks.keys()


# --- bones ----------------------------------------------------------------------------
def test_bone_weights(head):
    b = head.bones
    assert b.jaw_weights.shape == b.neck_weights.shape == (18, 4)
    assert b.jaw_weights.min() >= 0.0 and b.jaw_weights.max() <= 1.0
    assert b.jaw_weights[9, 0] == 1.0 and b.jaw_weights[9, 1] == 1.0   # lower lip, chin
    assert b.jaw_weights[0, 0] == 0.0 and b.jaw_weights[0, 1] == 0.0   # upper lip, nose
    assert np.all(b.jaw_weights[:, 3] == 0.0)                          # neck base
    assert 0.0 < b.jaw_weights[5, 1] < 1.0                             # cheek blends
    assert 0.0 < b.jaw_weights[9, 2] < 1.0                             # under-chin, partly
    assert np.all(b.neck_weights[:, :2] == 1.0)
    assert np.all(b.neck_weights[:, 3] == 0.0)
    np.testing.assert_allclose(b.jaw_axis, [1.0, 0.0, 0.0])
    assert 0.4 <= b.jaw_forward <= 1.0
    ear = lm(head)["Ear_L"]
    assert b.jaw_pivot[2] > ear[2] and abs(b.jaw_pivot[1] - ear[1]) < 3.0
    assert b.neck_pivot[2] < b.jaw_pivot[2] and b.neck_pivot[1] < ear[1]


def test_pose_base_points(head):
    bp = head.surface.base_points
    np.testing.assert_allclose(pose_base_points(head, 0.0, np.zeros(3)), bp, atol=1e-12)
    batch = pose_base_points(head, np.array([0.0, 15.0, 30.0]), np.zeros((3, 3)))
    assert batch.shape == (3, 18, 4, 3)
    opened = batch[2]
    assert opened[9, 0, 1] < bp[9, 0, 1] - 2.0        # lower lip CV drops
    np.testing.assert_allclose(opened[0, 1], bp[0, 1])  # the nose stays
    turned = pose_base_points(head, 0.0, np.array([0.0, 30.0, 0.0]))
    assert turned[0, 1, 0] > bp[0, 1, 0] + 2.0       # yaw turns the face to its left (+X)
    np.testing.assert_allclose(turned[:, 3], bp[:, 3])  # the neck base does not move


def test_jaw_opening_shows_the_mouth(head):
    p0 = lm(head)
    bp = pose_base_points(head, 30.0)
    hs = head.surface.with_base_points(bp)
    p1 = lm(head, hs)
    gap = p1["UpperLipMid"][1] - p1["LowerLipMid"][1]
    assert gap > 2.0
    assert p1["Chin"][1] < p0["Chin"][1] - 2.0
    # palate and tongue stay apart and the palate stays with the skull
    assert p1["Palate"][1] - p1["Tongue"][1] > p0["Palate"][1] - p0["Tongue"][1]
    assert abs(p1["Palate"][1] - p0["Palate"][1]) < 1.0


def test_pose_parts(head):
    t = pose_parts(head, 30.0, np.zeros(3), np.array([20.0, 0.0]))
    assert set(t) == {"EyeL", "EyeR", "TeethUpper", "TeethLower"}
    np.testing.assert_allclose(t["TeethUpper"], np.eye(4), atol=1e-12)
    c = head.bones.eye_centers[0]
    eye = t["EyeL"]
    np.testing.assert_allclose(eye[:3, :3] @ c + eye[:3, 3], c, atol=1e-9)
    assert (eye[:3, :3] @ np.array([0.0, 0.0, 1.0]))[0] > 0.3   # looks to its left
    lower = t["TeethLower"]
    front = head.parts[3].points.mean(0)
    assert (lower[:3, :3] @ front + lower[:3, 3])[1] < front[1] - 1.0
    frames = pose_parts(head, np.zeros(4), np.zeros((4, 3)), np.zeros((4, 2)))
    assert frames["EyeR"].shape == (4, 4, 4)


# --- variants -------------------------------------------------------------------------
def test_list_and_build_variants():
    names = build.list_variants()
    assert names[0] == "default" and len(names) >= 4
    with pytest.raises(FaceError, match="unknown head variant"):
        build.build_head("gargoyle")


def test_variants_differ_and_stay_economical(head, variants):
    _, base, _ = skin(head.surface)
    for name, v in variants.items():
        assert v.name == name
        assert v.landmarks.keys() == head.landmarks.keys()
        for k in head.landmarks:
            np.testing.assert_array_equal(v.landmarks[k], head.landmarks[k])
        assert v.surface.offset_total <= head.surface.offset_total
        assert len(variant_edits(head, name)) >= 20
        _, pts, _ = skin(v.surface)
        assert np.abs(pts - base).max() > 0.5, name
        p = lm(v)
        assert p["MouthCorner_L"][0] > p["MouthCorner_R"][0]
        assert p["UpperEyelid_L"][1] > p["NoseTip"][1] > p["Chin"][1]
        assert 18.0 < p["Crown"][1] - p["Chin"][1] < 30.0


def test_variant_parts_clear_the_skin(variants):
    for v in variants.values():
        _, pts, nrm = skin(v.surface, per_patch=24)
        for part, c in zip(v.parts[:2], v.bones.eye_centers):
            assert np.linalg.norm(pts - c, axis=1).min() > np.linalg.norm(
                part.points - c, axis=1).max()
        for part in v.parts[2:]:
            assert clearance(part.points, pts, nrm).min() > 0.0


def test_variants_do_not_self_intersect_at_full_jaw_opening(variants):
    from lw_usd.face.bones import posed_nets

    for v in variants.values():
        net = posed_nets(v, 30.0)[-1]
        pts = evaluate_net(net, grid_uv(SPP), level=v.surface.levels - 1)
        assert self_intersections(pts) == 0, v.name


def test_variants_do_not_self_intersect(variants):
    for v in variants.values():
        _, pts, _ = skin(v.surface)
        assert self_intersections(pts) == 0, v.name


@pytest.mark.parametrize("years", [6.0, 85.0])
def test_aged_heads_do_not_self_intersect(head, years):
    from lw_usd.face.aging import age_head

    _, pts, _ = skin(age_head(head, years).surface)
    assert self_intersections(pts) == 0
