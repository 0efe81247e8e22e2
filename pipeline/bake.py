"""``lw bake``: bake time-sampled skin points, normals and extent of a head under animation.

    lw bake HEAD [ANIM ...] -o SHOT [--frames A:B] [--fps N] [--form mesh|cage]
            [--samples N] [--chunk N] [--workers N|auto] [--scheduler ADDR] [--json] [--quiet]

The shot's root layer sublayers the animation layers (strongest first) over the head and
carries the baked values: inline for one chunk, else one crate file per chunk in
``SHOT.chunks/`` stitched with value clips. A rerun recomputes only chunks that are missing,
damaged or computed from other inputs, so an interrupted bake resumes; the result equals an
uninterrupted bake byte for byte, whatever the number of workers.

``--fps`` other than the animation's rate resamples it (linearly between its samples, as USD
interpolates them): the shot lasts as long as the animation, ``--frames`` counts the shot's
frames, and USD scales the animation layers' own samples and sound to the shot's rate.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from pipeline.common import (
    USD_SUFFIXES,
    Progress,
    check_inputs,
    check_output,
    check_samples,
    human_size,
    keep_freed_memory,
    make_parser,
    output_lock,
    print_json,
    release_freed_memory,
)
from pipeline.executors import dask_client, executor, start_forkserver

__all__ = ["main", "BakeSpec", "plan_chunks", "bake_chunk", "run_bake"]

DEFAULT_CHUNK = 120
# ``--workers auto`` starts one process per this much output left to bake (see pool_size)
AUTO_BYTES_PER_PROCESS = 120 * 2**20
# what a baking process holds, roughly: this, plus PROCESS_BYTES_PER_CHUNK_BYTE times the
# bytes of its chunk (the default head, 120-frame chunks: peak 272 MB measured, 335 MiB
# estimated; see process_bytes)
PROCESS_BASE_BYTES = 256 * 2**20
PROCESS_BYTES_PER_CHUNK_BYTE = 1.5


@dataclass(frozen=True)
class BakeSpec:
    """Everything a worker needs to compute any chunk (picklable, no open stages)."""

    head: str
    anims: tuple[str, ...]
    frames: tuple[int, int]
    fps: float
    form: str
    samples: int | None
    key: str
    chunk_dir: str


def _parser():
    p = make_parser("lw bake", __doc__.strip().splitlines()[0])
    p.add_argument("head", help="head asset (.usda/.usd)")
    p.add_argument("anims", nargs="*", help="animation layers, strongest first")
    p.add_argument("-o", "--output", required=True, help="shot root layer to write (.usd)")
    p.add_argument("--frames", metavar="A:B", help="inclusive frame range of the shot "
                   "(default: the animation's start..end)")
    p.add_argument("--fps", type=float, help="the shot's frames per second (default: the "
                   "animation's; another rate resamples it)")
    p.add_argument("--form", choices=("mesh", "cage"), default="mesh",
                   help="mesh: tessellated points+normals; cage: the finest control net as a "
                   "catmullClark mesh whose limit is the exact spline surface")
    p.add_argument("--samples", type=int, help="tessellation vertices per level-0 patch "
                   "(default: the head's lw:hbs:samplesPerPatch)")
    p.add_argument("--chunk", type=int, default=DEFAULT_CHUNK,
                   help=f"frames per chunk file (default {DEFAULT_CHUNK})")
    p.add_argument("--workers", type=_workers, default=1, metavar="N|auto",
                   help="local worker processes (auto: up to one per CPU this process may "
                   "use, under any container CPU quota, as many as the frames left to bake "
                   "pay for and the memory left holds)")
    p.add_argument("--scheduler", metavar="ADDR", help="run chunks on a Dask cluster "
                   "(needs the 'dask' extra)")
    p.add_argument("--json", action="store_true", help="JSON summary on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.epilog = ("environment: LW_CACHE_DIR=DIR keeps each head's precomputed evaluator in DIR "
                "(default ~/.cache/langwidere; 'off': none); LW_KERNELS=off bakes with the numpy "
                "path instead of the compiled kernels (the same bytes)")
    return p


class AutoWorkers(int):
    """``--workers auto``: the CPUs this process may run on, the most processes the bake
    starts; :func:`pool_size` says how many it does."""


def pool_size(workers: int, chunks: int, out_bytes: int, process: int = 0,
              memory: int | None = None) -> int:
    """How many local processes bake ``chunks`` chunks of ``out_bytes`` bytes, roughly
    (:func:`_bytes_per_frame`) with ``--workers`` ``workers``: that many, or for ``auto``
    (:class:`AutoWorkers`) one per :data:`AUTO_BYTES_PER_PROCESS` of output, at most one per
    CPU and per chunk, and, given the ``memory`` left to this process
    (:func:`~pipeline.machine.available_memory`) and what a process holds (``process``,
    :func:`process_bytes`), no more than fit in it. A pool process starts baking 0.25-0.5 s
    after this process (a fork server, imports, the job), and while two processes bake each
    goes 20-30% slower than one alone, so for the default head (0.44 MB a frame) two processes
    were 14-22% slower than one on 360-480 frames and faster from 600 (cold ``lw bake``, 2
    CPUs, five pairs each)."""
    if not isinstance(workers, AutoWorkers):
        return workers
    n = min(int(workers), chunks, out_bytes // AUTO_BYTES_PER_PROCESS)
    if memory is not None and process > 0:
        n = min(n, memory // process)
    return max(1, n)


def process_bytes(chunk: int, per_frame: int) -> int:
    """What one process baking chunks of ``chunk`` frames of ``per_frame`` bytes holds at its
    peak, roughly: the interpreter, pxr, numpy and the evaluator, plus the chunk's arrays
    (pxr's copies of them until the chunk is saved, and the blocks being evaluated). Peak RSS
    of one-process bakes of the default head (0.44 MB a frame), 24-480-frame chunks:
    222-421 MB, 213 MB + 1.0 x the chunk's bytes; this says 256 MiB + 1.5 x."""
    return PROCESS_BASE_BYTES + int(PROCESS_BYTES_PER_CHUNK_BYTE * chunk * per_frame)


def _pool_size(args, chunks: int, frames: int, per_frame: int, *, warn: bool = False) -> int:
    """:func:`pool_size` for ``args`` and ``chunks`` chunks of ``frames`` frames in all, with
    the memory this process has left; ``warn``: say so on stderr when the processes asked
    for (``--workers N``) look bigger than that memory."""
    if not isinstance(args.workers, AutoWorkers) and (not warn or args.workers <= 1):
        return args.workers                    # a number as given, nothing to say of it
    from pipeline.machine import available_memory

    memory = available_memory()
    process = process_bytes(min(args.chunk, frames), per_frame)
    n = pool_size(args.workers, chunks, frames * per_frame, process, memory)
    if warn and memory is not None and n > 1 and n * process > memory:
        sys.stderr.write(f"lw bake: warning: {n} processes may take up to about "
                         f"{human_size(n * process)}, and {human_size(memory)} of memory is "
                         f"left to this bake (--workers auto starts no more than fit)\n")
    return n


def _workers(text: str) -> int:
    """``--workers``: an integer, or ``auto`` (:class:`AutoWorkers`) for up to the CPUs this
    process may run on (:func:`~pipeline.machine.usable_cpus`)."""
    if text.strip().lower() == "auto":
        from pipeline.machine import usable_cpus

        return AutoWorkers(usable_cpus())
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1 or 'auto', got {text!r}"
                                         ) from None


