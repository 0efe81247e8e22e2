"""``lw bake`` end to end: inline and chunked shots, resume, determinism, safety (the
executors: test_bake_workers.py)."""

from __future__ import annotations

import os

import numpy as np
import pytest
from bake_helpers import bake_ok, tree_bytes

from pipeline.cli import main


def _points(path, t, prim="/Head/Skin", attr="points"):
    from pxr import Usd

    import lw_usd.usd  # noqa: F401 - registers the schemas

    stage = Usd.Stage.Open(str(path))
    return np.array(stage.GetPrimAtPath(prim).GetAttribute(attr).Get(t))


def _world(path, t, prim):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    return np.array(UsdGeom.Xformable(stage.GetPrimAtPath(prim)).ComputeLocalToWorldTransform(t))


def test_inline_and_chunked_shots_agree(small_shot_inputs, tmp_path):
    head, anim = small_shot_inputs
    bake_ok(head, anim, tmp_path / "one.usd")
    bake_ok(head, anim, tmp_path / "many.usd", "--chunk", "3")
    assert sorted(p.name for p in (tmp_path / "many.chunks").iterdir()) == [
        "chunk_000000_000002.usdc", "chunk_000003_000005.usdc", "chunk_000006_000006.usdc",
        "manifest.usda"]
    for t in range(7):
        a, b = _points(tmp_path / "one.usd", t), _points(tmp_path / "many.usd", t)
        assert a.shape == b.shape and np.array_equal(a, b)
        for prim in ("/Head/EyeL", "/Head/TeethLower"):
            assert np.array_equal(_world(tmp_path / "one.usd", t, prim),
                                  _world(tmp_path / "many.usd", t, prim))
    # the animation moves the skin, the jaw moves the lower teeth
    assert np.abs(_points(tmp_path / "many.usd", 6) - _points(tmp_path / "many.usd", 0)).max() > 0
    assert np.abs(_world(tmp_path / "many.usd", 6, "/Head/TeethLower")[3, :3]).max() > 0.1


def test_baked_points_equal_the_evaluator(small_shot_inputs, tmp_path):
    from usd_fixtures import make_small_performance

    from lw_usd.face.evaluate import make_head_evaluator
    from lw_usd.usd import read_head

    head, anim = small_shot_inputs
    bake_ok(head, anim, tmp_path / "s.usd", "--chunk", "2")
    ev = make_head_evaluator(read_head(head))
    perf = make_small_performance(7)
    acts = ev.activation_matrix(perf["muscles"], 7)
    block = ev.evaluate(acts, perf["jaw"], perf["neck"], perf["gaze"])
    for t in range(7):
        assert np.abs(_points(tmp_path / "s.usd", t) - block.points[t]).max() < 2e-5
        ext = _points(tmp_path / "s.usd", t, attr="extent")
        assert np.allclose(ext, block.extent[t])


@pytest.mark.parametrize("chunk", ["3", "100"])
def test_an_animation_at_another_rate_bakes_frame_for_frame(small_shot_inputs, tmp_path, chunk):
    """A 60 fps take (an ARKit capture) bakes each of its frames, as a 24 fps one with the same
    samples does: the shot plays at 60. The bake read it through a 24 fps root, which USD
    scales it to: the face played the take in its first 40% of frames, then held still."""
    from usd_fixtures import make_small_performance

    from lw_usd.usd import write_animation

    head, _ = small_shot_inputs
    shots = {}
    for fps in (24.0, 60.0):
        anim = tmp_path / f"anim{fps:g}.usda"
        write_animation(make_small_performance(9, fps=fps), anim)
        shots[fps] = tmp_path / f"s{fps:g}.usd"
        bake_ok(head, anim, shots[fps], "--chunk", chunk)
    from pxr import Usd

    assert Usd.Stage.Open(str(shots[60.0])).GetTimeCodesPerSecond() == 60.0
    for t in range(9):
        np.testing.assert_array_equal(_points(shots[24.0], t), _points(shots[60.0], t))
    assert not np.array_equal(_points(shots[60.0], 7), _points(shots[60.0], 8))


