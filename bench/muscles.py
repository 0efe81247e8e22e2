"""Benchmark: 40 muscles + bones + push-down + ~100k points and normals per frame.

A synthetic torus head (18x4 base, 5 levels, ~2500 offsets on levels 1-4) with 40 muscles
of all kinds and contraction types spread over levels 1-3, the jaw and the neck animated.
Measured side by side with the same rig without muscles. Prints one JSON object last; with
``--json-out PATH`` also writes it there.

Run: ``/work/venv/bin/python bench/muscles.py [--frames 48] [--batch 8] [--json-out PATH]``
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from lw_usd.hbspline import make_hierarchy, make_tessellation
from lw_usd.muscles import CONTRACTIONS, KINDS, Bones, make_muscle, make_muscle_rig

OFFSETS = {1: 150, 2: 400, 3: 800, 4: 1150}


def torus_head(seed: int = 0):
    """A torus 'head' (R 10 cm, r 4 cm) with random sparse offsets and bones."""
    nu, nv = 18, 4
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a, b = 2 * np.pi * i / nu, 2 * np.pi * j / nv
    base = np.stack([(10 + 4 * np.cos(b)) * np.cos(a), (10 + 4 * np.cos(b)) * np.sin(a),
                     4 * np.sin(b)], -1)
    rng = np.random.default_rng(seed)
    lv, ij, vals = [], [], []
    for k, c in OFFSETS.items():
        gu, gv = nu * 2**k, nv * 2**k
        flat = rng.choice(gu * gv, c, replace=False)
        lv.append(np.full(c, k))
        ij.append(np.stack([flat // gv, flat % gv], 1))
        vals.append(rng.normal(0.0, 0.3 / 2**k, (c, 3)))
    hs = make_hierarchy(base, levels=5, offset_levels=np.concatenate(lv),
                        offset_indices=np.concatenate(ij), offset_values=np.concatenate(vals))
    jaw = np.clip(np.cos(a) * 1.5, 0.0, 1.0) * (np.sin(b) < 0.5)
    neck = np.clip(0.5 + 0.5 * np.sin(a), 0.0, 1.0)
    bones = Bones(jaw_weights=jaw, neck_weights=neck, jaw_pivot=np.array([0.0, 0.0, -4.0]),
                  jaw_axis=np.array([0.0, 1.0, 0.0]), jaw_forward=0.6,
                  neck_pivot=np.array([0.0, -12.0, 0.0]),
                  eye_centers=np.array([[3.0, 6.0, 8.0], [-3.0, 6.0, 8.0]]))
    return hs, bones


def muscles(count: int = 40, seed: int = 1):
    """``count`` muscles of every kind and contraction type on levels 1-3."""
    rng = np.random.default_rng(seed)
    out = []
    for n in range(count):
        kind = KINDS[n % len(KINDS)]
        level = 1 + n % 3
        att = np.array([rng.uniform(0, 18), rng.uniform(0, 4)])
        ang = rng.uniform(0, 2 * math.pi)
        size = rng.uniform(1.2, 2.0)
        ins = att + size * np.array([math.cos(ang), 0.5 * math.sin(ang)])
        foci = np.stack([att, att + 0.5 * size * np.array([1.0, 0.0])])
        out.append(make_muscle(f"M{n:02d}", kind, contraction=CONTRACTIONS[n % 3],
                               level=level, attachment_level=int(rng.integers(0, level)),
                               attachment=att, insertion=ins, angle=60.0, width=0.35,
                               length=1.4, skin_thickness=0.4, foci=foci))
    return out


def run(frames: int, batch: int, repeats: int) -> dict:
    hs, bones = torus_head()
    ms = muscles()
    rig = make_muscle_rig(hs, ms, bones)
    bare = make_muscle_rig(hs, [], bones, operators=rig.operators)
    tess = make_tessellation(hs, 37)
    t = np.arange(frames) / 24.0
    act = 0.5 + 0.5 * np.sin(t[:, None] * 3.0 + np.arange(len(ms))[None, :])
    jaw = 10.0 + 10.0 * np.sin(t * 2.0)
    neck = np.stack([5 * np.sin(t), 10 * np.sin(0.7 * t), 3 * np.sin(1.3 * t)], -1)
    nu, nv = hs.grid_shape(hs.levels - 1)
    nets = np.empty((batch, nu, nv, 3))
    pts = np.empty((tess.n_points, 3), np.float32)
    nrm = np.empty((tess.n_points, 3), np.float32)

    def one_pass(r) -> float:
        start = time.perf_counter()
        for f0 in range(0, frames, batch):
            sl = slice(f0, f0 + batch)
            r.evaluate(act[sl] if r is rig else np.zeros((batch, 0)), jaw[sl], neck[sl],
                       out=nets)
            for f in range(batch):
                tess.evaluate(nets[f], dtype=np.float32, out=(pts, nrm))
        return (time.perf_counter() - start) / frames

    one_pass(rig), one_pass(bare)                      # warm the workspaces
    with_m, without = [], []
    for _ in range(repeats):                           # interleaved: same machine load
        with_m.append(one_pass(rig))
        without.append(one_pass(bare))
    ms_with = 1e3 * min(with_m)
    ms_without = 1e3 * min(without)
    entries = sum(len(rig.influence(m.name)[1]) for m in ms)
    return {"benchmark": "muscles", "frames": frames, "batch": batch, "muscles": len(ms),
            "influence_entries": int(entries), "offsets": int(hs.offset_total),
            "points": int(tess.n_points), "ms_per_frame": round(ms_with, 3),
            "ms_per_frame_without_muscles": round(ms_without, 3),
            "overhead_ratio": round(ms_with / ms_without, 3),
            "targets": {"ms_per_frame": 3.5, "overhead_ratio": 1.4}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=48)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--json-out", type=Path, default=None)
    a = p.parse_args(argv)
    res = run(a.frames, a.batch, a.repeats)
    line = json.dumps(res)
    if a.json_out is not None:
        a.json_out.parent.mkdir(parents=True, exist_ok=True)
        tmp = a.json_out.with_suffix(".tmp")
        tmp.write_text(line + "\n")
        os.replace(tmp, a.json_out)
    print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
