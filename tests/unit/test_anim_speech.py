"""Visemes, Cohen-Massaro coarticulation and muscle mapping (lw_usd.anim.speech)."""

from __future__ import annotations

import numpy as np
import pytest

from lw_usd.anim.curves import evaluate_tracks
from lw_usd.anim.phonemes import text_to_timeline
from lw_usd.anim.speech import (
    PARAMS,
    articulation_to_muscles,
    coarticulate,
    load_viseme_data,
    make_speech,
    to_visemes,
)
from lw_usd.anim.timing import PhoneTimeline

RATE = 120.0
P = {p: j for j, p in enumerate(PARAMS)}


def timeline(labels, dur=0.1):
    s = np.arange(len(labels)) * dur
    return PhoneTimeline(s, s + dur, tuple(labels))


def params_for(text):
    vis, scale = to_visemes(text_to_timeline(text, start=0.5))
    t = np.arange(0.0, vis.ends[-1] + 0.5, 1 / RATE)
    return vis, t, coarticulate(vis, t, dominance_scale=scale, lead=0.0)


def centre_values(vis, t, p, label):
    idx = [int(np.argmin(np.abs(t - 0.5 * (s + e))))
           for s, e, lab in zip(vis.starts, vis.ends, vis.labels) if lab == label]
    return p[idx]


def test_viseme_map_is_complete_and_editable_data():
    data = load_viseme_data()
    assert data["target_array"].shape == (15, 8)
    assert set(data["phoneme_to_viseme"]) >= {"P", "B", "M", "AA", "IY", "UW", "HH", "ER"}


def test_diphthongs_split_and_hh_borrows():
    vis, scale = to_visemes(timeline(["HH", "AY", "sil"]))
    assert vis.labels == ("aa", "aa", "ih", "sil")
    assert scale[0] == pytest.approx(load_viseme_data()["hh_dominance"])
    assert vis.ends[1] == pytest.approx(0.1 + 0.55 * 0.1)


@pytest.mark.parametrize(
    ("labels", "expected"),
    [(["X", "A", "D", "F"], ("sil", "PP", "aa", "ou")),
     (["rest", "MBP", "AI", "etc"], ("sil", "PP", "aa", "DD")),
     (["sil", "PP", "E"], ("sil", "PP", "E")),
     (["B", "AA1", "QQ"], ("PP", "aa", "sil"))],
)
def test_alphabets(labels, expected):
    assert to_visemes(timeline(labels))[0].labels == expected


def test_bilabials_close_the_lips_fully():
    vis, t, p = params_for("Bob ate a big map, mom.")
    pp = centre_values(vis, t, p, "PP")
    assert len(pp) >= 5
    np.testing.assert_allclose(pp[:, P["lip_press"]], 1.0)
    np.testing.assert_allclose(pp[:, P["lip_open"]], 0.0, atol=1e-9)


def test_labiodentals_reach_the_teeth():
    vis, t, p = params_for("five fine vans")
    ff = centre_values(vis, t, p, "FF")
    np.testing.assert_allclose(ff[:, P["labiodental"]], 1.0)
    assert np.all(ff[:, P["jaw_open"]] < 0.35)


def test_open_vowels_open_the_jaw():
    vis, t, p = params_for("father calm, papa car")
    aa = centre_values(vis, t, p, "aa")[:, P["jaw_open"]]
    cons = centre_values(vis, t, p, "PP")[:, P["jaw_open"]]
    assert aa.min() > 0.45
    assert aa.min() > cons.max() + 0.2
    sp = make_speech("father calm", start=0.5)
    jaw = evaluate_tracks(sp.tracks, np.arange(0, 2, 1 / 24))["jaw"]
    assert jaw.max() > 6.0  # degrees


def test_rounding_anticipates():
    vis, t, p = params_for("stew")  # S T UW: the S is already rounded ...
    rounded = centre_values(vis, t, p, "SS")[0][P["lip_round"]]
    vis, t, p = params_for("stay")  # ... and not before an unrounded vowel
    plain = centre_values(vis, t, p, "SS")[0][P["lip_round"]]
    assert rounded > 0.2 and rounded > plain + 0.2


def test_coarticulation_is_smooth_and_jaw_rate_limited():
    vis, t, p = params_for("The quick brown fox jumps over the lazy dog.")
    step = np.abs(np.diff(p, axis=0))
    jaw_rate = load_viseme_data()["jaw_rate_per_s"]
    assert step[:, P["jaw_open"]].max() <= jaw_rate / RATE + 1e-9
    blended = [P[n] for n in ("lip_round", "lip_spread", "upper_lip_raise", "lower_lip_depress")]
    assert step[:, blended].max() < 0.08  # dominance blending: no jumps at 120 Hz
    forced = [P["lip_press"], P["labiodental"], P["lip_open"]]
    assert step[:, forced].max() < 0.25  # closures take at least ~40 ms
    second = np.abs(np.diff(p[:, blended], 2, axis=0))
    assert second.max() < 0.03


def test_visual_track_leads_the_audio():
    vis, scale = to_visemes(text_to_timeline("hello there", start=0.5))
    t = np.arange(0.0, 2.0, 1 / RATE)
    a = coarticulate(vis, t, dominance_scale=scale, lead=0.04, rate_limit=False)
    b = coarticulate(vis, t + 0.04, dominance_scale=scale, lead=0.0, rate_limit=False)
    np.testing.assert_allclose(a, b, atol=1e-12)


def test_articulation_table():
    p = np.zeros((3, 8))
    p[0, P["lip_round"]] = 1.0
    p[1, P["lip_spread"]] = 1.0
    p[2, P["jaw_open"]] = 1.0
    m, jaw = articulation_to_muscles(p)
    assert m["Incisivus_L"][0] > 0.5 and m["OrbicularisOrisUpper_R"][0] > 0.3
    assert m["Risorius_L"][1] > 0.3 and m["ZygomaticMajor_R"][1] > 0.1
    assert jaw[2] == pytest.approx(14.0) and jaw[0] == 0.0
    assert all(np.all((v >= 0) & (v <= 1)) for v in m.values())


def test_make_speech_tracks_and_activity():
    sp = make_speech("Hi there.", start=1.0)
    assert {t.channel for t in sp.tracks} >= {"jaw", "muscle:OrbicularisOrisUpper_L"}
    t = np.array([0.2, 1.2, 5.0])
    act = evaluate_tracks([sp.activity], t)["speech:activity"]
    np.testing.assert_allclose(act, [0.0, 1.0, 0.0])
