"""validate_stage / describe_stage and the ``lw validate`` / ``lw info`` stages."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from pxr import Sdf, Usd, UsdGeom, Vt
from usd_fixtures import make_small_head, make_small_performance

from lw_usd.errors import FileNotFound, NotUsdFile
from lw_usd.usd import describe_stage, validate_stage, write_animation, write_head
from lw_usd.usd.validate import Finding, usd_validator_names
from pipeline import info as info_stage
from pipeline import validate as validate_stage_cli

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def files(tmp_path):
    head, anim = tmp_path / "head.usda", tmp_path / "anim.usda"
    write_head(make_small_head(), head)
    write_animation(make_small_performance(), anim)
    shot = tmp_path / "shot.usda"
    shot.write_text('#usda 1.0\n(\n    defaultPrim = "Head"\n    metersPerUnit = 0.01\n'
                    '    upAxis = "Y"\n    subLayers = [@./anim.usda@, @./head.usda@]\n)\n')
    return head, anim, shot


def _edit(path: Path, fn) -> Path:
    """Apply ``fn(stage)`` to the file's root layer in place."""
    stage = Usd.Stage.Open(str(path))
    fn(stage)
    stage.GetRootLayer().Save()
    return path


def test_usd_core_validators_are_available():
    names = usd_validator_names()
    for name in ("usdValidation:CompositionErrorTest", "usdValidation:StageMetadataChecker",
                 "usdGeomValidators:StageMetadataChecker", "usdValidation:AttributeTypeMismatch"):
        assert name in names


@pytest.mark.parametrize("which", [0, 1, 2])
def test_what_we_write_is_clean(files, which):
    assert validate_stage(files[which], strict=True) == []


def test_findings_name_rule_path_and_kind(files):
    head, _, _ = files

    def damage(stage):
        skin = stage.GetPrimAtPath("/Head/Skin")
        skin.GetAttribute("lw:hbs:offsetLevels").Set(Vt.IntArray([1, 1, 2, 2, 9]))
        m = stage.GetPrimAtPath("/Head/Muscles/ZygomaticMajor_L")
        m.GetAttribute("lw:muscle:width").Set(-1.0)
        m.GetAttribute("lw:muscle:kind").Set("blob")

    _edit(head, damage)
    found = validate_stage(head)
    kinds = sorted(f.kind for f in found if f.rule == "lw:head")
    assert kinds == ["IndexOutOfRange", "UnknownToken", "ValueOutOfRange"]
    for f in found:
        assert isinstance(f, Finding) and f.severity == "error" and f.path == "/Head"
        assert f"@{head}@" in f.message
    assert any('"lw:muscle:kind": expected one of fan, sheet' in f.message for f in found)


def test_type_mismatch_is_reported_by_usd_core_and_us(files):
    head, _, _ = files
    text = head.read_text().replace("uniform int lw:hbs:levels = 3",
                                    "uniform double lw:hbs:levels = 3")
    head.write_text(text)
    rules = {f.rule for f in validate_stage(head)}
    assert {"usdValidation:AttributeTypeMismatch", "lw:head"} <= rules


def test_time_sample_rules(files, tmp_path):
    _, anim, _ = files
    layer = Sdf.Layer.FindOrOpen(str(anim))
    path = Sdf.Path("/Head/Muscles/ZygomaticMajor_L.lw:muscle:activation")
    layer.SetTimeSample(path, 2.0, 1.5)
    layer.SetTimeSample(Sdf.Path("/Head.lw:jaw:open"), 3.0, float("nan"))
    layer.Save()
    found = validate_stage(anim)
    by_rule = {f.rule: f for f in found}
    assert set(by_rule) == {"lw:activation", "lw:finiteSamples"}
    assert "in [0, 1] at time 2, got 1.5" in by_rule["lw:activation"].message
    assert by_rule["lw:finiteSamples"].path == "/Head.lw:jaw:open"


