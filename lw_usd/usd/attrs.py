"""Typed attribute reads that report every problem as one of our errors.

Readers here are generators: they *yield* :class:`~lw_usd.errors.UsdError` instances for
what is wrong and *return* the converted value (or None when it cannot be used), so the same
checks serve :func:`lw_usd.usd.read_head` (raise the first) and
:func:`lw_usd.usd.validate_stage` (collect them all)::

    levels = yield from read_attr(ctx, prim, "lw:hbs:levels")
"""

from __future__ import annotations

import math
from collections.abc import Generator
from dataclasses import dataclass

import numpy as np
from pxr import Sdf, Usd

from lw_usd.errors import (
    IndexOutOfRange,
    MissingAttribute,
    NonFiniteValue,
    UnknownToken,
    UsdError,
    ValueOutOfRange,
    WrongLength,
    WrongType,
)
from lw_usd.usd.schema import attribute_spec
from lw_usd.usd.stage_io import file_label, where

__all__ = ["Checks", "Context", "Tally", "read_attr", "check_range", "check_indices", "fail",
           "value_or_raise", "NUMERIC_TYPES"]

#: numpy dtype and per-element shape of each numeric scalar type (role-insensitive)
NUMERIC_TYPES = {
    "int": (np.int64, ()), "GfVec2i": (np.int64, (2,)), "GfVec3i": (np.int64, (3,)),
    "double": (np.float64, ()), "GfVec2d": (np.float64, (2,)), "GfVec3d": (np.float64, (3,)),
    "float": (np.float32, ()), "GfVec2f": (np.float32, (2,)), "GfVec3f": (np.float32, (3,)),
}

Checks = Generator[UsdError, None, object]


@dataclass(frozen=True)
class Context:
    """What a check needs to name things: the stage (for file labels) and the time."""

    stage: Usd.Stage
    time: Usd.TimeCode = Usd.TimeCode.Default()

    def at(self, obj: Usd.Object | None, attr: str | None = None) -> str:
        """``@file@ <prim>`` or ``@file@ <prim> "attr"`` for a prim or attribute (for a prim
        and an attribute name: the file of the attribute's strongest opinion, where it has
        one, not of the prim's; an animation layer's ``over`` is stronger than the head)."""
        if attr is not None and isinstance(obj, Usd.Prim):
            obj = _attr_or_prim(obj, attr)
        if obj is None:
            return where(file_label(self.stage))
        prim = obj.GetPrim() if isinstance(obj, Usd.Property) else obj
        return where(file_label(self.stage, obj), prim.GetPath(), attr)


def _describe(type_name: Sdf.ValueTypeName) -> str:
    return str(type_name)


def read_attr(ctx: Context, prim: Usd.Prim, name: str, *,
              type_name: Sdf.ValueTypeName | None = None, length: int | None = None,
              length_reason: str = "", required: bool | None = None) -> Checks:
    """Read one attribute at ``ctx.time``; yield what is wrong, return the value.

    Parameters
    ----------
    name : str
        Attribute name; its type, fallback and allowed tokens come from the schema unless
        ``type_name`` is given (non-schema attributes such as ``points``).
    length : int, optional
        Required number of array elements (``length_reason`` explains where it comes from).
    required : bool, optional
        Whether an unauthored attribute is an error; default: when there is no fallback.

    Returns
    -------
    int, float, bool, str, list of str, or ndarray (float64/float32/int64 with the element
    shape of the type, e.g. ``(n, 3)`` for ``point3d[]``); None when unusable.
    """
    spec = None if type_name is not None else attribute_spec(name)
    expected = type_name if type_name is not None else spec.type_name
    fallback = None if spec is None else spec.fallback
    attr = prim.GetAttribute(name)
    authored = bool(attr) and attr.HasAuthoredValue()
    if not authored:
        if fallback is not None and required is not True:
            value = fallback
        elif bool(attr) and attr.Get(ctx.time) is not None and required is not True:
            value = attr.Get(ctx.time)  # a fallback from a registered schema
        else:
            yield MissingAttribute(f"{ctx.at(prim, name)}: expected an authored "
                                   f"{_describe(expected)} value, got none")
            return None
    else:
        # the authored spec's type: GetTypeName gives a schema attribute's declared type
        # whatever was authored (tried: the wrong-type checks then passed bad heads)
        stack = attr.GetPropertyStack(ctx.time)
        got = stack[0].typeName if stack else attr.GetTypeName()
        if got.type != expected.type:
            yield WrongType(f"{ctx.at(attr, name)}: expected type {_describe(expected)}, "
                            f"got {_describe(got)}")
            return None
        value = attr.Get(ctx.time)
        if value is None:
            yield MissingAttribute(f"{ctx.at(attr, name)}: expected a {_describe(expected)} "
                                   f"value at {_time(ctx.time)}, got none")
            return None
    out = _convert(value, expected)

    def place() -> str:                # only when something is wrong (a head reads ~600)
        return ctx.at(attr if authored else prim, name)

    if isinstance(out, np.ndarray):
        if out.dtype.kind == "f" and not np.isfinite(out).all():
            if expected.isArray:
                rows = ~np.all(np.isfinite(out.reshape(len(out), -1)), axis=1)
                r = int(np.flatnonzero(rows)[0])
                got = f"{out[r].tolist()} at index {r}"
            else:
                got = str(out.tolist())
            yield NonFiniteValue(f"{place()}: expected finite values, got {got}")
            return None
        if length is not None and len(out) != length:
            reason = f" ({length_reason})" if length_reason else ""
            yield WrongLength(f"{place()}: expected {length} entries{reason}, got {len(out)}")
            return None
    elif isinstance(out, float) and not math.isfinite(out):
        yield NonFiniteValue(f"{place()}: expected a finite value, got {out}")
        return None
    elif length is not None and isinstance(out, list) and len(out) != length:
        reason = f" ({length_reason})" if length_reason else ""
        yield WrongLength(f"{place()}: expected {length} entries{reason}, got {len(out)}")
        return None
    if spec is not None and spec.allowed_tokens:
        values = out if isinstance(out, list) else [out]
        for v in values:
            if v not in spec.allowed_tokens:
                yield UnknownToken(f"{place()}: expected one of {', '.join(spec.allowed_tokens)}, "
                                   f"got {v!r}")
                return None
    return out


