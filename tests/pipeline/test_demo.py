"""``lw demo`` end to end on the built-in head (short performance)."""

from __future__ import annotations

import json

from pipeline.cli import main


def test_demo_writes_everything_and_it_validates(tmp_path, capsys):
    from lw_usd.render import read_image
    from lw_usd.usd import validate_stage

    out = tmp_path / "demo"
    assert main(["demo", "-o", str(out), "--duration", "2", "--quiet", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    for name in ("head.usda", "anim.usda", "shot.usd", "rig.usd", "preview.png"):
        assert (out / name).is_file(), name
    assert summary["frames"] == 49
    for name in ("head.usda", "anim.usda", "shot.usd", "rig.usd"):
        errors = [f for f in validate_stage(out / name) if f.severity == "error"]
        assert not errors, (name, [str(f) for f in errors])
    img = read_image(out / "preview.png")
    assert img.std() > 0.02


def test_demo_refuses_a_file_as_folder(tmp_path, capsys):
    f = tmp_path / "x"
    f.write_text("not a folder")
    assert main(["demo", "-o", str(f)]) == 2
    assert "not a folder" in capsys.readouterr().err


def test_demo_folder_under_a_file_is_one_line(tmp_path, capsys):
    f = tmp_path / "x"
    f.write_text("not a folder")
    assert main(["demo", "-o", str(f / "sub")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "cannot make the folder" in err
