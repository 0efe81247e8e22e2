"""Benchmark: push-down + evaluation of ~100k points and normals per frame, against scipy.

A 5-level 18x4 torus with ~2500 offsets over levels 1-4. Each frame moves the level-0 net (so
nothing is reused between frames), pushes the offsets down to the finest net (float32) and
evaluates ~100k tessellated points and unit normals (float32, preallocated outputs). In the
same run, ``scipy.interpolate.NdBSpline`` evaluates the same points (points only) from the
pushed-down net. Last line: one JSON object.

    python bench/hbspline.py [--json-out bench/results/hbspline.json]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.interpolate import NdBSpline

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import best_of, emit, synthetic_hierarchy  # noqa: E402

from lw_usd.hbspline import make_operators, make_tessellation, push_down  # noqa: E402


def periodic_ndbspline(net: np.ndarray, h: float) -> NdBSpline:
    """The same periodic bicubic surface as an NdBSpline (extended knots, wrapped CVs)."""
    nu, nv = net.shape[:2]
    tu = (np.arange(nu + 7) - 3) * h
    tv = (np.arange(nv + 7) - 3) * h
    iu = (np.arange(nu + 3) - 1) % nu
    iv = (np.arange(nv + 3) - 1) % nv
    return NdBSpline((tu, tv), net[np.ix_(iu, iv)], 3)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=37, help="vertices per level-0 patch")
    ap.add_argument("--json-out", default=None)
    args = ap.parse_args(argv)
    hs = synthetic_hierarchy()
    ops = make_operators(hs)
    tess = make_tessellation(hs, args.samples)
    n = tess.n_points
    out = (np.empty((n, 3), np.float32), np.empty((n, 3), np.float32))
    rng = np.random.default_rng(0)
    frames = [hs.base_points + rng.normal(scale=0.2, size=hs.base_points.shape)
              for _ in range(8)]
    state = {"f": 0}

    def ours():
        bp = frames[state["f"] % len(frames)]
        state["f"] += 1
        net = push_down(ops, bp, dtype=np.float32)[-1]
        tess.evaluate(net, dtype=np.float32, out=out)

    net = push_down(ops, frames[0])[-1]
    h = 2.0 ** -(hs.levels - 1)
    xi = tess.uv

    def scipy_eval():
        return periodic_ndbspline(net, h)(xi)

    ref = scipy_eval()
    state["f"] = 0
    ours()                      # the per-frame path (float32 push-down) on frame 0
    err = float(np.abs(ref - out[0]).max())
    ms = best_of(ours, repeats=7, number=20) * 1e3
    ms_nd = best_of(scipy_eval, repeats=7, number=2) * 1e3
    # the two halves of a frame on their own (diagnostics; the frame is timed as a whole)
    net32 = push_down(ops, frames[0], dtype=np.float32)[-1]
    ms_push = best_of(lambda: push_down(ops, frames[1], dtype=np.float32), 7, 20) * 1e3
    ms_eval = best_of(lambda: tess.evaluate(net32, dtype=np.float32, out=out), 7, 20) * 1e3
    print(f"offsets {hs.offset_total} ({', '.join(str(hs.offset_count(k)) for k in range(5))}), "
          f"points {n}, max |ours - NdBSpline| = {err:.2e} cm", file=sys.stderr)
    emit({"ms_per_frame": round(ms, 3), "ndbspline_ms_per_frame": round(ms_nd, 2),
          "speedup": round(ms_nd / ms, 1), "points": n, "offsets": hs.offset_total,
          "max_abs_diff_cm": err, "push_down_ms": round(ms_push, 3),
          "evaluate_ms": round(ms_eval, 3)}, args.json_out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
