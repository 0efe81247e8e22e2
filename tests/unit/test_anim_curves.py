"""Keys, interpolation, vectorized evaluation and layering (lw_usd.anim.curves)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lw_usd.anim.curves import evaluate_track, evaluate_tracks, make_track
from lw_usd.errors import AnimationError


def naive_linear(keys, t):
    """Reference: per-point loop, linear segments, hold outside."""
    out = []
    for x in t:
        if x <= keys[0][0]:
            out.append(keys[0][1])
            continue
        if x >= keys[-1][0]:
            out.append(keys[-1][1])
            continue
        for (t0, v0), (t1, v1) in zip(keys[:-1], keys[1:]):
            if t0 <= x <= t1:
                out.append(v0 + (v1 - v0) * (x - t0) / (t1 - t0))
                break
    return np.array(out)


def test_linear_matches_naive_reference():
    keys = [(0.0, 0.0), (0.5, 1.0), (2.0, 0.25), (3.0, 0.75)]
    t = np.linspace(-1, 4, 257)
    got = evaluate_track(make_track("jaw", keys), t)
    np.testing.assert_allclose(got, naive_linear(keys, t), atol=1e-12)


@pytest.mark.parametrize(
    ("interp", "mid"),
    [("step", 0.0), ("linear", 0.5), ("ease", 0.5), ("ease_in", 0.25), ("ease_out", 0.75)],
)
def test_interpolation_midpoints(interp, mid):
    tr = make_track("au:12", [(0.0, 0.0, interp), (1.0, 1.0)])
    assert evaluate_track(tr, np.array([0.5]))[0] == pytest.approx(mid)
    np.testing.assert_allclose(evaluate_track(tr, np.array([0.0, 1.0])), [0.0, 1.0])


def test_step_holds_until_next_key():
    tr = make_track("au:1", [(0.0, 0.2), (1.0, 0.8), (2.0, 0.1)], interp="step")
    np.testing.assert_allclose(evaluate_track(tr, np.array([0.0, 0.99, 1.0, 1.5, 2.0, 5.0])),
                               [0.2, 0.2, 0.8, 0.8, 0.1, 0.1])


def test_smooth_is_monotone_and_c1():
    keys = [(0.0, 0.0), (1.0, 1.0), (2.0, 1.0), (3.0, 0.3), (3.5, 0.0)]
    tr = make_track("au:12", keys, interp="smooth")
    t = np.linspace(0.0, 3.5, 3501)
    v = evaluate_track(tr, t)
    assert v.min() >= -1e-12 and v.max() <= 1.0 + 1e-12  # no overshoot
    np.testing.assert_allclose(evaluate_track(tr, np.array([k[0] for k in keys])),
                               [k[1] for k in keys], atol=1e-12)
    h = 1e-6
    for tk in (1.0, 3.0):  # one-sided slopes agree at interior keys (C1)
        left = (evaluate_track(tr, np.array([tk]))[0]
                - evaluate_track(tr, np.array([tk - h]))[0]) / h
        right = (evaluate_track(tr, np.array([tk + h]))[0]
                 - evaluate_track(tr, np.array([tk]))[0]) / h
        assert left == pytest.approx(right, abs=1e-4)


def test_vector_tracks():
    tr = make_track("neck", [(0.0, [0.0, 0.0, 0.0]), (2.0, [10.0, -20.0, 4.0])])
    v = evaluate_track(tr, np.array([1.0, 3.0]))
    np.testing.assert_allclose(v, [[5.0, -10.0, 2.0], [10.0, -20.0, 4.0]])


def test_layering_add_max_override():
    t = np.array([0.0, 1.0])
    base = make_track("au:12", [(0.0, 0.4), (1.0, 0.4)])
    add = make_track("au:12", [(0.0, 0.2), (1.0, 0.2)], mode="add", weight=0.5)
    mx = make_track("au:12", [(0.0, 0.3), (1.0, 0.9)], mode="max")
    ov = make_track("au:12", [(0.0, 0.0), (1.0, 0.0)], mode="override", weight=0.25)
    out = evaluate_tracks([base, add, mx, ov], t)["au:12"]
    np.testing.assert_allclose(out, [0.75 * 0.5, 0.75 * 0.9])


def test_override_with_extrapolate_none_only_inside_its_keys():
    t = np.array([0.0, 1.5, 3.0])
    under = make_track("jaw", [(0.0, 10.0)])
    over = make_track("jaw", [(1.0, 0.0), (2.0, 0.0)], mode="override", extrapolate="none")
    np.testing.assert_allclose(evaluate_tracks([under, over], t)["jaw"], [10.0, 0.0, 10.0])


def test_base_is_the_starting_value():
    t = np.array([0.0, 1.0])
    tr = make_track("muscle:Mentalis_L", [(0.0, 0.1)], mode="add")
    out = evaluate_tracks([tr], t, base={"muscle:Mentalis_L": np.array([0.5, 0.6])})
    np.testing.assert_allclose(out["muscle:Mentalis_L"], [0.6, 0.7])


@pytest.mark.parametrize(
    ("kwargs", "match", "reason"),
    [
        ({"keys": [(1.0, 0.0), (0.5, 1.0)]}, "strictly increasing", "unsorted keys"),
        ({"keys": [(0.0, 0.0, "cubic")]}, "interp one of", "unknown interpolation"),
        ({"keys": [(0.0, 0.0)], "mode": "mul"}, "mode one of", "unknown mode"),
        ({"keys": []}, "at least one key", "no keys"),
        ({"keys": [(0.0, float("nan"))]}, "finite", "NaN value"),
    ],
)
def test_make_track_errors(kwargs, match, reason):
    with pytest.raises(AnimationError, match=match):
        make_track("jaw", **kwargs)


def test_width_mismatch_is_reported():
    tr = make_track("gaze", [(0.0, [1.0, 2.0, 3.0])])
    with pytest.raises(AnimationError, match="2 components"):
        evaluate_tracks([tr], np.zeros(2), widths={"gaze": 2})


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-5.0, 5.0, allow_nan=False), min_size=2, max_size=8),
    st.lists(st.floats(0.05, 2.0), min_size=8, max_size=8),
    st.sampled_from(["smooth", "ease", "linear", "ease_in", "ease_out"]),
)
def test_interpolants_stay_within_neighbouring_keys(values, gaps, interp):
    times = np.concatenate([[0.0], np.cumsum(gaps[: len(values) - 1])])
    tr = make_track("jaw", times=times, values=values, interp=interp)
    t = np.linspace(times[0], times[-1], 401)
    v = evaluate_track(tr, t)
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    lo = np.minimum(np.asarray(values)[i], np.asarray(values)[i + 1])
    hi = np.maximum(np.asarray(values)[i], np.asarray(values)[i + 1])
    assert np.all(v >= lo - 1e-9) and np.all(v <= hi + 1e-9)
