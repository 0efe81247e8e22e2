"""Small helpers shared by the stage modules: argument parsing, output safety, progress."""

from __future__ import annotations

import argparse
import errno
import json
import os
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

from lw_usd.errors import OutputError, UsageError

__all__ = ["make_parser", "check_inputs", "check_output", "output_lock", "Progress",
           "print_json", "keep_freed_memory", "release_freed_memory", "cache_dir"]


class _Parser(argparse.ArgumentParser):
    """argparse that raises :class:`UsageError` (exit 2 through the CLI) instead of exiting."""

    def error(self, message: str):  # noqa: D401 - argparse API
        raise UsageError(f"{message} (see '{self.prog} --help')")

    def parse_known_args(self, args=None, namespace=None):
        # an option's value that starts like a negative number (``--frames -12:48``) is taken
        # as the value, not as an unknown option (argparse takes only plain numbers so)
        args = list(sys.argv[1:] if args is None else args)
        one = {s for a in self._actions if a.nargs is None for s in a.option_strings}
        out = []
        for arg in args:
            if out and out[-1] in one and len(arg) > 1 and arg[0] == "-" and \
                    (arg[1].isdigit() or arg[1] == "."):
                out[-1] = f"{out[-1]}={arg}"
            else:
                out.append(arg)
        return super().parse_known_args(out, namespace)


def make_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """A stage's parser; ``description`` may be its module docstring's first line, which
    starts with the stage's name in backquotes: --help shows the rest, as a sentence."""
    name = f"``{prog}``:"
    if description.startswith(name):
        description = description[len(name):].strip()
        description = description[:1].upper() + description[1:]
    p = _Parser(prog=prog, description=description.replace("``", "'"))
    p.add_argument("--verbose", action="store_true", help="show tracebacks of errors")
    return p


USD_SUFFIXES = (".usd", ".usda", ".usdc")


def check_samples(samples: int | None) -> None:
    """``--samples``: tessellation vertices per level-0 patch, 1..256 like a head's
    ``lw:hbs:samplesPerPatch`` (256 is already 4.7 million vertices a frame)."""
    from lw_usd.usd.head_read import MAX_SAMPLES_PER_PATCH

    if samples is not None and not 1 <= samples <= MAX_SAMPLES_PER_PATCH:
        raise UsageError(f"--samples: expected an integer in 1..{MAX_SAMPLES_PER_PATCH}, "
                         f"got {samples}")


def check_output(out: str | os.PathLike, inputs: list[str | os.PathLike] = (), *,
                 suffixes: tuple[str, ...] | None = None) -> Path:
    """Refuse to overwrite an input, to write into a folder that does not exist and (with
    ``suffixes``) to write a file whose extension is not one of them."""
    out = Path(out)
    for src in inputs:
        try:
            if Path(src).exists() and out.exists() and os.path.samefile(src, out):
                raise OutputError(f"refusing to overwrite the input @{src}@")
        except FileNotFoundError:
            pass
        if Path(src).resolve() == out.resolve():
            raise OutputError(f"refusing to overwrite the input @{src}@")
    if suffixes is not None and out.suffix.lower() not in suffixes:
        raise OutputError(f"@{out}@: expected a file name ending in {', '.join(suffixes)}, "
                          f"got {out.suffix or 'no extension'!r}")
    if out.is_dir():
        raise OutputError(f"@{out}@: expected a file path, got a directory")
    parent = out.resolve().parent
    if not parent.is_dir():
        raise OutputError(f"output folder {str(parent)!r} does not exist (for @{out}@)")
    return out


