"""``lw bake``: bake time-sampled skin points, normals and extent of a head under animation.

    lw bake HEAD [ANIM ...] -o SHOT [--frames A:B] [--fps N] [--form mesh|cage]
            [--samples N] [--chunk N] [--workers N|auto] [--scheduler ADDR] [--json] [--quiet]

The shot's root layer sublayers the animation layers (strongest first) over the head and
carries the baked values: inline for one chunk, else one crate file per chunk in
``SHOT.chunks/`` stitched with value clips. A rerun recomputes only chunks that are missing,
damaged or computed from other inputs, so an interrupted bake resumes; the result equals an
uninterrupted bake byte for byte, whatever the number of workers.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from pipeline.common import (
    USD_SUFFIXES,
    Progress,
    check_inputs,
    check_output,
    check_samples,
    keep_freed_memory,
    make_parser,
    output_lock,
    print_json,
    release_freed_memory,
)

__all__ = ["main", "BakeSpec", "plan_chunks", "bake_chunk", "run_bake"]

DEFAULT_CHUNK = 120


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
    p.add_argument("--frames", metavar="A:B", help="inclusive frame range (default: the "
                   "animation's start..end)")
    p.add_argument("--fps", type=float, help="timeCodesPerSecond (default: the animation's)")
    p.add_argument("--form", choices=("mesh", "cage"), default="mesh",
                   help="mesh: tessellated points+normals; cage: the finest control net as a "
                   "catmullClark mesh whose limit is the exact spline surface")
    p.add_argument("--samples", type=int, help="tessellation vertices per level-0 patch "
                   "(default: the head's lw:hbs:samplesPerPatch)")
    p.add_argument("--chunk", type=int, default=DEFAULT_CHUNK,
                   help=f"frames per chunk file (default {DEFAULT_CHUNK})")
    p.add_argument("--workers", type=_workers, default=1, metavar="N|auto",
                   help="local worker processes (auto: one per CPU this process may use)")
    p.add_argument("--scheduler", metavar="ADDR", help="run chunks on a Dask cluster "
                   "(needs the 'dask' extra)")
    p.add_argument("--json", action="store_true", help="JSON summary on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.epilog = ("environment: LW_CACHE_DIR=DIR keeps each head's precomputed evaluator in DIR "
                "(default ~/.cache/langwidere; 'off': none); LW_KERNELS=off bakes with the numpy "
                "path instead of the compiled kernels (the same bytes)")
    return p


def _workers(text: str) -> int:
    """``--workers``: an integer, or ``auto`` for the CPUs this process may run on."""
    if text.strip().lower() == "auto":
        try:
            return max(1, len(os.sched_getaffinity(0)))
        except AttributeError:                 # not Linux
            return max(1, os.cpu_count() or 1)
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
        anim = read_animation(stage, None, frames)
        ev = _evaluator(head, spec.form, spec.samples)
        acts = ev.activation_matrix(anim["muscles"], len(frames))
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
        return first, last
    return (rng[0], rng[1]) if rng else (0, 0)


def _dask_client(address: str):
    """A connected Dask client, or a clear UsageError (checked before any work starts)."""
    from lw_usd.errors import UsageError

    try:
        from dask.distributed import Client
    except ImportError:
        raise UsageError("--scheduler needs Dask: pip install 'langwidere[dask]'") from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise UsageError(f"--scheduler: cannot reach {address!r}: {exc}") from None
    from pipeline._dask import Preload

    try:
        client.register_plugin(Preload())      # the workers import what a chunk needs, now
    except Exception as exc:  # noqa: BLE001 - a worker's own error, re-raised by Dask
        client.close()
        raise UsageError(f"--scheduler: a worker of {address!r} cannot bake: "
                         f"{type(exc).__name__}: {exc} (install langwidere in the workers' "
                         f"environment)") from None
    return client


def _executor(args, n_jobs: int, client=None, make_job=None):
    """A function ``run(fn, jobs) -> iterator of results in completion order``.

    ``make_job() -> (key, job)``, for local runs: computes this process's job (and, with
    ``--workers``, the job handed to every pool process, which then rebuilds nothing); with a
    pool it is called after the pool processes were started, so their start-up (imports)
    overlaps this process reading the animation and building the evaluator.
    """
    if client is not None:
        from dask.distributed import as_completed

        def run(fn, jobs):
            futures = [client.submit(fn, *j, pure=False) for j in jobs]
            for fut in as_completed(futures):
                yield fut.result()
        return run
    if args.workers > 1 and n_jobs > 1:
        from concurrent.futures import ProcessPoolExecutor
        from concurrent.futures.process import BrokenProcessPool
        from multiprocessing import get_context

        from lw_usd.hbspline import csr

        def run(fn, jobs):
            # ``--workers N``: this process (warm: evaluator built, memory touched) and N - 1
            # pool processes each claim the next chunk from a shared counter when they are
            # free, so none idles while chunks are left and they finish within a chunk of
            # each other; the pool reports its chunks through a queue as they are written
            ctx = get_context(_start_method())
            jobs = list(jobs)
            n_pool = min(args.workers - 1, len(jobs) - 1)
            # next chunk, stop flag, reports, and this process (a pool process stops claiming
            # when it is gone, e.g. killed: no orphan goes on baking)
            shared = (ctx.Value("l", 0), ctx.Value("b", 0), ctx.Queue(), os.getpid())
            with _job_inbox(ctx, make_job is not None) as inbox, \
                    ProcessPoolExecutor(max_workers=n_pool, mp_context=ctx,
                                        initializer=_pool_init, initargs=(inbox, *shared)) as pool:
                # the pool processes are started by a thread, so this process never waits
                # for them (a fork server still importing what they bake with) to bake
                futures: list = []
                starter = _Starter(lambda: futures.extend(
                    pool.submit(_pool_loop, fn, jobs) for _ in range(n_pool)))
                done: set[int] = set()             # chunks written, by anyone
                broken, late = False, []
                try:
                    if inbox is not None:
                        job = None
                        try:
                            job = make_job()
                        finally:                   # None: a worker builds its own job
                            if job is not None:     # pickled once; scipy's CSR
                                job = csr.dumps(job)  # matrices as Csr (see there)
                            for _ in range(n_pool):
                                inbox.put(job)
                    while (i := _claim(shared, len(jobs))) is not None:
                        yield fn(*jobs[i])
                        done.add(i)
                        for j, path in _drain(shared[2], futures, block=False):
                            done.add(j)
                            yield path
                    starter.join()
                    while len(done) < len(jobs):   # the pool's last chunks
                        for j, path in _drain(shared[2], futures, block=True):
                            done.add(j)
                            yield path
                except BrokenProcessPool:          # a pool process was killed (the kernel's
                    broken = True                  # OOM killer, kill -9): the pool is gone
                    shared[1].value = 1
                    starter.join()
                    late = _queued(shared[2])      # chunks written before it broke
                except BaseException:
                    shared[1].value = 1            # the pool claims no more chunks
                    starter.join()                 # (no submit after the pool shuts down)
                    raise
            if broken:
                for j, path in late:
                    if j not in done:
                        done.add(j)
                        yield path
                left = [i for i in range(len(jobs)) if i not in done]
                sys.stderr.write(f"lw bake: warning: a pool process ended abruptly (killed, or "
                                 f"out of memory?); this process bakes the {len(left)} "
                                 f"chunk(s) left\n")
                for i in left:
                    yield fn(*jobs[i])
        return run

    def run(fn, jobs):
        if make_job is not None:
            make_job()
        for j in jobs:
            yield fn(*j)
    return run


@contextmanager
def _job_inbox(ctx, wanted: bool):
    """The queue that hands this process's job to the pool processes (None if not
    ``wanted``). Once the pool is gone, a job no process read (one that did not start, or
    died before reading it) must not hold up this process's exit: a queue's feeder thread
    is joined at exit, and it would wait forever to write the job into a pipe nobody reads
    (``lw bake`` printed its error, then hung)."""
    inbox = ctx.Queue() if wanted else None
    try:
        yield inbox
    finally:
        if inbox is not None:
            inbox.cancel_join_thread()
            inbox.close()


class _Starter(threading.Thread):
    """Run ``start()`` (starting the pool processes) in a thread, so the baking thread never
    waits for it; :meth:`join` reports what it raised."""

    def __init__(self, start):
        super().__init__(name="lw-pool-start", daemon=True)
        self._start_pool, self.error = start, None
        self.start()

    def run(self) -> None:
        try:
            self._start_pool()
        except BaseException as exc:  # noqa: BLE001 - reported by the baking thread
            self.error = exc

    def join(self, timeout=None) -> None:
        """Wait for it; if the pool (or part of it) could not start, say so once: this
        process has baked, or goes on baking, the chunks no pool process claims."""
        from concurrent.futures.process import BrokenProcessPool

        super().join(timeout)
        # a pool broken by a process that died is said by the bake, with what is left
        if self.error is not None and not isinstance(self.error, BrokenProcessPool):
            sys.stderr.write(f"lw bake: warning: could not start the pool processes "
                             f"({self.error}); this process bakes their chunks\n")
        self.error = None


_POOL: dict = {}


def _pool_init(inbox, *shared) -> None:
    """Pool initializer: keep the shared counter, stop flag and results queue, then wait for
    the parent's job (see :func:`_executor`)."""
    _POOL["shared"] = shared
    _watch_owner(shared[3])
    _preload()                 # while the parent builds the job (else unpickling it imports)
    job = inbox.get() if inbox is not None else None
    if job is not None:
        import pickle

        _install_job(*pickle.loads(job))