def test_fps_resamples_the_animation(small_shot_inputs, tmp_path):
    """--fps 48 of a 24 fps animation: the shot lasts as long (frames 0..16 for 0..8), its
    even frames are the animation's frames exactly, the odd ones lie between (linear, as USD
    interpolates), and the animation's own samples compose at the shot's rate. It used to
    retag the rate: the face played twice as fast as the animation's samples and sound."""
    from pxr import Usd
    from usd_fixtures import make_small_performance

    from lw_usd.usd import write_animation

    head, _ = small_shot_inputs
    anim = tmp_path / "anim.usda"
    write_animation(make_small_performance(9), anim)
    bake_ok(head, anim, tmp_path / "s24.usd", "--chunk", "4")
    bake_ok(head, anim, tmp_path / "s48.usd", "--chunk", "4", "--fps", "48")
    stage = Usd.Stage.Open(str(tmp_path / "s48.usd"))
    assert (stage.GetTimeCodesPerSecond(), stage.GetEndTimeCode()) == (48.0, 16.0)
    jaw = stage.GetPrimAtPath("/Head").GetAttribute("lw:jaw:open")
    assert jaw.GetTimeSamples()[-1] == 16.0 and jaw.Get(16.0) == pytest.approx(10.0)
    for k in range(9):
        np.testing.assert_array_equal(_points(tmp_path / "s48.usd", 2 * k),
                                      _points(tmp_path / "s24.usd", k))
    mid = _world(tmp_path / "s48.usd", 5, "/Head/TeethLower")
    lo, hi = (_world(tmp_path / "s24.usd", t, "/Head/TeethLower") for t in (2, 3))
    assert np.all(np.minimum(lo, hi) - 1e-9 <= mid) and np.all(mid <= np.maximum(lo, hi) + 1e-9)
    assert not np.allclose(mid, lo) and not np.allclose(mid, hi)
    bake_ok(head, anim, tmp_path / "part.usd", "--fps", "48", "--frames", "4:6")  # shot frames
    np.testing.assert_array_equal(_points(tmp_path / "part.usd", 4),
                                  _points(tmp_path / "s24.usd", 2))


def test_muscles_the_head_does_not_have_are_warned_of(small_shot_inputs, tmp_path, capsys):
    """A misspelt muscle (or another rig's) moved nothing without a word."""
    from usd_fixtures import make_small_performance

    from lw_usd.usd import write_animation

    head, anim = small_shot_inputs
    perf = make_small_performance(5)
    perf["muscles"]["ZygomaticMajr_L"] = perf["muscles"].pop("ZygomaticMajor_L")
    bad = tmp_path / "typo.usda"
    write_animation(perf, bad)
    assert main(["bake", str(head), str(bad), "-o", str(tmp_path / "s.usd"), "--quiet"]) == 0
    assert capsys.readouterr().err.strip() == (
        f"lw bake: warning: @{bad}@ drives muscles the head </Head> does not have, which move "
        f"nothing: ZygomaticMajr_L (the head's muscles: lw info HEAD)")
    assert main(["bake", str(head), str(anim), "-o", str(tmp_path / "t.usd"), "--quiet"]) == 0
    assert capsys.readouterr().err == ""


def test_the_animation_range_of_layers_at_two_rates(tmp_path):
    """The range is in the time codes of the first layer's rate: a 24 fps layer of 0..8 under
    a 60 fps one reaches 60 fps frame 20, as USD composes it under a 60 fps root."""
    from usd_fixtures import make_small_performance

    from lw_usd.usd import write_animation
    from lw_usd.usd.shot_io import animation_range

    write_animation(make_small_performance(9, fps=60.0), tmp_path / "a60.usda")
    write_animation(make_small_performance(9), tmp_path / "a24.usda")
    a60, a24 = tmp_path / "a60.usda", tmp_path / "a24.usda"
    assert animation_range([a60, a24]) == (0, 20, 60.0)
    assert animation_range([a24, a60]) == (0, 8, 24.0)
    assert animation_range([a60]) == (0, 8, 60.0)
    # a layer that says only framesPerSecond (some exporters): USD takes it for its rate
    from pxr import Sdf

    layer = Sdf.Layer.FindOrOpen(str(a60))
    layer.ClearTimeCodesPerSecond()
    layer.framesPerSecond = 60.0
    layer.Save()
    assert animation_range([a60, a24]) == (0, 20, 60.0)
    from lw_usd.usd.shot_io import compose_layers

    stage = compose_layers([a60, a24])
    assert stage.GetTimeCodesPerSecond() == 60.0
    jaw = stage.GetPrimAtPath("/Head").GetAttribute("lw:jaw:open")
    assert jaw.GetTimeSamples() == [float(f) for f in range(9)]   # not scaled to 0..3.2


@pytest.mark.parametrize("fps", ["0", "-24", "nan", "inf"])
def test_a_rate_that_is_no_rate_is_refused(small_shot_inputs, tmp_path, capsys, fps):
    """--fps 0 used to bake at the animation's rate without a word."""
    head, anim = small_shot_inputs
    out = tmp_path / "s.usd"
    assert main(["bake", str(head), str(anim), "-o", str(out), "--fps", fps]) == 2
    assert capsys.readouterr().err.strip() == (f"lw bake: error: --fps: expected a rate > 0, "
                                               f"got {float(fps)}")
    assert not out.exists()


