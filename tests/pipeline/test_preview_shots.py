"""``lw preview`` of baked shots: shaded frames, contact sheets, progress, the limit surface of
a cage shot, batches of frames and frames outside the shot (split from test_bake.py)."""

from __future__ import annotations

import numpy as np
from bake_helpers import bake_ok

from pipeline.cli import main


def test_preview_shows_progress_unless_quiet(small_shot_inputs, tmp_path, capsys):
    """Rendering many frames takes a while: progress on stderr, as lw bake; --quiet: none."""
    head, anim = small_shot_inputs
    bake_ok(head, anim, tmp_path / "s.usd")
    args = ["preview", str(tmp_path / "s.usd"), "-o", str(tmp_path / "p.png"), "--frames",
            "0:6:2", "--size", "32x32"]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "render 4/4 frames" in err and "ETA" in err
    assert main([*args, "--quiet"]) == 0
    assert capsys.readouterr().err == ""


def test_preview_of_a_cage_shot_draws_its_limit_surface(small_shot_inputs, tmp_path):
    """A ``--form cage`` shot is a catmullClark control net: the preview draws the surface at
    its limit points, which are the mesh form's points at the finest knots (here 4 samples
    per patch on the 3-level head), not the net itself."""
    from lw_usd.render import catmull_clark_limit
    from lw_usd.usd.shot_io import read_shot_geometry

    head, anim = small_shot_inputs
    bake_ok(head, anim, tmp_path / "cage.usd", "--form", "cage")
    bake_ok(head, anim, tmp_path / "mesh.usd", "--samples", "4")
    cage = read_shot_geometry(tmp_path / "cage.usd", [3.0]).meshes[0]
    mesh = read_shot_geometry(tmp_path / "mesh.usd", [3.0]).meshes[0]
    assert cage["name"] == mesh["name"] == "Skin" and cage["subdivision"] == "catmullClark"
    limit = catmull_clark_limit(cage["counts"], cage["indices"], cage["points"].shape[1])
    net = cage["points"][0].astype(np.float64)
    assert np.abs(limit @ net - mesh["points"][0]).max() < 1e-4
    assert np.abs(net - mesh["points"][0]).max() > 0.05            # the net itself is not
    assert main(["preview", str(tmp_path / "cage.usd"), "-o", str(tmp_path / "c.png"),
                 "--frames", "3", "--size", "48x48", "--quiet"]) == 0


def test_preview_of_a_shot(small_shot_inputs, tmp_path):
    from lw_usd.render import read_image

    head, anim = small_shot_inputs
    bake_ok(head, anim, tmp_path / "s.usd", "--chunk", "3")
    assert main(["preview", str(tmp_path / "s.usd"), "-o", str(tmp_path / "p.png"),
                 "--frames", "0:6:2", "--size", "64x64"]) == 0
    img = read_image(tmp_path / "p.png")
    assert img.shape[0] >= 128 and img.std() > 0.01
    assert main(["preview", str(tmp_path / "s.usd"), "-o", str(tmp_path / "f.###.png"),
                 "--frames", "1,3", "--size", "32x32"]) == 0
    assert (tmp_path / "f.001.png").is_file() and (tmp_path / "f.003.png").is_file()


def test_preview_of_many_frames_reads_them_in_batches_alike(small_shot_inputs, tmp_path,
                                                            monkeypatch):
    """A long frame list is read BATCH frames at a time, with one camera for all: the same
    picture as reading them at once."""
    from pipeline import preview

    head, anim = small_shot_inputs
    bake_ok(head, anim, tmp_path / "s.usd")
    args = ["preview", str(tmp_path / "s.usd"), "--frames", "0:6", "--size", "32x32"]
    assert main([*args, "-o", str(tmp_path / "once.png")]) == 0
    monkeypatch.setattr(preview, "BATCH", 2)
    assert main([*args, "-o", str(tmp_path / "batched.png")]) == 0
    assert (tmp_path / "once.png").read_bytes() == (tmp_path / "batched.png").read_bytes()


def test_preview_refuses_frames_outside_the_shot(small_shot_inputs, tmp_path, capsys):
    head, anim = small_shot_inputs
    bake_ok(head, anim, tmp_path / "s.usd", "--frames", "0:4")
    assert main(["preview", str(tmp_path / "s.usd"), "-o", str(tmp_path / "p.png"),
                 "--frames", "3:9"]) == 2
    assert "--frames: 5, 6, 7, ... outside the frames of" in capsys.readouterr().err
    assert not (tmp_path / "p.png").exists()
    assert main(["preview", str(tmp_path / "s.usd"), "-o", str(tmp_path / "p.png"),
                 "--frames", "0:4", "--size", "8192x8192"]) == 2   # 5 x 64 MP held at once
    assert "make a 320-megapixel sheet; expected at most 256" in capsys.readouterr().err
    assert not (tmp_path / "p.png").exists()


def test_preview_refuses_an_image_type_it_cannot_write_before_rendering(small_shot_inputs,
                                                                        tmp_path, capsys,
                                                                        monkeypatch):
    """A .jpg (or a per-frame pattern ending in .tif) is refused at once: before, the frames
    were rendered and then the write said the extension was unknown."""
    from pipeline import preview

    head, anim = small_shot_inputs
    bake_ok(head, anim, tmp_path / "s.usd", "--frames", "0:4")

    def no_render(*a, **k):
        raise AssertionError("rendered before the output was checked")

    monkeypatch.setattr(preview, "_images", no_render)
    for out in ("p.jpg", "p.####.tif"):
        assert main(["preview", str(tmp_path / "s.usd"), "-o", str(tmp_path / out)]) == 2
        err = capsys.readouterr().err
        assert f"@{tmp_path / out}@: expected a file name ending in .png, .exr" in err, err
    assert not list(tmp_path.glob("p.*"))                  # nothing written
