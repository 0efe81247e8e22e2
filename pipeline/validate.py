"""``lw validate``: check a USD file against every usd-core validator and the langwidere rules.

    lw validate FILE [--strict] [--json]

Exit status: 0 clean, 1 findings, 2 unreadable file (missing, not USD) or bad usage.
``--strict`` also reports warnings (time samples not covering the frame range, usd-core
warnings); ``--json`` prints ``{"file", "strict", "clean", "findings": [...]}``.
"""

from __future__ import annotations

import sys

from pipeline.common import make_parser, print_json

__all__ = ["main"]


def _parser():
    p = make_parser("lw validate", __doc__.strip().splitlines()[0])
    p.add_argument("file", help="USD file (head asset, animation layer, shot, rig)")
    p.add_argument("--strict", action="store_true", help="also report warnings")
    p.add_argument("--json", action="store_true", help="print the findings as JSON on stdout")
    return p


def main(argv: list[str]) -> int:
    """Run ``lw validate``; return 0 (clean), 1 (findings); user errors raise (exit 2)."""
    args = _parser().parse_args(argv)
    from lw_usd.usd import validate_stage

    findings = validate_stage(args.file, strict=args.strict)
    if args.json:
        print_json({"file": args.file, "strict": args.strict, "clean": not findings,
                    "findings": [f.to_dict() for f in findings]})
    else:
        for f in findings:
            print(f)
        errors = sum(f.severity == "error" for f in findings)
        summary = (f"{args.file}: clean" if not findings else
                   f"{args.file}: {errors} error(s), {len(findings) - errors} warning(s)")
        print(summary)
    return 1 if findings else 0


if __name__ == "__main__":  # pragma: no cover
    from pipeline.cli import run_stage

    sys.exit(run_stage("pipeline.validate", sys.argv[1:], verbose=False, prog="lw validate"))
