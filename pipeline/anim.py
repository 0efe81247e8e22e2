"""``lw anim``: compile an animation script, or a shortcut performance, to an animation layer.

    lw anim SCRIPT.toml -o ANIM.usda
    lw anim --duration 10 --blink --say "Hello there" --emotion happiness:0.6 -o ANIM.usda

The layer holds only ``over`` prims with time samples (muscle activations, jaw, neck, gaze),
so the same layer drives every head and variant built with langwidere.
"""

from __future__ import annotations

import sys
from pathlib import Path

from pipeline.common import check_output, make_parser, print_json

__all__ = ["main", "build_performance"]


def _parser():
    p = make_parser("lw anim", __doc__.strip().splitlines()[0])
    p.add_argument("script", nargs="?", help="animation script (.toml or .json)")
    p.add_argument("-o", "--output", required=True, help="animation layer to write (.usda/.usd)")
    p.add_argument("--duration", type=float, help="seconds (shortcut mode, without a script)")
    p.add_argument("--fps", type=float, default=24.0, help="frames per second (default 24)")
    p.add_argument("--blink", action="store_true", help="spontaneous blinks")
    p.add_argument("--say", metavar="TEXT", help="speak TEXT (phonemes -> visemes -> muscles)")
    p.add_argument("--emotion", action="append", default=[], metavar="NAME:INTENSITY",
                   help="hold an emotion (repeatable), e.g. happiness:0.7")
    p.add_argument("--seed", type=int, default=0, help="seed of all randomness (default 0)")
    p.add_argument("--head-prim", default="/Head", help="prim path of the head (default /Head)")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    return p


def build_performance(args):
    """The :class:`~lw_usd.anim.Performance` the arguments ask for."""
    from lw_usd.anim import compile_script, make_performance, make_resolver, parse_emotion_option
    from lw_usd.errors import UsageError
    from lw_usd.face.facs import au_table, emotion_table

    resolver = make_resolver(au_table(), emotion_table=emotion_table())
    if args.script:
        if args.duration is not None or args.say or args.emotion or args.blink:
            raise UsageError("give either SCRIPT or the shortcut options (--duration, --blink, "
                             "--say, --emotion), not both")
        path = Path(args.script)
        if not path.is_file():
            from lw_usd.errors import FileNotFound

            raise FileNotFound(f"@{path}@: no such file")
        return compile_script(path, resolver)
    if args.duration is None:
        raise UsageError("give an animation SCRIPT or --duration SECONDS")
    if not args.duration > 0:
        raise UsageError(f"--duration: expected > 0 seconds, got {args.duration}")
    if not args.fps > 0:
        raise UsageError(f"--fps: expected > 0, got {args.fps}")
    emotions = [parse_emotion_option(e) for e in args.emotion]
    return make_performance(args.duration, fps=args.fps, blink=args.blink, say=args.say,
                            emotions=emotions, seed=args.seed, resolver=resolver)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    inputs = [args.script] if args.script else []
    out = check_output(args.output, inputs)
    perf = build_performance(args)
    from lw_usd.usd import write_animation

    write_animation(perf, out, head_prim=args.head_prim)
    summary = {"output": str(out), "frames": int(perf.n_frames), "fps": perf.fps,
               "start": float(perf.frames[0]), "end": float(perf.frames[-1]),
               "muscles": len(perf.muscles)}
    if args.json:
        print_json(summary)
    else:
        print(f"wrote {out} ({perf.n_frames} frames at {perf.fps:g} fps)")
    return 0
