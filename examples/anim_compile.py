"""Compile an animation script and summarise the resulting Performance.

    python examples/anim_compile.py [SCRIPT] [--npz OUT.npz]

Without SCRIPT, compiles examples/anim_hello.toml. Prints the most active muscles, the jaw
range and the blink count; ``--npz`` saves every curve for plotting.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from lw_usd.anim import MUSCLE_NAMES, compile_script
from lw_usd.errors import LangwidereError


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("script", nargs="?", default=str(Path(__file__).with_name("anim_hello.toml")))
    ap.add_argument("--npz", help="write frames, muscles, jaw, neck and gaze to this file")
    args = ap.parse_args(argv)
    try:
        perf = compile_script(args.script)
    except LangwidereError as exc:
        print(exc, file=sys.stderr)
        return 2
    act = perf.activation_matrix()
    print(f"{perf.n_frames} frames at {perf.fps:g} fps "
          f"({perf.frames[0]:g}..{perf.frames[-1]:g}), audio: {perf.audio}")
    print(f"jaw {perf.jaw.min():.1f}..{perf.jaw.max():.1f} deg; "
          f"gaze yaw {perf.gaze[:, 0].min():.1f}..{perf.gaze[:, 0].max():.1f} deg")
    lid = perf.muscles["OrbicularisOculiPalpebral_L"]
    blinks = int(np.sum((lid[1:] > 0.5) & (lid[:-1] <= 0.5)))
    print(f"blinks (lid above 0.5): {blinks}")
    print("most active muscles (peak, mean):")
    for j in np.argsort(act.max(axis=0))[::-1][:10]:
        print(f"  {MUSCLE_NAMES[j]:<36} {act[:, j].max():.2f}  {act[:, j].mean():.3f}")
    if args.npz:
        np.savez(args.npz, frames=perf.frames, fps=perf.fps, names=np.array(MUSCLE_NAMES),
                 activations=act, jaw=perf.jaw, neck=perf.neck, gaze=perf.gaze)
        print(f"wrote {args.npz}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