def _digest(paths, extra: str) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(Path(p).read_bytes())
        h.update(b"\0")
    h.update(extra.encode())
    return h.hexdigest()[:24]


def plan_chunks(first: int, last: int, chunk: int) -> list[tuple[int, int]]:
    """Inclusive frame ranges of ``chunk`` frames covering ``first..last``."""
    return [(a, min(a + chunk - 1, last)) for a in range(first, last + 1, chunk)]


def chunk_folder(out: str | os.PathLike) -> Path:
    """The folder of a shot's chunk files: ``SHOT.chunks`` beside ``SHOT``."""
    out = Path(out)
    return out.with_name(out.stem + ".chunks")


def chunk_path(spec: BakeSpec, a: int, b: int) -> Path:
    return Path(spec.chunk_dir) / f"chunk_{a:06d}_{b:06d}.usdc"


def _compose(head: str, anims):
    from lw_usd.usd.shot_io import compose_layers

    return compose_layers([*anims, head])


_JOB_CACHE: dict = {}
_EVALUATORS: dict = {}        # (head digest, form, samples) -> HeadEvaluator, most recent last
_MAX_EVALUATORS = 2
_MAX_CACHED_FILES = 8         # evaluators kept on disk (~25 MB each for the default head)


def _evaluator(head, form: str, samples: int | None):
    """The head's evaluator, reused while the same head (by content) is baked again in this
    process (a worker or a session baking many shots of one character builds it once), and
    across processes from the cache folder (:func:`~pipeline.common.cache_dir`): building one
    takes ~0.2 s for the default head, loading it ~15 ms."""
    import pickle

    key = (hashlib.sha256(pickle.dumps(head, protocol=5)).hexdigest(), form, samples)
    ev = _EVALUATORS.pop(key, None)
    if ev is None:
        ev = _cached_evaluator(key)
    if ev is None:
        from lw_usd.face.evaluate import make_head_evaluator

        ev = make_head_evaluator(head, form=form, samples_per_patch=samples)
        _cache_evaluator(key, ev)
    _EVALUATORS[key] = ev
    while len(_EVALUATORS) > _MAX_EVALUATORS:
        _EVALUATORS.pop(next(iter(_EVALUATORS)))
    return ev