def test_a_rig_of_an_animation_at_another_rate_keeps_its_frames(small_shot_inputs, tmp_path):
    from usd_fixtures import make_small_performance

    from lw_usd.usd import write_animation
    from lw_usd.usd.rig_io import read_rig

    head, _ = small_shot_inputs
    anim = tmp_path / "anim60.usda"
    write_animation(make_small_performance(9, fps=60.0), anim)
    assert main(["blendshapes", str(head), "--anim", str(anim), "-o", str(tmp_path / "r.usd"),
                 "--quiet"]) == 0
    rig = read_rig(tmp_path / "r.usd")
    assert rig["fps"] == 60.0 and list(rig["frames"]) == list(range(9))


def test_validate_is_clean_on_shots(small_shot_inputs, tmp_path):
    from lw_usd.usd import validate_stage

    head, anim = small_shot_inputs
    bake_ok(head, anim, tmp_path / "a.usd")
    bake_ok(head, anim, tmp_path / "b.usd", "--chunk", "4")
    bake_ok(head, anim, tmp_path / "c.usd", "--form", "cage")
    for name in ("a.usd", "b.usd", "c.usd"):
        errors = [f for f in validate_stage(tmp_path / name) if f.severity == "error"]
        assert not errors, [str(f) for f in errors]


def test_cage_form_is_the_finest_net(small_shot_inputs, tmp_path):
    from pxr import Usd, UsdGeom

    head, anim = small_shot_inputs
    bake_ok(head, anim, tmp_path / "c.usd", "--form", "cage")
    stage = Usd.Stage.Open(str(tmp_path / "c.usd"))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Head/Skin"))
    assert mesh.GetSubdivisionSchemeAttr().Get() == UsdGeom.Tokens.catmullClark
    pts = mesh.GetPointsAttr().Get(3)
    assert len(pts) == 72 * 4 * 4     # 3 levels: (18*4) x (4*4)
    assert max(mesh.GetFaceVertexIndicesAttr().Get()) == len(pts) - 1
    color = mesh.GetDisplayColorPrimvar()             # one per cage vertex, lips tinted
    assert color.GetInterpolation() == "vertex" and len(color.Get()) == len(pts)
    assert len({tuple(c) for c in color.Get()}) > 1


def test_resume_recomputes_only_missing_or_damaged_chunks(small_shot_inputs, tmp_path, capsys):
    head, anim = small_shot_inputs
    ref = tmp_path / "ref"
    ref.mkdir()
    bake_ok(head, anim, ref / "shot.usd", "--chunk", "2")
    out = tmp_path / "run"
    out.mkdir()
    bake_ok(head, anim, out / "shot.usd", "--chunk", "2")
    chunks = sorted((out / "shot.chunks").glob("chunk_*.usdc"))
    chunks[0].unlink()                                           # killed before writing
    chunks[2].write_bytes(chunks[2].read_bytes()[:100])         # damaged
    (out / "shot.usd").unlink()
    # a writer killed mid-save leaves its temporary file (named with its pid); a live one's stays
    import subprocess
    import sys

    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    dead = out / "shot.chunks" / f".{chunks[1].stem}.{gone}-0a1b2c.tmp.usdc"
    live = out / "shot.chunks" / f".{chunks[1].stem}.{os.getpid()}-0a1b2c.tmp.usdc"
    for p in (dead, live):
        p.write_bytes(b"partial")
    assert main(["bake", str(head), str(anim), "-o", str(out / "shot.usd"), "--chunk", "2",
                 "--json", "--quiet"]) == 0
    summary = capsys.readouterr().out
    assert '"chunks_reused": 2' in summary
    assert not dead.exists() and live.exists()
    live.unlink()
    assert tree_bytes(ref) == tree_bytes(out)


@pytest.mark.parametrize("extra, needle", [
    (("--frames", "5:2"), "A <= B"),
    (("--frames", "x"), "--frames"),
    (("--chunk", "0"), "--chunk"),
    (("--workers", "0"), "--workers"),
    (("--workers", "many"), "--workers"),
    (("--samples", "0"), "--samples"),
    (("--samples", "300"), "expected an integer in 1..256"),
    (("--scheduler", "tcp://127.0.0.1:1"), "scheduler"),
])
def test_bad_bake_arguments(small_shot_inputs, tmp_path, capsys, extra, needle):
    head, anim = small_shot_inputs
    assert main(["bake", str(head), str(anim), "-o", str(tmp_path / "x.usd"), *extra]) == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "x.usd").exists()


