"""Bad input: every problem is a LangwidereError naming @file@, <prim>, "attribute", expected
and got; a table of cases with the reason for each, and mutation tests with hypothesis."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pxr import Gf, Sdf, Usd, Vt
from usd_fixtures import make_small_head

from lw_usd.errors import (
    CompositionError,
    FileNotFound,
    InconsistentDimensions,
    IndexOutOfRange,
    LangwidereError,
    MissingAttribute,
    MissingPrim,
    NonFiniteValue,
    NotUsdFile,
    UnknownToken,
    UsdError,
    ValueOutOfRange,
    WrongLength,
    WrongType,
)
from lw_usd.usd import define_head, describe_stage, read_head, validate_stage, write_head

SKIN = "/Head/Skin"
FAN = "/Head/Muscles/ZygomaticMajor_L"
RING = "/Head/Muscles/OrbicularisOculi_L"


@pytest.fixture(scope="module")
def head_text() -> str:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "head.usda"
        write_head(make_small_head(), path)
        return path.read_text()


def _set(prim: str, name: str, value):
    def edit(stage):
        stage.GetPrimAtPath(prim).GetAttribute(name).Set(value)
    return edit


def _remove(prim: str, name: str):
    def edit(stage):
        stage.GetPrimAtPath(prim).RemoveProperty(name)
    return edit


def _retype(prim: str, name: str, type_name, value):
    def edit(stage):
        spec = stage.GetRootLayer().GetPrimAtPath(prim)
        spec.RemoveProperty(spec.attributes[name])
        Sdf.AttributeSpec(spec, name, type_name, Sdf.VariabilityUniform).default = value
    return edit


def _points(n=72, bad=None):
    pts = np.array(make_small_head().surface.base_points.reshape(-1, 3))[:n]
    if bad is not None:
        pts[5, 1] = bad
    return Vt.Vec3dArray.FromNumpy(np.ascontiguousarray(pts))


def _metadata(key, value):
    def edit(stage):
        layer = stage.GetRootLayer()
        data = dict(layer.customLayerData)
        data[key] = value
        layer.customLayerData = data
    return edit


tn = Sdf.ValueTypeNames

# (case id, edit of a valid head stage, expected error, message regex, reason)
CASES = [
    ("no-face-api", lambda s: s.GetPrimAtPath("/Head").RemoveAPI("LwFaceAPI") or
     s.GetPrimAtPath("/Head").SetMetadata("apiSchemas", Sdf.TokenListOp()),
     MissingPrim, r"expected a prim with LwFaceAPI applied \(a head\), got none",
     "a stage without a head"),
    ("no-skin", lambda s: s.RemovePrim(SKIN), MissingPrim,
     r"<\/Head>: expected a child Mesh <\/Head\/Skin>", "the skin prim is required"),
    ("skin-not-mesh", lambda s: s.GetPrimAtPath(SKIN).SetTypeName("Xform"), WrongType,
     r"<\/Head\/Skin>: expected a Mesh with LwHierarchicalSplineAPI applied, got a Xform",
     "the skin must be a Mesh"),
    ("no-base-points", _remove(SKIN, "lw:hbs:basePoints"), MissingAttribute,
     r'<\/Head\/Skin> "lw:hbs:basePoints": expected an authored point3d\[\] value, got none',
     "base points have no fallback"),
    ("levels-wrong-type", _retype(SKIN, "lw:hbs:levels", tn.Double, 3.0), WrongType,
     r'"lw:hbs:levels": expected type int, got double', "wrong value type"),
    ("base-points-float", _retype(SKIN, "lw:hbs:basePoints", tn.Point3fArray,
                                  Vt.Vec3fArray([(0, 0, 0)] * 72)), WrongType,
     r'expected type point3d\[\], got point3f\[\]', "double precision is part of the contract"),
    ("base-points-short", _set(SKIN, "lw:hbs:basePoints", _points(70)), WrongLength,
     r'"lw:hbs:basePoints": expected 72 entries \(nu0 \* nv0 = 18 \* 4\), got 70',
     "wrong array length"),
    ("dims-disagree", _set(SKIN, "lw:hbs:baseDims", Gf.Vec2i(17, 4)), WrongLength,
     r"expected 68 entries \(nu0 \* nv0 = 17 \* 4\), got 72", "inconsistent dimensions"),
    ("base-points-nan", _set(SKIN, "lw:hbs:basePoints", _points(bad=np.nan)), NonFiniteValue,
     r'"lw:hbs:basePoints": expected finite values, got \[.*nan.*\] at index 5', "NaN"),
    ("offset-inf", _set(SKIN, "lw:hbs:offsets", Vt.Vec3dArray([(0, 0, np.inf)] * 5)),
     NonFiniteValue, r'"lw:hbs:offsets": expected finite values', "infinity"),
    ("offset-index", _set(SKIN, "lw:hbs:offsetIndices",
                          Vt.Vec2iArray([(3, 2), (99, 5), (7, 1), (20, 9), (35, 15)])),
     IndexOutOfRange, r'"lw:hbs:offsetIndices": expected \(i, j\) on the level\'s grid inside '
                      r"0..\[36, 8\] \(exclusive\), got \[99, 5\] at index 1",
     "index outside its level's grid"),
    ("offset-level", _set(SKIN, "lw:hbs:offsetLevels", Vt.IntArray([1, 1, 2, 2, 5])),
     IndexOutOfRange, r"expected levels in 1..2 \(lw:hbs:levels = 3\), got 5 at index 4",
     "level beyond lw:hbs:levels"),
    ("offset-lengths", _set(SKIN, "lw:hbs:offsetLevels", Vt.IntArray([1, 1, 2, 2])),
     InconsistentDimensions, r"expected equal lengths, got 4, 5, 5",
     "offset arrays must agree"),
    ("offset-twice", _set(SKIN, "lw:hbs:offsetIndices",
                          Vt.Vec2iArray([(3, 2), (3, 2), (7, 1), (20, 9), (35, 15)])),
     InconsistentDimensions, r"expected each \(level, i, j\) once, got \[1, 3, 2\] 2 times",
     "duplicate offsets"),
    ("levels-zero", _set(SKIN, "lw:hbs:levels", 0), ValueOutOfRange,
     r'"lw:hbs:levels": expected a level count in \[1, 8\], got 0', "no levels"),
    ("samples-zero", _set(SKIN, "lw:hbs:samplesPerPatch", 0), ValueOutOfRange,
     r'"lw:hbs:samplesPerPatch": expected samples per patch in \[1, 256\], got 0',
     "no tessellation"),
    ("landmark-lengths", _set(SKIN, "lw:landmark:uv", Vt.Vec2dArray([(1, 1)])), WrongLength,
     r'"lw:landmark:uv": expected 2 entries \(one per lw:landmark:names\), got 1',
     "names and uv must agree"),
    ("landmark-twice", _set(SKIN, "lw:landmark:names", Vt.TokenArray(["Chin", "Chin"])),
     InconsistentDimensions, r"expected unique names, got \['Chin'\] twice", "duplicate"),
    ("muscle-kind", _set(FAN, "lw:muscle:kind", "blob"), UnknownToken,
     r'<\/Head\/Muscles\/ZygomaticMajor_L> "lw:muscle:kind": expected one of fan, sheet, '
     r"sphincter, triangular, pinned, floating, got 'blob'", "unknown token lists the choices"),
    ("muscle-contraction", _set(FAN, "lw:muscle:contraction", "typeIV"), UnknownToken,
     r"expected one of typeI, typeII, typeIII, got 'typeIV'", "unknown contraction"),
    ("muscle-no-kind", _remove(FAN, "lw:muscle:kind"), MissingAttribute,
     r'"lw:muscle:kind": expected an authored token value', "kind has no fallback"),
    ("muscle-level", _set(FAN, "lw:muscle:level", 3), IndexOutOfRange,
     r'"lw:muscle:level": expected a level in \[0, 2\], got 3', "level beyond the hierarchy"),
    ("muscle-angle", _set(FAN, "lw:muscle:angle", 200.0), ValueOutOfRange,
     r'"lw:muscle:angle": expected degrees in \(0, 180\), got 200', "fan angle range"),
    ("muscle-length", _set(FAN, "lw:muscle:length", 0.5), ValueOutOfRange,
     r'"lw:muscle:length": expected a length ratio > 1, got 0.5', "length must exceed 1"),
    ("muscle-width", _set(RING, "lw:muscle:width", 1.5), ValueOutOfRange,
     r"expected a width in \(0, 1\], got 1.5", "sphincter width is a ratio of axes"),
    ("muscle-attachment-nan", _set(FAN, "lw:muscle:attachment", (np.nan, 1.0)),
     NonFiniteValue, r'"lw:muscle:attachment": expected finite values, got \[nan, 1.0\]',
     "NaN parameter"),
    ("foci-coincide", _set(RING, "lw:muscle:foci", Vt.Vec2dArray([(5, 2), (5, 2)])),
     InconsistentDimensions, r'"lw:muscle:foci": expected two distinct points',
     "degenerate sphincter"),
    ("foci-three", _set(RING, "lw:muscle:foci", Vt.Vec2dArray([(5, 2), (6, 2), (7, 2)])),
     WrongLength, r'"lw:muscle:foci": expected 2 entries \(two foci\), got 3', "two foci"),
    ("muscle-names-twice", _set(RING, "lw:muscle:name", "ZygomaticMajor_L"),
     InconsistentDimensions, r"expected unique muscle names, got 'ZygomaticMajor_L' also at",
     "one animation channel per muscle"),
    ("jaw-weights-length", _set("/Head", "lw:bones:jawWeights", Vt.DoubleArray([0.0] * 70)),
     WrongLength, r'"lw:bones:jawWeights": expected 72 entries \(one per level-0 control '
                  r"vertex, 18 \* 4\), got 70", "weights per base CV"),
    ("neck-weights-range", _set("/Head", "lw:bones:neckWeights", Vt.DoubleArray([1.5] * 72)),
     ValueOutOfRange, r'"lw:bones:neckWeights": expected weights in \[0, 1\], got 1.5',
     "weights are fractions"),
    ("eye-centers", _set("/Head", "lw:bones:eyeCenters", Vt.Vec3dArray([(0, 0, 0)])),
     WrongLength, r"expected 2 entries \(left and right\), got 1", "two eyes"),
    ("jaw-axis", _set("/Head", "lw:bones:jawAxis", (0.0, 0.0, 0.0)), ValueOutOfRange,
     r'"lw:bones:jawAxis": expected a non-zero axis', "hinge needs a direction"),
    ("part-binding", _set("/Head/EyeL", "lw:part:binding", "nose"), UnknownToken,
     r"expected one of skull, jaw, eye_L, eye_R, got 'nose'", "unknown binding"),
    ("part-index", _set("/Head/EyeL", "faceVertexIndices", Vt.IntArray([0, 1, 2] * 3 + [9] * 3)),
     IndexOutOfRange, r'<\/Head\/EyeL> "faceVertexIndices": expected point indices inside '
                      r"0..4 \(exclusive\), got 9", "face index beyond the points"),
    ("part-colors", _set("/Head/EyeL", "primvars:displayColor", Vt.Vec3fArray([(1, 1, 1)] * 3)),
     WrongLength, r'"primvars:displayColor": expected 4 entries \(one per point\), got 3',
     "colour per vertex"),
    ("schema-newer", _metadata("langwidere:schemaVersion", 7), ValueOutOfRange,
     r'"langwidere:schemaVersion": expected <= 1 .*got 7; upgrade langwidere',
     "written by a newer langwidere"),
]


def _edited_head(folder: Path, head_text: str, edit) -> Path:
    """``folder/head.usda``: the small head with ``edit(stage)`` applied and saved."""
    path = folder / "head.usda"
    path.write_text(head_text)
    stage = Usd.Stage.Open(str(path))
    edit(stage)
    stage.GetRootLayer().Save()
    return path


@pytest.mark.parametrize("case, edit, error, match, reason", CASES, ids=[c[0] for c in CASES])
def test_bad_head(tmp_path, head_text, case, edit, error, match, reason):
    path = _edited_head(tmp_path, head_text, edit)
    with pytest.raises(error, match=match) as info:
        read_head(path)
    message = str(info.value)
    assert f"@{path}@" in message, reason
    if error not in (MissingPrim,) and case != "schema-newer":
        assert "<" in message and (
            '"' in message or error in (WrongType, InconsistentDimensions)), reason
    # the validator reports the same problem instead of raising (a stage without any head
    # is not an error for the validator: it may be a plain USD file)
    findings = validate_stage(path)
    if case != "no-face-api":
        assert findings and all(f.severity == "error" for f in findings), reason


FILE_CASES = [
    ("missing", lambda d: d / "nope.usda", FileNotFound, r"@.*nope\.usda@: no such file",
     "no such file"),
    ("directory", lambda d: d, NotUsdFile, r"expected a USD file, got a directory",
     "a folder is not a layer"),
    ("garbage", lambda d: _write(d / "x.usda", "hello {"), NotUsdFile,
     r"@.*x\.usda@: .*is not a valid usda layer", "not USD"),
    ("syntax", lambda d: _write(d / "x.usda", '#usda 1.0\ndef Mesh "M" {\n  int[] a = [1, 2\n'
                                              '}\n'), NotUsdFile,
     r"@.*x\.usda@: .*x\.usda:4:1: parse error matching (?!.*pxrInternal)", "a syntax error"),
    ("extension", lambda d: _write(d / "x.txt", "#usda 1.0\n"), NotUsdFile,
     r"Cannot determine file format", "unknown format"),
    ("sublayer", lambda d: _write(d / "x.usda", '#usda 1.0\n(\n subLayers = [@gone.usda@]\n)\n'),
     CompositionError, r"@.*x\.usda@: the stage composed with 1 error\(s\): Could not load "
                       r"sublayer @gone\.usda@", "composition errors"),
    ("reference", lambda d: _write(d / "x.usda", '#usda 1.0\ndef Xform "Head" '
                                                 '(references = @gone.usda@) {}\n'),
     CompositionError, r"Could not open asset @gone\.usda@ for reference", "broken reference"),
]


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


@pytest.mark.parametrize("case, make, error, match, reason", FILE_CASES,
                         ids=[c[0] for c in FILE_CASES])
def test_bad_file(tmp_path, case, make, error, match, reason):
    with pytest.raises(error, match=match):
        read_head(make(tmp_path))


def test_every_error_is_a_langwidere_error():
    for _, _, error, _, _ in CASES + FILE_CASES:
        assert issubclass(error, LangwidereError)


# --- mutations ---------------------------------------------------------------------------

MUTABLE = [
    ("/Head", "lw:bones:jawWeights"), ("/Head", "lw:bones:neckWeights"),
    ("/Head", "lw:bones:eyeCenters"), ("/Head", "lw:bones:jawAxis"),
    ("/Head", "lw:bones:jawForward"), ("/Head", "lw:face:name"),
    (SKIN, "lw:hbs:baseDims"), (SKIN, "lw:hbs:levels"), (SKIN, "lw:hbs:basePoints"),
    (SKIN, "lw:hbs:offsetLevels"), (SKIN, "lw:hbs:offsetIndices"), (SKIN, "lw:hbs:offsets"),
    (SKIN, "lw:hbs:samplesPerPatch"), (SKIN, "lw:hbs:periodicU"), (SKIN, "lw:landmark:names"),
    (SKIN, "lw:landmark:uv"), (FAN, "lw:muscle:kind"), (FAN, "lw:muscle:level"),
    (FAN, "lw:muscle:attachment"), (FAN, "lw:muscle:insertion"), (FAN, "lw:muscle:angle"),
    (RING, "lw:muscle:foci"), (RING, "lw:muscle:width"), (RING, "lw:muscle:length"),
    ("/Head/EyeL", "points"), ("/Head/EyeL", "faceVertexCounts"),
    ("/Head/EyeL", "faceVertexIndices"), ("/Head/EyeL", "primvars:displayColor"),
    ("/Head/TeethLower", "lw:part:binding"),
]

_SPECIALS = [0.0, -1.0, 1e9, np.nan, np.inf, -np.inf, 0.5, 3.0]


def _mutate(layer: Sdf.Layer, prim: str, name: str, how: str, data) -> None:
    path = Sdf.Path(prim).AppendProperty(name)
    spec = layer.GetAttributeAtPath(path)
    prim_spec = layer.GetPrimAtPath(prim)
    if how == "remove":
        prim_spec.RemoveProperty(spec)
        return
    if how == "retype":
        type_name = data.sampled_from([tn.String, tn.Int, tn.Float3, tn.DoubleArray,
                                       tn.Point3fArray])
        prim_spec.RemoveProperty(spec)
        new = Sdf.AttributeSpec(prim_spec, name, type_name)
        new.default = {tn.String: "x", tn.Int: 7, tn.Float3: (1, 2, 3),
                       tn.DoubleArray: Vt.DoubleArray([1.0]),
                       tn.Point3fArray: Vt.Vec3fArray([(0, 0, 0)])}[type_name]
        return
    value = spec.default
    if isinstance(value, str):
        spec.default = data.sampled_from(["", "blob", "fan", "jaw", "typeII"])
        return
    if isinstance(value, bool):
        spec.default = not value
        return
    arr = np.array(value)
    if isinstance(value, Vt.TokenArray) or arr.dtype.kind in "USO":
        spec.default = Vt.TokenArray(data.lists(st.sampled_from(["A", "B", ""]),
                                                max_size=3))
        return
    if how == "resize" and np.ndim(arr) >= 1 and type(value).__name__.endswith("Array"):
        n = data.integers(0, len(arr) + 3)
        idx = np.arange(n) % max(len(arr), 1)
        new = arr[idx] if len(arr) else np.zeros((n, *arr.shape[1:]), arr.dtype)
        spec.default = type(value).FromNumpy(np.ascontiguousarray(new))
        return
    flat = arr.reshape(-1).astype(np.float64)
    if flat.size:
        i = data.integers(0, flat.size - 1)
        special = data.sampled_from(_SPECIALS)
        if arr.dtype.kind in "iu":
            special = data.sampled_from([-1, 0, 3, 99, 2**20])
        flat[i] = special
    new = flat.reshape(arr.shape).astype(arr.dtype)
    if type(value).__name__.endswith("Array"):
        spec.default = type(value).FromNumpy(np.ascontiguousarray(new))
    elif np.ndim(new) == 0:
        spec.default = new.item()
    else:
        spec.default = type(value)(*new.tolist())


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_heads_keep_the_error_contract(head_text, data):
    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.ImportFromString(head_text)
    for _ in range(data.draw(st.integers(1, 3))):
        prim, name = data.draw(st.sampled_from(MUTABLE))
        if not layer.GetAttributeAtPath(Sdf.Path(prim).AppendProperty(name)):
            continue
        how = data.draw(st.sampled_from(["remove", "retype", "value", "resize"]))
        _mutate(layer, prim, name, how, _Draw(data))
    stage = Usd.Stage.Open(layer)
    try:
        head = read_head(stage)
        failed = None
    except LangwidereError as exc:
        head, failed = None, exc
        assert "@" in str(exc) and "expected" in str(exc)
    findings = validate_stage(stage)
    assert isinstance(describe_stage(stage), dict)
    if failed is not None:
        assert any(f.severity == "error" for f in findings), str(failed)
    elif head.samples_per_patch <= 8:  # what reads back also writes (or fails cleanly)
        try:
            define_head(Usd.Stage.CreateInMemory(), head)
        except LangwidereError as exc:
            assert "expected" in str(exc)


class _Draw:
    """Adapter so _mutate can draw like a strategy namespace."""

    def __init__(self, data):
        self._data = data

    def sampled_from(self, xs):
        return self._data.draw(st.sampled_from(xs))

    def integers(self, lo, hi):
        return self._data.draw(st.integers(lo, hi))

    def lists(self, strategy, max_size):
        return self._data.draw(st.lists(strategy, max_size=max_size))


@pytest.mark.parametrize("edit, match", [
    (_set("/Head", "lw:bones:jawAxis", (0.0, 0.0, 0.0)), r'"lw:bones:jawAxis": expected a '
                                                          r"non-zero axis"),
    (_set(RING, "lw:muscle:foci", Vt.Vec2dArray([(5, 2), (5, 2)])),
     r'"lw:muscle:foci": expected two distinct points'),
])
def test_an_error_names_the_file_of_the_attribute_not_of_an_animation_over(
        tmp_path, head_text, edit, match):
    """An animation layer's ``over "Head"`` is the prim's strongest opinion; a check of one of
    the head's attributes names the head file, which authored it (it named the animation)."""
    from lw_usd.usd.shot_io import compose_layers

    path = _edited_head(tmp_path, head_text, edit)
    anim = _write(tmp_path / "anim.usda", '#usda 1.0\nover "Head"\n{\n'
                  "    float lw:jaw:open = 0\n"
                  '    over "Muscles"\n    {\n        over "OrbicularisOculi_L"\n        {\n'
                  "        }\n    }\n}\n")
    with pytest.raises(UsdError, match=match) as info:
        read_head(compose_layers([anim, path]))
    assert str(info.value).startswith(f"@{path}@ <")


