"""``lw blendshapes`` end to end on a small head: sets, names, report, solve, user errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline import blendshapes
from pipeline.cli import main as lw


def _head():
    from lw_usd.face.model import Bones, Head, MeshPart
    from lw_usd.hbspline import make_hierarchy
    from lw_usd.muscles.model import make_muscle

    u = np.arange(18) * (2 * np.pi / 18)
    v = np.arange(4) * (2 * np.pi / 4)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    ring = 10.0 + 4.0 * np.cos(vv)
    base = np.stack([ring * np.cos(uu), 4.0 * np.sin(vv), ring * np.sin(uu)], -1)
    hs = make_hierarchy(base, levels=3, periodic=(True, True))
    muscles = (
        make_muscle("ZygomaticMajor_L", "fan", contraction="typeI", level=1,
                    attachment_level=0, attachment=(2.0, 1.0), insertion=(3.5, 1.25),
                    angle=35.0, width=0.3, length=1.4, skin_thickness=0.6),
        make_muscle("OrbicularisOculiPalpebral_L", "sphincter", contraction="typeII", level=2,
                    attachment_level=0, attachment=(5.0, 2.0), insertion=(5.5, 2.0),
                    width=0.6, length=1.5, foci=((5.0, 2.0), (6.0, 2.25))),
    )
    jw = np.zeros((18, 4))
    jw[0:4] = 1.0
    bones = Bones(jaw_weights=jw, neck_weights=np.ones((18, 4)),
                  jaw_pivot=np.array([0.0, -2.0, -3.0]), jaw_axis=np.array([1.0, 0.0, 0.0]),
                  jaw_forward=0.25, neck_pivot=np.array([0.0, -8.0, -2.0]),
                  eye_centers=np.array([[3.0, 4.0, 9.0], [-3.0, 4.0, 9.0]]))
    tet = np.array([[0, 0, 1], [0.94, 0, -0.33], [-0.47, 0.82, -0.33], [-0.47, -0.82, -0.33]])
    faces = np.array([0, 1, 2, 0, 2, 3, 0, 3, 1, 1, 3, 2], np.int32)
    parts = tuple(MeshPart(n, tet * 0.5 + c, np.full(4, 3, np.int32), faces,
                           np.full((4, 3), 0.9, np.float32), b)
                  for n, c, b in (("EyeL", (3, 4, 9), "eye_L"), ("EyeR", (-3, 4, 9), "eye_R"),
                                  ("TeethLower", (0, -0.5, 8), "jaw")))
    return Head(name="cli", surface=hs, muscles=muscles, landmarks={}, bones=bones,
                parts=parts, samples_per_patch=4)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    from lw_usd.usd import write_animation, write_head

    d = tmp_path_factory.mktemp("bs")
    head = _head()
    write_head(head, d / "head.usda")
    t = np.linspace(0, 1, 8)
    write_animation({"fps": 24.0, "frames": np.arange(8.0),
                     "muscles": {"ZygomaticMajor_L": t, "OrbicularisOculiPalpebral_L": 1 - t},
                     "jaw": 15 * t, "neck": np.zeros((8, 3)),
                     "gaze": np.stack([4 * t, 0 * t], -1)}, d / "anim.usda")
    return d, head


def test_default_rig_and_report(files, capsys):
    d, _ = files
    rc = blendshapes.main([str(d / "head.usda"), "--anim", str(d / "anim.usda"), "-o",
                           str(d / "rig.usd"), "--report", str(d / "rep.json"), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    rep = json.loads((d / "rep.json").read_text())
    assert rep["within_tolerance"] and rep["max_error_cm"] <= 0.05
    assert len(rep["with_correctives"]["frame_max_cm"]) == 8
    assert len(rep["with_correctives"]["frame_rms_cm"]) == 8
    assert summary["shapes"] == 3 and summary["shapes_total"] == 3 + summary["correctives"]
    from lw_usd.usd.rig_io import read_rig

    back = read_rig(d / "rig.usd")
    assert back["names"][:3] == ["ZygomaticMajor_L", "OrbicularisOculiPalpebral_L", "jawOpen"]


def test_corrective_inbetweens(files):
    from lw_usd.usd.rig_io import read_rig

    d, _ = files
    out = {}
    for mode in ("auto", "0"):
        rig = d / f"rig_ci_{mode}.usd"
        assert blendshapes.main([str(d / "head.usda"), "--anim", str(d / "anim.usda"), "-o",
                                 str(rig), "--quiet", "--corrective-inbetweens", mode,
                                 "--report", str(d / f"ci_{mode}.json")]) == 0
        rep = json.loads((d / f"ci_{mode}.json").read_text())
        back = read_rig(rig)
        corr = [(v, back["weights"][:, back["names"].index(k)].max())
                for k, v in back["shapes"].items() if v["drivers"]]
        assert len(corr) == rep["correctives"] >= 1
        assert back["info"]["corrective_inbetweens"] == mode
        out[mode] = (rep, corr)
    rep, corr = out["auto"]
    assert rep["corrective_inbetweens"] == sum(len(c["inbetweens"]) for c, _ in corr) > 0
    for c, peak in corr:       # below a peak near 1, the offsets hold from the peak to 1
        if peak < 0.95:
            assert np.isclose(c["inbetweens"][-1][0], peak, atol=1e-4)
            assert np.array_equal(c["offsets"], c["inbetweens"][-1][1])
    rep, corr = out["0"]
    assert rep["corrective_inbetweens"] == 0 and not any(c["inbetweens"] for c, _ in corr)


def test_quiet_call_like_the_demo(files, capsys):
    d, _ = files
    assert blendshapes.main([str(d / "head.usda"), "--anim", str(d / "anim.usda"), "-o",
                             str(d / "demo_rig.usd"), "--quiet"]) == 0
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""


@pytest.mark.parametrize("set_name, names, expect", [
    ("arkit", "apple", "eyeBlinkLeft"), ("arkit", "suffix", "eyeBlink_L"),
    ("arkit", "pascal", "EyeBlinkLeft"), ("facs", "apple", "AU45"),
    ("visemes", "apple", "viseme_PP")])
def test_sets_and_names(files, set_name, names, expect):
    from lw_usd.usd.rig_io import read_rig

    d, _ = files
    out = d / f"rig_{set_name}_{names}.usda"
    assert blendshapes.main([str(d / "head.usda"), "--anim", str(d / "anim.usda"), "-o",
                             str(out), "--set", set_name, "--names", names, "--quiet",
                             "--inbetweens", "2", "--correctives", "off"]) == 0
    back = read_rig(out)
    assert expect in back["names"]
    if set_name == "arkit":
        assert len(back["names"]) == 52
    assert np.all((back["weights"] >= 0) & (back["weights"] <= 1))


def test_solve_from_a_point_cache(files, tmp_path):
    from lw_usd.face.evaluate import make_head_evaluator
    from lw_usd.usd.rig_io import read_rig
    from lw_usd.usd.shot_io import ChunkData, write_shot

    d, head = files
    ev = make_head_evaluator(head)
    w = np.array([[0.0, 0.0], [0.3, 0.0], [0.8, 0.5], [0.0, 0.0]])
    jaw = np.array([0.0, 0.0, 0.0, 12.0])
    fb = ev.evaluate(w, jaw, np.zeros((4, 3)), np.zeros((4, 2)))
    shot = tmp_path / "cache.usd"
    write_shot(shot, sublayers=[], frames=np.arange(4.0), fps=24.0,
               inline=ChunkData(np.arange(4.0), fb.points, fb.normals, fb.extent, {}))
    out = tmp_path / "solved.usd"
    assert blendshapes.main([str(d / "head.usda"), "--solve", str(shot), "-o", str(out),
                             "--quiet", "--report", str(tmp_path / "r.json")]) == 0
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["max_error_cm"] <= 0.05
    back = read_rig(out)
    got = back["weights"][:, :3]
    assert np.abs(got[:, :2] - w).max() < 0.02
    assert np.abs(got[:, 2] * back["info"]["jawDegrees"] - jaw).max() < 0.5


@pytest.mark.parametrize("extra, needle", [
    (["--inbetweens", "many"], "--inbetweens"),
    (["--tolerance", "0"], "--tolerance"),
    (["--set", "blender"], "invalid choice"),
    (["--corrective-inbetweens", "3"], "invalid choice"),
    (["--solve", "nope.usd"], "--anim and --solve"),
    (["--smoothing", "nan"], "--smoothing"),
    (["--smoothing", "-1"], "--smoothing"),
    (["--fit-frames", "0"], "--fit-frames: expected an integer >= 1, got 0"),
    (["--fit-frames", "half"], "--fit-frames"),
])
def test_user_errors_exit_2(files, capsys, extra, needle):
    d, _ = files
    rc = lw(["blendshapes", str(d / "head.usda"), "--anim", str(d / "anim.usda"), "-o",
             str(d / "bad.usd"), *extra])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


def test_fit_frames_fits_a_long_take_to_a_sample(files, capsys):
    """A take longer than --fit-frames: the correctives from a sample, the errors of every
    frame, the progress counting every evaluation of the exact frames."""
    d, _ = files
    out = d / "fit4.usd"
    assert lw(["blendshapes", str(d / "head.usda"), "--anim", str(d / "anim.usda"), "-o",
               str(out), "--fit-frames", "4", "--report", str(d / "fit4.json")]) == 0
    rep = json.loads((d / "fit4.json").read_text())
    assert rep["fit_frames"] == 4 and rep["frames"] == 8
    assert len(rep["with_correctives"]["frame_max_cm"]) == 8
    err = capsys.readouterr().err
    # the errors before correctives (8), then a fit's sample and errors after (4 + 8)
    total = 8 + 12 * rep["fit_rounds"]
    assert f"exact frames {total}/{total} frames" in err
    notes = [ln for ln in err.splitlines() if ln.startswith("lw blendshapes: ")]
    assert notes[0] == "lw blendshapes: fitting correctives to 4 of the 8 frames ..."
    assert len(notes) == rep["fit_rounds"]
    assert all(ln.endswith("the tolerance by more than any inside; fitting again with them ...")
               for ln in notes[1:])


def test_a_rig_over_the_tolerance_is_warned_of(files, capsys):
    """A rig whose largest error is over --tolerance says so in one warning (with the
    correctives it used); within it, nothing is said."""
    d, _ = files
    args = [str(d / "head.usda"), "--anim", str(d / "anim.usda"), "-o", str(d / "t.usd"),
            "--quiet"]
    assert blendshapes.main([*args, "--correctives", "off", "--tolerance", "1e-6"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("lw blendshapes: warning: the rig's largest "
                                               "error, ")
    assert err[0].endswith(" cm, is over --tolerance 1e-06 cm (correctives off)")
    assert blendshapes.main([*args, "--tolerance", "1e-6", "--budget", "1"]) == 0
    assert capsys.readouterr().err.strip().endswith("(1 corrective of --budget 1)")
    assert blendshapes.main(args) == 0
    assert capsys.readouterr().err == ""


def test_a_take_too_long_for_the_memory_is_warned_of(files, capsys, monkeypatch):
    """A take whose estimate (up to --fit-frames frames fitted at once) is over the available
    memory is said before the work starts (one line), and the rig is still made."""
    d, head = files
    args = [str(d / "head.usda"), "--anim", str(d / "anim.usda"), "-o", str(d / "m.usd"),
            "--quiet"]
    need = (blendshapes.BASE_BYTES + blendshapes.BYTES_PER_POINT_FRAME * 18 * 4 * 16 * 8
            + blendshapes.BYTES_PER_FRAME * 8)
    monkeypatch.setattr(blendshapes, "available_memory", lambda: need - 1)
    assert blendshapes.main(args) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["lw blendshapes: warning: 8 frames may need about 400 MB of memory, and "
                   "400 MB is available; a smaller --fit-frames (or --samples) needs less"]
    monkeypatch.setattr(blendshapes, "available_memory", lambda: need)
    assert blendshapes.main(args) == 0
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(blendshapes, "available_memory", lambda: None)   # cannot tell: quiet
    assert blendshapes.main(args) == 0
    assert capsys.readouterr().err == "" and (d / "m.usd").exists()


def test_a_report_over_the_rig_is_refused(files, capsys):
    """--report naming the rig's own output wrote the JSON over the rig, with exit 0."""
    d, _ = files
    out = d / "same.usd"
    assert lw(["blendshapes", str(d / "head.usda"), "--anim", str(d / "anim.usda"), "-o",
               str(out), "--report", str(out), "--quiet"]) == 2
    assert capsys.readouterr().err.strip() == (
        f"lw blendshapes: error: --report: @{out}@ is the rig's own output (-o); expected "
        f"another file, e.g. same.json")
    assert not out.exists()


