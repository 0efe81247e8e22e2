"""Processes, asked about without signalling them, and the temporary files of writers
(no numpy, no pxr, no extension module: pool processes import it from a thread).

Every file this project writes is written to a temporary name beside it and renamed into
place. The name carries the writer's pid (``.NAME.PID-HEX.tmp.EXT``), so whoever finds one
can tell a killed writer's leftover from a file being written (:func:`stale_temporaries`).
"""

from __future__ import annotations

import fnmatch
import os
import re
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["pid_alive", "temporary_path", "create_temporary", "atomic_path",
           "write_text_atomically", "stale_temporaries", "remove_stale_temporaries"]

_TEMPORARY = re.compile(r"^\.(?P<stem>.+)\.(?P<pid>\d+)-[0-9a-f]+\.tmp(?P<ext>\.[^.]*)?$")


def temporary_path(target: str | os.PathLike, suffix: str | None = None) -> Path:
    """The name a writer of ``target`` writes to before renaming: ``.STEM.PID-HEX.tmp.EXT``
    beside it (``EXT``: ``suffix``, default the target's own; the file is not created)."""
    t = Path(os.fspath(target))
    ext = t.suffix if suffix is None else suffix
    return t.with_name(f".{t.stem}.{os.getpid()}-{os.urandom(6).hex()}.tmp{ext}")


def create_temporary(target: str | os.PathLike, suffix: str | None = None) -> Path:
    """:func:`temporary_path`, created empty (exclusively, with the permissions of any new
    file: the umask's); raises ``OSError`` where the folder cannot be written."""
    tmp = temporary_path(target, suffix)
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    return tmp


@contextmanager
def atomic_path(out: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``out`` (:func:`create_temporary`); rename it over
    ``out`` only on success, else remove it."""
    out = Path(os.fspath(out))
    tmp = create_temporary(out, suffix)
    try:
        yield tmp
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text_atomically(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` through a temporary file renamed into place: a
    reader never sees half a file, and a failed write leaves nothing (raises ``OSError``)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(os.fspath(path))


def stale_temporaries(folder: str | os.PathLike, pattern: str = "*") -> list[Path]:
    """The temporary files in ``folder`` of targets whose stem matches ``pattern`` whose
    writer process is gone (killed mid-write); a live writer's files are not listed, nor
    those of a pid another user's process has now."""
    out = []
    for p in Path(os.fspath(folder)).glob(".*.tmp*"):
        m = _TEMPORARY.match(p.name)
        if m and fnmatch.fnmatchcase(m["stem"], pattern) and pid_alive(int(m["pid"])) is False:
            out.append(p)
    return sorted(out)


def remove_stale_temporaries(folder: str | os.PathLike, pattern: str = "*") -> None:
    """Delete :func:`stale_temporaries` (``folder``, ``pattern``), each as far as it can be:
    one this user may not remove (another user's, in a shared folder such as /tmp or an
    output folder) is left, and the others still go; a sweep never fails the work it
    follows."""
    for left in stale_temporaries(folder, pattern):
        try:
            left.unlink(missing_ok=True)
        except OSError:
            pass


def pid_alive(pid: int) -> bool | None:
    """Whether process ``pid`` runs: True, False (gone), or None (a process of another user has
    that pid: it exists, but it is not known to be ours). Never signals the process (on
    Windows ``os.kill(pid, 0)`` would terminate it, so it is asked through the process API)."""
    if sys.platform == "win32":
        import ctypes

        kernel32 = ctypes.WinDLL("kernel32", use_last_error=True)
        kernel32.OpenProcess.restype = ctypes.c_void_p
        kernel32.OpenProcess.argtypes = (ctypes.c_ulong, ctypes.c_int, ctypes.c_ulong)
        kernel32.GetExitCodeProcess.argtypes = (ctypes.c_void_p, ctypes.POINTER(ctypes.c_ulong))
        kernel32.CloseHandle.argtypes = (ctypes.c_void_p,)
        handle = kernel32.OpenProcess(0x1000, False, int(pid))  # QUERY_LIMITED_INFORMATION
        if not handle:
            return None if ctypes.get_last_error() == 5 else False  # 5: access denied
        try:
            code = ctypes.c_ulong()
            if not kernel32.GetExitCodeProcess(handle, ctypes.byref(code)):
                return None
            return code.value == 259                                # STILL_ACTIVE
        finally:
            kernel32.CloseHandle(handle)
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return None
    return True
