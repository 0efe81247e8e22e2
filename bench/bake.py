"""Benchmark: baking the default head, against the I/O floor of pxr alone.

In one run:
- bake 240 frames of the default head at its default density (``lw bake`` internals, one
  worker) and, in the same process, time pxr alone authoring and saving the same arrays as time
  samples (the I/O floor) -> ``ratio``;
- bake 2400 frames -> ``frames_2400_s`` against ``frames_240_s`` (linear scaling);
- bake the 2400 frames with 2 workers -> ``workers2_speedup``;
- with ``--memory``, the peak RSS of ``lw bake`` subprocesses for 1,000 and 10,000 frames
  (``--memory-samples`` vertices per patch, default 8).
``ratio_paired_median`` is the median over the runs of each bake's time over the floor
measured right after it, ``workers2_speedup_paired_median`` the same for each 1-worker bake
over the 2-worker bake after it. Also the evaluation alone (``eval_ms_per_frame``: computing the
floor's arrays, no USD), the CPU time of this process for the 240-frame bake and the floor
(``*_cpu_*``: less disturbed by other work on a shared machine than wall time) and the 1-minute
load average at the start. Every other figure is the best of ``--repeat`` runs (default 2),
interleaved, each on fresh files deleted after it, after an unmeasured 2,400-frame bake and
floor that touch the memory the runs write (``warmup_2400_s``: that bake's time). Last line: one
JSON object.

    python bench/bake.py [--json-out bench/results/bake.json] [--memory] [--repeat N] [--dir D]
"""

from __future__ import annotations

import argparse
import functools
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit, machine_info, peak_rss_mb  # noqa: E402

from pipeline.bake import chunk_folder  # noqa: E402


@functools.cache
def _default_head():
    """The default head, built once per run (building it takes seconds)."""
    from lw_usd.face.build import build_head

    return build_head("default")


def _inputs(folder: Path, seconds: float, samples: int | None = None, head_file: str = "head.usda"):
    from dataclasses import replace

    from lw_usd.anim import make_performance, make_resolver
    from lw_usd.face.facs import au_table, emotion_table
    from lw_usd.usd import write_animation, write_head

    head = _default_head()
    if samples is not None:
        head = replace(head, samples_per_patch=samples)
    write_head(head, folder / head_file)
    perf = make_performance(seconds, fps=24, blink=True, say=None,
                            emotions=[("happiness", 0.6)], seed=3,
                            resolver=make_resolver(au_table(), emotion_table=emotion_table()))
    write_animation(perf, folder / f"anim_{int(seconds)}.usda")
    return folder / head_file, folder / f"anim_{int(seconds)}.usda"


def _settle() -> None:
    """Start a measurement with no writeback of the previous one pending (each bake writes
    100 MB-1 GB; the kernel flushing it would otherwise run on the cores being measured)."""
    if hasattr(os, "sync"):
        os.sync()


def _bake(head, anim, out, *extra, cpu: list | None = None) -> float:
    """Wall seconds of one in-process bake (``cpu``: gets this process's CPU seconds)."""
    from pipeline import bake

    args = bake._parser().parse_args([str(head), str(anim), "-o", str(out), "--quiet", *extra])
    _settle()
    c = time.process_time()
    t = time.perf_counter()
    bake.run_bake(args)
    dt = time.perf_counter() - t
    if cpu is not None:
        cpu.append(time.process_time() - c)
    return dt


def _floor(head, anim, folder: Path, first: int, last: int) -> float:
    """pxr alone: author the bake's arrays as time samples and save (arrays precomputed)."""
    from lw_usd.usd.shot_io import ChunkData, write_floor_layer
    from pipeline import bake

    spec = bake.BakeSpec(str(head), (str(anim),), (first, last), 24.0, "mesh", None,
                         "floor", str(folder))
    list(bake.compute_chunk(spec, first, last))                    # the job (animation read)
    t = time.perf_counter()
    blocks = list(bake.compute_chunk(spec, first, last))
    _EVAL.append(time.perf_counter() - t)
    data = ChunkData(np.concatenate([b.frames for b in blocks]),
                     np.concatenate([b.points for b in blocks]),
                     np.concatenate([b.normals for b in blocks]),
                     np.concatenate([b.extent for b in blocks]),
                     {k: np.concatenate([b.transforms[k] for b in blocks])
                      for k in blocks[0].transforms})
    _settle()
    c = time.process_time()
    t = time.perf_counter()
    write_floor_layer(folder / "floor.usdc", data)
    dt = time.perf_counter() - t
    _FLOOR_CPU.append(time.process_time() - c)
    (folder / "floor.usdc").unlink()
    return dt


_FLOOR_CPU: list = []
_EVAL: list = []           # wall seconds of the evaluation alone (the floor's arrays)