# what the fork server imports for the pool processes: numpy, the evaluator, this module
# (~0.2 s; no scipy: the job comes pickled by lw_usd.hbspline.csr), and pxr's modules the
# chunk writer uses (~0.15 s; importing them starts no thread). Not lw_usd.usd: registering
# our schema plugin starts pxr's (TBB) worker threads, which do not survive a fork (numpy's
# OpenBLAS threads do: OpenBLAS stops them around fork); a pool process registers it itself
_PRELOAD = ("lw_usd.face.evaluate", "pipeline.bake", "pxr.Sdf", "pxr.Usd", "pxr.UsdGeom")


def _start_method() -> str:
    """How pool processes start: from a fork server (Linux and other POSIX systems: no
    threads of this process are forked), else spawned (macOS, where forking a process that
    loaded system frameworks is unsafe, and Windows, which has no fork)."""
    import multiprocessing

    if sys.platform != "darwin" and "forkserver" in multiprocessing.get_all_start_methods():
        return "forkserver"
    return "spawn"


def _start_forkserver() -> None:
    """Start the process that pool processes are forked from, now, importing :data:`_PRELOAD`
    while this process composes and reads the inputs (the pool processes themselves are
    started by a thread, see :func:`_executor`), so a pool process starts with most of its
    imports done, and later pools of this process (a session baking several shots) find the
    server ready. Only where pool processes come from a fork server (see :func:`_start_method`)."""
    if _start_method() != "forkserver":
        return
    from multiprocessing import forkserver, get_context

    try:
        get_context("forkserver").set_forkserver_preload(list(_PRELOAD))
        forkserver.ensure_running()
    except Exception:  # noqa: BLE001 - the pool tries again and, failing, says so (_Starter)
        pass


