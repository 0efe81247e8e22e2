"""Keyframed tracks, vectorized evaluation and per-channel layering.

A :class:`Track` holds the keys of one channel. Times are seconds; values are scalars or
fixed-width vectors (``neck`` (3,), ``gaze`` (2,)). The interpolation of the segment from key
``i`` to key ``i + 1`` is the one stored at key ``i``:

``step``      hold the value of key ``i`` until key ``i + 1``
``linear``    straight line
``smooth``    C1 cubic Hermite with monotone (Fritsch-Carlson) tangents: never overshoots
``ease``      smoothstep ``3s^2 - 2s^3`` (zero slope at both keys, C1 across keys)
``ease_in``   ``s^2`` (starts slowly, arrives fast: an eyelid closing)
``ease_out``  ``1 - (1 - s)^2`` (leaves fast, settles slowly: an eyelid opening)

Outside its keys a track holds its first / last value (``extrapolate="hold"``) or does not
contribute at all (``extrapolate="none"``).

Tracks of one channel combine in order, starting from a base (0 unless given):
``add``  ``acc + w * v``; ``max``  ``maximum(acc, w * v)``;
``override``  ``(1 - w) * acc + w * v``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from lw_usd.errors import AnimationError

__all__ = [
    "INTERPOLATIONS",
    "MODES",
    "Track",
    "make_track",
    "sample_track",
    "evaluate_track",
    "evaluate_tracks",
    "combine_layer",
]

INTERPOLATIONS: tuple[str, ...] = ("step", "linear", "smooth", "ease", "ease_in", "ease_out")
MODES: tuple[str, ...] = ("add", "max", "override")
_CODE = {name: i for i, name in enumerate(INTERPOLATIONS)}


@dataclass(frozen=True)
class Track:
    """Keys of one channel.

    Parameters
    ----------
    channel : str                       channel name (see :mod:`lw_usd.anim.channels`)
    times : (k,) float64, seconds       strictly increasing
    values : (k,) or (k, d) float64     key values
    interp : (k,) int8                  interpolation code per key (index in INTERPOLATIONS)
    mode : {"add", "max", "override"}   how the track layers onto the channel
    weight : float                      layer weight
    extrapolate : {"hold", "none"}      behaviour outside [times[0], times[-1]]
    """

    channel: str
    times: np.ndarray = field(repr=False)
    values: np.ndarray = field(repr=False)
    interp: np.ndarray = field(repr=False)
    mode: str = "add"
    weight: float = 1.0
    extrapolate: str = "hold"


def make_track(
    channel: str,
    keys: Sequence[Sequence] | None = None,
    *,
    times: Iterable[float] | None = None,
    values: Iterable | None = None,
    interp: str | Sequence[str] = "linear",
    mode: str = "add",
    weight: float = 1.0,
    extrapolate: str = "hold",
) -> Track:
    """Build a :class:`Track` from ``(time, value[, interp])`` keys or from arrays.

    Parameters
    ----------
    channel : str
    keys : sequence of (time, value) or (time, value, interp), optional
        ``value`` is a number or a list for vector channels. A per-key interp overrides
        ``interp``.
    times : (k,) float, seconds, optional      alternative to ``keys``
    values : (k,) or (k, d) float, optional    alternative to ``keys``
    interp : str or sequence of str            default or per-key interpolation names
    mode, weight, extrapolate : see :class:`Track`

    Raises
    ------
    AnimationError
        Empty keys, unsorted times, unknown interpolation / mode, non-finite values.
    """
    if keys is not None:
        if len(keys) == 0:
            raise AnimationError(f"track {channel!r}: expected at least one key, got none")
        if not isinstance(interp, str):
            raise AnimationError(f"track {channel!r}: with keys, expected interp as one name "
                                 f"(per-key names go in the keys), got {interp!r}")
        times = [k[0] for k in keys]
        values = [k[1] for k in keys]
        names = [k[2] if len(k) > 2 else interp for k in keys]
    else:
        if times is None or values is None:
            raise AnimationError(f"track {channel!r}: expected keys or times and values")
        times = list(times)
        names = [interp] * len(times) if isinstance(interp, str) else list(interp)
    t = np.asarray(times, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    if t.ndim != 1 or t.size == 0 or v.shape[0] != t.size or v.ndim > 2:
        raise AnimationError(
            f"track {channel!r}: expected (k,) times and (k,) or (k, d) values, "
            f"got {t.shape} and {v.shape}"
        )
    if len(names) != t.size:
        raise AnimationError(f"track {channel!r}: expected {t.size} interps, got {len(names)}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
        raise AnimationError(f"track {channel!r}: expected finite times and values")
    if np.any(np.diff(t) <= 0):
        i = int(np.argmax(np.diff(t) <= 0))
        raise AnimationError(
            f"track {channel!r}: expected strictly increasing key times, got {t[i + 1]!r} "
            f"after {t[i]!r}"
        )
    bad = [n for n in names if n not in _CODE]
    if bad:
        raise AnimationError(
            f"track {channel!r}: expected interp one of {', '.join(INTERPOLATIONS)}, got {bad[0]!r}"
        )
    if mode not in MODES:
        raise AnimationError(f"track {channel!r}: expected mode one of {MODES}, got {mode!r}")
    if extrapolate not in ("hold", "none"):
        raise AnimationError(
            f"track {channel!r}: expected extrapolate 'hold' or 'none', got {extrapolate!r}"
        )
    codes = np.array([_CODE[n] for n in names], dtype=np.int8)
    return Track(channel, t, v, codes, mode, float(weight), extrapolate)


def sample_track(
    channel: str, times: np.ndarray, values: np.ndarray, *, mode: str = "add", weight: float = 1.0
) -> Track:
    """A linear track through densely sampled values (generator output).

    Parameters
    ----------
    times : (k,) float64, seconds, increasing
    values : (k,) or (k, d) float64
    """
    return make_track(channel, times=times, values=values, interp="linear", mode=mode,
                      weight=weight, extrapolate="hold")


def _monotone_slopes(t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Fritsch-Carlson tangents at the keys, shape of ``v``."""
    if t.size < 2:
        return np.zeros_like(v)
    h = np.diff(t).reshape((-1,) + (1,) * (v.ndim - 1))
    delta = np.diff(v, axis=0) / h
    m = np.zeros_like(v)
    m[0], m[-1] = delta[0], delta[-1]
    if t.size > 2:
        d0, d1 = delta[:-1], delta[1:]
        h0, h1 = h[:-1], h[1:]
        w1, w2 = 2 * h1 + h0, h1 + 2 * h0
        same = d0 * d1 > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            hm = (w1 + w2) / (w1 / d0 + w2 / d1)
        m[1:-1] = np.where(same, hm, 0.0)
    # endpoints: keep sign of the secant and limit to 3x (monotone)
    for i, d in ((0, delta[0]), (-1, delta[-1])):
        m[i] = np.where(np.abs(m[i]) > 3 * np.abs(d), 3 * d, m[i])
    return m


