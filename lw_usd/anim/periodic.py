"""Seeded periodic and stochastic actions: blinks, swallows, breathing, eye saccades.

Every generator takes a :class:`numpy.random.Generator` and returns :class:`~.curves.Track`
objects, so the same seed gives the same animation at any frame rate.

Blinks (spec-notes §4.2): inter-blink intervals (onset to onset) are log-normal with a mean
set by the state at the time of the previous blink: rest 17/min, talking 26/min, reading
4.5/min (Bentivoglio et al. 1997). A fraction of blinks is followed by a quick second blink
(double blink); the log-normal mean is reduced so the overall rate stays as stated. Profile:
close 70-100 ms (ease-in), hold 0-50 ms, open 150-200 ms (ease-out), amplitude 0.95-1 for
complete blinks and 0.6-0.9 for incomplete ones. Blinks are channel ``au:45`` (mode ``max``).

Swallows (§4.4): a Poisson process with a mean interval of 60 s, postponed until after speech;
each lasts 0.6-1 s: the jaw closes, the lips seal (orbicularis oris + mentalis) and the
platysma gives the throat bump (the model has no larynx).

Breathing: cycles of about 4 s (inhale 40 %): nostrils dilate slightly and the jaw drops a
fraction of a degree on each inhale.

Saccades: fixations with log-normal durations (rest 1.1 s, talking 0.8 s, reading 0.3 s)
separated by small gaze jumps (exponential amplitude, mean 4 degrees, pulled back toward
the centre), each lasting ``21 ms + 2.2 ms/degree`` (main sequence).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from lw_usd.anim.curves import Track, make_track
from lw_usd.anim.timing import PhoneTimeline
from lw_usd.errors import AnimationError

__all__ = [
    "STATES",
    "BlinkParams",
    "BlinkEvents",
    "talking_spans",
    "state_at",
    "sample_blinks",
    "blink_track",
    "sample_swallows",
    "swallow_tracks",
    "breathing_tracks",
    "saccade_track",
]

STATES: tuple[str, ...] = ("rest", "talking", "reading")
Spans = Sequence[tuple[float, float]]


@dataclass(frozen=True)
class BlinkParams:
    """Blink statistics (defaults from spec-notes §4.2).

    Parameters
    ----------
    rates : blinks per minute per state
    sigma : log-space standard deviation of the inter-blink interval
    close, hold, open : (lo, hi) seconds, uniform
    incomplete_probability : fraction of incomplete blinks
    complete_amplitude, incomplete_amplitude : (lo, hi) closure amount
    double_probability : fraction of blinks followed by a second one
    double_gap : (lo, hi) seconds, onset to onset
    """

    rates: dict = field(default_factory=lambda: {"rest": 17.0, "talking": 26.0, "reading": 4.5})
    sigma: float = 0.55
    close: tuple[float, float] = (0.07, 0.10)
    hold: tuple[float, float] = (0.0, 0.05)
    open: tuple[float, float] = (0.15, 0.20)
    incomplete_probability: float = 0.35
    complete_amplitude: tuple[float, float] = (0.95, 1.0)
    incomplete_amplitude: tuple[float, float] = (0.6, 0.9)
    double_probability: float = 0.08
    double_gap: tuple[float, float] = (0.38, 0.6)


@dataclass(frozen=True)
class BlinkEvents:
    """Sampled blinks, all arrays (n,) float64 in seconds except ``amplitude`` in [0, 1]."""

    onset: np.ndarray
    close: np.ndarray
    hold: np.ndarray
    open: np.ndarray
    amplitude: np.ndarray

    def __len__(self) -> int:
        return int(self.onset.size)


def talking_spans(timeline: PhoneTimeline, *, bridge: float = 0.6,
                  silence: Sequence[str] = ("sil", "X", "rest")) -> tuple[tuple[float, float], ...]:
    """Spans of speech: non-silent intervals merged across pauses shorter than ``bridge``."""
    spans: list[list[float]] = []
    for s, e, lab in zip(timeline.starts, timeline.ends, timeline.labels):
        if lab in silence:
            continue
        if spans and s - spans[-1][1] < bridge:
            spans[-1][1] = max(spans[-1][1], float(e))
        else:
            spans.append([float(s), float(e)])
    return tuple((a, b) for a, b in spans)


def state_at(t: float, spans: Spans, default: str) -> str:
    """``"talking"`` inside a span, else ``default``."""
    return "talking" if any(a <= t <= b for a, b in spans) else default


def _check_state(state: str) -> None:
    if state not in STATES:
        raise AnimationError(f"blink state: expected one of {', '.join(STATES)}, got {state!r}")


def sample_blinks(start: float, end: float, *, rng: np.random.Generator, state: str = "rest",
                  spans: Spans = (), params: BlinkParams | None = None,
                  rate_scale: float = 1.0) -> BlinkEvents:
    """Blink events in ``[start, end)``.

    Parameters
    ----------
    start, end : float, seconds
    rng : numpy Generator
    state : {"rest", "talking", "reading"}   state outside the talking ``spans``
    spans : talking spans (see :func:`talking_spans`)
    params : BlinkParams
    rate_scale : float     multiplies every rate
    """
    _check_state(state)
    p = params or BlinkParams()
    if rate_scale <= 0:
        raise AnimationError(f"blink rate_scale: expected > 0, got {rate_scale}")
    gap_mean = 0.5 * sum(p.double_gap)
    rows: list[tuple[float, float, float, float, float]] = []

    def draw_interval(t: float) -> float:
        m = 60.0 / (p.rates[state_at(t, spans, state)] * rate_scale)
        m_ln = max((m - p.double_probability * gap_mean) / (1 - p.double_probability), 0.5)
        return float(rng.lognormal(np.log(m_ln) - 0.5 * p.sigma**2, p.sigma))

    t = start + rng.uniform() * draw_interval(start)
    while t < end:
        c, h, o = rng.uniform(*p.close), rng.uniform(*p.hold), rng.uniform(*p.open)
        incomplete = rng.uniform() < p.incomplete_probability
        amp = rng.uniform(*(p.incomplete_amplitude if incomplete else p.complete_amplitude))
        rows.append((t, c, h, o, amp))
        length = c + h + o + 0.02
        if rng.uniform() < p.double_probability:
            t += max(rng.uniform(*p.double_gap), length)
        else:
            t += max(draw_interval(t), length)
    a = np.array(rows, np.float64).reshape(-1, 5)
    return BlinkEvents(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4])


def blink_track(events: BlinkEvents, *, channel: str = "au:45") -> Track:
    """Keys of the blink profile (ease-in close, hold, ease-out open); mode ``max``."""
    keys: list[tuple[float, float, str]] = [(-1e9, 0.0, "linear")]
    for t, c, h, o, a in zip(events.onset, events.close, events.hold, events.open,
                             events.amplitude):
        keys += [(t, 0.0, "ease_in"), (t + c, a, "linear"), (t + c + max(h, 1e-3), a, "ease_out"),
                 (t + c + max(h, 1e-3) + o, 0.0, "linear")]
    return make_track(channel, keys, mode="max")


def sample_swallows(start: float, end: float, *, rng: np.random.Generator, spans: Spans = (),
                    mean_interval: float = 60.0, duration: tuple[float, float] = (0.6, 1.0)
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Swallow onsets and durations (seconds); none overlaps a talking span (+-0.3 s)."""
    if mean_interval <= 0:
        raise AnimationError(f"swallow mean_interval: expected > 0 s, got {mean_interval}")
    onsets, durs = [], []
    t = start + rng.exponential(mean_interval)
    while t < end:
        d = rng.uniform(*duration)
        for a, b in sorted(spans):
            if t < b + 0.3 and t + d > a - 0.3:
                t = b + rng.uniform(0.3, 1.5)
        if t + d <= end:
            onsets.append(t)
            durs.append(d)
        t += d + rng.exponential(mean_interval)
    return np.asarray(onsets, np.float64), np.asarray(durs, np.float64)


