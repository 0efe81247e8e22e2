"""Head assets: layout, metadata, determinism, round trips, composition, atomic writes."""

from __future__ import annotations

import os

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom
from usd_fixtures import make_small_head

import lw_usd
from lw_usd.errors import FaceError, MissingPrim, OutputError, UsdError, WrongType
from lw_usd.face.colors import SKIN_COLOR, skin_colors
from lw_usd.face.model import Head
from lw_usd.hbspline import evaluate_net, make_operators, make_tessellation, push_down
from lw_usd.usd import define_head, find_heads, make_prim_name, read_head, write_head
from lw_usd.usd.head_write import MUSCLE_CURVE_SAMPLES


@pytest.fixture(scope="module")
def head() -> Head:
    return make_small_head()


@pytest.fixture
def head_file(tmp_path, head):
    path = tmp_path / "head.usda"
    write_head(head, path)
    return path


def assert_same_head(a: Head, b: Head, *, parts_f32: bool = True) -> None:
    assert a.name == b.name and a.samples_per_patch == b.samples_per_patch
    sa, sb = a.surface, b.surface
    assert sa.levels == sb.levels and sa.periodic == sb.periodic
    for field in ("base_points", "offset_levels", "offset_indices", "offset_values"):
        np.testing.assert_array_equal(getattr(sa, field), getattr(sb, field), err_msg=field)
    assert len(a.muscles) == len(b.muscles)
    for ma, mb in zip(a.muscles, b.muscles):
        for field in ("name", "kind", "contraction", "level", "attachment_level", "angle",
                      "width", "length", "skin_thickness"):
            assert getattr(ma, field) == getattr(mb, field), field
        for field in ("attachment", "insertion", "foci"):
            np.testing.assert_array_equal(getattr(ma, field), getattr(mb, field))
    assert sorted(a.landmarks) == sorted(b.landmarks)
    for k in a.landmarks:
        np.testing.assert_array_equal(a.landmarks[k], b.landmarks[k])
    for field in ("jaw_weights", "neck_weights", "jaw_pivot", "jaw_axis", "neck_pivot",
                  "eye_centers", "jaw_forward"):
        np.testing.assert_array_equal(getattr(a.bones, field), getattr(b.bones, field))
    assert [p.name for p in a.parts] == [p.name for p in b.parts]
    for pa, pb in zip(a.parts, b.parts):
        want = pa.points.astype(np.float32).astype(np.float64) if parts_f32 else pa.points
        np.testing.assert_array_equal(want, pb.points)
        np.testing.assert_array_equal(pa.face_vertex_counts, pb.face_vertex_counts)
        np.testing.assert_array_equal(pa.face_vertex_indices, pb.face_vertex_indices)
        np.testing.assert_array_equal(pa.colors, pb.colors)
        assert pa.binding == pb.binding


def test_stage_metadata_and_provenance(head_file):
    stage = Usd.Stage.Open(str(head_file))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == 0.01
    assert stage.GetTimeCodesPerSecond() == 24
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/Head")
    data = stage.GetRootLayer().customLayerData
    assert data["langwidere:schemaVersion"] == lw_usd.usd.SCHEMA_VERSION
    assert data["langwidere:toolVersion"] == lw_usd.__version__
    assert data["langwidere:generator"] == "lw_usd.usd.write_head"
    head = stage.GetPrimAtPath("/Head")
    assert Usd.ModelAPI(head).GetKind() == "component"
    assert head.IsA(UsdGeom.Xform)
    assert list(head.GetAppliedSchemas()) == ["LwFaceAPI", "LwBonesAPI"]
    for name, value in (("lw:jaw:open", 0.0), ("lw:neck:rotate", (0, 0, 0)),
                        ("lw:gaze", (0, 0))):
        assert head.GetAttribute(name).Get() == value
        assert head.GetAttribute(name).HasAuthoredValue()