def evaluate_track(track: Track, times: np.ndarray) -> np.ndarray:
    """Values of a track at ``times``.

    Parameters
    ----------
    track : Track
    times : (f,) float64, seconds

    Returns
    -------
    (f,) or (f, d) float64
    """
    t = np.asarray(times, dtype=np.float64)
    kt, kv = track.times, track.values
    if kt.size == 1:
        return np.broadcast_to(kv[0], t.shape + kv.shape[1:]).astype(np.float64)
    i = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, kt.size - 2)
    t0, t1 = kt[i], kt[i + 1]
    h = t1 - t0
    s = np.clip((t - t0) / h, 0.0, 1.0)
    code = track.interp[i]
    v0, v1 = kv[i], kv[i + 1]
    w = np.select(
        [code == 0, code == 1, code == 3, code == 4, code == 5],
        [np.where(s >= 1.0, 1.0, 0.0), s, s * s * (3 - 2 * s), s * s, 1 - (1 - s) ** 2],
        default=s,
    )
    shape = (-1,) + (1,) * (kv.ndim - 1)
    out = v0 + (v1 - v0) * w.reshape(shape)
    smooth = code == 2
    if np.any(smooth):
        m = _monotone_slopes(kt, kv)
        ss = s[smooth].reshape(shape)
        hh = h[smooth].reshape(shape)
        a, b = v0[smooth], v1[smooth]
        ma, mb = m[i[smooth]], m[i[smooth] + 1]
        h00 = 2 * ss**3 - 3 * ss**2 + 1
        h10 = ss**3 - 2 * ss**2 + ss
        h01 = -2 * ss**3 + 3 * ss**2
        h11 = ss**3 - ss**2
        out[smooth] = h00 * a + h10 * hh * ma + h01 * b + h11 * hh * mb
    out = np.where((t < kt[0]).reshape(shape), kv[0], out)
    out = np.where((t > kt[-1]).reshape(shape), kv[-1], out)
    return out


def combine_layer(acc: np.ndarray, values: np.ndarray, mode: str, weight: float | np.ndarray
                  ) -> np.ndarray:
    """Layer ``values`` onto ``acc`` by ``mode`` with ``weight`` (scalar or per frame)."""
    w = np.asarray(weight, dtype=np.float64)
    if w.ndim == 1 and acc.ndim == 2:
        w = w[:, None]
    if mode == "add":
        return acc + w * values
    if mode == "max":
        return np.maximum(acc, w * values)
    if mode == "override":
        return (1.0 - w) * acc + w * values
    raise AnimationError(f"expected mode one of {MODES}, got {mode!r}")


def evaluate_tracks(
    tracks: Iterable[Track],
    times: np.ndarray,
    *,
    base: Mapping[str, np.ndarray] | None = None,
    widths: Mapping[str, int] | None = None,
) -> dict[str, np.ndarray]:
    """Evaluate and layer many tracks, channel by channel, in the given order.

    Parameters
    ----------
    tracks : iterable of Track
    times : (f,) float64, seconds
    base : mapping channel -> (f,) or (f, d) float64, optional
        Starting value of a channel (zero otherwise).
    widths : mapping channel -> int, optional
        Component count of vector channels, to check track values against.

    Returns
    -------
    dict channel -> (f,) or (f, d) float64
        One entry per channel that has a track or a base.
    """
    t = np.asarray(times, dtype=np.float64)
    out: dict[str, np.ndarray] = {k: np.array(v, dtype=np.float64) for k, v in (base or {}).items()}
    for tr in tracks:
        vals = evaluate_track(tr, t)
        d = 1 if vals.ndim == 1 else vals.shape[1]
        want = (widths or {}).get(tr.channel, d)
        if d != want:
            raise AnimationError(
                f"track {tr.channel!r}: expected values with {want} components, got {d}"
            )
        acc = out.get(tr.channel)
        if acc is None:
            acc = np.zeros_like(vals)
        w: float | np.ndarray = tr.weight
        if tr.extrapolate == "none":
            w = np.where((t >= tr.times[0]) & (t <= tr.times[-1]), tr.weight, 0.0)
        out[tr.channel] = combine_layer(acc, vals, tr.mode, w)
    return out
