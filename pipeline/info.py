"""``lw info``: summarize a head asset, animation layer or shot.

    lw info FILE [--json]

Prints the stage metadata, what wrote it (a baked shot: its form, frames and chunk files; a
blend-shape rig: its set, shapes, correctives, inbetweens and tolerance),
each head (levels, offsets per level, muscles by kind, landmarks, parts) and what is animated
(muscles, pose attributes, frame range). Exit 0, or 2 when the file cannot be read.
"""

from __future__ import annotations

import sys

from pipeline.common import make_parser, print_json

__all__ = ["main", "format_info"]


def _parser():
    p = make_parser("lw info", __doc__.strip().splitlines()[0])
    p.add_argument("file", help="USD file")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    return p


def format_info(info: dict) -> str:
    """The human-readable form of :func:`lw_usd.usd.describe_stage`'s summary."""
    rng = info["frameRange"]
    lines = [
        f"file: {info['file']}",
        f"schema version: {info['schemaVersion'] if info['schemaVersion'] is not None else '-'}",
        f"units: upAxis {info['upAxis']}, metersPerUnit {info['metersPerUnit']:g}",
        f"time: {info['timeCodesPerSecond']:g} time codes/s, "
        f"{'no frame range' if rng is None else f'frames {rng[0]:g}..{rng[1]:g}'}",
    ]
    b = info.get("bake")
    if b:
        where = (f"in {b['chunks']} chunk file{'s' * (b['chunks'] != 1)} (value clips)"
                 if b["chunks"] else "in the root layer")
        bad = b.get("chunksUnreadable", 0)
        if bad:
            where += (f", {bad} of them missing or damaged (run lw bake again to recompute "
                      f"{'them' if bad != 1 else 'it'}; lw validate names them)")
        lines.append(f"baked by lw bake {b['toolVersion'] or '?'}: {b['form'] or '?'} form, "
                     f"{b['frames']} frames {where}")
    elif info.get("generator"):
        lines.append(f"written by {info['generator']}")
    r = info.get("rig")
    if r:
        src = r["cache"] or r["anims"]
        made = f"from {src} over {r['head']}" if src else f"of {r['head']}"
        lines.append(f"blend-shape rig: {r['set']!r} set, {r['shapes']} shapes + "
                     f"{r['correctives']} correctives, {r['inbetweens']} inbetweens, tolerance "
                     f"{r['tolerance']:g} cm, {made}")
    for h in info["heads"]:
        lines.append(f"head <{h['prim']}> {h['name']!r}")
        dims = "x".join(str(d) for d in h["baseDims"]) if h["baseDims"] else "?"
        lines.append(f"  surface: base {dims}, {h['levels']} levels, periodic {h['periodic']}, "
                     f"{h['samplesPerPatch']} samples/patch, {h['meshPoints']} mesh points")
        if h["offsetsPerLevel"] is not None:
            per = ", ".join(f"L{k}: {n}" for k, n in enumerate(h["offsetsPerLevel"]))
            lines.append(f"  offsets: {h['offsetCount']} ({per})")
        lines.append(f"  muscles: {h['muscleCount']}")
        for kind, names in h["muscles"].items():
            lines.append(f"    {kind} ({len(names)}): {', '.join(names)}")
        lines.append(f"  landmarks ({len(h['landmarks'])}): {', '.join(h['landmarks'])}")
        lines.append(f"  parts: {', '.join(h['parts']) or '-'}")
    a = info["animation"]
    if a["timeSampledAttributes"]:
        sr = a["sampleRange"]
        lines.append(f"animation: {a['timeSampledAttributes']} time-sampled attributes, "
                     f"samples {sr[0]:g}..{sr[1]:g}")
        if not r:                         # a rig animates its blend-shape weights and joints
            lines.append(f"  muscles ({len(a['muscles'])}): {', '.join(a['muscles']) or '-'}")
            lines.append(f"  pose: {', '.join(a['pose']) or '-'}")
    else:
        lines.append("animation: none")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    """Run ``lw info``; return 0; user errors raise (exit 2 through the CLI)."""
    args = _parser().parse_args(argv)
    from lw_usd.usd import describe_stage

    info = describe_stage(args.file)
    if args.json:
        print_json(info)
    else:
        print(format_info(info))
    return 0


if __name__ == "__main__":  # pragma: no cover
    from pipeline.cli import run_stage

    sys.exit(run_stage("pipeline.info", sys.argv[1:], verbose=False, prog="lw info"))