def test_skin_is_the_neutral_tessellation(head_file, head):
    stage = Usd.Stage.Open(str(head_file))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Head/Skin"))
    tess = make_tessellation(head.surface, head.samples_per_patch)
    net = push_down(make_operators(head.surface))[-1]
    pts, nrm = tess.points_and_normals(net)
    np.testing.assert_array_equal(np.array(mesh.GetPointsAttr().Get()), pts.astype(np.float32))
    np.testing.assert_array_equal(np.array(mesh.GetNormalsAttr().Get()), nrm.astype(np.float32))
    assert mesh.GetNormalsInterpolation() == UsdGeom.Tokens.vertex
    assert mesh.GetSubdivisionSchemeAttr().Get() == UsdGeom.Tokens.none
    np.testing.assert_array_equal(np.array(mesh.GetFaceVertexIndicesAttr().Get()),
                                  tess.face_vertex_indices)
    st = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st")
    assert st.GetInterpolation() == UsdGeom.Tokens.vertex
    assert str(st.GetTypeName()) == "texCoord2f[]"
    np.testing.assert_array_equal(np.array(st.Get()),
                                  (tess.uv / np.array([18.0, 4.0])).astype(np.float32))
    ext = np.array(mesh.GetExtentAttr().Get())
    p32 = pts.astype(np.float32)
    np.testing.assert_array_equal(ext, np.stack([p32.min(0), p32.max(0)]))
    assert set(mesh.GetPrim().GetAppliedSchemas()) == {"LwHierarchicalSplineAPI",
                                                        "LwLandmarksAPI"}
    # per-vertex display colours from st: the lips tinted, the rest skin
    color = mesh.GetDisplayColorPrimvar()
    assert color.GetInterpolation() == UsdGeom.Tokens.vertex
    c = np.array(color.Get())
    np.testing.assert_array_equal(c, skin_colors(np.array(st.Get()), (18, 4)))
    u, v = tess.uv[:, 0], tess.uv[:, 1]
    lips = (v < 0.15) & ((u < 2.0) | (u > 16.0) | (np.abs(u - 9.0) < 2.0))  # off the corners
    skin = (v > 1.0) & (v < 2.5)
    assert lips.any() and skin.any()
    np.testing.assert_allclose(c[skin], np.broadcast_to(SKIN_COLOR, c[skin].shape), atol=1e-6)
    assert np.all(c[lips, 1] < SKIN_COLOR[1] - 0.15)            # redder: less green


def test_muscles_are_guide_curves_on_the_surface(head_file, head):
    stage = Usd.Stage.Open(str(head_file))
    net = push_down(make_operators(head.surface))[-1]
    scope = stage.GetPrimAtPath("/Head/Muscles")
    assert scope.IsA(UsdGeom.Scope)
    assert [p.GetName() for p in scope.GetChildren()] == [m.name for m in head.muscles]
    fan = UsdGeom.BasisCurves(scope.GetChild("ZygomaticMajor_L"))
    assert fan.GetPurposeAttr().Get() == UsdGeom.Tokens.guide
    assert fan.GetTypeAttr().Get() == UsdGeom.Tokens.linear
    assert fan.GetWrapAttr().Get() == UsdGeom.Tokens.nonperiodic
    pts = np.array(fan.GetPointsAttr().Get())
    assert len(pts) == MUSCLE_CURVE_SAMPLES[0]
    ends = evaluate_net(net, np.stack([head.muscles[0].attachment, head.muscles[0].insertion]),
                        level=head.surface.levels - 1)
    np.testing.assert_allclose(pts[[0, -1]], ends, atol=1e-5)
    ring = UsdGeom.BasisCurves(scope.GetChild("OrbicularisOculi_L"))
    assert ring.GetWrapAttr().Get() == UsdGeom.Tokens.periodic
    assert list(ring.GetCurveVertexCountsAttr().Get()) == [MUSCLE_CURVE_SAMPLES[1]]
    assert ring.GetPrim().GetAttribute("lw:muscle:kind").Get() == "sphincter"
    assert not ring.GetPrim().GetAttribute("lw:muscle:name").HasAuthoredValue()


def test_parts_have_vertex_colours(head_file, head):
    stage = Usd.Stage.Open(str(head_file))
    for part in head.parts:
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath(f"/Head/{part.name}"))
        color = mesh.GetDisplayColorPrimvar()
        assert color.GetInterpolation() == UsdGeom.Tokens.vertex
        np.testing.assert_array_equal(np.array(color.Get()), part.colors)
        assert mesh.GetPrim().GetAttribute("lw:part:binding").Get() == part.binding


def test_round_trip_is_exact(head_file, head):
    back = read_head(head_file)
    assert_same_head(head, back)


def test_evaluation_after_reading_is_bit_identical(head_file, head):
    back = read_head(head_file)
    before = push_down(make_operators(head.surface))
    after = push_down(make_operators(back.surface))
    for a, b in zip(before, after):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("suffix", [".usda", ".usdc", ".usd"])
def test_write_read_write_is_byte_identical(tmp_path, head, suffix):
    a, b, c = (tmp_path / f"{n}{suffix}" for n in "abc")
    write_head(head, a)
    write_head(head, b)
    assert a.read_bytes() == b.read_bytes()
    write_head(read_head(a), c)
    assert a.read_bytes() == c.read_bytes()


