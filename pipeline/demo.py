"""``lw demo``: the whole pipeline on the built-in default head.

    lw demo [-o DIR] [--duration S] [--quiet]

Builds the default head, a ~10 s performance (speech, emotions, blinks, idle motion), bakes it
into a shot, bakes a blendshape rig of the same animation, renders a preview contact sheet, and
says how to open the results.
"""

from __future__ import annotations

import contextlib
import io
import sys
import time
from pathlib import Path

from pipeline.common import make_parser, print_json

__all__ = ["main", "demo_script"]

DEMO_LINE = ("Hello. I am Langwidere: one closed spline surface, moved by muscles. "
             "One script drives every face.")


def demo_script(duration: float = 10.0, fps: float = 24.0) -> dict:
    """The demo performance as an animation script document (see docs/animation.md)."""
    d = float(duration)
    return {
        "version": 1, "fps": fps, "duration": d, "seed": 7,
        "blink": {}, "saccades": {}, "breathing": {},
        "speech": {"text": DEMO_LINE, "start": 0.4, "audio": "auto"},
        "emotion": [
            {"name": "happiness", "intensity": 0.7, "start": 0.0, "end": 0.42 * d},
            {"name": "surprise", "intensity": 0.8, "start": 0.45 * d, "end": 0.62 * d},
            {"name": "sadness", "intensity": 0.6, "start": 0.66 * d, "end": 0.84 * d},
            {"name": "happiness", "intensity": 0.9, "start": 0.86 * d, "end": d},
        ],
    }


def _parser():
    p = make_parser("lw demo", __doc__.strip().splitlines()[0])
    p.add_argument("-o", "--output", default="demo", help="folder to write (default ./demo)")
    p.add_argument("--duration", type=float, default=10.0, help="seconds (default 10)")
    p.add_argument("--workers", type=int, default=1, help="bake worker processes")
    p.add_argument("--no-rig", action="store_true", help="skip the blendshape rig")
    p.add_argument("--json", action="store_true", help="JSON summary on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return p


def _say(quiet: bool, text: str) -> None:
    if not quiet:
        print(text, file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    from lw_usd.errors import OutputError, UsageError

    if not args.duration > 0:
        raise UsageError(f"--duration: expected > 0 seconds, got {args.duration}")
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise OutputError(f"-o: {str(out)!r} exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:                      # a file on the way, no permission, read-only
        raise OutputError(f"-o: cannot make the folder {str(out)!r} "
                          f"({exc.strerror or exc})") from None
    t0 = time.perf_counter()
    written: dict[str, str] = {}

    from lw_usd.anim import compile_script, make_resolver
    from lw_usd.face.build import build_head
    from lw_usd.face.facs import au_table, emotion_table
    from lw_usd.usd import write_animation, write_head

    _say(args.quiet, "building the default head ...")
    head = build_head("default")
    write_head(head, out / "head.usda")
    written["head"] = str(out / "head.usda")
    _say(args.quiet, "compiling the performance ...")
    resolver = make_resolver(au_table(), emotion_table=emotion_table())
    import warnings
    from dataclasses import replace

    from lw_usd.anim.audio import relocate_audio
    from lw_usd.anim.timing import AnimationWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AnimationWarning)
        perf = compile_script(demo_script(args.duration), resolver,
                              audio_path=out / "anim.wav")
    for w in caught:        # e.g. no espeak-ng: duration-model timing, no sound
        if issubclass(w.category, AnimationWarning):
            _say(args.quiet, f"note: {str(w.message).removeprefix('@<dict>@: ')}")
    perf = replace(perf, audio=relocate_audio(perf.audio, Path.cwd(), out.absolute()))
    write_animation(perf, out / "anim.usda")
    written["anim"] = str(out / "anim.usda")
    if perf.audio is not None:
        written["audio"] = str(out / "anim.wav")
    _say(args.quiet, f"baking {perf.n_frames} frames ...")
    from pipeline import bake

    bake_args = [str(out / "head.usda"), str(out / "anim.usda"), "-o", str(out / "shot.usd"),
                 "--workers", str(args.workers)] + (["--quiet"] if args.quiet else [])
    bake_summary = bake.run_bake(bake._parser().parse_args(bake_args))
    written["shot"] = str(out / "shot.usd")
    if not args.no_rig:
        try:
            from pipeline import blendshapes
        except ImportError:  # the blendshape stage is optional in this build
            blendshapes = None
        if blendshapes is not None:
            _say(args.quiet, "baking the blendshape rig ...")
            with contextlib.redirect_stdout(io.StringIO()):   # our summary is the output
                blendshapes.main([str(out / "head.usda"), "--anim", str(out / "anim.usda"),
                                  "-o", str(out / "rig.usd"), "--quiet"])
            written["rig"] = str(out / "rig.usd")
    _say(args.quiet, "rendering the preview ...")
    from pipeline import preview

    with contextlib.redirect_stdout(io.StringIO()):
        preview.main([str(out / "shot.usd"), "-o", str(out / "preview.png"), "--size",
                      "320x320", "--view", "three-quarter"] + (["--quiet"] if args.quiet else []))
    written["preview"] = str(out / "preview.png")
    dt = time.perf_counter() - t0
    summary = {"outputs": written, "frames": int(perf.n_frames), "seconds": round(dt, 1),
               "bake": bake_summary}
    if args.json:
        print_json(summary)
    else:
        print(f"\nlangwidere demo: {perf.n_frames} frames in {dt:.1f} s")
        for k, v in written.items():
            print(f"  {k:8s} {v}")
        print(f"\nplay it:   usdview {out / 'shot.usd'}")
        print(f"look at:   {out / 'preview.png'}")
        print("Blender:   File > Import > Universal Scene Description, pick shot.usd "
              "(or rig.usd for shape keys)")
    return 0
