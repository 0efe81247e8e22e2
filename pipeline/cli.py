"""The ``lw`` command: a thin dispatcher to the stage modules of :mod:`pipeline`.

Imports are lazy: ``lw --help`` loads neither numpy nor pxr. Every stage module exposes
``main(argv) -> int``; user errors (:class:`lw_usd.errors.LangwidereError`) end in one line on
stderr and exit status 2 (a traceback only with ``--verbose``); running out of memory ends in
one line and exit status 1; other internal errors exit 1 with their traceback.
"""

from __future__ import annotations

import importlib
import sys
import warnings

__all__ = ["main", "entry", "STAGES"]

#: subcommand -> (module, one-line help)
STAGES: dict[str, tuple[str, str]] = {
    "demo": ("pipeline.demo", "build the default head, a performance, bake it and preview it"),
    "head": ("pipeline.head", "create heads: 'lw head new -o FILE', 'lw head list'"),
    "anim": ("pipeline.anim", "compile an animation script (or shortcuts) to an animation layer"),
    "bake": ("pipeline.bake", "bake time-sampled points of a head under animation layers"),
    "blendshapes": ("pipeline.blendshapes", "bake a UsdSkel blendshape rig"),
    "preview": ("pipeline.preview", "render shaded preview frames of a shot to PNG/EXR"),
    "validate": ("pipeline.validate", "check USD files against USD and langwidere rules"),
    "info": ("pipeline.info", "summarize a head, animation or shot file"),
}

_USAGE = """usage: lw [-h] [--version] [--verbose] COMMAND [ARGS ...]

langwidere: muscle-driven facial animation on hierarchical B-spline heads, baked to OpenUSD.

commands:
{commands}

options:
  -h, --help     show this help and exit ('lw COMMAND --help' for a command)
  --version      print the version and exit
  --verbose      show tracebacks of errors
"""


def _usage() -> str:
    width = max(len(n) for n in STAGES)
    lines = [f"  {name:<{width}}  {help_}" for name, (_, help_) in STAGES.items()]
    return _USAGE.format(commands="\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    """Run ``lw`` with ``argv`` (default ``sys.argv[1:]``); return the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    verbose = False
    while argv and argv[0].startswith("-"):
        opt = argv.pop(0)
        if opt in ("-h", "--help"):
            sys.stdout.write(_usage())
            return 0
        if opt == "--version":
            from importlib.machinery import EXTENSION_SUFFIXES
            from pathlib import Path

            import lw_usd

            folder = Path(lw_usd.__file__).parent / "hbspline"
            built = any((folder / f"_kernels{s}").exists() for s in EXTENSION_SUFFIXES)
            kernels = "built" if built else "not built (no C compiler at install: numpy path)"
            if built and lw_usd.kernels_turned_off():
                kernels = "built, off (LW_KERNELS)"
            print(f"lw (langwidere) {lw_usd.__version__}, compiled kernels {kernels}")
            return 0
        if opt == "--verbose":
            verbose = True
            continue
        sys.stderr.write(f"lw: error: unknown option {opt!r}\n{_usage()}")
        return 2
    if not argv:
        sys.stderr.write(_usage())
        return 2
    name, rest = argv[0], argv[1:]
    if name not in STAGES:
        sys.stderr.write(f"lw: error: unknown command {name!r}; valid: {', '.join(STAGES)}\n")
        return 2
    if verbose:
        rest = ["--verbose", *rest] if "--verbose" not in rest else rest
    return run_stage(STAGES[name][0], rest, verbose=verbose, prog=f"lw {name}")


class Terminated(BaseException):
    """SIGTERM (a farm's scheduler stopping or preempting the job), raised in the main thread
    by :func:`entry`'s handler, so a stage stops as after Ctrl-C: temporary files removed,
    pool processes stopped after their chunk, the lock released, the chunks written kept."""


def _on_sigterm(signum, frame):
    raise Terminated()


def run_stage(module: str, argv: list[str], *, verbose: bool, prog: str) -> int:
    """Import a stage module and run its ``main(argv)`` under the error contract.

    pxr's own warnings (printed by USD's C++ code straight to stderr: several lines each, often
    about the very problem our error then names) are collected while the command runs and
    printed once each, after it, as ``PROG: USD: ...``; after one of our errors they are
    dropped unless ``--verbose``.
    """
    from lw_usd.errors import LangwidereError

    verbose = verbose or "--verbose" in argv
    diagnostics = _collect_usd_diagnostics()
    show = True
    try:
        with warnings.catch_warnings():    # each command says its own warnings (once each)
            from lw_usd.errors import LangwidereWarning

            warnings.simplefilter("default", LangwidereWarning)
            warnings.showwarning = _one_line_warnings(prog, warnings.showwarning)
            mod = importlib.import_module(module)
            return int(mod.main(argv) or 0)
    except LangwidereError as exc:
        show = verbose
        _report_usd_diagnostics(diagnostics, prog, show)
        diagnostics = None
        if verbose:
            import traceback

            traceback.print_exc()
        sys.stderr.write(f"{prog}: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        show = verbose
        sys.stderr.write(f"{prog}: interrupted\n")
        return 130
    except Terminated:
        show = verbose
        sys.stderr.write(f"{prog}: terminated\n")
        return 143                                  # 128 + SIGTERM, as the shell reports it
    except MemoryError as exc:
        if verbose:
            import traceback

            traceback.print_exc()
        sys.stderr.write(f"{prog}: error: out of memory ({exc or 'MemoryError'}); ask for less "
                         "work at once (fewer frames, --samples or --size) or use a larger "
                         "machine\n")
        return 1
    except BrokenPipeError:
        return 0
    finally:
        _report_usd_diagnostics(diagnostics, prog, show)


def _one_line_warnings(prog: str, fallback):
    """``warnings.showwarning`` for a stage: our own warnings (clamped activations, say) as
    one line ``PROG: warning: ...``, not Python's file, line and source; others as before."""
    from lw_usd.errors import LangwidereWarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, LangwidereWarning):
            (file or sys.stderr).write(f"{prog}: warning: {message}\n")
        else:
            fallback(message, category, filename, lineno, file, line)
    return show


def _collect_usd_diagnostics():
    """A pxr delegate holding USD's warnings instead of printing them (None without pxr)."""
    try:
        from pxr import UsdUtils
    except ImportError:  # pragma: no cover - usd-core is a dependency
        return None
    return UsdUtils.CoalescingDiagnosticDelegate()


def _report_usd_diagnostics(delegate, prog: str, show: bool) -> None:
    if delegate is None:
        return
    seen: list[str] = []
    for d in delegate.TakeUncoalescedDiagnostics():
        text = " ".join(str(d.commentary).split())
        if text and text not in seen:
            seen.append(text)
    if show:
        for text in seen:
            sys.stderr.write(f"{prog}: USD: {text}\n")


def entry() -> None:  # console script
    import signal

    try:
        signal.signal(signal.SIGTERM, _on_sigterm)
    except (AttributeError, OSError, ValueError):  # pragma: no cover - no SIGTERM here
        pass
    sys.exit(main())


if __name__ == "__main__":  # pragma: no cover
    entry()