def check_inputs(stage, head_file: str | os.PathLike, anim_files, *, tool: str,
                 usage: str) -> None:
    """Checks of a stage composing the animation layers over ``head_file``
    (``shot_io.compose_layers``) that USD's own cannot make:

    - a head asset given as an animation layer (HEAD and ANIM swapped) is refused: the
      head's default values would hide the animation's samples, giving a still face;
    - an animation layer that animates prims none of which is the head (written for another
      head prim path) moves nothing: said in one warning;
    - a blend-shape rig given as an animation layer is refused: it animates no muscle, and
      its SkelRoot would turn the shot's head into a skinned rig;
    - muscles an animation drives that the head does not have (a misspelt name, another
      rig's) move nothing: said in one warning per layer.
    """
    from lw_usd.usd.head_read import find_head
    from lw_usd.usd.rig_io import rig_layers
    from lw_usd.usd.shot_io import head_defined_elsewhere, layers_missing_the_head

    rigs = rig_layers(anim_files)
    if rigs:
        raise UsageError(f"@{rigs[0]}@: is a blend-shape rig (lw blendshapes), not an "
                         f"animation layer: {usage} takes the animation layers (lw anim), "
                         f"e.g. the one the rig was made from")
    prim = find_head(stage)
    head = prim.GetPath()
    layer = head_defined_elsewhere(stage, prim, head_file)
    if layer is not None:
        raise UsageError(f"@{head_file}@: defines no head, while @{layer.realPath}@, given as "
                         f"an animation layer, defines <{head}>: expected the head asset "
                         f"first ({usage}); are the two swapped?")
    for path, roots in layers_missing_the_head(anim_files, head):
        shown = ", ".join(f"<{r}>" for r in roots[:3]) + (", ..." if len(roots) > 3 else "")
        sys.stderr.write(f"{tool}: warning: @{path}@ animates {shown}, not the head <{head}>: "
                         f"it moves nothing (write it with lw anim --head-prim {head})\n")
    from lw_usd.usd.anim_io import unknown_muscles

    unknown = unknown_muscles(prim)
    by_layer: dict[str, list[str]] = {}
    for name, path in unknown:
        by_layer.setdefault(path, []).append(name)
    for path, names in by_layer.items():
        shown = ", ".join(names[:5]) + (f", ... ({len(names)} in all)" if len(names) > 5 else "")
        sys.stderr.write(f"{tool}: warning: @{path}@ drives muscles the head <{head}> does not "
                         f"have, which move nothing: {shown} (the head's muscles: lw info "
                         f"HEAD)\n")


def _lock(fd: int) -> bool:
    """Take an exclusive lock on the open file ``fd`` without waiting; False if another
    process holds it, None where the file system has no locks (where Python has no file
    locks at all, True)."""
    try:
        import fcntl
    except ImportError:                               # Windows
        try:
            import msvcrt
        except ImportError:  # pragma: no cover - neither: no locking
            return True
        try:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        except OSError:
            return False
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    except OSError as exc:             # a file system without locks (some NFS mounts)
        if exc.errno not in _NO_LOCKS:
            raise
        return None
    return True


_NO_LOCKS = {getattr(errno, n) for n in ("ENOLCK", "EOPNOTSUPP", "ENOTSUP", "ENOSYS")
             if hasattr(errno, n)}


def _unlock_and_close(fd: int) -> None:
    """Release the lock :func:`_lock` took and close ``fd`` (``flock``: closing releases it;
    Windows asks for the locked byte to be unlocked first, from the position it was locked at)."""
    if sys.platform == "win32":
        import msvcrt

        with suppress(OSError):
            os.lseek(fd, 0, os.SEEK_SET)
            msvcrt.locking(fd, msvcrt.LK_UNLCK, 1)
    os.close(fd)


