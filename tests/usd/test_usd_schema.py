"""The codeless schemas: generated files up to date, names as in the contract, registration."""

from __future__ import annotations

import difflib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from pxr import Sdf, Usd

import lw_usd.usd  # noqa: F401  (registers the plugin)
from lw_usd.face.model import PART_BINDINGS
from lw_usd.muscles.model import CONTRACTIONS, KINDS
from lw_usd.usd.schema import (
    API_SCHEMAS,
    PLUGIN_DIR,
    SCHEMA_SOURCE,
    attribute_spec,
    is_registered,
    schema_attributes,
)

REPO = Path(__file__).resolve().parents[2]
REGENERATE = (f"{sys.executable} -m pxr.Usd.usdGenSchema schemas/schema.usda lw_usd/usd/schema"
              "   (run in the repository root)")

#: DESIGN.md section 3: public attribute names, per schema
CONTRACT = {
    "LwFaceAPI": {"lw:jaw:open", "lw:neck:rotate", "lw:gaze", "lw:face:name"},
    "LwHierarchicalSplineAPI": {
        "lw:hbs:baseDims", "lw:hbs:levels", "lw:hbs:basePoints", "lw:hbs:offsetLevels",
        "lw:hbs:offsetIndices", "lw:hbs:offsets", "lw:hbs:samplesPerPatch",
        "lw:hbs:periodicU", "lw:hbs:periodicV"},
    "LwLandmarksAPI": {"lw:landmark:names", "lw:landmark:uv"},
    "LwMuscleAPI": {
        "lw:muscle:kind", "lw:muscle:contraction", "lw:muscle:level",
        "lw:muscle:attachmentLevel", "lw:muscle:attachment", "lw:muscle:insertion",
        "lw:muscle:angle", "lw:muscle:width", "lw:muscle:length", "lw:muscle:skinThickness",
        "lw:muscle:foci", "lw:muscle:activation", "lw:muscle:name"},
    "LwBonesAPI": {
        "lw:bones:jawWeights", "lw:bones:neckWeights", "lw:bones:jawPivot", "lw:bones:jawAxis",
        "lw:bones:jawForward", "lw:bones:neckPivot", "lw:bones:eyeCenters"},
    "LwPartAPI": {"lw:part:binding", "lw:part:name"},
}

ANIMATABLE = {"lw:jaw:open", "lw:neck:rotate", "lw:gaze", "lw:muscle:activation"}


@pytest.mark.skipif(not SCHEMA_SOURCE.exists(), reason="needs the source checkout")
def test_generated_plugin_is_up_to_date(tmp_path):
    pytest.importorskip("jinja2")
    out = tmp_path / "schema"
    out.mkdir()
    # usdGenSchema keeps the hand-set paths of an existing plugInfo.json: start from ours
    shutil.copy(PLUGIN_DIR / "plugInfo.json", out / "plugInfo.json")
    subprocess.run([sys.executable, "-m", "pxr.Usd.usdGenSchema", "-q",
                    str(SCHEMA_SOURCE), str(out)], check=True, capture_output=True, cwd=REPO)
    for name in ("generatedSchema.usda", "plugInfo.json"):
        want = (out / name).read_text().splitlines(keepends=True)
        have = (PLUGIN_DIR / name).read_text().splitlines(keepends=True)
        diff = "".join(difflib.unified_diff(have, want, f"committed/{name}", f"regenerated/{name}"))
        assert not diff, f"{name} is out of date with schemas/schema.usda; fix with\n" \
                         f"    {REGENERATE}\n{diff[:3000]}"
    assert sorted(p.name for p in PLUGIN_DIR.iterdir()) == ["generatedSchema.usda",
                                                            "plugInfo.json"]


def test_plugin_paths_are_relative():
    text = (PLUGIN_DIR / "plugInfo.json").read_text()
    assert "@PLUG_INFO" not in text
    assert '"LibraryPath": ""' in text and '"Root": "."' in text


@pytest.mark.parametrize("schema", sorted(CONTRACT))
def test_contract_attribute_names(schema):
    assert {s.name for s in schema_attributes(schema)} == CONTRACT[schema]


