"""``lw anim``: compile an animation script, or a shortcut performance, to an animation layer.

    lw anim SCRIPT.toml -o ANIM.usda
    lw anim --duration 10 --blink --say "Hello there" --emotion happiness:0.6 -o ANIM.usda
    lw anim --duration 3 --say "Hello there" --audio none|auto|LINE.wav [--voice en-gb] -o A.usda
    lw anim --arkit CAPTURE.csv -o ANIM.usda [--fps N]

The layer holds only ``over`` prims with time samples (muscle activations, jaw, neck, gaze),
so the same layer drives every head and variant built with langwidere. With audio it also
holds a UsdMedia ``SpatialAudio`` prim ``<head>/Audio`` playing the line in sync.

``--arkit`` retargets an ARKit / Live Link Face CSV take onto the muscles (jaw from
``jawOpen``, gaze from the ``eyeLook*`` shapes, neck from the head columns when the take has
them, otherwise the neck is not animated); ``--fps`` resamples it (default: the take's rate).

``--audio auto`` (the default with ``--say``) synthesizes ``<ANIM stem>.wav`` beside the
layer with espeak-ng when it is installed and aligns the timing to it; without espeak-ng the
timing comes from the duration model (one note on stderr). ``--audio none`` never
synthesizes; ``--audio FILE.wav`` uses a recording of the line.
"""

from __future__ import annotations

import os
import sys
import warnings
from dataclasses import replace
from pathlib import Path

from pipeline.common import USD_SUFFIXES, check_output, make_parser, print_json

__all__ = ["main", "build_performance"]


def _parser():
    p = make_parser("lw anim", __doc__.strip().splitlines()[0])
    p.add_argument("script", nargs="?", help="animation script (.toml or .json)")
    p.add_argument("-o", "--output", required=True, help="animation layer to write (.usda/.usd)")
    p.add_argument("--duration", type=float, help="seconds (shortcut mode, without a script)")
    p.add_argument("--fps", type=float, help="frames per second (default 24; --arkit: the "
                   "take's rate)")
    p.add_argument("--arkit", metavar="CAPTURE.csv",
                   help="retarget an ARKit / Live Link Face CSV take (instead of a script)")
    p.add_argument("--blink", action="store_true", help="spontaneous blinks")
    p.add_argument("--say", metavar="TEXT", help="speak TEXT (phonemes -> visemes -> muscles)")
    p.add_argument("--emotion", action="append", default=[], metavar="NAME:INTENSITY",
                   help="hold an emotion (repeatable), e.g. happiness:0.7")
    p.add_argument("--audio", metavar="auto|none|FILE.wav",
                   help="sound of the --say line: synthesize with espeak-ng when installed "
                        "(auto, the default), duration-model timing only (none), or a WAV "
                        "recording whose speech sets the timing")
    p.add_argument("--voice", metavar="V", help="espeak-ng voice for --audio auto (en-us)")
    p.add_argument("--seed", type=int, default=0, help="seed of all randomness (default 0)")
    p.add_argument("--head-prim", default="/Head", help="prim path of the head (default /Head)")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    return p


def _audio_mode(args) -> str:
    """``auto``, ``none`` or the WAV path of ``--audio``."""
    from lw_usd.errors import FileNotFound, UsageError

    mode = args.audio or "auto"
    if mode in ("auto", "none"):
        return mode
    if not args.say:
        raise UsageError(f"--audio {mode}: expected --say TEXT (the line the recording times)")
    if not Path(mode).is_file():
        raise FileNotFound(f"@{mode}@: --audio: expected a WAV file, got no such file")
    return mode


def _arkit_performance(args):
    """The retargeted :class:`~lw_usd.anim.Performance` of ``--arkit``; without head columns
    in the take its ``neck`` is None (not animated)."""
    from lw_usd.anim import read_arkit_csv, retarget_take
    from lw_usd.anim.arkit import load_arkit_table
    from lw_usd.errors import FileNotFound, UsageError

    others = [name for name, given in (
        ("SCRIPT", args.script), ("--duration", args.duration is not None),
        ("--say", args.say), ("--emotion", args.emotion), ("--blink", args.blink),
        ("--audio", args.audio), ("--voice", args.voice)) if given]
    if others:
        raise UsageError(f"--arkit: expected no other animation source, got {', '.join(others)}")
    path = Path(args.arkit)
    if not path.is_file():
        raise FileNotFound(f"@{path}@: --arkit: expected a CSV take, got no such file")
    take = read_arkit_csv(path)
    perf = retarget_take(take, fps=args.fps)
    columns = load_arkit_table()["pose"]["head"]["columns"]
    if not all(c in take.extras for c in columns):
        perf = replace(perf, neck=None)
    return perf


