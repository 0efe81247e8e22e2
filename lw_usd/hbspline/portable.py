"""Products and angles whose bits do not depend on the machine.

numpy hands float64 dot and matrix products (``a @ b``, ``np.dot``, ``np.linalg.norm`` of a
whole array, ``np.linalg.solve``) to the BLAS and LAPACK it was built with, and OpenBLAS
picks its kernels for the CPU it runs on; some of numpy's own functions (``arctan2``,
``power``, ``exp``, ...) are dispatched by CPU too. The same call then rounds differently on
different machines: even 3-element dot products differ between OpenBLAS's Haswell and
Prescott kernels (``OPENBLAS_CORETYPE``), and numpy's AVX2 ``arctan2`` rounds some angles
differently from its baseline one. What an evaluator precomputes from a head (the muscles'
fields, rest lengths and gains, the bone levels' neutral nets) feeds every frame a bake
writes, so on a farm of mixed CPUs two workers baking the same shot wrote chunks that
differed in their last bits. Those paths use these instead: numpy's ``einsum`` (its own
loops, no BLAS; the same bits with numpy's AVX-512 and AVX2 paths turned off), a 2 x 2 solve
by Cramer's rule and an ``arctan2`` of IEEE arithmetic alone.
``tests/pipeline/test_bake_portable.py`` bakes under other CPUs' code paths and compares
the bytes.
"""

from __future__ import annotations

import numpy as np

__all__ = ["matmul", "norm", "solve2", "arctan2"]


def matmul(a, b) -> np.ndarray:
    """``a @ b`` of float64 arrays without BLAS: vectors, matrices, or stacks of matrices
    ``(..., n, m) @ (..., m, p)`` broadcast as ``@`` does; a 0-d array for two vectors."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.ndim == 0 or b.ndim == 0:
        raise ValueError(f"matmul: expected arrays of 1 or more dimensions, got {a.ndim}-D "
                         f"and {b.ndim}-D")
    if a.ndim == 1:
        sub = "i,i->" if b.ndim == 1 else "j,...jk->...k"
    else:
        sub = "...ij,j->...i" if b.ndim == 1 else "...ij,...jk->...ik"
    return np.einsum(sub, a, b)


def norm(v) -> float:
    """The Euclidean length of all of ``v`` (``np.linalg.norm(v)`` without BLAS)."""
    v = np.asarray(v, dtype=np.float64).ravel()
    return float(np.sqrt(np.einsum("i,i->", v, v)))


def solve2(m, b) -> np.ndarray:
    """``x`` with ``m @ x = b`` for a 2 x 2 ``m`` (Cramer's rule, not LAPACK)."""
    (p, q), (r, s) = np.asarray(m, dtype=np.float64)
    b0, b1 = np.asarray(b, dtype=np.float64)
    det = p * s - q * r
    if det == 0.0:
        raise np.linalg.LinAlgError("solve2: singular matrix")
    return np.array([(b0 * s - q * b1) / det, (p * b1 - b0 * r) / det])


# Cephes' atan (Moshier): a rational approximation on [0, 0.66] after reducing the argument
# with tan(3 pi / 8) and tan(pi / 8); peak relative error ~2e-16 in IEEE double
_T3P8 = 2.41421356237309504880      # tan(3 pi / 8)
_MOREBITS = 6.123233995736765886130e-17
_P = (-8.750608600031904122785e-1, -1.615753718733365076637e1, -7.500855792314704667340e1,
      -1.228866684490136173410e2, -6.485021904942025371773e1)
_Q = (2.485846490142306297962e1, 1.650270098316988542046e2, 4.328810604912902668951e2,
      4.853903996359136964868e2, 1.945506571482613964425e2)


def _atan_nonneg(x: np.ndarray) -> np.ndarray:
    """atan of finite ``x >= 0`` (float64 arrays), by +, -, *, / alone."""
    big = x > _T3P8
    mid = (x > 0.66) & ~big
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(big, -1.0 / np.where(big, x, 1.0),
                     np.where(mid, (x - 1.0) / (x + 1.0), x))
    base = np.where(big, np.pi / 2, np.where(mid, np.pi / 4, 0.0))
    extra = np.where(big, _MOREBITS, np.where(mid, 0.5 * _MOREBITS, 0.0))
    zz = z * z
    p = ((((_P[0] * zz + _P[1]) * zz + _P[2]) * zz + _P[3]) * zz + _P[4])
    q = (((((zz + _Q[0]) * zz + _Q[1]) * zz + _Q[2]) * zz + _Q[3]) * zz + _Q[4])
    return base + ((z * zz * p / q + extra) + z)


def arctan2(y, x) -> np.ndarray:
    """``np.arctan2(y, x)`` of finite float64 arrays by IEEE arithmetic alone, the same bits
    on every machine (within ~1 ulp of numpy's). ``(0, 0)`` gives 0; signed zeros are not
    told apart (``(0, -0)`` gives 0)."""
    y = np.asarray(y, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    ay, ax = np.abs(y), np.abs(x)
    steep = ay > ax                                   # |angle| past pi / 4: use x / y
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(steep, ax / np.where(steep, ay, 1.0), ay / np.where(ax > 0, ax, 1.0))
    r = np.where((ax == 0) & (ay == 0), 0.0, r)
    a = _atan_nonneg(r)
    a = np.where(steep, np.pi / 2 - a, a)             # the first quadrant's angle of |y|, |x|
    a = np.where(x < 0, np.pi - a, a)
    return np.where(y < 0, -a, a)
