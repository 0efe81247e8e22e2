"""``lw validate``: check USD files against every usd-core validator and the langwidere rules.

    lw validate FILE [FILE ...] [--strict] [--json]

Exit status: 0 all clean, 1 findings, 2 an unreadable file (missing, not USD; the other files
are still checked) or bad usage. ``--strict`` also reports warnings (time samples not covering
the frame range, usd-core warnings); ``--json`` prints ``{"file", "strict", "clean",
"findings": [...]}`` for one file, a list of them for several (an unreadable file's has
``"error"`` instead of findings).
"""

from __future__ import annotations

import sys

from pipeline.common import make_parser, print_json

__all__ = ["main"]


def _parser():
    p = make_parser("lw validate", __doc__.strip().splitlines()[0])
    p.add_argument("files", nargs="+", metavar="FILE",
                   help="USD files (head assets, animation layers, shots, rigs)")
    p.add_argument("--strict", action="store_true", help="also report warnings")
    p.add_argument("--json", action="store_true", help="print the findings as JSON on stdout")
    return p


def main(argv: list[str]) -> int:
    """Run ``lw validate``; return 0 (clean), 1 (findings); a user error raises (exit 2) for
    one file, and for several is said on stderr, the others checked, and 2 returned."""
    args = _parser().parse_args(argv)
    from lw_usd.errors import LangwidereError
    from lw_usd.usd import validate_stage

    reports, status = [], 0
    for name in args.files:
        try:
            findings = validate_stage(name, strict=args.strict)
        except LangwidereError as exc:
            if len(args.files) == 1:
                raise
            sys.stderr.write(f"lw validate: error: {exc}\n")
            reports.append({"file": name, "strict": args.strict, "clean": False,
                            "error": str(exc)})
            status = 2
            continue
        reports.append({"file": name, "strict": args.strict, "clean": not findings,
                        "findings": [f.to_dict() for f in findings]})
        if findings:
            status = max(status, 1)
        if not args.json:
            for f in findings:
                print(f)
            errors = sum(f.severity == "error" for f in findings)
            print(f"{name}: clean" if not findings else
                  f"{name}: {errors} error(s), {len(findings) - errors} warning(s)")
    if args.json:
        print_json(reports[0] if len(args.files) == 1 else reports)
    return status


if __name__ == "__main__":  # pragma: no cover
    from pipeline.cli import run_stage

    sys.exit(run_stage("pipeline.validate", sys.argv[1:], verbose=False, prog="lw validate"))