def test_returned_prims_stay_valid(tmp_path, head):
    import gc

    from usd_fixtures import make_small_performance

    from lw_usd.usd import write_animation
    xform = write_head(head, tmp_path / "h.usda")
    over = write_animation(make_small_performance(), tmp_path / "a.usda")
    gc.collect()
    assert xform and xform.GetPath() == Sdf.Path("/Head")
    assert xform.GetPrim().GetAttribute("lw:face:name").Get() == "tiny"
    assert over and over.GetAttribute("lw:jaw:open").GetNumTimeSamples() == 5


def test_nothing_left_behind(tmp_path, head):
    write_head(head, tmp_path / "head.usda")
    write_head(head, tmp_path / "head.usda")  # overwrite in place
    assert sorted(os.listdir(tmp_path)) == ["head.usda"]


def test_failed_write_leaves_target_untouched(tmp_path, head, monkeypatch):
    target = tmp_path / "head.usda"
    target.write_text("previous")

    def broken(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("lw_usd.usd.stage_io.os.replace", broken)
    with pytest.raises(OutputError, match=r"@.*head\.usda@: No space left"):
        write_head(head, target)
    assert target.read_text() == "previous"
    assert sorted(os.listdir(tmp_path)) == ["head.usda"]


@pytest.mark.parametrize("name, reason", [
    ("missing/head.usda", "folder does not exist"),
    ("head.txt", "not a USD extension"),
    (".", "a directory"),
])
def test_unwritable_targets(tmp_path, head, name, reason):
    with pytest.raises(OutputError, match="@"):
        write_head(head, tmp_path / name)
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir()), reason


def test_artist_names_become_prim_names(tmp_path):
    from dataclasses import replace

    from lw_usd.muscles.model import make_muscle
    head = make_small_head()
    odd = make_muscle("Levator labii-sup. (L)", "sheet", level=1, attachment=(1.0, 1.0),
                      insertion=(1.5, 1.5), width=0.2, length=1.2)
    head = replace(head, muscles=(*head.muscles, odd))
    path = tmp_path / "h.usda"
    write_head(head, path)
    stage = Usd.Stage.Open(str(path))
    prim = stage.GetPrimAtPath("/Head/Muscles/Levator_labii_sup_L")
    assert prim, "the prim name of an artist name"
    assert prim.GetAttribute("lw:muscle:name").Get() == "Levator labii-sup. (L)"
    assert read_head(path).muscles[-1].name == "Levator labii-sup. (L)"


@pytest.mark.parametrize("artist, prim", [
    ("ZygomaticMajor_L", "ZygomaticMajor_L"),
    ("Zygomatic Major L", "Zygomatic_Major_L"),
    ("3 eye-L", "_3_eye_L"),
    ("  brow.inner  ", "brow_inner"),
    ("a/b:c", "a_b_c"),
    ("naïve", "naïve"),
])
def test_make_prim_name(artist, prim):
    assert make_prim_name(artist) == prim
    assert Sdf.Path.IsValidIdentifier(make_prim_name(artist))


@pytest.mark.parametrize("bad", ["", "  ", "--", None, 3])
def test_make_prim_name_rejects(bad):
    with pytest.raises(UsdError, match="prim name"):
        make_prim_name(bad)


def test_colliding_names_are_rejected(tmp_path):
    from dataclasses import replace

    head = make_small_head()
    twin = replace(head.parts[0], name="Eye L")
    clash = replace(head, parts=(replace(head.parts[0], name="Eye_L"), twin))
    with pytest.raises(FaceError, match="unique name"):
        write_head(clash, tmp_path / "h.usda")
    skin = replace(head, parts=(replace(head.parts[0], name="Skin"),))
    with pytest.raises(FaceError, match="Skin"):
        write_head(skin, tmp_path / "h.usda")
    assert list(tmp_path.iterdir()) == []


# --- composition -------------------------------------------------------------------------

def _layer(tmp_path, name: str, text: str):
    path = tmp_path / name
    path.write_text("#usda 1.0\n" + text)
    return path


def test_read_through_a_sublayer(tmp_path, head_file, head):
    shot = _layer(tmp_path, "shot.usda", '(\n    subLayers = [@./head.usda@]\n)\n')
    assert_same_head(head, read_head(shot))


def test_read_a_referenced_head_under_another_prim(tmp_path, head_file, head):
    shot = _layer(tmp_path, "shot.usda",
                  'def Xform "World" {\n def Xform "Bob" (references = @./head.usda@) {}\n}\n')
    stage = Usd.Stage.Open(str(shot))
    assert find_heads(stage) == [Sdf.Path("/World/Bob")]
    assert_same_head(head, read_head(stage))
    assert_same_head(head, read_head(shot, "/World/Bob"))