def _bump_track(channel: str, onsets: np.ndarray, durs: np.ndarray, amp: float, *,
                rise: float = 0.25, fall: float = 0.75) -> Track:
    keys: list[tuple[float, float, str]] = [(-1e9, 0.0, "linear")]
    for t, d in zip(onsets, durs):
        keys += [(t, 0.0, "ease"), (t + rise * d, amp, "linear"), (t + fall * d, amp, "ease"),
                 (t + d, 0.0, "linear")]
    return make_track(channel, keys)


def swallow_tracks(onsets: np.ndarray, durations: np.ndarray, *, strength: float = 1.0
                   ) -> list[Track]:
    """Jaw close (adds -4 degrees; the jaw is clipped at 0), lip seal and throat bump."""
    s = float(strength)
    return [
        _bump_track("jaw", onsets, durations, -4.0 * s),
        _bump_track("muscle:OrbicularisOrisUpper", onsets, durations, 0.35 * s),
        _bump_track("muscle:OrbicularisOrisLower", onsets, durations, 0.35 * s),
        _bump_track("muscle:Mentalis", onsets, durations, 0.3 * s),
        _bump_track("muscle:Platysma", onsets, durations, 0.3 * s, rise=0.4, fall=0.6),
    ]


def breathing_tracks(start: float, end: float, *, rng: np.random.Generator,
                     rate_per_min: float = 15.0, amplitude: float = 1.0) -> list[Track]:
    """Nostril dilation and a small jaw drop on each inhale."""
    if rate_per_min <= 0:
        raise AnimationError(f"breathing rate_per_min: expected > 0, got {rate_per_min}")
    period = 60.0 / rate_per_min
    t = start - rng.uniform(0, period)
    times, level = [], []
    while t < end + period:
        per = period * float(np.clip(rng.normal(1.0, 0.1), 0.7, 1.3))
        depth = float(np.clip(rng.normal(1.0, 0.15), 0.5, 1.5))
        times += [t, t + 0.4 * per]
        level += [0.0, depth]
        t += per
    times_a, level_a = np.asarray(times), np.asarray(level) * amplitude
    return [
        make_track("muscle:DilatorNaris", times=times_a, values=0.08 * level_a, interp="ease"),
        make_track("jaw", times=times_a, values=0.5 * level_a, interp="ease"),
    ]