def _remove(out: Path) -> None:
    """Delete a shot and its chunk folder."""
    shutil.rmtree(chunk_folder(out), ignore_errors=True)
    out.unlink(missing_ok=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json-out", default=None)
    ap.add_argument("--memory", action="store_true", help="also measure 1k vs 10k frames RSS")
    ap.add_argument("--memory-samples", type=int, default=8)
    ap.add_argument("--dir", help="make the inputs and outputs in a temporary folder inside "
                    "this one (default: the system's; /dev/shm leaves the disk's page cache "
                    "out of the figures)")
    ap.add_argument("--repeat", type=int, default=2, help="runs per figure (best is kept)")
    ap.add_argument("--head-format", choices=("usda", "usdc"), default="usda",
                    help="the head asset as text (the default head's form, as lw demo writes "
                    "it) or as a crate file")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        folder = Path(tmp)
        name = f"head.{args.head_format}"
        head, anim10 = _inputs(folder, 10.0, head_file=name)        # 241 frames
        _, anim100 = _inputs(folder, 100.0, head_file=name)         # 2401 frames
        _bake(head, anim10, folder / "warm.usd", "--frames", "0:23")       # imports, caches
        _remove(folder / "warm.usd")
        # the memory the measured runs write, touched once before they run: on a VM whose
        # host backs guest memory lazily and takes back what the guest frees (this one's
        # free page reporting), writing a page that was not written lately costs ~18 us, so
        # whichever run came first paid for 1 GB of it (docs/design.md, "Fresh memory")
        warm_2400 = _bake(head, anim100, folder / "warm.usd", "--frames", "0:2399",
                          "--workers", "1")
        _remove(folder / "warm.usd")
        _floor(head, anim10, folder, 0, 239)
        _EVAL.clear()
        _FLOOR_CPU.clear()
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
        # each figure is the best of --repeat runs, interleaved (bake, floor, bake, floor, ...),
        # every run writing fresh files that are deleted after it (resume would reuse them)
        t240s, cpu240, floors, t2400s, t2400ws, fixed = [], [], [], [], [], []
        for r in range(args.repeat):
            out = folder / f"s2_{r}.usd"                 # the per-bake cost: 2 frames
            fixed.append(_bake(head, anim10, out, "--frames", "0:1"))
            _remove(out)
            out = folder / f"s240_{r}.usd"
            t240s.append(_bake(head, anim10, out, "--frames", "0:239", cpu=cpu240))
            if r == 0:
                size = sum(p.stat().st_size for p in chunk_folder(out).glob("*.usdc"))
            _remove(out)
            floors.append(_floor(head, anim10, folder, 0, 239))
        for r in range(args.repeat):
            for w, times in (("1", t2400s), ("2", t2400ws)):
                out = folder / f"s2400_w{w}_{r}.usd"
                times.append(_bake(head, anim100, out, "--frames", "0:2399", "--workers", w))
                _remove(out)
        best = int(np.argmin(t240s))
        t240, floor = t240s[best], min(floors)
        t2400, t2400w = min(t2400s), min(t2400ws)
        result = {
            "bake_ms_per_frame": round(t240 / 240 * 1e3, 3),
            "floor_ms_per_frame": round(floor / 240 * 1e3, 3),
            "eval_ms_per_frame": round(min(_EVAL) / 240 * 1e3, 3),
            "ratio": round(t240 / floor, 3),
            # each bake over the floor measured right after it (the two share the machine's
            # state, which on a shared VM swings more than either between runs), median
            "ratio_paired_median": round(float(np.median(np.divide(t240s, floors))), 3),
            "frames_240_s": round(t240, 3),
            # what every bake costs whatever its length (compose and read the inputs, build
            # the job, write the shot): a 2-frame bake, ms
            "bake_fixed_ms": round(min(fixed) * 1e3, 1),
            "frames_2400_s": round(t2400, 3),
            "scaling_2400_over_240": round(t2400 / t240, 2),
            "workers2_speedup": round(t2400 / t2400w, 2),
            # the first pair alone: its 2-worker bake also started the fork server
            "workers2_speedup_first_pair": round(t2400s[0] / t2400ws[0], 2),
            # each pair's 1-worker over 2-worker time (run one after the other), median: less
            # swayed than the best-of figure by one slow or fast run on a shared machine
            "workers2_speedup_paired_median": round(float(np.median(
                np.divide(t2400s, t2400ws))), 2),
            "shot_240_mb": round(size / 2**20, 1),
            # CPU seconds of this process, all its threads (the machine is shared: CPU time is
            # less disturbed by other work than wall time)
            "bake_cpu_ms_per_frame": round(min(cpu240) / 240 * 1e3, 3),
            "floor_cpu_ms_per_frame": round(min(_FLOOR_CPU) / 240 * 1e3, 3),
            "ratio_cpu": round(min(cpu240) / min(_FLOOR_CPU), 3),
            "repeat": args.repeat,
            # the unmeasured 2,400-frame bake that touched the memory first (against
            # frames_2400_s: what fresh memory costs on this machine)
            "warmup_2400_s": round(warm_2400, 3),
            "folder": tempfile.gettempdir() if args.dir is None else args.dir,
            "head_format": args.head_format,
            "loadavg_1min_at_start": None if load is None else round(load, 2),
            "machine": machine_info(),
        }
        if args.memory:
            small_head, _ = _inputs(folder, 1.0, samples=args.memory_samples)
            mem = {}
            for frames in (1000, 10000):
                _, an = _inputs(folder, frames / 24.0 + 1, samples=args.memory_samples)
                out = folder / f"m{frames}.usd"
                cmd = [sys.executable, "-m", "pipeline", "bake", str(small_head), str(an), "-o",
                       str(out), "--frames", f"0:{frames - 1}", "--quiet"]
                mem[frames] = peak_rss_mb(cmd)
                _remove(out)
            result["peak_rss_mb_1k_frames"] = round(mem[1000], 1)
            result["peak_rss_mb_10k_frames"] = round(mem[10000], 1)
        emit(result, args.json_out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
