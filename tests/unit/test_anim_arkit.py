"""ARKit names, aliases and retargeting onto muscles (lw_usd.anim.arkit)."""

from __future__ import annotations

import numpy as np
import pytest

from lw_usd.anim.arkit import (
    ARKIT_NAMES,
    canonical_arkit_name,
    load_arkit_table,
    retarget_take,
    retarget_weights,
    synthesize_weights,
)
from lw_usd.anim.capture import CaptureTake
from lw_usd.anim.channels import MUSCLE_NAMES
from lw_usd.errors import AnimationError


def test_52_unique_names_all_covered_by_the_table():
    assert len(ARKIT_NAMES) == 52 == len(set(ARKIT_NAMES))
    t = load_arkit_table()
    covered = set(t["recipes"]) | {"jawOpen"} | set(t["pose"]["gaze"]["shapes"]) | set(t["ignored"])
    assert covered == set(ARKIT_NAMES)


@pytest.mark.parametrize(
    ("alias", "name"),
    [("eyeBlinkLeft", "eyeBlinkLeft"), ("eyeBlink_L", "eyeBlinkLeft"),
     ("EyeBlinkLeft", "eyeBlinkLeft"), ("eye_blink_left", "eyeBlinkLeft"),
     ("mouthUpperUp_R", "mouthUpperUpRight"), ("JawOpen", "jawOpen"),
     ("blendShapes.browInnerUp", "browInnerUp"), ("TongueOut", "tongueOut")],
)
def test_aliases(alias, name):
    assert canonical_arkit_name(alias) == name


def test_unknown_name():
    assert canonical_arkit_name("HeadYaw", strict=False) is None
    with pytest.raises(AnimationError, match="ARKit blendshape name"):
        canonical_arkit_name("smileBig")


def activations(**kw):
    x = np.zeros(len(MUSCLE_NAMES))
    for name, v in kw.items():
        x[MUSCLE_NAMES.index(name)] = v
    return x


#: muscles a capture identifies on its own (each has a distinct recipe signature)
IDENTIFIABLE = ("FrontalisLateral", "LevatorPalpebrae", "OrbicularisOculiOrbital",
                "OrbicularisOculiPalpebral", "LevatorLabiiSuperioris", "ZygomaticMinor",
                "ZygomaticMajor", "Buccinator", "DepressorAnguliOris",
                "DepressorLabiiInferioris", "Risorius", "Platysma")


def test_retarget_recovers_known_activations():
    rng = np.random.default_rng(0)
    cols = [MUSCLE_NAMES.index(f"{b}_{s}") for b in IDENTIFIABLE for s in "LR"]
    truth = np.zeros((20, len(MUSCLE_NAMES)))
    truth[:, cols] = rng.uniform(0.0, 0.6, (20, len(cols))) * (rng.uniform(size=(20, 24)) < 0.5)
    jaw = rng.uniform(0, 25, 20)
    gaze = np.stack([rng.uniform(-20, 20, 20), rng.uniform(-20, 20, 20)], axis=1)
    x, jaw_hat, gaze_hat = retarget_weights(synthesize_weights(truth, jaw=jaw, gaze=gaze))
    np.testing.assert_allclose(x, truth, atol=0.02)
    np.testing.assert_allclose(jaw_hat, jaw, atol=1e-9)
    np.testing.assert_allclose(gaze_hat, gaze, atol=1e-9)


def test_retarget_reproduces_the_capture_when_muscles_are_confounded():
    from lw_usd.anim.arkit import recipe_matrix

    truth = np.stack([activations(CorrugatorSupercilii_R=0.5, Procerus_R=0.3,
                                  FrontalisMedial_L=0.4, FrontalisMedial_R=0.4,
                                  Mentalis_L=0.5, Mentalis_R=0.5)])
    w = synthesize_weights(truth)
    x, _, _ = retarget_weights(w)
    shapes, a = recipe_matrix()
    np.testing.assert_allclose(x @ a.T, truth @ a.T, atol=0.01)  # same ARKit weights
    corr, proc = (x[0, MUSCLE_NAMES.index(n)] for n in ("CorrugatorSupercilii_R", "Procerus_R"))
    assert corr / proc == pytest.approx(0.75 / 0.35, rel=0.02)  # shared by recipe weight


def test_retarget_respects_bounds():
    w = np.zeros((2, 52))
    w[0, ARKIT_NAMES.index("mouthSmileLeft")] = 1.0  # needs ZygomaticMajor_L > 1 alone
    w[1, ARKIT_NAMES.index("mouthFrownRight")] = 0.5
    w[1, ARKIT_NAMES.index("mouthSmileRight")] = 0.0
    x, _, _ = retarget_weights(w)
    assert x.min() >= 0.0 and x.max() <= 1.0
    assert x[0, MUSCLE_NAMES.index("ZygomaticMajor_L")] == pytest.approx(1.0, abs=0.02)


def test_retarget_take_resamples_and_drives_the_neck():
    times = np.array([0.0, 0.5, 1.0])
    w = np.zeros((3, 52))
    w[:, ARKIT_NAMES.index("jawOpen")] = [0.0, 0.5, 1.0]
    take = CaptureTake(times, ARKIT_NAMES, w, 2.0,
                       {"HeadPitch": np.zeros(3), "HeadYaw": np.array([0.0, 0.1, 0.2]),
                        "HeadRoll": np.zeros(3)})
    perf = retarget_take(take, fps=4)
    assert perf.n_frames == 5 and perf.fps == 4.0
    np.testing.assert_allclose(perf.jaw, [0.0, 7.5, 15.0, 22.5, 30.0])
    assert perf.neck[-1, 1] == pytest.approx(np.degrees(0.2))