def test_missing_head_exit_2(tmp_path, capsys):
    assert lw(["blendshapes", str(tmp_path / "none.usda"), "-o", str(tmp_path / "r.usd")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_solve_with_wrong_topology(files, tmp_path, capsys):
    from lw_usd.usd.shot_io import ChunkData, write_shot

    d, _ = files
    pts = np.zeros((2, 10, 3), np.float32)
    shot = tmp_path / "small.usd"
    write_shot(shot, sublayers=[], frames=np.arange(2.0), fps=24.0,
               inline=ChunkData(np.arange(2.0), pts, None, np.zeros((2, 2, 3), np.float32), {}))
    assert lw(["blendshapes", str(d / "head.usda"), "--solve", str(shot), "-o",
               str(tmp_path / "r.usd")]) == 2
    assert "topology" in capsys.readouterr().err


def test_solve_from_a_shot_with_a_chunk_missing_is_refused(files, tmp_path, capsys):
    """A chunked shot whose chunk file is gone: its frames would read as the rest pose, and
    the solve made a rig of no motion with a USD warning. Now one line naming the chunk, exit
    2, no rig; with the chunk back, the solve runs."""
    d, _ = files
    shot = tmp_path / "shot.usd"
    assert lw(["bake", str(d / "head.usda"), str(d / "anim.usda"), "-o", str(shot),
               "--chunk", "2", "--quiet"]) == 0
    chunk = sorted((tmp_path / "shot.chunks").glob("chunk_*.usdc"))[0]
    kept = chunk.read_bytes()
    chunk.unlink()
    out = tmp_path / "r.usd"
    assert lw(["blendshapes", str(d / "head.usda"), "--solve", str(shot), "-o", str(out),
               "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "value clip" in err and chunk.name in err and "rerun lw bake" in err, err
    assert len(err.splitlines()) == 1 and not out.exists()
    chunk.write_bytes(kept)
    assert lw(["blendshapes", str(d / "head.usda"), "--solve", str(shot), "-o", str(out),
               "--quiet"]) == 0


def test_a_head_given_as_the_animation_is_refused(files, tmp_path, capsys):
    """HEAD and --anim swapped made a rig of a one-frame 'animation' without a word."""
    d, _ = files
    out = tmp_path / "r.usd"
    assert lw(["blendshapes", str(d / "anim.usda"), "--anim", str(d / "head.usda"), "-o",
               str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "are the two swapped?" in err
    assert "lw blendshapes HEAD --anim ANIM" in err and not out.exists()


def test_preview_of_a_rig_poses_it_as_the_bake_does(files, tmp_path):
    """``lw preview RIG``: pxr's UsdSkel poses the rig (blend shapes, then the skeleton for
    the skin, eyes and teeth); it matches the baked shot of the same animation within the
    rig's tolerance, and renders."""
    from lw_usd.usd.rig_io import read_rig_geometry
    from lw_usd.usd.shot_io import read_shot_geometry

    d, _ = files
    rig, shot = tmp_path / "rig.usd", tmp_path / "shot.usd"
    assert blendshapes.main([str(d / "head.usda"), "--anim", str(d / "anim.usda"), "-o",
                             str(rig), "--quiet"]) == 0
    assert lw(["bake", str(d / "head.usda"), str(d / "anim.usda"), "-o", str(shot),
               "--quiet"]) == 0
    frames = [0.0, 3.0, 7.0]
    posed = {m["name"]: m["points"] for m in read_rig_geometry(rig, frames).meshes}
    baked = {m["name"]: m["points"] for m in read_shot_geometry(shot, frames).meshes}
    assert sorted(posed) == sorted(baked) == ["EyeL", "EyeR", "Skin", "TeethLower"]
    assert np.abs(posed["Skin"] - baked["Skin"]).max() < 0.06            # the tolerance
    assert np.abs(posed["Skin"][2] - posed["Skin"][0]).max() > 0.5       # it moves
    for part in ("EyeL", "EyeR", "TeethLower"):
        assert np.abs(posed[part] - baked[part]).max() < 1e-3
    out = tmp_path / "rig.png"
    assert lw(["preview", str(rig), "-o", str(out), "--frames", "0,7", "--sheet",
               "--size", "48x48"]) == 0
    assert out.stat().st_size > 0


def test_a_rig_given_as_an_animation_layer_is_refused(files, tmp_path, capsys):
    """A rig animates no muscle, and its SkelRoot would make the shot's head a skinned rig:
    ``lw bake HEAD RIG`` used to bake a still face over it without a word."""
    d, _ = files
    rig = tmp_path / "rig.usd"
    assert blendshapes.main([str(d / "head.usda"), "--anim", str(d / "anim.usda"), "-o",
                             str(rig), "--quiet"]) == 0
    for argv, usage in ((["bake", str(d / "head.usda"), str(rig), "-o",
                          str(tmp_path / "s.usd")], "lw bake HEAD [ANIM ...]"),
                        (["blendshapes", str(d / "head.usda"), "--anim", str(rig), "-o",
                          str(tmp_path / "r.usd")], "lw blendshapes HEAD --anim ANIM")):
        assert lw(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [f"lw {argv[0]}: error: @{rig}@: is a blend-shape rig "
                       f"(lw blendshapes), not an animation layer: {usage} takes the "
                       f"animation layers (lw anim), e.g. the one the rig was made from"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rig.usd"]


def test_info_of_a_rig(files, tmp_path, capsys):
    """lw info says what a rig is (it listed 'muscles (0): -' and 'pose: -')."""
    d, _ = files
    rig = tmp_path / "rig.usd"
    assert blendshapes.main([str(d / "head.usda"), "--anim", str(d / "anim.usda"), "-o",
                             str(rig), "--json"]) == 0
    made = json.loads(capsys.readouterr().out)
    assert lw(["info", str(rig), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)["rig"]
    assert got == {"set": "muscles", "shapes": made["shapes"],
                   "correctives": made["correctives"],
                   "inbetweens": made["inbetweens"] + made["corrective_inbetweens"],
                   "tolerance": 0.05, "head": "head.usda", "anims": "anim.usda", "cache": None}
    assert lw(["info", str(rig)]) == 0
    text = capsys.readouterr().out
    assert (f"blend-shape rig: 'muscles' set, {got['shapes']} shapes + {got['correctives']} "
            f"correctives, {got['inbetweens']} inbetweens, tolerance 0.05 cm, from anim.usda "
            f"over head.usda") in text
    assert "muscles (0)" not in text
