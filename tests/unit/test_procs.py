"""pid_alive: asks about a process without signalling it."""

from __future__ import annotations

import os
import subprocess
import sys

from lw_usd.procs import pid_alive


def test_pid_alive_tells_running_from_gone():
    assert pid_alive(os.getpid()) is True
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()                                   # reaped: its pid is free
    assert pid_alive(child.pid) is False
    if sys.platform != "win32" and os.geteuid() != 0:
        assert pid_alive(1) is None                # init: another user's process


def _gone_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_temporaries_are_named_by_their_writer_and_swept_when_it_is_gone(tmp_path):
    """Every writer's temporary file is ``.STEM.PID-HEX.tmp.EXT`` beside its target; the ones
    of a process that is gone are listed for removal, a live writer's never."""
    from lw_usd.procs import create_temporary, stale_temporaries, temporary_path

    target = tmp_path / "shot.v2.usd"
    t = temporary_path(target)
    assert t.parent == tmp_path and t.name.startswith(f".shot.v2.{os.getpid()}-")
    assert t.name.endswith(".tmp.usd") and not t.exists()
    assert temporary_path(target, ".usdc").name.endswith(".tmp.usdc")
    assert temporary_path(target) != t                     # two writers in one process
    made = create_temporary(tmp_path / "report.json")
    assert made.is_file() and made.stat().st_size == 0
    if sys.platform != "win32":                           # the umask's permissions, not 0600
        umask = os.umask(0)
        os.umask(umask)
        assert made.stat().st_mode & 0o777 == 0o666 & ~umask

    gone = _gone_pid()
    dead = [tmp_path / f".shot.v2.{gone}-0a1b2c3d4e5f.tmp.usd",
            tmp_path / f".chunk_000000_000119.{gone}-00ff.tmp.usdc",
            tmp_path / f".manifest.{gone}-1234.tmp.usda"]
    live = tmp_path / f".shot.v2.{os.getpid()}-0a1b2c3d4e5f.tmp.usd"
    other = [tmp_path / ".shot.v2.usd", tmp_path / f".notes.{gone}.txt",
             tmp_path / f"shot.{gone}-abcd.tmp.usd", tmp_path / ".x.abc-12.tmp.usd"]
    for p in (*dead, live, *other):
        p.write_bytes(b"partial")
    assert stale_temporaries(tmp_path) == sorted(dead)
    assert stale_temporaries(tmp_path, "shot.v2") == [dead[0]]
    assert stale_temporaries(tmp_path, "chunk_*") == [dead[1]]
    assert stale_temporaries(tmp_path / "missing") == []


def test_a_stale_temporary_that_cannot_be_removed_is_left(tmp_path, monkeypatch):
    """Sweeping a shared folder: a killed writer's file this user may not remove (another
    user's) stays, the others go, and the sweep raises nothing (it ran after a bake had
    written its shot, and an error there failed the finished bake)."""
    from pathlib import Path

    from lw_usd.procs import remove_stale_temporaries, stale_temporaries

    gone = _gone_pid()
    theirs = tmp_path / f".shot.{gone}-0a.tmp.usd"
    ours = [tmp_path / f".chunk_000000_000119.{gone}-0b.tmp.usdc",
            tmp_path / f".manifest.{gone}-0c.tmp.usda"]
    for p in (theirs, *ours):
        p.write_bytes(b"partial")
    unlink = Path.unlink

    def refuse(self, missing_ok=False):
        if self == theirs:
            raise PermissionError(13, "Permission denied", str(self))
        return unlink(self, missing_ok=missing_ok)

    monkeypatch.setattr(Path, "unlink", refuse)
    remove_stale_temporaries(tmp_path)
    monkeypatch.undo()
    assert stale_temporaries(tmp_path) == [theirs]
    remove_stale_temporaries(tmp_path / "missing")


def test_text_is_written_whole_or_not_at_all(tmp_path):
    import pytest

    from lw_usd.procs import write_text_atomically

    out = write_text_atomically(tmp_path / "cues.tsv", "0.000\tX\n")
    assert out.read_text() == "0.000\tX\n"
    write_text_atomically(out, "0.000\tA\n")                     # replaced whole
    assert out.read_text() == "0.000\tA\n"
    (tmp_path / "a.json").mkdir()
    with pytest.raises(OSError):
        write_text_atomically(tmp_path / "a.json", "{}")          # cannot replace a folder
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "cues.tsv"]


def test_procs_loads_no_extension_module(tmp_path, package_env):
    """A pool process's owner watch thread uses lw_usd.procs while its main thread imports
    pxr, whose libraries take the GIL inside dlopen: a module loaded from a shared library
    by the thread then deadlocks the two. lw_usd.procs loads none (and ``_watch_owner``
    imports it before starting the thread)."""
    code = ("import sys; before = set(sys.modules); import lw_usd.procs; "
            "print([n for n in set(sys.modules) - before "
            "if str(getattr(sys.modules[n], '__file__', '') or '').endswith(('.so', '.pyd'))])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=tmp_path, env=package_env).stdout.strip()
    assert out == "[]"
