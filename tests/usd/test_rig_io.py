"""UsdSkel rig writer/reader, checked through pxr's own UsdSkel evaluation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pxr import Usd, UsdGeom, UsdSkel
from usd_fixtures import make_small_head

from lw_usd.blend import JOINTS, RigOptions, build_rig, rig_points
from lw_usd.errors import WrongLength
from lw_usd.face.evaluate import make_head_evaluator
from lw_usd.muscles.model import make_muscle
from lw_usd.usd.rig_io import (
    compute_part_transforms,
    compute_skin_points,
    read_point_cache,
    read_rig,
    write_rig,
)


def _head():
    h = make_small_head(samples_per_patch=5)
    jw = np.zeros((18, 4))
    jw[0:4, :] = 1.0
    jw[4, :] = 0.5
    nw = np.ones((18, 4))
    nw[:, 0] = 0.0
    nw[:, 1] = 0.5
    extra = make_muscle("Risorius_L", "fan", contraction="typeI", level=1, attachment_level=0,
                        attachment=(4.5, 1.0), insertion=(3.2, 1.2), angle=30.0, width=0.3,
                        length=1.2, skin_thickness=0.4)
    return dataclasses.replace(h, bones=dataclasses.replace(h.bones, jaw_weights=jw,
                                                            neck_weights=nw),
                               muscles=h.muscles + (extra,))


def _anim(n=10, neck=0.0):
    f = np.arange(n, dtype=np.float64)
    t = f / (n - 1)
    return {"fps": 30.0, "frames": f + 5,
            "muscles": {"ZygomaticMajor_L": t, "OrbicularisOculi_L": 1 - t,
                        "Risorius_L": 0.5 + 0.5 * np.sin(5 * t)},
            "jaw": 24 * t * (1 - t) * 4, "neck": neck * np.stack([t, -t, 0.5 * t], -1),
            "gaze": np.stack([6 * t, -3 * t], -1)}


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    head = _head()
    ev = make_head_evaluator(head)
    anim = _anim()
    rig, rep = build_rig(head, anim, options=RigOptions(), evaluator=ev)
    path = tmp_path_factory.mktemp("rig") / "rig.usd"
    write_rig(rig, path)
    acts = ev.activation_matrix(anim["muscles"], len(anim["frames"]))
    exact = ev.evaluate(acts, anim["jaw"], anim["neck"], anim["gaze"])
    return head, ev, anim, rig, rep, path, exact


def test_pxr_reconstruction_within_tolerance(built):
    head, ev, anim, rig, rep, path, exact = built
    pxr_pts = compute_skin_points(path, anim["frames"])
    err = np.linalg.norm(pxr_pts - exact.points, axis=-1)
    assert err.max() <= 0.05
    assert np.abs(pxr_pts - rig_points(rig)).max() < 1e-4      # ours agrees with pxr's
    assert abs(err.max() - rep["max_error_cm"]) < 1e-4
    stage = Usd.Stage.Open(str(path))
    ext = np.asarray(UsdGeom.Boundable(stage.GetPrimAtPath("/Head")).GetExtentAttr().Get())
    assert np.all(pxr_pts.min(axis=(0, 1)) >= ext[0] - 1e-4)
    assert np.all(pxr_pts.max(axis=(0, 1)) <= ext[1] + 1e-4)


def test_pxr_zero_weights_and_single_shape(built, tmp_path):
    head, ev, anim, rig, rep, path, exact = built
    names = rig.shape_names
    w = np.zeros((4, len(names)), np.float32)
    j = names.index("ZygomaticMajor_L")
    w[1, j] = 1.0
    w[2, j] = 0.25
    w[3, names.index("jawOpen")] = 1.2           # beyond 1: UsdSkel extrapolates, as we do
    one = dataclasses.replace(rig, frames=np.arange(4.0), weights=w, jaw=np.zeros(4),
                              neck=np.zeros((4, 3)), gaze=np.zeros((4, 2)))
    write_rig(one, tmp_path / "one.usda")
    got = compute_skin_points(tmp_path / "one.usda")
    assert np.abs(got[0] - rig.neutral).max() < 1e-6
    a = np.zeros((1, len(ev.muscle_names)))
    a[0, ev.muscle_names.index("ZygomaticMajor_L")] = 1.0
    ex = ev.evaluate(a, np.zeros(1), np.zeros((1, 3)), np.zeros((1, 2))).points[0]
    assert np.abs(got[1] - ex).max() < 2e-4
    assert np.abs(got - rig_points(one)).max() < 1e-4


def test_rig_layout(built):
    head, ev, anim, rig, rep, path, exact = built
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == "Y"
    assert UsdGeom.GetStageMetersPerUnit(stage) == 0.01
    assert stage.GetTimeCodesPerSecond() == 30.0
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (5.0, 14.0)
    root = stage.GetDefaultPrim()
    assert root.GetName() == "Head" and root.IsA(UsdSkel.Root)
    assert UsdGeom.Boundable(root).GetExtentAttr().HasAuthoredValue()
    assert "langwidere:rig" in stage.GetRootLayer().customLayerData
    skel = UsdSkel.Skeleton(root.GetChild("Skel"))
    assert list(skel.GetJointsAttr().Get()) == list(JOINTS)
    src = UsdSkel.BindingAPI(skel.GetPrim()).GetAnimationSourceRel().GetTargets()
    assert src == [root.GetChild("Anim").GetPath()]
    skin = root.GetChild("Skin")
    assert skin.HasAPI(UsdSkel.BindingAPI)
    b = UsdSkel.BindingAPI(skin)
    names = list(b.GetBlendShapesAttr().Get())
    targets = b.GetBlendShapeTargetsRel().GetTargets()
    assert len(names) == len(targets) == len(rig.shapes)
    assert b.GetSkeletonRel().GetTargets() == [skel.GetPath()]
    for name, tgt in zip(names, targets):
        bs = UsdSkel.BlendShape(stage.GetPrimAtPath(tgt))
        assert tgt.name == name
        idx = bs.GetPointIndicesAttr().Get()
        assert len(idx) == len(bs.GetOffsetsAttr().Get()) == len(bs.GetNormalOffsetsAttr().Get())
        ws = [ib.GetWeight() for ib in bs.GetInbetweens()]
        assert all(0 < w < 1 for w in ws) and len(set(ws)) == len(ws)
        assert bs.ValidatePointIndices(idx, len(rig.neutral))[0]
    assert any(UsdSkel.BlendShape(stage.GetPrimAtPath(t)).GetInbetweens() for t in targets)
    anim = UsdSkel.Animation(root.GetChild("Anim"))
    assert list(anim.GetBlendShapesAttr().Get()) == names
    assert anim.GetBlendShapeWeightsAttr().GetNumTimeSamples() == 10
    for part in head.parts:
        p = root.GetChild(part.name)
        pb = UsdSkel.BindingAPI(p)
        assert p.HasAPI(UsdSkel.BindingAPI)
        assert pb.GetJointIndicesPrimvar().GetInterpolation() == UsdGeom.Tokens.constant


def test_parts_follow_their_joints(built):
    head, ev, anim, rig, rep, path, exact = built
    for part in head.parts:
        m = compute_part_transforms(path, part.name, anim["frames"])
        assert np.abs(m - exact.transforms[part.name]).max() < 1e-5


def test_neck_motion_through_pxr(tmp_path):
    head = _head()
    ev = make_head_evaluator(head)
    anim = _anim(neck=2.0)
    rig, rep = build_rig(head, anim, options=RigOptions(), evaluator=ev)
    write_rig(rig, tmp_path / "neck.usd")
    got = compute_skin_points(tmp_path / "neck.usd")
    assert np.abs(got - rig_points(rig)).max() < 1e-4
    acts = ev.activation_matrix(anim["muscles"], 10)
    exact = ev.evaluate(acts, anim["jaw"], anim["neck"], anim["gaze"]).points
    assert abs(np.linalg.norm(got - exact, axis=-1).max() - rep["max_error_cm"]) < 1e-4


def test_deterministic_atomic_and_read_back(built, tmp_path):
    head, ev, anim, rig, rep, path, exact = built
    a, b = tmp_path / "a.usd", tmp_path / "b.usd"
    write_rig(rig, a)
    write_rig(rig, b)
    assert a.read_bytes() == b.read_bytes() == path.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.usd", "b.usd"]
    back = read_rig(a)
    assert back["names"] == list(rig.shape_names)
    assert np.allclose(back["weights"], rig.weights, atol=1e-7)
    s = rig.shapes[0]
    got = back["shapes"][s.name]
    assert np.array_equal(got["point_indices"], s.point_indices)
    assert [w for w, _, _ in got["inbetweens"]] == pytest.approx(list(s.weights))
    corr = [s for s in rig.shapes if s.drivers]
    assert all(back["shapes"][c.name]["drivers"] == c.drivers for c in corr)


def test_read_point_cache(built, tmp_path):
    from lw_usd.usd.shot_io import ChunkData, write_shot

    head, ev, anim, rig, rep, path, exact = built
    shot = tmp_path / "cache.usd"
    write_shot(shot, sublayers=[], frames=anim["frames"], fps=30.0,
               inline=ChunkData(anim["frames"], exact.points, exact.normals, exact.extent, {}))
    cache = read_point_cache(shot, "/Head/Skin")
    assert cache["fps"] == 30.0 and np.array_equal(cache["frames"], anim["frames"])
    assert np.array_equal(cache["points"], exact.points)
    pts = cache["points"]                       # read as asked for, not held
    assert pts.shape == exact.points.shape and len(pts) == len(exact.points)
    assert np.array_equal(pts[2:5], exact.points[2:5])
    assert np.array_equal(pts[np.array([4, 0])], exact.points[[4, 0]])
    assert pts[1:2].dtype == np.float32


def test_a_point_cache_frame_of_another_length_is_named(built, tmp_path):
    from pxr import Usd, UsdGeom, Vt

    head, ev, anim, rig, rep, path, exact = built
    shot = tmp_path / "bad.usda"
    stage = Usd.Stage.CreateNew(str(shot))
    mesh = UsdGeom.Mesh.Define(stage, "/Head/Skin")
    stage.SetDefaultPrim(stage.GetPrimAtPath("/Head"))
    attr = mesh.CreatePointsAttr()
    for t in range(3):
        attr.Set(Vt.Vec3fArray.FromNumpy(exact.points[t, :(None if t != 2 else 10)]), t)
    stage.GetRootLayer().Save()
    cache = read_point_cache(shot)
    assert np.array_equal(cache["points"][0:2], exact.points[0:2])
    with pytest.raises(WrongLength, match=r'bad.usda@ </Head/Skin> "points": expected '
                       rf"{exact.points.shape[1]} points at time 2, got 10"):
        cache["points"][1:3]
