"""``lw blendshapes``: bake a UsdSkel blend-shape rig of a head (and of an animation).

    lw blendshapes HEAD [--anim ANIM ...] -o RIG [--set muscles|facs|arkit|visemes]
            [--inbetweens auto|N] [--correctives auto|off] [--corrective-inbetweens auto|0]
            [--tolerance CM] [--budget N] [--report FILE] [--solve CACHE] [--smoothing S]
            [--names apple|suffix|pascal] [--samples N] [--json] [--quiet]

Shapes are baked from the exact muscle model (one per muscle, FACS action unit, ARKit shape or
viseme), with inbetweens where the response to the weight is not linear; the SkelAnimation's
weights reproduce ``--anim`` (the activations for the muscles set, a bounded least-squares solve
of the exact bake otherwise) or a point cache (``--solve``), and corrective combination shapes
driven by products of weights are added until the largest error is within ``--tolerance``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from pipeline.common import (
    USD_SUFFIXES,
    Progress,
    check_inputs,
    check_output,
    check_samples,
    human_size,
    make_parser,
    print_json,
)
from pipeline.machine import available_memory

__all__ = ["main", "run_blendshapes"]


def _parser():
    p = make_parser("lw blendshapes", __doc__.strip().splitlines()[0])
    p.add_argument("head", help="head asset (.usda/.usd)")
    p.add_argument("--anim", action="append", default=[], metavar="ANIM",
                   help="animation layer (repeatable, strongest first)")
    p.add_argument("-o", "--output", required=True, help="rig to write (.usd/.usda/.usdc)")
    p.add_argument("--set", dest="set_name", default="muscles",
                   choices=("muscles", "facs", "arkit", "visemes"), help="shape set")
    p.add_argument("--inbetweens", default="auto", metavar="auto|N",
                   help="auto: add inbetweens until linear interpolation is within half the "
                   "tolerance; N: N evenly spaced inbetweens per shape")
    p.add_argument("--correctives", default="auto", choices=("auto", "off"))
    p.add_argument("--corrective-inbetweens", default="auto", choices=("auto", "0"),
                   help="auto: correctives respond through inbetweens (the interaction rule is "
                   "degree 1 in the activations); 0: linear correctives, for importers that "
                   "read no inbetweens")
    p.add_argument("--tolerance", type=float, default=0.05, metavar="CM",
                   help="largest reconstruction error allowed, cm (default 0.05)")
    p.add_argument("--budget", type=int, default=64, help="most corrective shapes (64)")
    p.add_argument("--report", metavar="FILE", help="write the error report as JSON")
    p.add_argument("--solve", metavar="CACHE", help="solve weights from a point cache with "
                   "the skin's topology (e.g. a baked shot) instead of --anim")
    p.add_argument("--smoothing", type=float, default=0.0,
                   help="temporal smoothing of solved weights (0: per frame)")
    p.add_argument("--names", default="apple", choices=("apple", "suffix", "pascal"),
                   help="ARKit naming: eyeBlinkLeft | eyeBlink_L | EyeBlinkLeft")
    p.add_argument("--samples", type=int, help="tessellation vertices per level-0 patch "
                   "(default: the head's lw:hbs:samplesPerPatch)")
    p.add_argument("--fit-frames", type=int, default=None, metavar="N",
                   help="most frames the correctives are fitted to at once (default "
                   "1200); a longer take is fitted to a sample of N frames, its "
                   "errors still measured on every frame, so memory stays bounded")
    p.add_argument("--json", action="store_true", help="JSON summary on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return p


def _inbetweens(text: str):
    from lw_usd.errors import UsageError

    if text == "auto":
        return "auto"
    try:
        n = int(text)
    except ValueError:
        raise UsageError(f"--inbetweens: expected auto or an integer >= 0, got {text!r}") \
            from None
    if not 0 <= n <= 32:
        raise UsageError(f"--inbetweens: expected auto or an integer in 0..32, got {n}")
    return n


def run_blendshapes(args) -> dict:
    """Build and write the rig for parsed arguments; returns the summary (with the report)."""
    from lw_usd.blend import RigOptions, build_rig
    from lw_usd.blend.rig import FIT_FRAMES
    from lw_usd.errors import UsageError
    from lw_usd.usd import read_animation, read_head
    from lw_usd.usd.rig_io import read_point_cache, write_rig
    from lw_usd.usd.shot_io import compose_layers

    t0 = time.perf_counter()
    if args.anim and args.solve:
        raise UsageError("--anim and --solve: expected one source of motion, got both")
    if args.budget < 0:
        raise UsageError(f"--budget: expected an integer >= 0, got {args.budget}")
    fit_frames = FIT_FRAMES if args.fit_frames is None else args.fit_frames
    if fit_frames < 1:
        raise UsageError(f"--fit-frames: expected an integer >= 1, got {fit_frames}")
    check_samples(args.samples)
    if not args.tolerance > 0:
        raise UsageError(f"--tolerance: expected a length > 0 cm, got {args.tolerance}")
    if not 0 <= args.smoothing < float("inf"):
        raise UsageError(f"--smoothing: expected a number >= 0, got {args.smoothing}")
    inputs = [args.head, *args.anim] + ([args.solve] if args.solve else [])
    out = check_output(args.output, inputs, suffixes=USD_SUFFIXES)
    if args.report:
        report_out = check_output(args.report, inputs)
        if Path(report_out).resolve() == Path(out).resolve():
            raise UsageError(f"--report: @{args.report}@ is the rig's own output (-o); expected "
                             f"another file, e.g. {Path(out).with_suffix('.json').name}")
    stage = compose_layers([*args.anim, args.head])
    head = read_head(stage)
    check_inputs(stage, args.head, args.anim, tool="lw blendshapes",
                 usage="lw blendshapes HEAD --anim ANIM")
    anim = read_animation(stage) if args.anim else None
    cache = read_point_cache(args.solve) if args.solve else None
    n_frames = len(anim["frames"]) if anim else (len(cache["frames"]) if cache else 0)
    _warn_if_short_of_memory(head, n_frames, args.samples, fit_frames)
    opts = RigOptions(set_name=args.set_name, inbetweens=_inbetweens(args.inbetweens),
                      correctives=args.correctives, tolerance=args.tolerance,
                      names=args.names, budget=args.budget, smoothing=args.smoothing,
                      corrective_inbetweens=("auto" if args.corrective_inbetweens == "auto"
                                             else 0),
                      samples_per_patch=args.samples, fit_frames=fit_frames)
    progress = Progress(n_frames, quiet=args.quiet or not n_frames, label="exact frames ")

    def tick(stage_name: str, n: int) -> None:
        if stage_name == "frames":
            progress.update(n)
        elif stage_name == "total":          # a long take: evaluated more than once
            progress.total = n
        elif stage_name == "fit" and n_frames > opts.fit_frames:   # a long take's fit
            progress.note(f"lw blendshapes: fitting correctives to {n:,} of the "
                          f"{n_frames:,} frames ...")
        elif stage_name == "refit":
            progress.note(f"lw blendshapes: {n:,} frame{'' if n == 1 else 's'} outside the "
                          f"sample miss{'es' if n == 1 else ''} the tolerance by more than "
                          f"any inside; fitting again with them ...")

    rig, report = build_rig(head, anim, options=opts, cache=cache, progress=tick)
    rig.info.update({"head": os.path.basename(args.head),
                     "anims": ",".join(os.path.basename(a) for a in args.anim),
                     "cache": os.path.basename(args.solve) if args.solve else ""})
    write_rig(rig, out)
    report["output"] = os.fspath(out)
    report["bytes"] = out.stat().st_size
    report["seconds"]["write"] = round(time.perf_counter() - t0 - report["seconds"]["total"], 3)
    report["seconds"]["total"] = round(time.perf_counter() - t0, 3)
    if args.report:
        from lw_usd.procs import write_text_atomically

        write_text_atomically(args.report, json.dumps(report, indent=2, sort_keys=True) + "\n")
    return report


#: what a frame fitted at once adds to the rig build's peak memory, per skin point (the exact
#: frames, their rest-space copies and the residual the correctives are fitted to, with
#: temporaries): 0.90-0.95 MB a frame for the 18,432-point default head, measured between
#: 241, 1,201 and 2,401 frames fitted whole (peak RSS 0.55, 1.46, 2.55 GB)
BYTES_PER_POINT_FRAME = 52
#: what every frame of the take adds whatever the fit (its weights, errors and report; a
#: --solve point cache is read a block at a time)
BYTES_PER_FRAME = 4096
BASE_BYTES = 400 * 2**20     # the evaluator, the shapes and the imports


def _warn_if_short_of_memory(head, frames: int, samples: int | None, fit_frames: int) -> None:
    """One warning when the take looks too long for this machine's memory (at most
    ``fit_frames`` frames are fitted at once, but a few thousand of them need gigabytes), so
    the user hears it before the work starts, not from the OOM killer."""
    s = samples or head.samples_per_patch
    nu, nv = head.surface.patch_dims
    points = nu * nv * s * s
    need = (BASE_BYTES + BYTES_PER_POINT_FRAME * points * min(frames, fit_frames)
            + BYTES_PER_FRAME * frames)
    have = available_memory()
    if have is not None and need > have:
        sys.stderr.write(f"lw blendshapes: warning: {frames:,} frames may need about "
                         f"{human_size(need)} of memory, and {human_size(have)} is available; "
                         f"a smaller --fit-frames (or --samples) needs less\n")


def _warn_over_tolerance(args, report: dict) -> None:
    """One warning when the rig misses ``--tolerance`` (a user who sets one expects to hear;
    and a shape set that cannot express the animation, e.g. visemes for blinks, misses it)."""
    if report.get("within_tolerance", True):
        return
    n = report["correctives"]
    why = ("correctives off" if args.correctives == "off" else
           f"{n} corrective{'' if n == 1 else 's'} of --budget {args.budget}")
    sys.stderr.write(f"lw blendshapes: warning: the rig's largest error, "
                     f"{report['max_error_cm']:.4f} cm, is over --tolerance {args.tolerance:g} cm "
                     f"({why})\n")


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    report = run_blendshapes(args)
    _warn_over_tolerance(args, report)
    summary = {k: v for k, v in report.items()
               if k not in ("with_correctives", "without_correctives")}
    if args.json:
        print_json(summary)
    elif not args.quiet:
        err = ""
        if "max_error_cm" in report:
            err = (f", max error {report['max_error_cm']:.4f} cm, RMS "
                   f"{report['rms_error_cm']:.5f} cm over {report['frames']} frames")
        print(f"wrote {report['output']} ({report['shapes']} shapes + "
              f"{report['correctives']} correctives, {report['inbetweens']} inbetweens{err}, "
              f"{report['seconds']['total']} s)")
    return 0
