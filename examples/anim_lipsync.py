"""Lip sync from text or a timing file, printed as a viseme strip and a jaw curve.

    python examples/anim_lipsync.py "Bobby ripped the ledger."
    python examples/anim_lipsync.py path/to/file.TextGrid   (.tsv .json .pgo .dat too)
    python examples/anim_lipsync.py "Hello." --rhubarb out.tsv

``--rhubarb`` writes the viseme segments as a Rhubarb TSV (shapes via a viseme -> shape map),
which Rhubarb-aware tools can read back.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from lw_usd.anim.curves import evaluate_tracks
from lw_usd.anim.speech import make_speech
from lw_usd.anim.timing import PhoneTimeline, read_timeline, write_rhubarb_tsv
from lw_usd.errors import LangwidereError

#: closest Rhubarb shape for each Meta viseme (for exporting only)
TO_RHUBARB = {"sil": "X", "PP": "A", "FF": "G", "TH": "B", "DD": "B", "kk": "B", "CH": "B",
              "SS": "B", "nn": "H", "RR": "E", "aa": "D", "E": "C", "ih": "C", "oh": "E",
              "ou": "F"}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("source", help="text to speak, or a timing file")
    ap.add_argument("--fps", type=float, default=24.0)
    ap.add_argument("--rhubarb", help="write the visemes as Rhubarb TSV")
    args = ap.parse_args(argv)
    try:
        src = Path(args.source)
        speech = make_speech(read_timeline(src, fps=args.fps) if src.is_file() else args.source)
    except LangwidereError as exc:
        print(exc, file=sys.stderr)
        return 2
    vis = speech.visemes
    print(" ".join(f"{lab}@{s:.2f}" for s, lab in zip(vis.starts, vis.labels)))
    t = np.arange(0.0, vis.duration + 0.3, 1.0 / args.fps)
    curves = evaluate_tracks(speech.tracks, t)
    jaw, press = curves["jaw"], curves.get("muscle:OrbicularisOrisUpper_L", np.zeros_like(t))
    for ti, j, p in zip(t, jaw, press):
        print(f"{ti:6.2f}s jaw {j:5.1f} {'#' * int(round(j * 2)):<30} lips {'=' * int(p * 10)}")
    if args.rhubarb:
        write_rhubarb_tsv(PhoneTimeline(vis.starts, vis.ends,
                                        tuple(TO_RHUBARB[v] for v in vis.labels)), args.rhubarb)
        print(f"wrote {args.rhubarb}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
