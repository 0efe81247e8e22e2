"""Shared pieces of the benchmarks: a synthetic head-like hierarchy and timing."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from lw_usd.hbspline import make_hierarchy


def torus_base(nu: int = 18, nv: int = 4, big: float = 10.0, small: float = 4.0) -> np.ndarray:
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = 2 * np.pi * i / nu
    b = 2 * np.pi * j / nv
    return np.stack([(big + small * np.cos(b)) * np.cos(a),
                     (big + small * np.cos(b)) * np.sin(a), small * np.sin(b)], -1)


def synthetic_hierarchy(counts=(150, 350, 800, 1200), seed: int = 7):
    """A 5-level 18x4 torus with ``sum(counts)`` offsets spread over levels 1-4."""
    rng = np.random.default_rng(seed)
    hs = make_hierarchy(torus_base(), levels=5)
    lv, ij, vals = [], [], []
    for k, m in enumerate(counts, start=1):
        nu, nv = hs.grid_shape(k)
        flat = np.sort(rng.choice(nu * nv, m, replace=False))
        lv.append(np.full(m, k))
        ij.append(np.stack([flat // nv, flat % nv], 1))
        vals.append(rng.normal(scale=0.4 / 2**k, size=(m, 3)))
    return make_hierarchy(torus_base(), levels=5, offset_levels=np.concatenate(lv),
                          offset_indices=np.concatenate(ij), offset_values=np.concatenate(vals))


def best_of(fn, repeats: int = 5, number: int = 20) -> float:
    """Best mean seconds per call over ``repeats`` runs of ``number`` calls (noise-robust)."""
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t) / number)
    return best


def peak_rss_mb(cmd: list[str]) -> float:
    """Peak resident memory of a child process running ``cmd``, MB (Linux ``ru_maxrss`` is
    KB). The child builds its own evaluator (``LW_CACHE_DIR=off``: with a cache folder one
    run would build it and the next load it)."""
    code = ("import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True); "
            "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
    env = dict(os.environ, LW_CACHE_DIR="off")
    out = subprocess.run([sys.executable, "-c", code, *cmd], check=True, capture_output=True,
                         text=True, env=env).stdout.split()[-1]
    return int(out) / 1024.0


def machine_info() -> dict:
    """What the figures were measured on: the CPUs this process may use (under any cgroup
    quota), the CPU's model, and the kernel's free page reporting delay where it has one (a
    VM whose host takes back freed guest memory: writing it again is slow, see
    docs/design.md "Fresh memory"; None elsewhere)."""
    from pipeline.machine import usable_cpus

    model = None
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            model = next((line.split(":", 1)[1].strip() for line in fh
                          if line.startswith("model name")), None)
    except OSError:
        pass
    delay = None
    try:
        delay = int(Path("/sys/module/page_reporting/parameters/page_reporting_delay_ms")
                    .read_text())
    except (OSError, ValueError):
        pass
    return {"cpus": usable_cpus(), "cpu_model": model, "page_reporting_delay_ms": delay}


def emit(result: dict, json_out: str | None) -> None:
    line = json.dumps(result, sort_keys=True)
    if json_out:
        Path(json_out).parent.mkdir(parents=True, exist_ok=True)
        Path(json_out).write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    print(line)