def test_extent_and_frame_range(tmp_path):
    path = tmp_path / "shot.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    mesh = UsdGeom.Mesh.Define(stage, "/Mesh")
    stage.SetDefaultPrim(mesh.GetPrim())
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(10)
    mesh.CreateFaceVertexCountsAttr([3])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2])
    for t in (0, 1, 2):
        mesh.GetPointsAttr().Set(Vt.Vec3fArray([(0, 0, 0), (1, 0, 0), (0, 1, t)]), t)
    mesh.CreateExtentAttr().Set(Vt.Vec3fArray([(0, 0, 0), (1, 1, 0)]), 0)
    stage.Save()
    found = validate_stage(path)
    assert [f.rule for f in found] == ["lw:extent"]
    assert "got none at 2 time(s): 1, 2" in found[0].message
    strict = validate_stage(path, strict=True)
    assert "lw:frameRange" in {f.rule for f in strict}
    assert {f.severity for f in strict if f.rule == "lw:frameRange"} == {"warning"}


def test_mesh_topology_rule(tmp_path):
    path = tmp_path / "m.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    mesh = UsdGeom.Mesh.Define(stage, "/M")
    stage.SetDefaultPrim(mesh.GetPrim())
    mesh.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    mesh.CreateFaceVertexCountsAttr([3])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 7])
    stage.Save()
    found = [f for f in validate_stage(path) if f.rule == "lw:meshTopology"]
    assert len(found) == 1 and found[0].kind == "IndexOutOfRange"


def test_wrong_units_for_a_head(files):
    head, _, _ = files
    _edit(head, lambda s: UsdGeom.SetStageUpAxis(s, UsdGeom.Tokens.z))
    found = validate_stage(head)
    assert [f.rule for f in found] == ["lw:stageMetadata"]
    assert 'expected "Y", got "Z"' in found[0].message


def test_newer_schema_version(files):
    head, _, _ = files
    layer = Sdf.Layer.FindOrOpen(str(head))
    data = dict(layer.customLayerData)
    data["langwidere:schemaVersion"] = 99
    layer.customLayerData = data
    layer.Save()
    found = validate_stage(head)
    assert [f.rule for f in found] == ["lw:schemaVersion"]
    assert "expected <= 1" in found[0].message and "got 99" in found[0].message


def test_composition_errors_are_findings(tmp_path):
    path = tmp_path / "broken.usda"
    path.write_text('#usda 1.0\n(\n    subLayers = [@./missing.usda@]\n)\n')
    rules = {f.rule for f in validate_stage(path)}
    assert "usdValidation:CompositionErrorTest" in rules


def test_unreadable_files_raise(tmp_path):
    with pytest.raises(FileNotFound, match="no such file"):
        validate_stage(tmp_path / "nope.usda")
    bad = tmp_path / "bad.usda"
    bad.write_text("this is not usd")
    with pytest.raises(NotUsdFile, match="not a valid usda layer"):
        validate_stage(bad)


def test_describe(files):
    head, anim, shot = files
    d = describe_stage(head)
    (h,) = d["heads"]
    assert h["prim"] == "/Head" and h["name"] == "tiny"
    assert h["baseDims"] == [18, 4] and h["levels"] == 3 and h["periodic"] == [True, True]
    assert h["offsetsPerLevel"] == [0, 2, 3] and h["offsetCount"] == 5
    assert h["muscles"] == {"fan": ["ZygomaticMajor_L"], "sphincter": ["OrbicularisOculi_L"]}
    assert h["landmarks"] == ["MouthCorner_L", "NoseTip"]
    assert h["parts"] == ["EyeL", "EyeR", "TeethUpper", "TeethLower"]
    assert h["meshPoints"] == 36 * 8
    assert d["frameRange"] is None and d["animation"]["timeSampledAttributes"] == 0
    assert d["generator"] == "lw_usd.usd.write_head" and d["bake"] is None
    a = describe_stage(anim)
    assert a["heads"] == [] and a["frameRange"] == [0.0, 4.0]
    assert a["animation"]["pose"] == ["lw:gaze", "lw:jaw:open", "lw:neck:rotate"]
    s = describe_stage(shot)
    assert len(s["heads"]) == 1 and s["animation"]["muscles"] == ["OrbicularisOculi_L",
                                                                  "ZygomaticMajor_L"]
    json.dumps(s)


