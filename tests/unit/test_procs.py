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
