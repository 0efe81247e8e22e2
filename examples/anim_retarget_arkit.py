"""Retarget an ARKit / Live Link Face CSV take onto the anatomical muscles.

    python examples/anim_retarget_arkit.py TAKE.csv [--fps 24]

Prints how well the muscle solution reproduces the captured blendshape weights.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from lw_usd.anim.arkit import ARKIT_NAMES, retarget_take, synthesize_weights
from lw_usd.anim.capture import read_arkit_csv
from lw_usd.errors import LangwidereError


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("take")
    ap.add_argument("--fps", type=float, default=None)
    args = ap.parse_args(argv)
    try:
        take = read_arkit_csv(args.take)
    except LangwidereError as exc:
        print(exc, file=sys.stderr)
        return 2
    perf = retarget_take(take, fps=args.fps)
    print(f"take: {take.weights.shape[0]} rows at {take.fps:g} fps -> {perf.n_frames} frames "
          f"at {perf.fps:g} fps")
    w = np.stack([np.interp(perf.times, take.times, take.weights[:, j]) for j in range(52)], 1)
    back = synthesize_weights(perf.activation_matrix(), jaw=perf.jaw, gaze=perf.gaze)
    err = np.abs(back - w).mean(axis=0)
    print("shapes reproduced worst (mean |error|):")
    for j in np.argsort(err)[::-1][:8]:
        print(f"  {ARKIT_NAMES[j]:<22} {err[j]:.3f}  (captured mean {w[:, j].mean():.3f})")
    print(f"jaw {perf.jaw.max():.1f} deg max; gaze pitch {perf.gaze[:, 1].min():.1f}.."
          f"{perf.gaze[:, 1].max():.1f} deg")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