def test_every_schema_is_registered_and_codeless():
    assert is_registered()
    reg = Usd.SchemaRegistry()
    for schema in API_SCHEMAS:
        definition = reg.FindAppliedAPIPrimDefinition(schema)
        assert definition is not None, schema
        assert set(definition.GetPropertyNames()) == CONTRACT[schema]


def test_variability_types_and_tokens():
    for schema, names in CONTRACT.items():
        for name in names:
            spec = attribute_spec(name)
            assert spec.schema == schema
            assert spec.uniform == (name not in ANIMATABLE), name
    assert attribute_spec("lw:muscle:kind").allowed_tokens == KINDS
    assert attribute_spec("lw:muscle:contraction").allowed_tokens == CONTRACTIONS
    assert attribute_spec("lw:part:binding").allowed_tokens == PART_BINDINGS
    assert str(attribute_spec("lw:hbs:basePoints").type_name) == "point3d[]"
    assert str(attribute_spec("lw:hbs:offsets").type_name) == "double3[]"
    assert str(attribute_spec("lw:hbs:offsetIndices").type_name) == "int2[]"
    assert str(attribute_spec("lw:jaw:open").type_name) == "float"
    assert str(attribute_spec("lw:neck:rotate").type_name) == "float3"
    assert str(attribute_spec("lw:gaze").type_name) == "float2"
    assert attribute_spec("lw:hbs:basePoints").fallback is None
    assert attribute_spec("lw:muscle:activation").fallback == 0.0


@pytest.mark.skipif(not SCHEMA_SOURCE.exists(), reason="needs the source checkout")
def test_every_attribute_is_documented():
    layer = Sdf.Layer.OpenAsAnonymous(str(SCHEMA_SOURCE))
    glob = layer.GetPrimAtPath("/GLOBAL").customData
    assert glob["libraryName"] == "langwidere" and glob["skipCodeGeneration"] is True
    for schema in API_SCHEMAS:
        prim = layer.GetPrimAtPath(f"/{schema}")
        assert prim.documentation.strip(), schema
        for attr in prim.attributes:
            assert len(attr.documentation) > 20, attr.path
            assert ". " not in attr.documentation, f"{attr.path}: one sentence (userDocBrief)"


def _fresh_python(code: str, env: dict | None = None) -> str:
    full = dict(os.environ, PYTHONPATH=str(REPO), **(env or {}))
    full.pop("PXR_PLUGINPATH_NAME", None) if env is None else None
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=full, check=True, timeout=120)
    return res.stdout.strip()


def test_import_registers_without_env_var():
    code = ("import lw_usd.usd; from pxr import Usd; "
            "print(Usd.SchemaRegistry().FindAppliedAPIPrimDefinition('LwMuscleAPI') is not None)")
    assert _fresh_python(code) == "True"


def test_plugin_path_env_var_for_other_applications():
    code = ("from pxr import Usd; "
            "print(Usd.SchemaRegistry().FindAppliedAPIPrimDefinition('LwFaceAPI') is not None)")
    assert _fresh_python(code, {"PXR_PLUGINPATH_NAME": str(PLUGIN_DIR)}) == "True"


def test_late_import_warns_and_still_reads(tmp_path):
    from usd_fixtures import make_small_head

    path = tmp_path / "head.usda"
    lw_usd.usd.write_head(make_small_head(), path)
    code = ("import warnings; from pxr import Usd; "
            "Usd.Stage.CreateInMemory().DefinePrim('/A', 'Xform'); "
            "warnings.simplefilter('always'); "
            "import lw_usd.usd as lu; "
            "from lw_usd.usd.schema import is_registered; "
            f"h = lu.read_head({str(path)!r}); print(is_registered(), h.name, len(h.muscles))")
    full = dict(os.environ, PYTHONPATH=str(REPO))
    full.pop("PXR_PLUGINPATH_NAME", None)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=full, check=True, timeout=120)
    assert res.stdout.split() == ["False", "tiny", "2"]
    assert "PXR_PLUGINPATH_NAME" in res.stderr