_FIXATION_S = {"rest": 1.1, "talking": 0.8, "reading": 0.3}


def saccade_track(start: float, end: float, *, rng: np.random.Generator, state: str = "rest",
                  spans: Spans = (), amplitude: float = 4.0, limit: tuple[float, float] = (20, 15)
                  ) -> Track:
    """Gaze (yaw, pitch) degrees: fixations joined by main-sequence saccades; mode ``add``.

    Parameters
    ----------
    amplitude : float, degrees   mean jump size
    limit : (yaw, pitch) degrees   the gaze stays within +-limit
    """
    _check_state(state)
    g = np.zeros(2)
    keys: list[tuple[float, list[float], str]] = [(start - 1e-3, [0.0, 0.0], "linear")]
    t = start + rng.uniform(0.1, 1.0) * _FIXATION_S[state]
    while t < end:
        size = min(rng.exponential(amplitude), 3 * amplitude)
        ang = rng.uniform(0, 2 * np.pi)
        new = 0.6 * g + size * np.array([np.cos(ang), 0.6 * np.sin(ang)])
        new = np.clip(new, -np.asarray(limit, float), np.asarray(limit, float))
        dur = 0.021 + 0.0022 * float(np.hypot(*(new - g)))
        keys += [(t, g.tolist(), "ease"), (t + dur, new.tolist(), "linear")]
        g = new
        m = _FIXATION_S[state_at(t, spans, state)]
        t += dur + max(float(rng.lognormal(np.log(m) - 0.18, 0.6)), 0.08)
    return make_track("gaze", keys)
