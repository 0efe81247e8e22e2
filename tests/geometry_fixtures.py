"""Synthetic geometry shared by the tests (seeded): torus nets, random sparse offsets, a
small bumpy hierarchy, the rig's point-major layout."""

from __future__ import annotations

import numpy as np


def torus_base(nu: int = 18, nv: int = 4, big: float = 10.0, small: float = 4.0) -> np.ndarray:
    """Level-0 control net ``(nu, nv, 3)`` of a torus (u around the axis, v around the tube)."""
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = 2 * np.pi * i / nu
    b = 2 * np.pi * j / nv
    return np.stack([(big + small * np.cos(b)) * np.cos(a),
                     (big + small * np.cos(b)) * np.sin(a), small * np.sin(b)], -1)


def random_offsets(hs, counts, seed: int = 0, scale: float = 0.3):
    """Random sparse offsets: ``counts[k-1]`` offsets on level k, magnitude ~scale / 2**k."""
    rng = np.random.default_rng(seed)
    lv, ij, vals = [], [], []
    for k, m in enumerate(counts, start=1):
        nu, nv = hs.grid_shape(k)
        flat = rng.choice(nu * nv, m, replace=False)
        lv.append(np.full(m, k))
        ij.append(np.stack([flat // nv, flat % nv], 1))
        vals.append(rng.normal(scale=scale / 2**k, size=(m, 3)))
    return np.concatenate(lv), np.concatenate(ij), np.concatenate(vals)


def bumpy_hierarchy(periodic=(True, True), levels: int = 4, seed: int = 3):
    """A 7 x 5 torus net with seeded bumps and random offsets on every finer level."""
    from lw_usd.hbspline import make_hierarchy

    nu, nv = 7, 5
    base = torus_base(nu, nv) + np.random.default_rng(seed).normal(scale=0.3, size=(nu, nv, 3))
    hs = make_hierarchy(base, levels=levels, periodic=periodic)
    counts = [min(25 * 2**k, int(np.prod(hs.grid_shape(k))) // 2) for k in range(1, levels)]
    lv, ij, vals = random_offsets(hs, counts, seed=seed)
    return make_hierarchy(base, levels=levels, periodic=periodic, offset_levels=lv,
                          offset_indices=ij, offset_values=vals)


def point_major(nets: np.ndarray) -> np.ndarray:
    """``(F, nu, nv, 3)`` nets in the rig's point-major layout ``(nu * nv, F * 3)``."""
    f = nets.shape[0]
    return np.ascontiguousarray(nets.reshape(f, -1, 3).transpose(1, 0, 2).reshape(-1, f * 3))