_CODE: list[str] = []


def _evaluator_file(key) -> Path | None:
    """The cache file of an evaluator: named by the head's content, form and density, the
    versions of Python, numpy and scipy (the pickles and the numbers are theirs) and the source
    of the code that builds evaluators (so a changed rig never loads an old one)."""
    from pipeline.common import cache_dir

    folder = cache_dir()
    if folder is None:
        return None
    if not _CODE:
        import numpy

        import lw_usd

        h = hashlib.sha256(f"{sys.version_info[:2]}|{numpy.__version__}|"
                           f"{lw_usd.__version__}".encode())
        root = Path(lw_usd.__file__).parent
        try:
            h.update(_scipy_version())
            for part in ("hbspline", "muscles", "face"):
                for src in sorted((root / part).rglob("*.py")):
                    h.update(src.relative_to(root).as_posix().encode() + b"\0"
                             + src.read_bytes())
        except OSError:                 # the source cannot be read: no cache (never stale)
            return None
        _CODE.append(h.hexdigest()[:16])
    name = hashlib.sha256(f"{key}|{_CODE[0]}".encode()).hexdigest()[:32]
    return folder / "evaluators" / f"{name}.pickle"


def _scipy_version() -> bytes:
    """scipy's version file (version and git revision), read rather than imported: a bake
    with a cached evaluator imports no scipy (``import scipy`` alone is ~25 ms)."""
    import importlib.util

    spec = importlib.util.find_spec("scipy")
    if spec is None or not spec.submodule_search_locations:
        raise OSError("scipy not found")
    return (Path(list(spec.submodule_search_locations)[0]) / "version.py").read_bytes()


def _cached_evaluator(key):
    """The evaluator from the cache folder, or None (no cache, no file, or one that does not
    load: it is rebuilt and rewritten)."""
    import pickle

    path = _evaluator_file(key)
    if path is None:
        return None
    try:
        with open(path, "rb") as fh:
            ev = pickle.load(fh)
    except Exception:  # noqa: BLE001 - missing, truncated, from another build: rebuild
        return None
    try:
        os.utime(path)                          # most recently used: pruned last
    except OSError:                             # a read-only (shared) cache folder
        pass
    from lw_usd.face.evaluate import HeadEvaluator

    return ev if isinstance(ev, HeadEvaluator) else None


def _cache_evaluator(key, ev) -> None:
    """Write the evaluator to the cache folder (atomically; a folder that cannot be written
    only means no cache) and keep the :data:`_MAX_CACHED_FILES` most recently used."""
    from lw_usd.hbspline import csr
    from lw_usd.procs import atomic_path, remove_stale_temporaries

    path = _evaluator_file(key)
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            csr.dump(ev, fh)           # loads without importing scipy
        files = sorted((p for p in path.parent.glob("*.pickle") if not p.name.startswith(".")),
                       key=lambda p: p.stat().st_mtime)
        for old in files[: max(0, len(files) - _MAX_CACHED_FILES)]:
            old.unlink(missing_ok=True)
        remove_stale_temporaries(path.parent)          # of writers killed mid-write
    except OSError:
        pass


