"""Slow reference B-spline evaluation (Cox–de Boor recursion, scalar), for checking the fast one."""

from __future__ import annotations

import numpy as np


def cox_de_boor(knots, i: int, p: int, t: float) -> float:
    if p == 0:
        last = t == knots[-1] and knots[i] < knots[i + 1] == knots[-1]
        return 1.0 if (knots[i] <= t < knots[i + 1]) or last else 0.0
    a = 0.0
    d1 = knots[i + p] - knots[i]
    if d1 > 0:
        a = (t - knots[i]) / d1 * cox_de_boor(knots, i, p - 1, t)
    b = 0.0
    d2 = knots[i + p + 1] - knots[i + 1]
    if d2 > 0:
        b = (knots[i + p + 1] - t) / d2 * cox_de_boor(knots, i + 1, p - 1, t)
    return a + b


def periodic_basis(n: int, h: float, t: float) -> np.ndarray:
    """Values of the n periodic cubic basis functions (CV i centred at i*h) at t."""
    # unwrap: periodic basis j = sum over shifts of the open uniform B-spline with knots
    # (j-2)h .. (j+2)h
    out = np.zeros(n)
    period = n * h
    for j in range(n):
        for shift in (-1, 0, 1):
            c = j * h + shift * period
            knots = [c + (q - 2) * h for q in range(5)]
            out[j] += cox_de_boor(knots, 0, 3, t)
    return out


def clamped_basis(knots, t: float) -> np.ndarray:
    n = len(knots) - 4
    return np.array([cox_de_boor(knots, i, 3, t) for i in range(n)])


def surface_point(net, bu, bv) -> np.ndarray:
    return np.einsum("i,j,ijc->c", bu, bv, net)
