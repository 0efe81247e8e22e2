"""Progress on stderr: frames, frames/s and ETA; lines in a log, one redrawn line on a tty."""

from __future__ import annotations

import io

from pipeline import common
from pipeline.cli import main


class _Err(io.StringIO):
    def __init__(self, tty: bool):
        super().__init__()
        self._tty = tty

    def isatty(self) -> bool:
        return self._tty


def _run(monkeypatch, tty: bool, steps: int, dt: float) -> str:
    err = _Err(tty)
    monkeypatch.setattr(common.sys, "stderr", err)
    clock = iter([i * dt for i in range(steps + 2)])
    monkeypatch.setattr(common.time, "perf_counter", lambda: next(clock))
    p = common.Progress(steps, label="bake ")
    for _ in range(steps):
        p.update()
    return err.getvalue()


def test_a_log_gets_whole_lines_every_ten_seconds(monkeypatch):
    out = _run(monkeypatch, tty=False, steps=100, dt=1.0)      # 100 s
    lines = out.splitlines()
    assert "\r" not in out and out.endswith("\n")
    assert len(lines) == 10                                     # at 10, 20, ... and the end
    assert lines[0].startswith("bake 10/100 frames") and "frames/s" in lines[0]
    assert "ETA 90 s" in lines[0] and lines[-1].startswith("bake 100/100 frames")


def test_a_terminal_gets_one_redrawn_line(monkeypatch):
    out = _run(monkeypatch, tty=True, steps=20, dt=0.25)        # 5 s
    assert out.count("\r") == 10 and out.count("\n") == 1 and out.endswith("\n")
    assert out.split("\r")[-1].startswith("bake 20/20 frames")


def test_a_short_job_in_a_log_says_it_once(monkeypatch):
    out = _run(monkeypatch, tty=False, steps=5, dt=0.1)
    assert out.count("\n") == 1 and out.startswith("bake 5/5 frames")


def test_bake_reports_progress_unless_quiet(small_shot_inputs, tmp_path, capfd):
    head, anim = small_shot_inputs
    assert main(["bake", str(head), str(anim), "-o", str(tmp_path / "a.usd")]) == 0
    err = capfd.readouterr().err
    assert "frames/s" in err and "ETA" in err and err.count("\n") >= 1
    assert main(["bake", str(head), str(anim), "-o", str(tmp_path / "b.usd"), "--quiet"]) == 0
    assert capfd.readouterr().err == ""


def test_a_note_ends_the_terminal_line_and_stands_alone(monkeypatch):
    for tty in (True, False):
        err = _Err(tty)
        monkeypatch.setattr(common.sys, "stderr", err)
        clock = iter([i * 1.0 for i in range(10)])
        monkeypatch.setattr(common.time, "perf_counter", lambda c=clock: next(c))
        p = common.Progress(4, label="exact frames ", )
        p.update()
        p.note("fitting correctives ...")
        p.update(3)
        lines = err.getvalue().replace("\r", "\n").split("\n")
        assert "fitting correctives ..." in lines
        assert err.getvalue().endswith("\n") and "...exact" not in err.getvalue()
    quiet = common.Progress(4, quiet=True)
    err = _Err(False)
    monkeypatch.setattr(common.sys, "stderr", err)
    quiet.note("nothing")
    assert err.getvalue() == ""