def _time(t: Usd.TimeCode) -> str:
    return "the default time" if t.IsDefault() else f"time {t.GetValue():g}"


def _convert(value, type_name: Sdf.ValueTypeName):
    scalar = type_name.scalarType.type.typeName
    if scalar in NUMERIC_TYPES:
        dtype, shape = NUMERIC_TYPES[scalar]
        if type_name.isArray:
            return np.array(value, dtype=dtype).reshape(-1, *shape)
        if shape:
            return np.array(value, dtype=dtype).reshape(shape)
        return int(value) if dtype is np.int64 else float(value)
    if scalar == "TfToken":
        return [str(v) for v in value] if type_name.isArray else str(value)
    if scalar == "bool":
        return [bool(v) for v in value] if type_name.isArray else bool(value)
    return str(value)


def check_range(ctx: Context, prim: Usd.Prim, name: str, value, *, lo=None, hi=None,
                lo_open: bool = False, hi_open: bool = False, what: str = "values",
                error: type[UsdError] = ValueOutOfRange) -> Checks:
    """Yield ``error`` when any of ``value`` is outside ``lo``/``hi`` (open or closed)."""
    if value is None:
        return None
    if isinstance(value, (int, float)) and not isinstance(value, bool):   # most of them
        v = float(value)
        if not ((lo is not None and (v <= lo if lo_open else v < lo))
                or (hi is not None and (v >= hi if hi_open else v > hi))):
            return value
    arr = np.asarray(value, dtype=np.float64)
    bad = np.zeros(arr.shape, bool)
    if lo is not None:
        bad |= (arr <= lo) if lo_open else (arr < lo)
    if hi is not None:
        bad |= (arr >= hi) if hi_open else (arr > hi)
    if bad.any():
        lo_s = "" if lo is None else f"{'(' if lo_open else '['}{lo:g}"
        hi_s = "" if hi is None else f"{hi:g}{')' if hi_open else ']'}"
        interval = (f"in {lo_s}, {hi_s}" if lo is not None and hi is not None else
                    f"{'>' if lo_open else '>='} {lo:g}" if lo is not None else
                    f"{'<' if hi_open else '<='} {hi:g}")
        flat = arr.reshape(-1)
        idx = int(np.flatnonzero(bad.reshape(-1))[0])
        at = f" at index {idx}" if arr.ndim else ""
        yield error(f"{ctx.at(_attr_or_prim(prim, name), name)}: expected {what} {interval}, "
                    f"got {flat[idx]:g}{at}")
    return value


def check_indices(ctx: Context, prim: Usd.Prim, name: str, indices: np.ndarray,
                  limits: np.ndarray, what: str) -> Checks:
    """Yield :class:`IndexOutOfRange` for the first row of ``indices`` outside ``limits``.

    ``indices`` (n, d) int, ``limits`` (n, d) or (d,) exclusive upper bounds (lower bound 0).
    """
    idx = np.asarray(indices).reshape(len(indices), -1)
    lim = np.broadcast_to(np.asarray(limits).reshape(-1, idx.shape[1]), idx.shape)
    bad = np.any((idx < 0) | (idx >= lim), axis=1)
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        got = idx[r].tolist() if idx.shape[1] > 1 else int(idx[r, 0])
        bound = lim[r].tolist() if idx.shape[1] > 1 else int(lim[r, 0])
        yield IndexOutOfRange(f"{ctx.at(_attr_or_prim(prim, name), name)}: expected {what} "
                              f"inside 0..{bound} (exclusive), got {got} at index {r}")
    return None


def _attr_or_prim(prim: Usd.Prim, name: str) -> Usd.Object:
    attr = prim.GetAttribute(name)
    return attr if attr and attr.HasAuthoredValue() else prim


def fail(error: UsdError) -> Checks:
    """A check that reports one error (for ``yield from tally(fail(...))``)."""
    yield error
    return None


def value_or_raise(checks: Checks):
    """Run a check: raise the first error it yields, else return its value."""
    while True:
        try:
            err = next(checks)
        except StopIteration as stop:
            return stop.value
        raise err


class Tally:
    """Counts the errors of the checks run through it::

        tally = Tally()
        value = yield from tally(read_attr(ctx, prim, name))
        ...
        if tally.count == 0: build the result
    """

    def __init__(self) -> None:
        self.count = 0

    def __call__(self, checks: Checks) -> Checks:
        while True:
            try:
                err = next(checks)
            except StopIteration as stop:
                return stop.value
            self.count += 1
            yield err