def test_check_range_decides_scalars_as_arrays():
    """check_range's shortcut for a plain number gives what its array path gives (bounds
    open and closed, NaN, ints); booleans keep the array path."""
    from lw_usd.usd.attrs import Context, check_range

    stage = Usd.Stage.CreateInMemory()
    prim = stage.DefinePrim("/P")
    ctx = Context(stage)
    for value in (0, 1, 2, -1.0, 0.5, 1.0, float("nan"), float("inf"), True):
        for lo, hi, lo_open, hi_open in ((0.0, 1.0, False, False), (0.0, 1.0, True, True),
                                         (None, 1.0, False, True), (0.0, None, True, False)):
            kw = dict(lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)
            got = list(check_range(ctx, prim, "x", value, **kw))
            want = list(check_range(ctx, prim, "x", np.asarray([value], np.float64), **kw))
            assert len(got) == len(want), (value, kw)


def test_describe_survives_infinite_integers(head_text):
    # a head whose baseDims were retyped to floats holding inf (found by the mutation test
    # above: int(inf) raised OverflowError out of describe_stage)
    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.ImportFromString(head_text)
    skin = layer.GetPrimAtPath("/Head/Skin")
    skin.RemoveProperty(layer.GetAttributeAtPath("/Head/Skin.lw:hbs:baseDims"))
    Sdf.AttributeSpec(skin, "lw:hbs:baseDims", Sdf.ValueTypeNames.DoubleArray).default = (
        Vt.DoubleArray([float("inf"), 4.0]))
    stage = Usd.Stage.Open(layer)
    info = describe_stage(stage)
    assert info["heads"][0]["baseDims"] is None
    assert any(f.severity == "error" for f in validate_stage(stage))