def test_output_must_be_a_usd_file_and_the_head_a_head(small_shot_inputs, tmp_path, capsys):
    head, anim = small_shot_inputs
    tmp_path = tmp_path / "out"
    tmp_path.mkdir()
    assert main(["bake", str(head), str(anim), "-o", str(tmp_path / "shot.txt")]) == 2
    assert "expected a file name ending in .usd, .usda, .usdc" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())
    # an animation layer given as the head: the message names that file, not the in-memory
    # stage composed from it
    assert main(["bake", str(anim), "-o", str(tmp_path / "shot.usd")]) == 2
    err = capsys.readouterr().err
    assert f"@{anim.absolute()}@: expected a prim with LwFaceAPI" in err and "anon:" not in err
    assert not list(tmp_path.iterdir())
    # a folder named like a shot: refused before any work (it used to bake every chunk first)
    (tmp_path / "dir.usd").mkdir()
    assert main(["bake", str(head), str(anim), "-o", str(tmp_path / "dir.usd")]) == 2
    assert "expected a file path, got a directory" in capsys.readouterr().err
    assert [p.name for p in tmp_path.iterdir()] == ["dir.usd"]


def test_workers_auto_is_up_to_one_per_usable_cpu_as_the_work_pays_for():
    from pipeline import bake, machine

    args = bake._parser().parse_args(["h.usda", "-o", "s.usd", "--workers", "auto"])
    cpus = machine.usable_cpus()               # the affinity, under any cgroup CPU quota
    assert args.workers == cpus >= 1 and isinstance(args.workers, bake.AutoWorkers)
    three = bake._parser().parse_args(["h.usda", "-o", "s.usd", "--workers", "3"]).workers
    assert three == 3 and not isinstance(three, bake.AutoWorkers)
    per = bake.AUTO_BYTES_PER_PROCESS
    assert bake.pool_size(3, 2, 0) == 3                   # a number asked for is kept
    auto = bake.AutoWorkers(4)
    assert [bake.pool_size(auto, 20, n * per) for n in (0, 1, 2, 3, 4, 9)] == [1, 1, 2, 3, 4, 4]
    assert bake.pool_size(auto, 2, 9 * per) == 2          # one process per chunk at most
    assert bake.pool_size(bake.AutoWorkers(1), 20, 9 * per) == 1


def test_refuses_to_overwrite_an_input(small_shot_inputs, capsys):
    head, anim = small_shot_inputs
    before = head.read_bytes()
    assert main(["bake", str(head), str(anim), "-o", str(head)]) == 2
    assert "overwrite" in capsys.readouterr().err
    assert head.read_bytes() == before