def _preload() -> None:
    """Import what a pool process needs to bake and the fork server did not preload (pxr and
    the chunk writer, ~0.2 s; everything, ~0.4 s, where processes are spawned) before it waits
    for the parent's job."""
    import lw_usd.face.evaluate  # noqa: F401
    import lw_usd.usd.shot_io  # noqa: F401


def _owner_alive(owner: int) -> bool:
    """Whether the bake's own process runs (a pid another user's process has now: it is gone)."""
    from lw_usd.procs import pid_alive

    return pid_alive(owner) is True


def _watch_owner(owner: int, every: float = 1.0) -> None:
    """End this pool process soon after the bake's own process is gone (killed with -9, say):
    a process pool's workers otherwise wait on their task queue forever."""
    import threading

    # asked once here, not first in the thread: its imports (lw_usd.procs; ctypes on Windows)
    # would run while this thread imports pxr, whose libraries take the GIL in their static
    # initializers, inside dlopen; an extension module loaded by the thread meanwhile
    # (holding the GIL, waiting for dlopen's lock) deadlocked both (seen 2026-12-18 when
    # lw_usd.procs imported secrets)
    _owner_alive(owner)

    def watch():
        while _owner_alive(owner):
            time.sleep(every)
        os._exit(1)

    threading.Thread(target=watch, name="lw-bake-owner", daemon=True).start()


