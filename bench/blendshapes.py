"""Benchmark: bake a blend-shape rig of the default head for the demo's 10 s performance.

Measures the rig bake time (shapes, exact frames, weights, correctives, USD write), the rig's
size on disk against a point cache of the same animation (points + normals per frame, crate),
and the reconstruction error (max / RMS, cm) with and without correctives, the latter also
re-measured independently through pxr's UsdSkel on a subset of frames. With ``--memory``,
also the peak RSS of ``lw blendshapes`` (a subprocess, the default ``--fit-frames``) for the
demo's performance stretched to ``--memory-seconds`` (default 100 and 200 s: 2,401 and 4,801
frames), with its largest error: past ``--fit-frames`` frames memory should not grow with the
take. Prints one JSON object last; with ``--json-out PATH`` also writes it there.

Run: ``/work/venv/bin/python bench/blendshapes.py [--duration 10] [--set muscles]
[--samples N] [--memory [--memory-seconds 100 200]] [--json-out PATH]``
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.fspath(Path(__file__).resolve().parent))
sys.path.insert(0, os.fspath(Path(__file__).resolve().parents[1]))

from _common import emit, peak_rss_mb  # noqa: E402


def _performance(duration: float) -> dict:
    from lw_usd.anim import compile_script, make_resolver
    from lw_usd.face.facs import au_table, emotion_table
    from pipeline.demo import demo_script

    perf = compile_script(demo_script(duration), make_resolver(au_table(),
                                                               emotion_table=emotion_table()))
    return {"fps": perf.fps, "frames": perf.frames, "muscles": perf.muscles, "jaw": perf.jaw,
            "neck": perf.neck, "gaze": perf.gaze}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--set", dest="set_name", default="muscles")
    p.add_argument("--samples", type=int, default=None)
    p.add_argument("--check-frames", type=int, default=12,
                   help="frames re-measured through pxr's UsdSkel")
    p.add_argument("--memory", action="store_true",
                   help="also the peak RSS of lw blendshapes for long takes")
    p.add_argument("--memory-seconds", type=float, nargs="+", default=[100.0, 200.0])
    p.add_argument("--json-out")
    args = p.parse_args(argv)

    from lw_usd.blend import RigOptions, build_rig, rig_points
    from lw_usd.face.build import build_head
    from lw_usd.face.evaluate import make_head_evaluator
    from lw_usd.usd.rig_io import compute_skin_points, write_rig
    from lw_usd.usd.shot_io import ChunkData, write_shot

    head = build_head("default")
    anim = _performance(args.duration)
    nf = len(anim["frames"])
    t = time.perf_counter()
    ev = make_head_evaluator(head, samples_per_patch=args.samples)
    t_setup = time.perf_counter() - t
    out: dict = {"bench": "blendshapes", "set": args.set_name, "frames": nf,
                 "points": int(ev.n_points), "evaluator_setup_s": round(t_setup, 3)}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t = time.perf_counter()
        rig, rep = build_rig(head, anim, options=RigOptions(set_name=args.set_name),
                             evaluator=ev)
        t_build = time.perf_counter() - t
        t = time.perf_counter()
        write_rig(rig, tmp / "rig.usd")
        t_write = time.perf_counter() - t
        t = time.perf_counter()
        off, rep_off = build_rig(head, anim, options=RigOptions(set_name=args.set_name,
                                                                correctives="off"),
                                 evaluator=ev)
        t_off = time.perf_counter() - t
        acts = ev.activation_matrix(anim["muscles"], nf)

        def blocks():
            for s in range(0, nf, 24):
                sl = slice(s, min(s + 24, nf))
                b = ev.evaluate(acts[sl], anim["jaw"][sl], anim["neck"][sl], anim["gaze"][sl])
                yield ChunkData(anim["frames"][sl], b.points, b.normals, b.extent, {})
        t = time.perf_counter()
        write_shot(tmp / "cache.usd", sublayers=[], frames=anim["frames"], fps=anim["fps"],
                   inline=blocks())
        t_cache = time.perf_counter() - t
        pick = np.unique(np.linspace(0, nf - 1, min(args.check_frames, nf)).astype(int))
        exact = ev.evaluate(acts[pick], anim["jaw"][pick], anim["neck"][pick],
                            anim["gaze"][pick]).points
        pxr_pts = compute_skin_points(tmp / "rig.usd", anim["frames"][pick])
        err = np.linalg.norm(pxr_pts - exact, axis=-1)
        ours = np.linalg.norm(rig_points(rig, frames=pick) - exact, axis=-1)
        rig_bytes = (tmp / "rig.usd").stat().st_size
        cache_bytes = (tmp / "cache.usd").stat().st_size
    out.update({
        "rig_build_s": round(t_build, 3), "rig_write_s": round(t_write, 3),
        "rig_bake_s": round(t_build + t_write, 3),
        "rig_build_no_correctives_s": round(t_off, 3),
        "build_breakdown_s": rep["seconds"],
        "point_cache_bake_and_write_s": round(t_cache, 3),
        "rig_bytes": rig_bytes, "point_cache_bytes": cache_bytes,
        "size_ratio_cache_over_rig": round(cache_bytes / rig_bytes, 2),
        "shapes": rep["shapes"], "null_shapes": rep["null_shapes"],
        "inbetweens": rep["inbetweens"], "correctives": rep["correctives"],
        "corrective_inbetweens": rep["corrective_inbetweens"],
        "largest_corrective_offset_cm": round(rep["largest_corrective_offset_cm"], 4),
        "tolerance_cm": rep["tolerance_cm"],
        "max_error_cm": round(rep["max_error_cm"], 5),
        "rms_error_cm": round(rep["rms_error_cm"], 6),
        "max_error_no_correctives_cm": round(rep_off["max_error_cm"], 5),
        "rms_error_no_correctives_cm": round(rep_off["rms_error_cm"], 6),
        "pxr_check_frames": int(len(pick)),
        "pxr_max_error_cm": round(float(err.max()), 5),
        "pxr_rms_error_cm": round(float(np.sqrt(np.mean(err ** 2))), 6),
        "pxr_vs_ours_max_cm": round(float(np.abs(err - ours).max()), 7),
        "within_tolerance": rep["within_tolerance"],
    })
    if args.memory:
        out["long_takes"] = _long_takes(head, args.memory_seconds, args.set_name)
    emit(out, args.json_out)
    return 0


def _long_takes(head, seconds, set_name: str) -> list[dict]:
    """Peak RSS, time and largest error of ``lw blendshapes`` for the demo's performance
    stretched to each of ``seconds``."""
    import json

    from lw_usd.usd import write_head
    from pipeline.demo import demo_script

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_head(head, tmp / "head.usda")
        for sec in seconds:
            script = demo_script(sec)
            script["speech"]["audio"] = "none"
            (tmp / "take.json").write_text(json.dumps(script))
            anim = tmp / f"anim_{sec:g}.usda"
            subprocess.run([sys.executable, "-m", "pipeline", "anim", str(tmp / "take.json"),
                            "-o", str(anim)], check=True, stdout=subprocess.DEVNULL)
            t = time.perf_counter()
            rss = peak_rss_mb([sys.executable, "-m", "pipeline", "blendshapes",
                               str(tmp / "head.usda"), "--anim", str(anim), "--set", set_name,
                               "-o", str(tmp / "rig.usd"), "--report", str(tmp / "rep.json"),
                               "--quiet"])
            dt = time.perf_counter() - t
            rep = json.loads((tmp / "rep.json").read_text())
            rows.append({"seconds": sec, "frames": rep["frames"], "peak_rss_mb": round(rss, 1),
                         "wall_s": round(dt, 2), "fit_frames": rep["fit_frames"],
                         "fit_rounds": rep["fit_rounds"], "correctives": rep["correctives"],
                         "max_error_cm": round(rep["max_error_cm"], 5)})
    return rows


if __name__ == "__main__":
    sys.exit(main())
