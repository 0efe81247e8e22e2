"""Emotions, valence/arousal and speech weighting; the table resolver."""

from __future__ import annotations

import numpy as np
import pytest

from lw_usd.anim.channels import EMOTIONS
from lw_usd.anim.curves import evaluate_track
from lw_usd.anim.emotion import (
    CIRCUMPLEX,
    emotion_cue,
    emotions_from_valence_arousal,
    split_face_regions,
)
from lw_usd.anim.resolve import make_resolver
from lw_usd.errors import AnimationError


@pytest.mark.parametrize("emotion", EMOTIONS)
def test_valence_arousal_at_an_emotion_picks_it(emotion):
    v, a = CIRCUMPLEX[emotion]
    mix = emotions_from_valence_arousal(np.array([v]), np.array([a]))
    assert max(mix, key=lambda e: mix[e][0]) == emotion
    assert sum(m[0] for m in mix.values()) == pytest.approx(min(1.0, np.hypot(v, a)))


def test_neutral_is_no_emotion_and_radius_scales():
    mix = emotions_from_valence_arousal(np.array([0.0, 0.4, 0.8]), np.array([0.0, 0.0, 0.0]))
    assert all(m[0] == 0.0 for m in mix.values())
    assert mix["happiness"][2] == pytest.approx(2 * mix["happiness"][1])


def test_emotion_cue_envelope():
    tr = emotion_cue("anger", 1.0, 3.0, 0.8, attack=0.5, release=0.5)
    v = evaluate_track(tr, np.array([0.5, 1.5, 2.0, 3.0]))
    np.testing.assert_allclose(v, [0.0, 0.8, 0.8, 0.0])


def test_split_face_regions_attenuates_the_mouth_while_speaking():
    ch = {"emotion:happiness": np.array([0.8, 0.8]), "au:1": np.array([0.1, 0.1])}
    out = split_face_regions(ch, np.array([0.0, 1.0]), lower_face_gain=0.25)
    np.testing.assert_allclose(out["emotion:happiness:upper"], [0.8, 0.8])
    np.testing.assert_allclose(out["emotion:happiness:lower"], [0.8, 0.2])
    np.testing.assert_allclose(out["au:1"], [0.1, 0.1])
    assert "emotion:happiness" not in out


def test_resolver_regions_aus_and_sides():
    res = make_resolver()
    one = np.ones(1)
    m, jaw = res({"emotion:happiness:upper": one})
    assert m["OrbicularisOculiOrbital_L"][0] == 1.0 and "ZygomaticMajor_L" not in m
    m, jaw = res({"emotion:happiness:lower": one})
    assert m["ZygomaticMajor_R"][0] == 1.0 and "OrbicularisOculiOrbital_L" not in m
    m, jaw = res({"emotion:surprise": one})
    assert jaw[0] == pytest.approx(12.0) and m["FrontalisLateral_L"][0] == 1.0
    m, _ = res({"au:12:L": 0.5 * one})
    assert m == {"ZygomaticMajor_L": pytest.approx(0.5 * one)}
    m, _ = res({"emotion:contempt": one})
    assert "ZygomaticMajor_R" in m and "ZygomaticMajor_L" not in m
    m, jaw = res({"viseme:aa": one})
    assert jaw[0] > 10.0


def test_resolver_takes_the_facs_table_as_argument():
    res = make_resolver({"AU12": {"ZygomaticMajor": 0.5, "Risorius_L": 0.2}, 45: {"jaw": 1.0}})
    m, jaw = res({"au:12": np.ones(2), "au:45": np.ones(2)})
    np.testing.assert_allclose(m["ZygomaticMajor_R"], 0.5)
    np.testing.assert_allclose(m["Risorius_L"], 0.2)
    np.testing.assert_allclose(jaw, 1.0)
    with pytest.raises(AnimationError, match="expected an AU of the table"):
        res({"au:6": np.ones(2)})
    with pytest.raises(AnimationError, match="expected muscle names"):
        make_resolver({"1": {"Frontalis": 1.0}})
