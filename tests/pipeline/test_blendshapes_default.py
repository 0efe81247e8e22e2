"""``lw blendshapes`` on the default head (low tessellation, a 1 s demo performance)."""

from __future__ import annotations

import json

import numpy as np
import pytest

build = pytest.importorskip("lw_usd.face.build")


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    from lw_usd.anim import compile_script, make_resolver
    from lw_usd.anim.timing import AnimationWarning
    from lw_usd.face.facs import au_table, emotion_table
    from lw_usd.usd import write_animation, write_head
    from pipeline.demo import demo_script

    d = tmp_path_factory.mktemp("default")
    head = build.build_head("default", samples_per_patch=4)
    write_head(head, d / "head.usda")
    with pytest.warns(AnimationWarning, match="are cut"):   # the demo's line, cut to 1 s
        perf = compile_script(demo_script(1.0), make_resolver(au_table(),
                                                              emotion_table=emotion_table()))
    write_animation(perf, d / "anim.usda")
    return d, head, perf


def test_default_head_muscles_rig(demo):
    from lw_usd.face.evaluate import make_head_evaluator
    from lw_usd.usd.rig_io import compute_skin_points
    from pipeline import blendshapes

    d, head, perf = demo
    assert blendshapes.main([str(d / "head.usda"), "--anim", str(d / "anim.usda"), "-o",
                             str(d / "rig.usd"), "--report", str(d / "r.json"),
                             "--quiet"]) == 0
    rep = json.loads((d / "r.json").read_text())
    assert rep["shapes"] == len(head.muscles) + 1
    ev = make_head_evaluator(head)
    pick = np.array([0, len(perf.frames) // 2, len(perf.frames) - 1])
    acts = ev.activation_matrix(perf.muscles, len(perf.frames))[pick]
    exact = ev.evaluate(acts, perf.jaw[pick], perf.neck[pick], perf.gaze[pick]).points
    got = compute_skin_points(d / "rig.usd", perf.frames[pick])
    err = np.linalg.norm(got - exact, axis=-1).max(axis=1)
    frame_max = np.array(rep["with_correctives"]["frame_max_cm"])[pick]
    assert np.allclose(err, frame_max, atol=1e-4)        # pxr's UsdSkel agrees with the report
    assert rep["max_error_cm"] < rep["without_correctives"]["max_cm"]
    assert rep["within_tolerance"] and rep["max_error_cm"] <= rep["tolerance_cm"] == 0.05


def test_default_head_full_demo_within_tolerance(tmp_path):
    """The demo's 10 s performance on the default head at its own tessellation (what
    ``lw demo`` and ``bench/blendshapes.py`` bake): every frame within the default tolerance,
    measured against the exact bake, and independently through pxr's UsdSkel."""
    from lw_usd.anim import compile_script, make_resolver
    from lw_usd.blend import RigOptions, build_rig
    from lw_usd.face.evaluate import make_head_evaluator
    from lw_usd.face.facs import au_table, emotion_table
    from lw_usd.usd.rig_io import compute_skin_points, write_rig
    from pipeline.demo import demo_script

    head = build.build_head("default")
    perf = compile_script(demo_script(10.0), make_resolver(au_table(),
                                                           emotion_table=emotion_table()))
    anim = {"fps": perf.fps, "frames": perf.frames, "muscles": perf.muscles, "jaw": perf.jaw,
            "neck": perf.neck, "gaze": perf.gaze}
    ev = make_head_evaluator(head)
    rig, rep = build_rig(head, anim, options=RigOptions(), evaluator=ev)
    assert rep["within_tolerance"], f"max {rep['max_error_cm']:.4f} cm"
    assert max(rep["with_correctives"]["frame_max_cm"]) <= 0.05
    assert rep["correctives"] <= 64
    assert rep["largest_corrective_offset_cm"] < 1.0            # no huge cancelling shapes
    frame_max = np.array(rep["with_correctives"]["frame_max_cm"])
    pick = np.unique(np.r_[np.argsort(-frame_max)[:3], 0, len(frame_max) - 1])
    acts = ev.activation_matrix(perf.muscles, len(perf.frames))[pick]
    exact = ev.evaluate(acts, perf.jaw[pick], perf.neck[pick], perf.gaze[pick]).points
    write_rig(rig, tmp_path / "rig.usd")
    got = compute_skin_points(tmp_path / "rig.usd", perf.frames[pick])
    err = np.linalg.norm(got - exact, axis=-1).max(axis=1)
    assert np.allclose(err, frame_max[pick], atol=1e-4)   # pxr's UsdSkel agrees (worst frames)
    assert err.max() <= 0.05


def test_default_head_arkit_names(demo):
    from lw_usd.anim.arkit import ARKIT_NAMES
    from lw_usd.usd.rig_io import read_rig
    from pipeline import blendshapes

    d, head, perf = demo
    assert blendshapes.main([str(d / "head.usda"), "-o", str(d / "arkit.usda"), "--set",
                             "arkit", "--quiet"]) == 0
    back = read_rig(d / "arkit.usda")
    assert tuple(back["names"]) == ARKIT_NAMES
    blink = back["shapes"]["eyeBlinkLeft"]
    # the closure moves the lids alone: about ten vertices at 4 samples per patch
    assert len(blink["point_indices"]) >= 8 and np.abs(blink["offsets"]).max() > 0.5
