"""Periodic 1-D bases as stencils: the programs the tessellation runs on shifted slices of a
padded net (numpy) and that the compiled kernel (``_kernels.c``) runs element by element, with
the same float32 operations in the same order, so both give the same bits."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Stencil", "make_stencil", "stencil_program", "stencil_ops", "kernel_program",
           "normal_scale", "run_ops"]


@dataclass(frozen=True)
class Stencil:
    """A periodic 1-D basis (``n_s`` samples of ``n_cv`` CVs) and its derivative as stencils.

    Sample ``j = q * period + r`` (phase ``r``) of derivative ``d`` is ``scale * sum(coef *
    cv[q * step + off])`` over the taps ``(off, coef)`` of ``phases[d][r]``, ``off`` indexing
    the CV axis padded with ``pad[0]`` wrapped CVs before it and ``pad[1]`` after. With one
    scale for every phase it is ``scale[d]``, left for the caller to apply; otherwise each
    phase carries its own (and ``scale[d]`` is 1). At the default density of a head the samples
    are the finest knots: taps ``(1, 4, 1)`` (scale 1/6) and ``(-1, 1)`` (scale ``1/(2h)``).
    """

    n_s: int
    n_cv: int
    pad: tuple[int, int]
    period: int
    step: int
    phases: tuple[tuple[tuple[tuple[tuple[int, float], ...], float | None], ...], ...]
    scale: tuple[float, float]


def make_stencil(b0: np.ndarray, b1: np.ndarray) -> Stencil | None:
    """The stencil form of a periodic basis and its derivative (dense ``(n_s, n_cv)``), or None
    if they are not shifts of ``period`` rows by ``step`` CVs. Weights below ``1e-12`` of a
    row's largest are zeros and the rows of a phase may differ by that much (sample parameters
    such as ``j / 3`` are rounded)."""
    n_s, n_cv = b0.shape
    g = math.gcd(n_s, n_cv)
    period, step = n_s // g, n_cv // g
    counts = [len(range(r, n_s, period)) for r in range(period)]
    per_deriv, lo, hi = [], 0, 0
    for b in (b0, b1):
        phases, rebuilt = [], np.zeros_like(b)
        for r in range(period):
            cols = np.flatnonzero(np.abs(b[r]) > 1e-12 * np.abs(b[r]).max())
            if not len(cols):
                return None
            centre = (r * step) // period
            rel = (cols - centre + n_cv // 2) % n_cv - n_cv // 2
            taps = [(int(centre + rel[i]), float(b[r, cols[i]])) for i in np.argsort(rel)]
            q = np.arange(counts[r])
            for off, w in taps:
                rebuilt[r + q * period, (q * step + off) % n_cv] += w
            lo = min(lo, taps[0][0])
            hi = max(hi, (counts[r] - 1) * step + taps[-1][0])
            phases.append(taps)
        if not np.allclose(rebuilt, b, rtol=0.0, atol=1e-12 * np.abs(b).max()):
            return None
        per_deriv.append(phases)
    pad = (-lo, max(0, hi - (n_cv - 1)))
    if max(pad) > n_cv:                     # a window wider than the net: not worth it
        return None
    out_phases, scales = [], []
    for phases in per_deriv:
        sc = [min(abs(w) for _, w in taps) for taps in phases]
        common = all(x == sc[0] for x in sc)
        out_phases.append(tuple(
            (tuple((off + pad[0], w / s) for off, w in taps), None if common else s)
            for taps, s in zip(phases, sc)))
        scales.append(sc[0] if common else 1.0)
    return Stencil(n_s, n_cv, pad, period, step, tuple(out_phases), tuple(scales))


# the operations of a stencil program (shared with the compiled kernel, _kernels.c)
_ADD2, _SUB2, _MUL1, _ADD, _SUB, _MULADD, _SCALE = range(7)


def stencil_program(st: Stencil, deriv: int) -> list[list[tuple[int, int, int, float]]]:
    """Per phase, the operations ``(op, a, b, coef)`` that make one sample of derivative
    ``deriv`` from the padded CVs ``q * step + a`` (and ``+ b``): unit coefficients are adds
    and subtracts; a sum starts from two of them where it can (the default's points: 3
    operations, a derivative: 1). The numpy path (:func:`stencil_ops`) and the compiled
    kernel run the same program, so they give the same bits."""
    phases = []
    for taps, scale in st.phases[deriv]:
        terms = sorted(taps, key=lambda term: (term[1] != 1.0, term[1] != -1.0))
        (a0, c0), rest = terms[0], terms[1:]
        prog = []
        if c0 == 1.0 and rest and rest[0][1] in (1.0, -1.0):
            a1, c1 = rest.pop(0)
            prog.append((_ADD2 if c1 == 1.0 else _SUB2, a0, a1, 1.0))
        else:
            prog.append((_MUL1, a0, 0, c0))
        for a, c in rest:
            if c in (1.0, -1.0):
                prog.append((_ADD if c == 1.0 else _SUB, a, 0, 1.0))
            else:
                prog.append((_MULADD, a, 0, c))
        if scale is not None:
            prog.append((_SCALE, 0, 0, scale))
        phases.append(prog)
    return phases


def stencil_ops(st: Stencil, deriv: int, src: np.ndarray, dst: np.ndarray,
                 tmp: np.ndarray, axis: int, dt: np.dtype) -> list:
    """Operations ``(ufunc, a, b, out)`` running :func:`stencil_program` along ``axis``:
    ``src`` is padded along it, ``dst`` and ``tmp`` have the samples."""

    def along(a, start, stride, count):
        idx = [slice(None)] * a.ndim
        idx[axis] = slice(start, start + stride * (count - 1) + 1, stride)
        return a[tuple(idx)]

    ops = []
    for r, prog in enumerate(stencil_program(st, deriv)):
        count = len(range(r, st.n_s, st.period))
        o, t = along(dst, r, st.period, count), along(tmp, r, st.period, count)

        def cv(off, count=count):
            return along(src, off, st.step, count)

        for op, a, b, c in prog:
            if op in (_ADD2, _SUB2):
                ops.append((np.add if op == _ADD2 else np.subtract, cv(a), cv(b), o))
            elif op == _MUL1:
                ops.append((np.multiply, cv(a), dt.type(c), o))
            elif op in (_ADD, _SUB):
                ops.append((np.add if op == _ADD else np.subtract, o, cv(a), o))
            elif op == _MULADD:
                ops.append((np.multiply, cv(a), dt.type(c), t))
                ops.append((np.add, o, t, o))
            else:
                ops.append((np.multiply, o, dt.type(c), o))
    return ops


def kernel_program(st: Stencil, deriv: int) -> tuple:
    """:func:`stencil_program` encoded for the compiled kernel."""
    phases = stencil_program(st, deriv)
    starts = np.cumsum([0] + [len(p) for p in phases]).astype(np.intc)
    flat = [ins for p in phases for ins in p]
    code = np.array([(op, a, b) for op, a, b, _ in flat], np.intc).reshape(-1)
    coef = np.array([c for *_, c in flat], np.float32)
    return (st.period, st.step, st.pad[0], st.n_s, starts, code, coef)


def normal_scale(su: np.ndarray, sv: np.ndarray, n: np.ndarray, t: np.ndarray,
                  s: np.ndarray, out: np.ndarray | None = None) -> None:
    """``n = S_u x S_v`` and ``s = 1 / |n|`` from component-major derivatives ``(3, ...)``
    (``t``: scratch of one component's shape); ``|n|`` is clamped at 1e-10, so a degenerate
    normal stays 0 when multiplied by ``s``. ``out`` (``(..., 3)``, interleaved), if given,
    receives the unit normals ``n * s``."""
    for a, b, c in ((1, 2, 0), (2, 0, 1), (0, 1, 2)):   # n_c = su_a sv_b - su_b sv_a
        np.multiply(su[a], sv[b], out=n[c])
        np.multiply(su[b], sv[a], out=t)
        np.subtract(n[c], t, out=n[c])
        if c == 0:
            np.multiply(n[0], n[0], out=s)
        else:
            np.multiply(n[c], n[c], out=t)
            np.add(s, t, out=s)
    np.maximum(s, 1e-20, out=s)
    np.sqrt(s, out=s)
    np.divide(1.0, s, out=s)
    if out is not None:
        for c in range(3):
            np.multiply(n[c], s, out=out[..., c])


def run_ops(ops: list) -> None:
    """Run precomputed ``(ufunc, a, b, out)`` operations (products, stencil adds)."""
    for f, a, b, o in ops:
        f(a, b, out=o)