# --- the CLI stages ---------------------------------------------------------------------

def test_validate_main_exit_codes(files, tmp_path, capsys):
    head, _, _ = files
    assert validate_stage_cli.main([str(head)]) == 0
    assert capsys.readouterr().out.strip().endswith("clean")
    assert validate_stage_cli.main([str(head), "--strict", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["clean"] is True and out["findings"] == []
    _edit(head, lambda s: s.GetPrimAtPath("/Head/Skin").GetAttribute("lw:hbs:levels").Set(0))
    assert validate_stage_cli.main([str(head), "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["findings"][0]["rule"] == "lw:head"
    assert out["findings"][0]["kind"] == "ValueOutOfRange"


def test_validate_takes_several_files(files, tmp_path, capsys):
    """Every file is checked and said; the worst result is the exit status, an unreadable file
    says its one line and the others are still checked."""
    head, _, shot = files
    assert validate_stage_cli.main([str(head), str(shot)]) == 0
    assert capsys.readouterr().out.split("\n")[:2] == [f"{head}: clean", f"{shot}: clean"]
    missing = tmp_path / "missing.usda"
    assert validate_stage_cli.main([str(missing), str(shot), "--json"]) == 2
    out = capsys.readouterr()
    assert out.err.strip() == f"lw validate: error: @{missing}@: no such file"
    reports = json.loads(out.out)
    assert [r["file"] for r in reports] == [str(missing), str(shot)]
    assert "no such file" in reports[0]["error"] and reports[1]["clean"] is True
    _edit(head, lambda s: s.GetPrimAtPath("/Head/Skin").GetAttribute("lw:hbs:levels").Set(0))
    assert validate_stage_cli.main([str(shot), str(head)]) == 1
    assert capsys.readouterr().out.splitlines()[-1].startswith(f"{head}: 1 error(s)")


def test_info_main(files, capsys):
    _, _, shot = files
    assert info_stage.main([str(shot)]) == 0
    text = capsys.readouterr().out
    assert "offsets: 5 (L0: 0, L1: 2, L2: 3)" in text and "sphincter (1)" in text
    assert info_stage.main([str(shot), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["heads"][0]["muscleCount"] == 2


@pytest.mark.parametrize("args, code, stream, text", [
    (["validate", "{head}"], 0, "stdout", "clean"),
    (["validate", "{missing}"], 2, "stderr", "no such file"),
    (["validate", "{notusd}"], 2, "stderr", "not a valid usda layer"),
    (["validate", "{broken}", "--json"], 1, "stdout", "CompositionErrorTest"),
    (["info", "{head}", "--json"], 0, "stdout", '"muscleCount": 2'),
    (["info", "{missing}"], 2, "stderr", "no such file"),
])
def test_cli_as_subprocess(files, tmp_path, args, code, stream, text):
    head, _, _ = files
    (tmp_path / "notusd.usda").write_text("nope")
    (tmp_path / "broken.usda").write_text('#usda 1.0\n(\n    subLayers = [@./gone.usda@]\n)\n')
    names = {"head": head, "missing": tmp_path / "missing.usda",
             "notusd": tmp_path / "notusd.usda", "broken": tmp_path / "broken.usda"}
    argv = [a.format(**names) for a in args]
    res = subprocess.run([sys.executable, "-m", "pipeline.cli", *argv], capture_output=True,
                         text=True, cwd=REPO, timeout=120)
    assert res.returncode == code, res.stderr
    assert text in getattr(res, stream)


def test_finding_str_and_dict():
    f = Finding("error", "lw:head", "@a.usda@ <Head>: boom", "/Head", "WrongType")
    assert str(f) == "error: [lw:head] @a.usda@ <Head>: boom"
    assert f.to_dict() == {"severity": "error", "rule": "lw:head",
                           "message": "@a.usda@ <Head>: boom", "path": "/Head",
                           "kind": "WrongType"}