def _claim(shared, n: int) -> int | None:
    """The index of the next chunk nobody has taken, or None (all taken, stopped, or the bake's
    own process is gone)."""
    nxt, stop, _, owner = shared
    if not _owner_alive(owner):
        return None
    with nxt.get_lock():
        if stop.value or nxt.value >= n:
            return None
        i = nxt.value
        nxt.value = i + 1
    return i


def _pool_loop(fn, jobs) -> int:
    """A pool process: bake chunks as they are claimed, report each written path."""
    shared = _POOL["shared"]
    n = 0
    while (i := _claim(shared, len(jobs))) is not None:
        shared[2].put((i, fn(*jobs[i])))
        n += 1
    return n


def _queued(done) -> list:
    """What the pool reported and nobody read yet (a broken pool's last chunks)."""
    import queue

    out = []
    while True:
        try:
            out.append(done.get(timeout=0.05))
        except (queue.Empty, OSError, EOFError):
            return out


def _drain(done, futures, *, block: bool):
    """``(chunk index, path)`` the pool reported; raises a pool process's error. ``block``:
    wait up to a few seconds for one (a pool process's queue may deliver after its task
    returned)."""
    import queue

    waited = 0.0
    while True:
        try:
            item = done.get(timeout=0.05) if block else done.get_nowait()
        except queue.Empty:
            item = None
        if item is not None:
            yield item
            block = False
            continue
        failed = next((f for f in futures if f.done() and f.exception() is not None), None)
        if failed is not None:
            raise failed.exception()
        if not block:
            return
        waited += 0.05
        if waited > 10.0 and all(f.done() for f in futures):
            raise RuntimeError("lw bake: the pool processes finished but chunks are missing")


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
    first, last = _frame_range(args, rng)
    if args.workers > 1 and not args.scheduler and len(plan_chunks(first, last, args.chunk)) > 1:
        _start_forkserver()           # while this process reads the head and the animation
    if rng and (first < rng[0] or last > rng[1]):      # handles: USD holds the end poses
        sys.stderr.write(f"lw bake: warning: frames {first}..{last} reach past the animation's "
                         f"{rng[0]:g}..{rng[1]:g}; frames outside it hold its first or last "
                         f"pose\n")
    fps = float(args.fps or (rng[2] if rng else 24.0))
    if not fps > 0:
        raise UsageError(f"--fps: expected > 0, got {fps}")
    from lw_usd.usd import read_head

    head = read_head(stage)   # fail early, in the parent, with the file/prim/attribute message
    check_inputs(stage, args.head, args.anims, tool="lw bake", usage="lw bake HEAD [ANIM ...]")
    composed = _Composed(stage, head)
    del stage
    client = _dask_client(args.scheduler) if args.scheduler else None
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
    reused = 0
    inline = len(chunks) == 1
    if inline:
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
            chunk_files, reused = _bake_chunks(args, spec, chunks, chunk_dir, client, composed,
                                               progress)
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
            "chunks_reused": reused, "seconds": round(dt, 3),
            "frames_per_second": round(n_frames / dt, 2) if dt > 0 else None}


def _bake_chunks(args, spec: BakeSpec, chunks, chunk_dir: Path, client, composed, progress):
    """Bake the chunks of a chunked shot that are missing or stale (run by the executor of
    ``args``); returns their files in frame order and how many were reused."""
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
    make_job = None
    if client is None and todo:       # this process or its pool evaluates: reuse the stage
        def make_job():
            return key, composed.job(spec)
    else:                             # nothing to evaluate here (Dask workers read the
        composed.drop()               # inputs themselves; or every chunk is reused)
    run = _executor(args, len(todo), client, make_job)
    for path in run(bake_chunk, todo):
        name = Path(path).stem.split("_")
        progress.update(int(name[2]) - int(name[1]) + 1)
    chunk_files = [chunk_path(spec, a, b) for a, b in chunks]
    keep = {p.name for p in chunk_files} | {"manifest.usda"}
    for stale in chunk_dir.glob("chunk_*.usdc"):
        if stale.name not in keep:
            stale.unlink()
    remove_stale_temporaries(chunk_dir)     # chunks, manifest, skin of a killed bake
    return chunk_files, reused


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    summary = run_bake(args)
    if args.json:
        print_json(summary)
    elif not args.quiet:
        print(f"wrote {summary['output']} ({summary['frames']} frames, {summary['chunks']} "
              f"chunk(s), {summary['chunks_reused']} reused, {summary['seconds']} s)")
    return 0