def test_a_file_given_twice_is_one_clear_error(small_shot_inputs, tmp_path, capsys):
    """The head given again as an animation layer, or one animation layer twice (another name
    of it too), cannot be sublayered twice: one line naming it, exit 2, nothing written. It
    was USD's traceback from assigning the sublayers."""
    head, anim = small_shot_inputs
    again = tmp_path / "again.usda"
    again.symlink_to(anim)
    for inputs, said in (([head, head], "is the head and also"),
                         ([head, anim, again], "twice as an animation layer")):
        out = tmp_path / "s.usd"
        assert main(["bake", *map(str, inputs), "-o", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert said in err and len(err.splitlines()) == 1 and "Traceback" not in err, err
        assert not out.exists() and not (tmp_path / "s.chunks").exists()


def test_frames_option_and_no_temp_files_left(small_shot_inputs, tmp_path):
    head, anim = small_shot_inputs
    bake_ok(head, anim, tmp_path / "s.usd", "--frames", "2:4", "--chunk", "2")
    from pxr import Usd

    stage = Usd.Stage.Open(str(tmp_path / "s.usd"))
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (2.0, 4.0)
    leftovers = [p for p in tmp_path.rglob("*") if ".tmp" in p.name]
    assert not leftovers
    assert os.listdir(tmp_path / "s.chunks")


def test_frames_past_the_animation_are_baked_with_a_warning(small_shot_inputs, tmp_path,
                                                             capsys):
    from pxr import Sdf

    head, anim = small_shot_inputs
    end = int(Sdf.Layer.FindOrOpen(str(anim)).endTimeCode)
    bake_ok(head, anim, tmp_path / "s.usd", "--frames", f"{end - 1}:{end + 2}")
    assert f"frames {end - 1}..{end + 2} reach past the animation's" in capsys.readouterr().err
    bake_ok(head, anim, tmp_path / "t.usd", "--frames", f"0:{end}")
    assert "warning" not in capsys.readouterr().err


def test_a_frame_range_of_more_than_a_million_frames_is_refused(small_shot_inputs, tmp_path,
                                                                  capsys):
    """A typo in --frames (0:99999999) would bake for days: refused, as lw anim refuses such a
    take, before any work."""
    head, anim = small_shot_inputs
    out = tmp_path / "s.usd"
    assert main(["bake", str(head), str(anim), "-o", str(out), "--frames", "0:99999999"]) == 2
    assert capsys.readouterr().err.strip() == (
        "lw bake: error: --frames: 0..99999999 is 100,000,000 frames; expected at most "
        "1,000,000: split a take that long into several shots")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["anim.usda", "head.usda"]


@pytest.mark.parametrize("chunk", ["100", "2"])
def test_a_bake_bigger_than_the_free_space_is_warned_of(small_shot_inputs, tmp_path, capsys,
                                                        monkeypatch, chunk):
    """When the frames to bake look bigger than the free space, one warning says so first
    (inline and chunked); the bake goes on (a shot that holds still takes less)."""
    import shutil
    from collections import namedtuple

    head, anim = small_shot_inputs
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(10**6, 10**6 - 5000, 5000))
    bake_ok(head, anim, tmp_path / "s.usd", "--frames", "0:5", "--chunk", chunk)
    err = capsys.readouterr().err
    assert err.count("warning") == 1
    assert "lw bake: warning: 6 frames may take up to about " in err
    assert "has 5 KB free" in err
    monkeypatch.undo()
    bake_ok(head, anim, tmp_path / "t.usd", "--frames", "0:5", "--chunk", chunk)
    assert "warning" not in capsys.readouterr().err


def test_activations_out_of_range_are_clamped_with_one_warning_line(small_shot_inputs,
                                                                     tmp_path, capsys):
    """An animation whose activations leave [0, 1] bakes clamped, with one warning line for
    the take (it was Python's warning, file, line and source, for every block of frames)."""
    from pxr import Sdf

    head, anim = small_shot_inputs
    layer = Sdf.Layer.FindOrOpen(str(anim))
    specs = []
    layer.Traverse("/", lambda p: specs.append(p) if p.name == "lw:muscle:activation" else None)
    for t in layer.ListTimeSamplesForPath(specs[0]):
        layer.SetTimeSample(specs[0], t, 1.7)
    out = tmp_path / "hot.usda"
    layer.Export(str(out))
    muscle = specs[0].GetPrimPath().name
    for chunk in ("100", "2"):
        bake_ok(head, out, tmp_path / f"s{chunk}.usd", "--chunk", chunk)
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [f"lw bake: warning: activations outside [0, 1] clamped for muscle(s) "
                       f"{muscle} (range seen [0, 1.7])"]


def test_missing_or_damaged_chunks_are_named_by_validate_and_preview(small_shot_inputs,
                                                                     tmp_path, capsys):
    head, anim = small_shot_inputs
    shot = tmp_path / "s.usd"
    bake_ok(head, anim, shot, "--frames", "0:5", "--chunk", "2")
    chunks = sorted((tmp_path / "s.chunks").glob("chunk_*.usdc"))
    chunks[1].unlink()                                   # frames 2..3
    chunks[2].write_bytes(b"not a crate file")           # frames 4..5
    capsys.readouterr()
    assert main(["validate", str(shot)]) == 1
    out = capsys.readouterr().out
    assert f"[lw:valueClips] @{chunks[1]}@: the value clip of frames 2..3 (of </Head>) is " \
           "missing; rerun lw bake to recompute it" in out
    assert f"@{chunks[2]}@: the value clip of frames 4..5 (of </Head>) cannot be read" in out
    for frame, chunk in (("3", chunks[1]), ("4", chunks[2])):
        assert main(["preview", str(shot), "-o", str(tmp_path / "p.png"),
                     "--frames", frame]) == 2
        assert f"lw preview: error: @{chunk}@: the value clip of frames" in capsys.readouterr().err
    assert not (tmp_path / "p.png").exists()
    assert main(["preview", str(shot), "-o", str(tmp_path / "p.png"), "--frames", "1"]) == 0
    bake_ok(head, anim, shot, "--frames", "0:5", "--chunk", "2")      # the rerun mends it
    assert main(["validate", str(shot)]) == 0


def test_usd_warnings_are_printed_once_each_after_the_command(small_shot_inputs, tmp_path,
                                                                capfd):
    """pxr's C++ warnings (several lines each, straight to stderr) come out as one line each."""
    head, anim = small_shot_inputs
    shot = tmp_path / "s.usd"
    bake_ok(head, anim, shot, "--frames", "0:3", "--chunk", "2")
    next((tmp_path / "s.chunks").glob("chunk_000002_*.usdc")).unlink()
    capfd.readouterr()
    assert main(["info", str(shot)]) == 0
    err = capfd.readouterr().err
    assert "Warning: in" not in err
    lines = [x for x in err.splitlines() if x.startswith("lw info: USD: ")]
    assert len(lines) == 1 and "Unable to open clip layer" in lines[0]


def test_a_bake_at_another_density_authors_its_own_topology(small_shot_inputs, tmp_path):
    """--samples other than the head's: the skin's faces, st and neutral points come with the
    shot (they used to stay the head asset's, indexing past the baked points)."""
    from pxr import Usd, UsdGeom

    from lw_usd.usd import validate_stage

    head, anim = small_shot_inputs                           # the head: 3 samples per patch
    for chunk in ("1", "100"):                               # value clips, and inline
        shot = tmp_path / f"s{chunk}.usd"
        bake_ok(head, anim, shot, "--samples", "5", "--chunk", chunk)
        baked = Usd.Stage.Open(str(shot))
        mesh = UsdGeom.Mesh(baked.GetPrimAtPath("/Head/Skin"))
        n = (18 * 5) * (4 * 5)
        idx = np.asarray(mesh.GetFaceVertexIndicesAttr().Get())
        assert len(mesh.GetPointsAttr().Get(2)) == n == idx.max() + 1
        assert len(mesh.GetNormalsAttr().Get(2)) == n and len(mesh.GetPointsAttr().Get()) == n
        assert len(UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st").Get()) == n
        color = mesh.GetDisplayColorPrimvar()          # the asset's has one per asset point
        assert color.GetInterpolation() == "vertex" and len(color.Get()) == n
        assert mesh.GetSubdivisionSchemeAttr().Get() == "none"
        assert validate_stage(shot) == []
    # the validator sees a shot whose samples do not fit the topology it composes: 2 samples
    # per patch (288 points) under the asset's faces (648 points)
    bake_ok(head, anim, tmp_path / "s2.usd", "--samples", "2")
    stage = Usd.Stage.Open(str(tmp_path / "s2.usd"))
    asset_stage = Usd.Stage.Open(str(head))
    asset = UsdGeom.Mesh(asset_stage.GetPrimAtPath("/Head/Skin"))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Head/Skin"))
    mesh.GetFaceVertexIndicesAttr().Set(asset.GetFaceVertexIndicesAttr().Get())
    mesh.GetFaceVertexCountsAttr().Set(asset.GetFaceVertexCountsAttr().Get())
    mesh.GetPointsAttr().Set(asset.GetPointsAttr().Get())
    stage.GetRootLayer().Export(str(tmp_path / "bad.usd"))
    found = validate_stage(tmp_path / "bad.usd")
    assert any(f.rule == "lw:meshTopology" and "faceVertexIndices" in f.message for f in found)


def test_chunked_cage_and_other_density_shots_animate(small_shot_inputs, tmp_path):
    """The topology defaults of a chunked shot live in SHOT.chunks/skin.usdc: in the root layer
    they were stronger than its value clips, so every frame showed the neutral cage (and the
    normals of a mesh at another density were blocked)."""
    from pxr import Usd, UsdGeom

    head, anim = small_shot_inputs
    for extra in (("--form", "cage"), ("--samples", "5")):
        values = {}
        for chunk in ("2", "100"):
            shot = tmp_path / f"{extra[1]}_{chunk}.usd"
            bake_ok(head, anim, shot, "--chunk", chunk, *extra)
            stage = Usd.Stage.Open(str(shot))
            mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Head/Skin"))
            values[chunk] = [(np.asarray(mesh.GetPointsAttr().Get(t)),
                              mesh.GetNormalsAttr().Get(t)) for t in (0, 3, 6)]
        (p0, n0), (p3, n3), _ = values["2"]
        assert np.abs(p3 - p0).max() > 1e-3                   # it moves
        for (pc, nc), (pi, ni) in zip(values["2"], values["100"]):
            assert np.array_equal(pc, pi)                      # chunked == inline
            assert (nc is None) == (ni is None) == (extra[1] == "cage")
            if nc is not None:
                assert np.array_equal(np.asarray(nc), np.asarray(ni))
    assert (tmp_path / "cage_2.chunks" / "skin.usdc").is_file()
    bake_ok(head, anim, tmp_path / "cage_2.usd", "--chunk", "2")     # the mesh again: gone
    assert not (tmp_path / "cage_2.chunks" / "skin.usdc").exists()


def test_compiled_kernels_and_numpy_bake_the_same_bytes(small_shot_inputs, tmp_path):
    """A machine with the compiled kernels and one without write the same shot (a cluster may
    mix them): `lw bake` with LW_KERNELS=off against the default, in fresh processes."""
    import subprocess
    import sys

    from lw_usd.hbspline.hierarchy import _kernels

    if _kernels is None:
        pytest.skip("compiled kernels not built")
    head, anim = small_shot_inputs
    shots = {}
    for mode in ("on", "off"):
        out = tmp_path / mode / "shot.usd"
        out.parent.mkdir()
        env = dict(os.environ, LW_KERNELS="1" if mode == "on" else "off")
        subprocess.run([sys.executable, "-m", "pipeline", "bake", str(head), str(anim), "-o",
                        str(out), "--chunk", "3", "--quiet"], check=True, env=env)
        shots[mode] = tree_bytes(out.parent)
    assert len(shots["on"]) == 5 and shots["on"] == shots["off"]


def test_bake_help_names_its_environment():
    from pipeline import bake

    out = " ".join(bake._parser().format_help().split())
    assert "LW_CACHE_DIR=DIR" in out and "~/.cache/langwidere" in out and "LW_KERNELS=off" in out


def test_a_full_disk_is_one_short_line_and_leaves_nothing(small_shot_inputs, tmp_path,
                                                          monkeypatch, capsys):
    """pxr reports a full disk once per array it could not write; the bake says it once, with
    the free space, exits 2, and leaves neither a temporary file nor an empty chunk folder."""
    from pxr import Sdf, Tf

    from pipeline.cli import main

    head, anim = small_shot_inputs

    def full(self, path, *a, **k):               # crate's writer: one error per array
        open(path, "wb").write(b"partial")
        raise Tf.ErrorException("".join(
            f"\n\tError in 'w' at line {i} in file crateFile.cpp : 'Error occurred writing "
            "file: No space left on device'" for i in range(50)))

    monkeypatch.setattr(Sdf.Layer, "Export", full)
    out = tmp_path / "out" / "s.usd"
    out.parent.mkdir()
    assert main(["bake", str(head), str(anim), "-o", str(out), "--chunk", "3", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and len(err) < 300, err
    assert "no space left on device" in err and "MB free in" in err
    assert list(out.parent.iterdir()) == []       # no chunk folder, no temporary file


def test_usd_errors_are_said_once_each():
    from pxr import Tf

    from lw_usd.usd.stage_io import tf_message

    text = ("\n\tError in 'f' at line 1 in file x.cpp : 'a'" * 5
            + "\n\tError in 'f' at line 2 in file x.cpp : 'b'"
            + "".join(f"\n\tError in 'f' at line 3 in file x.cpp : 'e{i}'" for i in range(4)))
    assert tf_message(Tf.ErrorException(text)) == "a; b; e0 (and 3 more USD error(s))"


def test_a_second_bake_of_the_same_shot_stops_at_once(small_shot_inputs, tmp_path, capsys,
                                                      package_env):
    """While one process writes a shot, another `lw bake` of it exits 2 naming the holder and
    touches nothing; a killed holder holds nothing; the lock file goes with its holder."""
    import signal
    import subprocess
    import sys

    from pipeline import bake
    from pipeline.cli import main
    from pipeline.common import output_lock

    head, anim = small_shot_inputs
    out = tmp_path / "s.usd"
    argv = ["bake", str(head), str(anim), "-o", str(out), "--chunk", "3", "--quiet"]
    with output_lock(out):
        assert (tmp_path / ".s.usd.lock").exists()
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "another lw bake" in err and f"pid {os.getpid()}" in err
        assert not out.exists() and not bake.chunk_folder(out).exists()
    assert not (tmp_path / ".s.usd.lock").exists()
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from pipeline.common import output_lock\n"
         f"with output_lock({str(out)!r}):\n    print('held', flush=True); time.sleep(60)"],
        stdout=subprocess.PIPE, text=True, cwd=tmp_path, env=package_env)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert main(argv) == 2
        holder.send_signal(signal.SIGKILL)
        holder.wait(10)
    finally:
        holder.kill()
    assert (tmp_path / ".s.usd.lock").exists()          # left by the killed holder, unlocked
    assert main(argv) == 0
    assert out.exists() and not (tmp_path / ".s.usd.lock").exists()


def test_a_folder_that_cannot_be_written_is_one_line(small_shot_inputs, tmp_path, monkeypatch,
                                                     capsys):
    from pipeline import common
    from pipeline.cli import main

    head, anim = small_shot_inputs
    real_open = os.open

    def denied(path, *a, **k):
        if str(path).endswith(".lock"):
            raise PermissionError(13, "Permission denied")
        return real_open(path, *a, **k)

    monkeypatch.setattr(common.os, "open", denied)
    out = tmp_path / "s.usd"
    assert main(["bake", str(head), str(anim), "-o", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith(f"cannot write in {tmp_path} (Permission denied)"), err
    assert len(err.splitlines()) == 1 and not out.exists()



def test_info_says_how_a_shot_was_baked(small_shot_inputs, tmp_path, capsys):
    """lw info on a shot: the form, how many frames, and whether they are in chunk files
    (value clips) or in the root layer; on a head: what wrote it, and no frame range."""
    from lw_usd.usd import describe_stage

    head, anim = small_shot_inputs
    bake_ok(head, anim, tmp_path / "c.usd", "--frames", "0:4", "--chunk", "2")
    bake_ok(head, anim, tmp_path / "i.usd", "--frames", "1:3", "--form", "cage")
    c, i = describe_stage(tmp_path / "c.usd")["bake"], describe_stage(tmp_path / "i.usd")["bake"]
    assert (c["form"], c["frames"], c["chunks"]) == ("mesh", 5, 3)
    assert (i["form"], i["frames"], i["chunks"]) == ("cage", 3, 0)
    assert len(c["key"]) > 8 and c["key"] != i["key"]
    capsys.readouterr()
    assert main(["info", str(tmp_path / "c.usd")]) == 0
    assert "mesh form, 5 frames in 3 chunk files (value clips)" in capsys.readouterr().out
    assert main(["info", str(tmp_path / "i.usd")]) == 0
    assert "cage form, 3 frames in the root layer" in capsys.readouterr().out
    assert main(["info", str(head)]) == 0
    out = capsys.readouterr().out
    assert "no frame range" in out and "written by lw_usd.usd.write_head" in out
    assert c["chunksUnreadable"] == 0
    sorted((tmp_path / "c.chunks").glob("chunk_*.usdc"))[1].unlink()    # a chunk lost
    assert describe_stage(tmp_path / "c.usd")["bake"]["chunksUnreadable"] == 1
    assert main(["info", str(tmp_path / "c.usd")]) == 0
    assert ("3 chunk files (value clips), 1 of them missing or damaged (run lw bake again"
            in capsys.readouterr().out)


def test_a_head_given_as_an_animation_layer_is_refused(small_shot_inputs, tmp_path, capsys):
    """HEAD and ANIM swapped would bake a still face (the head's defaults, now the stronger
    layer, hide the animation's samples): refused in one line naming both files, nothing
    written. A HEAD that brings the head in through its own sublayers (a wrapper, a shot) or
    a reference is a head."""
    head, anim = small_shot_inputs
    out = tmp_path / "out"
    out.mkdir()
    assert main(["bake", str(anim), str(head), "-o", str(out / "s.usd"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "are the two swapped?" in err
    assert f"@{anim}@: defines no head" in err and str(head) in err
    assert list(out.iterdir()) == []
    wrap = tmp_path / "wrap.usda"
    wrap.write_text('#usda 1.0\n(\n    subLayers = [@./head.usda@]\n)\n')
    ref = tmp_path / "ref.usda"
    ref.write_text('#usda 1.0\n(\n    defaultPrim = "Head"\n)\n\n'
                   'def "Head" (\n    prepend references = @./head.usda@\n)\n{\n}\n')
    for h in (wrap, ref):
        bake_ok(h, anim, out / f"{h.stem}.usd", "--frames", "0:1")


def test_a_file_system_without_locks_bakes_with_one_warning(small_shot_inputs, tmp_path,
                                                            capsys, monkeypatch):
    """Where the shot's folder cannot lock files (some NFS mounts: flock fails with ENOLCK),
    the bake goes on and says once that a second bake would not be stopped; other lock
    failures are not hidden."""
    import errno

    fcntl = pytest.importorskip("fcntl")

    def no_locks(fd, op):
        raise OSError(errno.ENOLCK, os.strerror(errno.ENOLCK))

    monkeypatch.setattr(fcntl, "flock", no_locks)
    head, anim = small_shot_inputs
    out = tmp_path / "nfs" / "s.usd"
    out.parent.mkdir()
    assert main(["bake", str(head), str(anim), "-o", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot lock files" in err[0] and str(out) in err[0]
    assert out.exists() and not (out.parent / ".s.usd.lock").exists()

    def broken(fd, op):
        raise OSError(errno.EBADF, os.strerror(errno.EBADF))

    monkeypatch.setattr(fcntl, "flock", broken)
    assert main(["bake", str(head), str(anim), "-o", str(out), "--quiet"]) == 2
    assert "cannot lock" in capsys.readouterr().err


def test_a_file_where_the_chunk_folder_goes_is_one_line(small_shot_inputs, tmp_path, capsys):
    head, anim = small_shot_inputs
    (tmp_path / "s.chunks").write_text("not a folder")
    assert main(["bake", str(head), str(anim), "-o", str(tmp_path / "s.usd"), "--chunk", "2",
                 "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "expected the folder of s.usd's chunks, got a file" in err
    assert (tmp_path / "s.chunks").read_text() == "not a folder"
    assert not (tmp_path / "s.usd").exists()


def test_an_animation_of_another_prim_is_said(small_shot_inputs, tmp_path, capsys):
    """An animation layer written for another head prim path moves nothing: the bake says so
    once, naming the layer, the prims it animates and the head."""
    from usd_fixtures import make_small_performance

    from lw_usd.usd import write_animation

    head, anim = small_shot_inputs
    other = tmp_path / "other.usda"
    write_animation(make_small_performance(3), other, head_prim="/Other")
    capsys.readouterr()
    bake_ok(head, other, tmp_path / "s.usd")
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert f"@{other}@ animates </Other>, not the head </Head>" in line
    bake_ok(head, anim, tmp_path / "t.usd")
    assert capsys.readouterr().err == ""
