"""Small helpers shared by the stage modules: argument parsing, output safety, progress."""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from lw_usd.errors import OutputError, UsageError

__all__ = ["make_parser", "atomic_path", "check_output", "Progress", "print_json"]


class _Parser(argparse.ArgumentParser):
    """argparse that raises :class:`UsageError` (exit 2 through the CLI) instead of exiting."""

    def error(self, message: str):  # noqa: D401 - argparse API
        raise UsageError(f"{message} (see '{self.prog} --help')")


def make_parser(prog: str, description: str) -> argparse.ArgumentParser:
    p = _Parser(prog=prog, description=description)
    p.add_argument("--verbose", action="store_true", help="show tracebacks of errors")
    return p


def check_output(out: str | os.PathLike, inputs: list[str | os.PathLike] = ()) -> Path:
    """Refuse to overwrite an input and to write into a folder that does not exist."""
    out = Path(out)
    for src in inputs:
        try:
            if Path(src).exists() and out.exists() and os.path.samefile(src, out):
                raise OutputError(f"refusing to overwrite the input @{src}@")
        except FileNotFoundError:
            pass
        if Path(src).resolve() == out.resolve():
            raise OutputError(f"refusing to overwrite the input @{src}@")
    parent = out.resolve().parent
    if not parent.is_dir():
        raise OutputError(f"output folder {str(parent)!r} does not exist (for @{out}@)")
    return out


@contextmanager
def atomic_path(out: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``out``; rename it over ``out`` only on success."""
    out = Path(out)
    suffix = out.suffix if suffix is None else suffix
    fd, tmp = tempfile.mkstemp(prefix=f".{out.stem}.", suffix=f".tmp{suffix}", dir=out.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()


class Progress:
    """Progress on stderr: done/total, rate, ETA; silent when ``quiet``."""

    def __init__(self, total: int, unit: str = "frames", *, quiet: bool = False,
                 label: str = "") -> None:
        self.total, self.unit, self.quiet, self.label = total, unit, quiet, label
        self.start = time.perf_counter()
        self.done = 0
        self._last = 0.0

    def update(self, n: int = 1) -> None:
        self.done += n
        now = time.perf_counter()
        if self.quiet or (now - self._last < 0.5 and self.done < self.total):
            return
        self._last = now
        el = now - self.start
        rate = self.done / el if el > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else 0.0
        sys.stderr.write(f"\r{self.label}{self.done}/{self.total} {self.unit}  "
                         f"{rate:,.1f} {self.unit}/s  ETA {eta:,.0f} s   ")
        if self.done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def print_json(obj) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, sort_keys=True) + "\n")
