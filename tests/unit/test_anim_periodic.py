"""Blinks, swallows, breathing and saccades (lw_usd.anim.periodic)."""

from __future__ import annotations

import numpy as np
import pytest

from lw_usd.anim.curves import evaluate_track
from lw_usd.anim.periodic import (
    blink_track,
    breathing_tracks,
    saccade_track,
    sample_blinks,
    sample_swallows,
    swallow_tracks,
    talking_spans,
)
from lw_usd.anim.timing import PhoneTimeline

HOURS = 2 * 3600.0
#: Doughty 2001 95 % ranges (blinks/min) and Bentivoglio 1997 means
RANGES = {"rest": (8.0, 21.0, 17.0), "talking": (10.5, 32.5, 26.0), "reading": (1.4, 14.4, 4.5)}


@pytest.mark.parametrize("state", sorted(RANGES))
def test_blink_rate_per_state(state):
    ev = sample_blinks(0.0, HOURS, rng=np.random.default_rng(11), state=state)
    rate = len(ev) / (HOURS / 60.0)
    lo, hi, mean = RANGES[state]
    assert lo <= rate <= hi
    assert rate == pytest.approx(mean, rel=0.1)


def test_talking_spans_raise_the_rate_only_inside():
    spans = ((0.0, HOURS / 2),)
    ev = sample_blinks(0.0, HOURS, rng=np.random.default_rng(5), state="rest", spans=spans)
    first = np.sum(ev.onset < HOURS / 2) / (HOURS / 120.0)
    second = np.sum(ev.onset >= HOURS / 2) / (HOURS / 120.0)
    assert first == pytest.approx(26.0, rel=0.12)
    assert second == pytest.approx(17.0, rel=0.12)


def test_blink_profile_statistics():
    ev = sample_blinks(0.0, 3600.0, rng=np.random.default_rng(2))
    assert np.all((ev.close >= 0.07) & (ev.close <= 0.10))
    assert np.all((ev.hold >= 0.0) & (ev.hold <= 0.05))
    assert np.all((ev.open >= 0.15) & (ev.open <= 0.20))
    assert np.all((ev.amplitude >= 0.6) & (ev.amplitude <= 1.0))
    incomplete = np.mean(ev.amplitude < 0.95)
    assert 0.2 < incomplete < 0.5
    gaps = np.diff(ev.onset)
    assert np.any(gaps < 0.6)  # double blinks exist
    assert np.all(gaps >= ev.close[:-1] + ev.hold[:-1] + ev.open[:-1])  # never overlap


def test_blink_curve_shape():
    ev = sample_blinks(0.0, 60.0, rng=np.random.default_rng(3))
    tr = blink_track(ev)
    assert tr.channel == "au:45" and tr.mode == "max"
    t0, c, h, o, a = (float(x[0]) for x in (ev.onset, ev.close, ev.hold, ev.open, ev.amplitude))
    at = lambda x: float(evaluate_track(tr, np.array([x]))[0])  # noqa: E731
    assert at(t0 - 0.01) == 0.0
    assert at(t0 + 0.5 * c) < 0.5 * a  # ease-in close: slow start
    assert at(t0 + c) == pytest.approx(a)
    assert at(t0 + c + h) == pytest.approx(a, abs=1e-2)
    assert at(t0 + c + max(h, 1e-3) + 0.5 * o) < 0.5 * a  # ease-out open: leaves fast
    assert at(t0 + c + max(h, 1e-3) + o + 1e-3) == 0.0


def test_generators_are_deterministic_under_a_seed():
    def run(seed):
        ev = sample_blinks(0.0, 120.0, rng=np.random.default_rng(seed))
        sac = saccade_track(0.0, 120.0, rng=np.random.default_rng(seed))
        return ev.onset, sac.values

    a, b, c = run(7), run(7), run(8)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert a[0].shape != c[0].shape or not np.array_equal(a[0], c[0])


def test_swallows_poisson_and_suppressed_while_speaking():
    spans = tuple((t, t + 20.0) for t in np.arange(0.0, 3 * HOURS, 120.0))
    on, du = sample_swallows(0.0, 3 * HOURS, rng=np.random.default_rng(4))
    assert np.mean(np.diff(on)) == pytest.approx(60.0, rel=0.2)
    assert np.all((du >= 0.6) & (du <= 1.0))
    on2, du2 = sample_swallows(0.0, 3 * HOURS, rng=np.random.default_rng(4), spans=spans)
    for a, b in spans:
        assert not np.any((on2 < b) & (on2 + du2 > a))
    tracks = {t.channel: t for t in swallow_tracks(on[:3], du[:3])}
    mid = on[0] + 0.5 * du[0]
    assert evaluate_track(tracks["jaw"], np.array([mid]))[0] < 0.0
    assert evaluate_track(tracks["muscle:OrbicularisOrisUpper"], np.array([mid]))[0] > 0.3
    assert evaluate_track(tracks["muscle:Platysma"], np.array([mid]))[0] > 0.2


def test_breathing_is_slow_and_small():
    tracks = {t.channel: t for t in breathing_tracks(0.0, 60.0, rng=np.random.default_rng(1))}
    t = np.linspace(0, 60, 6001)
    nose = evaluate_track(tracks["muscle:DilatorNaris"], t)
    assert 0.0 <= nose.min() and nose.max() <= 0.13
    peaks = np.sum((nose[1:-1] > nose[:-2]) & (nose[1:-1] >= nose[2:]) & (nose[1:-1] > 0.03))
    assert 11 <= peaks <= 19  # ~15 breaths per minute
    assert evaluate_track(tracks["jaw"], t).max() < 1.0


def test_saccades_fixate_and_stay_in_range():
    tr = saccade_track(0.0, 300.0, rng=np.random.default_rng(9))
    t = np.arange(0.0, 300.0, 1 / 120)
    g = evaluate_track(tr, t)
    assert np.all(np.abs(g[:, 0]) <= 20) and np.all(np.abs(g[:, 1]) <= 15)
    moving = np.any(np.abs(np.diff(g, axis=0)) > 1e-9, axis=1)
    assert moving.mean() < 0.15  # mostly fixations
    n_jumps = np.sum(np.diff(moving.astype(int)) == 1)
    assert 150 <= n_jumps <= 450  # about one per second at rest


def test_talking_spans_merge_short_pauses():
    tl = PhoneTimeline(np.array([0.0, 1.0, 1.2, 1.5, 4.0]), np.array([1.0, 1.2, 1.5, 2.0, 5.0]),
                       ("sil", "aa", "sil", "E", "ou"))
    assert talking_spans(tl) == ((1.0, 2.0), (4.0, 5.0))


def test_bad_state_is_rejected():
    from lw_usd.errors import AnimationError

    with pytest.raises(AnimationError, match="rest, talking, reading"):
        sample_blinks(0, 10, rng=np.random.default_rng(0), state="sleeping")