def test_read_an_instanced_head(tmp_path, head_file, head):
    shot = _layer(tmp_path, "shot.usda",
                  'def Xform "Bob" (instanceable = true\n references = @./head.usda@) {}\n')
    assert_same_head(head, read_head(shot))


def test_read_a_head_in_a_variant(tmp_path, head_file, head):
    shot = _layer(tmp_path, "shot.usda", '''
def Xform "Cast" (
    variants = { string who = "tiny" }
    prepend variantSets = "who"
)
{
    variantSet "who" = {
        "none" {
        }
        "tiny" {
            def Xform "Head" (references = @./head.usda@)
            {
            }
        }
    }
}
''')
    assert_same_head(head, read_head(shot))
    stage = Usd.Stage.Open(str(shot))
    stage.GetPrimAtPath("/Cast").GetVariantSet("who").SetVariantSelection("none")
    with pytest.raises(MissingPrim, match="LwFaceAPI"):
        read_head(stage)


def test_several_heads_need_a_prim_path(tmp_path, head):
    stage = Usd.Stage.CreateInMemory()
    define_head(stage, head, "/A/Head")
    define_head(stage, make_small_head(name="other"), "/B/Head")
    with pytest.raises(UsdError, match=r"expected one head, got 2: </A/Head>, </B/Head>"):
        read_head(stage)
    assert read_head(stage, "/B/Head").name == "other"
    with pytest.raises(MissingPrim, match=r"<\/C>"):
        read_head(stage, "/C")
    with pytest.raises(WrongType, match="LwFaceAPI"):
        read_head(stage, "/A")


def _bones(**changes):
    from dataclasses import replace
    head = make_small_head()
    return replace(head, bones=replace(head.bones, **changes))


@pytest.mark.parametrize("head, match, reason", [
    (_bones(jaw_weights=np.zeros((4, 18))), r'"bones.jaw_weights" expected shape \(18, 4\), '
     r"got \(4, 18\)", "weights follow the base grid"),
    (_bones(neck_weights=np.full((18, 4), 2.0)), r"values in \[0.0, 1.0\]", "weights in [0, 1]"),
    (_bones(eye_centers=np.zeros(3)), r"eye_centers\" expected shape \(2, 3\)", "two eyes"),
    (_bones(jaw_pivot=np.array([0.0, np.nan, 0.0])), "finite values", "NaN pivot"),
])
def test_write_rejects_bad_heads(tmp_path, head, match, reason):
    with pytest.raises(FaceError, match=match):
        write_head(head, tmp_path / "h.usda")
    assert list(tmp_path.iterdir()) == [], reason


def test_write_rejects_bad_parts_and_density(tmp_path):
    from dataclasses import replace
    head = make_small_head()
    part = replace(head.parts[0], face_vertex_indices=np.array([0, 1, 9] * 4, np.int32))
    with pytest.raises(FaceError, match=r"indices in 0..3"):
        write_head(replace(head, parts=(part,)), tmp_path / "h.usda")
    part = replace(head.parts[0], binding="nose")
    with pytest.raises(FaceError, match="one of skull, jaw, eye_L, eye_R"):
        write_head(replace(head, parts=(part,)), tmp_path / "h.usda")
    with pytest.raises(FaceError, match=r"an integer in 1..256"):
        write_head(replace(head, samples_per_patch=0), tmp_path / "h.usda")
    with pytest.raises(FaceError, match="expected a lw_usd.face.Head"):
        write_head("head", tmp_path / "h.usda")


def test_clamped_and_empty_heads_round_trip(tmp_path):
    from dataclasses import replace

    from usd_fixtures import torus_points

    from lw_usd.hbspline import make_hierarchy
    from lw_usd.usd import validate_stage
    head = make_small_head()
    hs = make_hierarchy(torus_points(18, 6), levels=3, periodic=(True, False),
                        offset_levels=[1, 2], offset_indices=[[35, 8], [71, 14]],
                        offset_values=[[0.0, 0.0, 0.3], [0.1, 0.0, 0.0]])
    bones = replace(head.bones, jaw_weights=np.zeros((18, 6)), neck_weights=np.ones((18, 6)))
    clamped = replace(head, surface=hs, bones=bones)
    empty = replace(head, muscles=(), landmarks={}, parts=())
    for name, h in (("clamped", clamped), ("empty", empty)):
        path = tmp_path / f"{name}.usda"
        write_head(h, path)
        assert_same_head(h, read_head(path))
        assert validate_stage(path, strict=True) == [], name
    stage = Usd.Stage.Open(str(tmp_path / "clamped.usda"))
    st = np.array(UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/Head/Skin")).GetPrimvar("st").Get())
    assert st[:, 1].max() == 1.0 and st[:, 0].max() < 1.0  # clamped v includes its end