def _job(spec: BakeSpec, stage=None, head=None):
    """Per-process cache of (evaluator, frames, activations, animation arrays) for a spec
    (``stage``, ``head``: the composed stage and its head when the caller already has them)."""
    job = _JOB_CACHE.get(spec.key)
    if job is None:
        import numpy as np

        from lw_usd.usd import read_animation, read_head

        stage = _compose(spec.head, spec.anims) if stage is None else stage
        head = read_head(stage) if head is None else head
        frames = np.arange(spec.frames[0], spec.frames[1] + 1, dtype=np.float64)
        # the shot's frames at the animation's time codes (the stage plays at its rate)
        rate = float(stage.GetTimeCodesPerSecond()) / spec.fps
        anim = read_animation(stage, None, frames * rate)      # exact when the rate is 1
        ev = _evaluator(head, spec.form, spec.samples)
        # checked whole (one warning for a take with activations outside [0, 1], not one a
        # block); the clamped values are what every block would clamp to
        acts = ev.rig.check_activations(ev.activation_matrix(anim["muscles"], len(frames)))
        anim = {k: anim[k] for k in ("jaw", "neck", "gaze")}   # the muscles' curves: acts
        job = (ev, frames, acts, anim)
        _install_job(spec.key, job)
    return job


def _install_job(key: str, job) -> None:
    """Make ``job`` this process's job for ``key`` (also a process pool's initializer: the
    parent ships its evaluator and arrays, so a worker rebuilds nothing)."""
    _JOB_CACHE.clear()
    _JOB_CACHE[key] = job


BLOCK = 12