@contextmanager
def output_lock(out: str | os.PathLike, tool: str = "lw bake") -> Iterator[None]:
    """Hold ``.NAME.lock`` beside the output ``out`` while writing it: a second process
    writing the same output (a farm job submitted twice, a rerun while the first still
    runs) stops at once with :class:`OutputError` naming the holder, instead of mixing its
    files with the first one's. The lock is the kernel's (``flock``), so a killed holder
    holds nothing; the file is removed when released."""
    import socket

    out = Path(out)
    path = out.with_name(f".{out.name}.lock")
    warned = False
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:               # e.g. a folder this user cannot write in
            raise OutputError(f"@{out}@: cannot write in {path.parent} "
                              f"({exc.strerror or exc})") from None
        try:
            locked = _lock(fd)
        except OSError as exc:
            os.close(fd)
            raise OutputError(f"@{out}@: cannot lock {path} ({exc.strerror or exc})") from None
        if locked is None and not warned:
            warned = True
            sys.stderr.write(f"{tool}: warning: @{out}@: the file system of {path.parent} "
                             f"cannot lock files, so a second {tool} of this output would not "
                             f"be stopped\n")
        elif locked is False:
            try:
                holder = os.read(fd, 200).decode("utf-8", "replace").split()
            except OSError:
                holder = []
            os.close(fd)
            who = f" (pid {holder[0]} on {holder[1]})" if len(holder) >= 2 else ""
            raise OutputError(f"@{out}@: another {tool}{who} is writing it; wait for it to "
                              f"finish, or write to another file")
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(path))
        except FileNotFoundError:                 # the holder before us removed it
            same = False
        if same:
            break
        os.close(fd)                              # locked a file no longer there: again
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()} {socket.gethostname()}\n".encode())
        yield
    finally:
        if sys.platform != "win32":
            with suppress(FileNotFoundError):
                path.unlink()
        _unlock_and_close(fd)
        if sys.platform == "win32":               # (Windows cannot remove an open file; one
            with suppress(OSError):               # another bake opened since stays)
                path.unlink()


class Progress:
    """Progress on stderr: done/total, rate, ETA; silent when ``quiet``.

    On a terminal one line is redrawn twice a second; into a file or a pipe (a farm's log)
    a whole line is written every :attr:`LOG_EVERY` seconds and at the end, so a log reads as
    lines rather than one line of carriage returns."""

    LOG_EVERY = 10.0

    def __init__(self, total: int, unit: str = "frames", *, quiet: bool = False,
                 label: str = "") -> None:
        self.total, self.unit, self.quiet, self.label = total, unit, quiet, label
        self.start = time.perf_counter()
        self.done = 0
        self._last = self.start
        self._open = False             # a terminal line drawn and not yet ended
        try:
            self._tty = sys.stderr.isatty()
        except (AttributeError, ValueError):      # replaced or closed stderr
            self._tty = False

    def update(self, n: int = 1) -> None:
        self.done += n
        now = time.perf_counter()
        every = 0.5 if self._tty else self.LOG_EVERY
        if self.quiet or (now - self._last < every and self.done < self.total):
            return
        self._last = now
        el = now - self.start
        rate = self.done / el if el > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else 0.0
        line = (f"{self.label}{self.done}/{self.total} {self.unit}  "
                f"{rate:,.1f} {self.unit}/s  ETA {eta:,.0f} s")
        if self._tty:
            self._open = self.done < self.total
            sys.stderr.write(f"\r{line}   " + ("" if self._open else "\n"))
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()

    def note(self, text: str) -> None:
        """A line of its own about the work (a stage starting), between progress lines: on
        a terminal the redrawn line is ended first and drawn again at the next update."""
        if self.quiet:
            return
        sys.stderr.write(("\n" if self._open else "") + text + "\n")
        sys.stderr.flush()
        self._open = False


def human_size(n: float) -> str:
    """``n`` bytes as ``1.5 GB``, ``101 MB`` or ``442 KB``."""
    if n >= 2**30:
        return f"{n / 2**30:.1f} GB"
    if n >= 2**20:
        return f"{n / 2**20:.0f} MB"
    return f"{n / 2**10:.0f} KB"


def print_json(obj) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, sort_keys=True) + "\n")


