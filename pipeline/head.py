"""``lw head``: create head assets.

    lw head new -o head.usda [--variant NAME] [--age YEARS] [--samples N]
    lw head list
"""

from __future__ import annotations

import sys
import time

from pipeline.common import USD_SUFFIXES, check_output, check_samples, make_parser, print_json

__all__ = ["main"]


def _parser():
    p = make_parser("lw head", __doc__.strip().splitlines()[0])
    sub = p.add_subparsers(dest="action", metavar="ACTION")
    sub.required = True
    new = sub.add_parser("new", help="write a new head asset")
    new.add_argument("-o", "--output", required=True, help="head asset to write (.usda/.usd)")
    new.add_argument("--variant", default="default", help="character ('lw head list')")
    new.add_argument("--age", type=float, metavar="YEARS",
                     help="grow or age the character to YEARS (5-95; the heads are 35)")
    new.add_argument("--samples", type=int, help="tessellation vertices per level-0 patch "
                     "(default: the head's own)")
    new.add_argument("--json", action="store_true", help="JSON summary on stdout")
    sub.add_parser("list", help="the variant names, one a line, 'default' first")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = _parser().parse_args(argv)
    from lw_usd.face.build import build_head, list_variants

    if args.action == "list":
        for name in list_variants():
            print(name)
        return 0
    from dataclasses import replace

    from lw_usd.errors import FaceError, UsageError

    variants = list_variants()
    if args.variant not in variants:
        raise FaceError(f"--variant: expected one of {', '.join(variants)}, "
                        f"got {args.variant!r}")
    check_samples(args.samples)
    from lw_usd.face.aging import AGE_RANGE, age_head

    if args.age is not None and not AGE_RANGE[0] <= args.age <= AGE_RANGE[1]:
        raise UsageError(f"--age: expected years in {AGE_RANGE[0]:g}..{AGE_RANGE[1]:g}, "
                         f"got {args.age:g}")
    out = check_output(args.output, suffixes=USD_SUFFIXES)
    t0 = time.perf_counter()
    head = build_head(args.variant)
    if args.age is not None:
        head = age_head(head, args.age)
    if args.samples is not None:
        head = replace(head, samples_per_patch=args.samples)
    from lw_usd.usd import write_head

    write_head(head, out)
    hs = head.surface
    summary = {"output": str(out), "variant": args.variant, "age": args.age,
               "levels": hs.levels,
               "offsets": hs.offset_total,
               "offsets_per_level": [hs.offset_count(k) for k in range(hs.levels)],
               "muscles": len(head.muscles), "landmarks": len(head.landmarks),
               "seconds": round(time.perf_counter() - t0, 2)}
    if args.json:
        print_json(summary)
    else:
        age = "" if args.age is None else f" at {args.age:g} years"
        print(f"wrote {out} ({args.variant}{age}: {hs.offset_total} offsets, "
              f"{len(head.muscles)} muscles)")
    return 0