def compute_chunk(spec: BakeSpec, a: int, b: int, progress=None):
    """Frames ``a..b`` as a stream of :class:`~lw_usd.usd.shot_io.ChunkData` blocks of at most
    :data:`BLOCK` frames, as even as they divide (memory stays bounded however long the
    chunk; a batch of frames evaluates faster than a short remainder)."""
    from lw_usd.usd.shot_io import ChunkData

    ev, frames, acts, anim = _job(spec)
    count = b - a + 1
    blocks = -(-count // BLOCK)
    for j in range(blocks):
        i0 = a - spec.frames[0] + j * count // blocks
        i1 = a - spec.frames[0] + (j + 1) * count // blocks
        block = ev.evaluate(acts[i0:i1], anim["jaw"][i0:i1], anim["neck"][i0:i1],
                            anim["gaze"][i0:i1])
        xforms = {name: t.transpose(0, 2, 1) for name, t in block.transforms.items()}
        yield ChunkData(frames[i0:i1], block.points, block.normals, block.extent, xforms)
        if progress is not None:
            progress.update(i1 - i0)


def bake_chunk(spec: BakeSpec, a: int, b: int) -> str:
    """Compute frames ``a..b`` and write their chunk file (used by every executor)."""
    from lw_usd.usd.shot_io import write_chunk

    keep_freed_memory()                  # in every process that bakes (pool, Dask, this one)
    path = chunk_path(spec, a, b)
    write_chunk(path, compute_chunk(spec, a, b), key=spec.key)
    return os.fspath(path)


def _frame_range(args, rng) -> tuple[int, int]:
    """``--frames``, else the animation layers' range ``rng`` (from ``animation_range``)."""
    from lw_usd.errors import UsageError

    if args.frames:
        try:
            a, _, b = args.frames.partition(":")
            first, last = int(a), int(b if b else a)
        except ValueError:
            raise UsageError(f"--frames: expected A:B (integers), got {args.frames!r}") from None
        if last < first:
            raise UsageError(f"--frames: expected A <= B, got {args.frames!r}")
    else:
        first, last = (rng[0], rng[1]) if rng else (0, 0)
    from lw_usd import MAX_FRAMES

    n = last - first + 1
    if n > MAX_FRAMES:          # as lw anim: a typo in --frames would bake for days
        what = "--frames" if args.frames else "the animation's frame range"
        raise UsageError(f"{what}: {first}..{last} is {n:,} frames; expected at most "
                         f"{MAX_FRAMES:,}: split a take that long into several shots")
    return first, last


def _bytes_per_frame(head, form: str, samples: int | None) -> int:
    """What one frame of a shot adds to its files, roughly: the skin's float32 points (and
    normals, for a mesh), its extent and the parts' 4x4 transforms."""
    hs = head.surface
    if form == "cage":
        nu, nv = hs.grid_shape(hs.levels - 1)
        per_point = 12
    else:
        s = samples or head.samples_per_patch
        nu, nv = hs.patch_dims[0] * s, hs.patch_dims[1] * s
        per_point = 24
    return nu * nv * per_point + 24 + 128 * len(head.parts)


def _warn_if_short_of_space(folder: Path, frames: int, per_frame: int) -> None:
    """One warning when the frames still to bake look bigger than the free space (not an
    error: a shot that holds still takes less, as the crate files share identical arrays; a
    bake that does run out stops with 'no space left on device')."""
    import shutil

    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return
    need = frames * per_frame
    if need > free:
        sys.stderr.write(f"lw bake: warning: {frames:,} frames may take up to about "
                         f"{human_size(need)}, and {folder} has {human_size(free)} free\n")


def run_bake(args) -> dict:
    """Bake according to parsed arguments; returns the summary."""
    from lw_usd.errors import UsageError

    t0 = time.perf_counter()
    keep_freed_memory()
    for opt, v in (("--chunk", args.chunk), ("--workers", args.workers)):
        if v < 1:
            raise UsageError(f"{opt}: expected an integer >= 1, got {v}")
    check_samples(args.samples)
    inputs = [args.head, *args.anims]
    out = check_output(args.output, inputs, suffixes=USD_SUFFIXES)
    with output_lock(out):
        return _run_bake(args, out, inputs, t0)


def _run_bake(args, out: Path, inputs, t0: float) -> dict:
    from lw_usd.errors import UsageError

    stage = _compose(args.head, args.anims)
    from lw_usd.usd.shot_io import animation_range

    rng = animation_range(args.anims)
    fps = float(args.fps if args.fps is not None else (rng[2] if rng else 24.0))
    if not 0 < fps < float("inf"):
        raise UsageError(f"--fps: expected a rate > 0, got {args.fps}")
    if rng and fps != rng[2]:         # the animation's range in the shot's frames
        scale = fps / rng[2]
        rng = (math.ceil(rng[0] * scale - 1e-9), math.floor(rng[1] * scale + 1e-9), fps)
    first, last = _frame_range(args, rng)
    if rng and (first < rng[0] or last > rng[1]):      # handles: USD holds the end poses
        sys.stderr.write(f"lw bake: warning: frames {first}..{last} reach past the animation's "
                         f"{rng[0]:g}..{rng[1]:g}; frames outside it hold its first or last "
                         f"pose\n")
    from lw_usd.usd import read_head

    head = read_head(stage)   # fail early, in the parent, with the file/prim/attribute message
    n_chunks = len(plan_chunks(first, last, args.chunk))
    if not args.scheduler and n_chunks > 1 and _pool_size(
            args, n_chunks, last - first + 1, _bytes_per_frame(head, args.form,
                                                               args.samples)) > 1:
        start_forkserver()            # while this process reads the animation, builds the job
    check_inputs(stage, args.head, args.anims, tool="lw bake", usage="lw bake HEAD [ANIM ...]")
    composed = _Composed(stage, head)
    del stage
    client = dask_client(args.scheduler, verbose=args.verbose) if args.scheduler else None
    try:
        return _bake(args, out, inputs, first, last, fps, client, t0, composed)
    finally:
        if client is not None:
            client.close()


class _Composed:
    """The parent's composed inputs and its head: the stage is dropped once this process's job
    is built from it (the animation arrays are read; a long take's layer is tens of MB that
    pxr would otherwise hold while the bake authors)."""

    def __init__(self, stage, head):
        self.stage, self.head = stage, head

    def job(self, spec: BakeSpec):
        job = _job(spec, self.stage, self.head)
        self.drop()
        return job

    def drop(self) -> None:
        """Let the stage go (once), and what parsing a long take left free in the heap."""
        if self.stage is not None:
            self.stage = None
            release_freed_memory()


def _bake(args, out: Path, inputs, first: int, last: int, fps: float, client, t0: float,
          composed: _Composed) -> dict:
    import lw_usd
    from lw_usd.errors import OutputError
    from lw_usd.usd.shot_io import write_shot

    chunks = plan_chunks(first, last, args.chunk)
    extra = "|".join(map(str, (lw_usd.__version__, first, last, fps, args.form, args.samples,
                               args.chunk, len(args.anims))))
    key = _digest(inputs, extra)
    chunk_dir = chunk_folder(out)
    spec = BakeSpec(os.fspath(Path(args.head).absolute()),
                    tuple(os.fspath(Path(a).absolute()) for a in args.anims),
                    (first, last), fps, args.form, args.samples, key, os.fspath(chunk_dir))
    n_frames = last - first + 1
    progress = Progress(n_frames, quiet=args.quiet, label="bake ")
    reused, workers = 0, 1
    inline = len(chunks) == 1
    per_frame = _bytes_per_frame(composed.head, args.form, args.samples)
    if inline:
        _warn_if_short_of_space(out.parent, n_frames, per_frame)
        composed.job(spec)                # this process evaluates: reuse the composed stage
        data = compute_chunk(spec, first, last, progress)
        chunk_files: list[Path] = []
    else:
        made = not chunk_dir.exists()
        if not made and not chunk_dir.is_dir():
            raise OutputError(f"@{chunk_dir}@: expected the folder of {out.name}'s chunks, got "
                              f"a file; remove it, or write the shot under another name")
        try:
            chunk_dir.mkdir(exist_ok=True)
        except OSError as exc:
            raise OutputError(f"@{chunk_dir}@: cannot make the folder of {out.name}'s chunks "
                              f"({exc.strerror or exc})") from None
        try:
            chunk_files, reused, workers = _bake_chunks(args, spec, chunks, chunk_dir, client,
                                                        composed, progress, per_frame)
        except BaseException:
            if made and not any(chunk_dir.iterdir()):   # a bake that wrote nothing leaves
                chunk_dir.rmdir()                        # no empty folder behind
            raise
        data = None
    import numpy as np

    # the workers evaluated the chunks; the parent needs the evaluator only for a cage, or
    # for a mesh of another density than the head asset's skin (its topology, st, neutral)
    topology = None
    if args.form == "cage":
        topology = composed.job(spec)[0].cage_topology()
    elif args.samples is not None and args.samples != composed.head.samples_per_patch:
        topology = composed.job(spec)[0].mesh_topology()
    write_shot(out, sublayers=[*args.anims, args.head],
               frames=np.arange(first, last + 1, dtype=np.float64), fps=fps,
               chunks=chunk_files, chunk_starts=[float(a) for a, _ in chunks] if chunk_files
               else None, inline=data, topology=topology,
               provenance={"bakeKey": key, "form": args.form},
               xform_prims=[p.name for p in composed.head.parts])
    from lw_usd.procs import remove_stale_temporaries

    remove_stale_temporaries(out.parent, out.stem)     # the root layer of a killed bake
    dt = time.perf_counter() - t0
    return {"output": os.fspath(out), "frames": n_frames, "first": first, "last": last,
            "fps": fps, "form": args.form, "chunks": len(chunks),
            "chunks_reused": reused, "workers": workers, "seconds": round(dt, 3),
            "frames_per_second": round(n_frames / dt, 2) if dt > 0 else None}


def _bake_chunks(args, spec: BakeSpec, chunks, chunk_dir: Path, client, composed, progress,
                 per_frame: int):
    """Bake the chunks of a chunked shot that are missing or stale (run by the executor of
    ``args``); returns their files in frame order, how many were reused and how many local
    processes baked (None: a Dask cluster did). ``per_frame``: bytes a frame takes, roughly
    (:func:`_bytes_per_frame`)."""
    from lw_usd.procs import remove_stale_temporaries
    from lw_usd.usd.shot_io import read_chunk_key

    key = spec.key
    reused = 0
    todo = []
    for a, b in chunks:
        if read_chunk_key(chunk_path(spec, a, b)) == key:
            reused += 1
            progress.update(b - a + 1)
        else:
            todo.append((spec, a, b))
    todo_frames = sum(b - a + 1 for _, a, b in todo)
    if todo:
        _warn_if_short_of_space(chunk_dir, todo_frames, per_frame)
    make_job = None
    if client is None and todo:       # this process or its pool evaluates: reuse the stage
        def make_job():
            return key, composed.job(spec)
    else:                             # nothing to evaluate here (Dask workers read the
        composed.drop()               # inputs themselves; or every chunk is reused)
    workers = None if client is not None else _pool_size(args, len(todo), todo_frames,
                                                             per_frame, warn=True)
    run = executor(workers or 1, len(todo), client, make_job)
    for path in run(bake_chunk, todo):
        name = Path(path).stem.split("_")
        progress.update(int(name[2]) - int(name[1]) + 1)
    chunk_files = [chunk_path(spec, a, b) for a, b in chunks]
    keep = {p.name for p in chunk_files} | {"manifest.usda"}
    for stale in chunk_dir.glob("chunk_*.usdc"):
        if stale.name not in keep:
            stale.unlink()
    remove_stale_temporaries(chunk_dir)     # chunks, manifest, skin of a killed bake
    if workers is not None:                 # no more processes than chunks baked
        workers = min(workers, len(todo)) or 1
    return chunk_files, reused, workers


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    summary = run_bake(args)
    if args.json:
        print_json(summary)
    elif not args.quiet:
        n = summary["frames"]
        print(f"wrote {summary['output']} ({n} frame{'' if n == 1 else 's'}, "
              f"{summary['chunks']} chunk(s), {summary['chunks_reused']} reused, "
              f"{summary['seconds']} s)")
    return 0
