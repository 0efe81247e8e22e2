"""Long takes: correctives fitted to a sample of the frames in bounded memory, the errors
measured on every frame."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from test_blend_core import make_blend_head

from lw_usd.blend import RigOptions, build_rig, rig_points
from lw_usd.blend.rig import fit_sample
from lw_usd.face.evaluate import make_head_evaluator


def _anim(frames: int, neck: float = 0.0) -> dict:
    """A take that repeats a varied 1.5 s cycle (as long performances do)."""
    f = np.arange(frames, dtype=np.float64)
    t = f / 36.0
    return {"fps": 24.0, "frames": f,
            "muscles": {"ZygomaticMajor_L": 0.5 + 0.5 * np.sin(2 * np.pi * t),
                        "Risorius_L": 0.5 + 0.5 * np.sin(2 * np.pi * 1.7 * t + 1.0),
                        "OrbicularisOculiPalpebral_L": 0.5 - 0.5 * np.cos(2 * np.pi * 0.6 * t)},
            "jaw": 10.0 + 9.0 * np.sin(2 * np.pi * 0.8 * t),
            "neck": neck * np.stack([np.sin(t), -np.cos(t), 0.5 * np.sin(2 * t)], -1),
            "gaze": np.stack([5.0 * np.sin(t), -2.0 * np.cos(t)], -1)}


@pytest.fixture(scope="module")
def ev():
    """The evaluator of test_blend_core's three-muscle head (``ev.head``)."""
    return make_head_evaluator(make_blend_head())


@pytest.fixture(scope="module")
def head(ev):
    return ev.head


def _exact_errors(ev, rig, anim):
    n = len(anim["frames"])
    acts = ev.activation_matrix(anim["muscles"], n)
    exact = ev.evaluate(acts, anim["jaw"], anim["neck"], anim["gaze"]).points
    return np.linalg.norm(rig_points(rig) - exact, axis=-1).max(axis=1)


@pytest.mark.parametrize("neck", [0.0, 4.0], ids=["still", "neck"])
def test_a_long_take_reports_every_frame_as_the_rig_plays_it(head, ev, neck):
    anim = _anim(120, neck)
    rig, rep = build_rig(head, anim, options=RigOptions(fit_frames=60), evaluator=ev)
    assert rep["fit_frames"] == 60 and 1 <= rep["fit_rounds"] <= 3
    assert rep["correctives"] >= 1
    err = _exact_errors(ev, rig, anim)              # independent: pxr-free rig playback
    got = np.array(rep["with_correctives"]["frame_max_cm"])
    assert len(got) == 120 and np.abs(got - err).max() < 1e-4
    assert rep["max_error_cm"] == pytest.approx(err.max(), abs=1e-4)
    assert rep["with_correctives"]["max_cm"] < rep["without_correctives"]["max_cm"]
    whole, rep_whole = build_rig(head, anim, options=RigOptions(), evaluator=ev)
    assert rep_whole["fit_frames"] == 120 and rep_whole["fit_rounds"] == 1
    # the same shapes and set weights: only the correctives' fit differs
    k = len(whole.shapes) - rep_whole["correctives"]
    assert [s.name for s in rig.shapes[:k]] == [s.name for s in whole.shapes[:k]]
    assert np.array_equal(rig.weights[:, :k], whole.weights[:, :k])
    # half the frames fit about as well as all of them (0.0499 and 0.0456 cm against 0.0526
    # and 0.0407 when written); without correctives 0.97
    assert rep["max_error_cm"] < 1.3 * rep_whole["max_error_cm"]


def test_a_long_take_solves_the_weights_of_every_frame(head, ev):
    """A solved set's weights come from every frame, a block at a time: what a whole-take
    solve gives."""
    anim = _anim(90)
    o = RigOptions(set_name="facs", correctives="off")
    long, rep = build_rig(head, anim, options=dataclass_replace(o, fit_frames=30), evaluator=ev)
    whole, _ = build_rig(head, anim, options=o, evaluator=ev)
    assert rep["fit_frames"] == 0 and rep["correctives"] == 0
    assert np.abs(long.weights - whole.weights).max() < 1e-9
    err = _exact_errors(ev, long, anim)
    assert rep["max_error_cm"] == pytest.approx(err.max(), abs=1e-4)


def dataclass_replace(o, **kw):
    import dataclasses

    return dataclasses.replace(o, **kw)


def test_memory_does_not_grow_with_the_take(head, ev):
    """Peak memory of two takes, 4x apart, fitted to 24 frames: it grows by the per-frame
    weights and errors, not by the exact frames (what a whole fit holds, ~65 KB a frame
    here, would add ~13 MB)."""
    def peak(frames):
        tracemalloc.start()
        try:
            build_rig(head, _anim(frames), options=RigOptions(fit_frames=24), evaluator=ev)
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()

    peak(48)                                   # first-use caches out of the figures
    small, large = peak(72), peak(288)
    held = 3 * 12 * 1800                       # y_posed, y_rest, residual: float32 (p, 3)
    assert large - small < 0.2 * held * (288 - 72)


def test_fit_sample_takes_the_worst_the_included_and_the_peaks():
    rng = np.random.default_rng(5)
    err = rng.uniform(0, 1, 1000)
    w = rng.uniform(0, 0.5, (1000, 4))
    w[777, 2] = 1.0                                            # a driver's extreme
    got = fit_sample(w, err, 100, include=np.array([3, 5]))
    assert len(got) == 100 and np.all(np.diff(got) > 0)
    assert {3, 5, 777} <= set(got.tolist())
    assert set(np.argsort(-err)[:50].tolist()) <= set(got.tolist())
    assert np.array_equal(fit_sample(w, err, 100, include=np.array([3, 5])), got)
    assert np.array_equal(fit_sample(w[:80], err[:80], 100), np.arange(80))
