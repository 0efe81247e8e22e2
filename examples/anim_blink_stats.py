"""Simulated blink statistics per state, against the published human ranges.

    python examples/anim_blink_stats.py [--minutes 60] [--seed 0]
"""

from __future__ import annotations

import argparse

import numpy as np

from lw_usd.anim.periodic import STATES, sample_blinks

#: Bentivoglio et al. 1997 means; Doughty 2001 95 % ranges (blinks per minute)
HUMAN = {"rest": (17.0, "8-21"), "talking": (26.0, "10.5-32.5"), "reading": (4.5, "1.4-14.4")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    for state in STATES:
        ev = sample_blinks(0.0, args.minutes * 60, rng=np.random.default_rng(args.seed),
                           state=state)
        gaps = np.diff(ev.onset)
        mean, rng = HUMAN[state]
        print(f"{state:<8} {len(ev) / args.minutes:5.1f}/min (human {mean}, range {rng}); "
              f"incomplete {np.mean(ev.amplitude < 0.95):.0%}; double {np.mean(gaps < 0.6):.0%}; "
              f"duration {np.mean(ev.close + ev.hold + ev.open) * 1000:.0f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