def build_performance(args, audio_path: str | os.PathLike | None = None):
    """The :class:`~lw_usd.anim.Performance` the arguments ask for.

    ``audio_path`` is where ``auto`` audio is synthesized (the CLI: ``<ANIM stem>.wav``).
    Audio paths in the result are relative to the script's folder (shortcut: the current
    folder) or absolute.
    """
    from lw_usd.anim import compile_script, make_performance, make_resolver, parse_emotion_option
    from lw_usd.anim.audio import find_espeak
    from lw_usd.errors import UsageError
    from lw_usd.face.facs import au_table, emotion_table

    if args.fps is not None and not args.fps > 0:
        raise UsageError(f"--fps: expected > 0, got {args.fps:g}")
    if getattr(args, "arkit", None):
        return _arkit_performance(args)
    resolver = make_resolver(au_table(), emotion_table=emotion_table())
    if args.script:
        if (args.duration is not None or args.say or args.emotion or args.blink
                or args.audio or args.voice):
            raise UsageError("give either SCRIPT or the shortcut options (--duration, --blink, "
                             "--say, --emotion, --audio, --voice), not both; a script sets "
                             "its audio with [speech] audio = ...")
        path = Path(args.script)
        if not path.is_file():
            from lw_usd.errors import FileNotFound

            raise FileNotFound(f"@{path}@: no such file")
        return compile_script(path, resolver, audio_path=audio_path)
    if args.duration is None:
        raise UsageError("give an animation SCRIPT or --duration SECONDS")
    if not args.duration > 0:
        raise UsageError(f"--duration: expected > 0 seconds, got {args.duration}")
    if args.seed < 0:       # the script's check would name a '<dict>' instead of the option
        raise UsageError(f"--seed: expected an integer >= 0, got {args.seed}")
    emotions = [parse_emotion_option(e) for e in args.emotion]
    mode = _audio_mode(args)
    if mode == "auto" and args.say and (audio_path is None or find_espeak() is None):
        if audio_path is not None:
            sys.stderr.write("lw anim: espeak-ng not found; speech timing from the duration "
                             "model, no audio\n")
        mode = "none"
    return make_performance(args.duration, fps=24.0 if args.fps is None else args.fps,
                            blink=args.blink, say=args.say,
                            emotions=emotions, seed=args.seed, resolver=resolver,
                            speech_audio=mode if args.say else None, voice=args.voice,
                            audio_path=audio_path)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    inputs = [args.script] if args.script else []
    if args.arkit:
        inputs.append(args.arkit)
    if args.audio not in (None, "auto", "none"):
        inputs.append(args.audio)
    out = check_output(args.output, inputs, suffixes=USD_SUFFIXES)
    from lw_usd.errors import UsageError, UsdError
    from lw_usd.usd.naming import make_prim_path

    try:                # before the take is compiled (minutes for a long one), with its name
        make_prim_path(args.head_prim)
    except UsdError:
        raise UsageError(f"--head-prim: expected an absolute prim path such as '/Head', got "
                         f"{args.head_prim!r}") from None
    wav = out.with_suffix(".wav")  # 'auto' speech; compile_script refuses to overwrite inputs
    with warnings.catch_warnings(record=True) as caught:
        from lw_usd.anim.timing import AnimationWarning

        warnings.simplefilter("always", AnimationWarning)
        perf = build_performance(args, audio_path=wav)
    for w in caught:  # one line each on stderr (e.g. 'auto' audio without espeak-ng)
        if issubclass(w.category, AnimationWarning):
            sys.stderr.write(f"lw anim: {w.message}\n")
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    from lw_usd.anim.audio import relocate_audio
    from lw_usd.usd import write_animation

    base = Path(args.script).parent if args.script else Path.cwd()
    perf = replace(perf, audio=relocate_audio(perf.audio, base, out.absolute().parent))
    write_animation(perf, out, head_prim=args.head_prim)
    summary = {"output": str(out), "frames": int(perf.n_frames), "fps": perf.fps,
               "start": float(perf.frames[0]), "end": float(perf.frames[-1]),
               "muscles": len(perf.muscles), "neck": perf.neck is not None,
               "audio": None if perf.audio is None else {"path": perf.audio.path,
                                                         "offset": perf.audio.offset}}
    if args.json:
        print_json(summary)
    else:
        sound = "" if perf.audio is None else f", audio {perf.audio.path}"
        n = perf.n_frames
        print(f"wrote {out} ({n} frame{'' if n == 1 else 's'} at {perf.fps:g} fps{sound})")
    return 0