#: glibc ``mallopt`` parameters and the values a bake sets (see :func:`keep_freed_memory`)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
MMAP_THRESHOLD = 32 * 2**20          # glibc's largest allowed value on 64-bit
TRIM_THRESHOLD = 256 * 2**20
_KEPT: list[bool] = []


def keep_freed_memory() -> bool:
    """Make glibc keep memory a bake frees and reuse it, instead of handing it back to the
    kernel and faulting it in again for the next block (once per process; True if set).

    A bake allocates and frees the same few-hundred-KB to MB arrays every block (pxr's copies
    of each frame's points and normals among them); with glibc's defaults each is a fresh
    mapping, so every page of every frame's output costs a page fault. Allocations up to
    :data:`MMAP_THRESHOLD` now come from the heap and up to :data:`TRIM_THRESHOLD` of free heap
    stays mapped. Measured on the default head, 2,400 frames: 249k -> 42k page faults, system
    time 0.5-1.9 s -> 0.4 s (docs/design.md). Peak memory is bounded by a chunk as before.
    Only on Linux with glibc; elsewhere nothing changes.
    """
    if _KEPT:
        return _KEPT[0]
    ok = False
    mallopt = _glibc("mallopt")
    if mallopt is not None:
        import ctypes

        mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
        ok = bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and \
            bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    _KEPT.append(ok)
    return ok


def _glibc(name: str):
    """glibc's function ``name`` (ctypes), or None where there is none (not Linux, or a libc
    without it: musl has no ``mallopt``). Looked up among the symbols this process has
    loaded (``dlopen(NULL)``: Python's own libc), not by ``ctypes.util.find_library``, which
    runs ``ldconfig -p`` in a subprocess each time (2 ms, twice a bake)."""
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    try:
        return getattr(ctypes.CDLL(None), name)
    except (OSError, AttributeError):
        return None


def release_freed_memory() -> bool:
    """Hand the free pages inside the heap back to the kernel (glibc's ``malloc_trim``; a
    no-op elsewhere), the first time in a process; True if it trimmed. Called once the
    inputs' composed stage is dropped: parsing a long take's layer leaves tens of MB free in
    holes among live allocations that the bake's arrays do not fit in, which
    :func:`keep_freed_memory` would otherwise keep resident for the whole bake (10,000
    frames: peak 5 MB lower).

    Later calls (a session baking shot after shot in one process) do nothing: by then the
    free heap is mostly what the previous bake freed, which :func:`keep_freed_memory` keeps
    for the next one. Trimming it gave ~40 MB of it back to the kernel only for the next
    bake to fault it in again: repeated 240-frame bakes of the default head took 15k page
    faults and 10 ms of trimming each, and were 13% slower (paired median of ten) than with
    no trim, which faulted 228 pages (docs/design.md)."""
    if _TRIMMED:
        return False
    _TRIMMED.append(True)
    trim = _glibc("malloc_trim")
    if trim is None:
        return False
    import ctypes

    trim.argtypes = (ctypes.c_size_t,)
    trim(0)
    return True


_TRIMMED: list = []         # whether this process has trimmed its heap


_CACHE_OFF = ("", "0", "off", "no", "none", "false")


def cache_dir() -> Path | None:
    """Where ``lw`` keeps what it derives from a head between runs (the bake's precomputed
    evaluators), or None when caching is off.

    ``LW_CACHE_DIR`` names the folder (``off``, ``0`` or empty: no cache); otherwise
    ``$XDG_CACHE_HOME/langwidere``, ``~/.cache/langwidere`` (``%LOCALAPPDATA%`` on Windows).
    """
    env = os.environ.get("LW_CACHE_DIR")
    if env is not None:
        return None if env.strip().lower() in _CACHE_OFF else Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME")
    if not base and sys.platform == "win32":
        base = os.environ.get("LOCALAPPDATA")
    if not base:
        try:
            base = Path.home() / ".cache"
        except (RuntimeError, KeyError):          # no home folder (a bare service account)
            return None
    return Path(base) / "langwidere"
