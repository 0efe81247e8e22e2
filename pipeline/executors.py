"""Where the chunks of ``lw bake`` run: this process, a pool of local processes
(``--workers``) or a Dask cluster (``--scheduler``). Every executor runs the same
``bake_chunk`` on the same chunks, so the bytes are the same whatever runs them.

``--workers N``: this process and N - 1 pool processes (forked from a fork server that
imported what they bake with, or spawned where forking is unsafe) claim chunks from a shared
counter; the pool processes get this process's job pickled, report each chunk through a
queue, stop claiming when this process is gone, and a pool process that dies leaves its
chunks to this process.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from contextlib import contextmanager

__all__ = ["dask_client", "executor", "start_forkserver"]


def dask_client(address: str, *, verbose: bool = False):
    """A connected Dask client, or a clear UsageError (checked before any work starts);
    ``verbose`` keeps the client's own log records (:func:`pipeline._dask.quiet_client_logs`)."""
    from lw_usd.errors import UsageError

    try:
        from dask.distributed import Client
    except ImportError:
        raise UsageError("--scheduler needs Dask: pip install 'langwidere[dask]'") from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise UsageError(f"--scheduler: cannot reach {address!r}: {exc}") from None
    from pipeline._dask import Preload, quiet_client_logs

    if not verbose:
        quiet_client_logs()
    try:
        client.register_plugin(Preload())      # the workers import what a chunk needs, now
    except Exception as exc:  # noqa: BLE001 - a worker's own error, re-raised by Dask
        client.close()
        raise UsageError(f"--scheduler: a worker of {address!r} cannot bake: "
                         f"{type(exc).__name__}: {exc} (install langwidere in the workers' "
                         f"environment)") from None
    return client


def executor(workers: int, n_jobs: int, client=None, make_job=None):
    """A function ``run(fn, jobs) -> iterator of results in completion order``.

    ``make_job() -> (key, job)``, for local runs: computes this process's job (and, with
    ``--workers``, the job handed to every pool process, which then rebuilds nothing); with a
    pool it is called after the pool processes were started, so their start-up (imports)
    overlaps this process reading the animation and building the evaluator (the job reaches
    them as :class:`_JobPost` says).
    """
    if client is not None:
        from dask.distributed import as_completed

        def run(fn, jobs):
            futures = [client.submit(fn, *j, pure=False) for j in jobs]
            done = as_completed(futures)
            idle = _NoWorkers(client)
            while not done.is_empty():
                if not done.has_ready():
                    idle.check()          # a cluster with no worker would wait in silence
                    time.sleep(_POLL)
                    continue
                for fut in done.next_batch(block=False):
                    yield _dask_result(fut, idle.address)
        return run
    if workers > 1 and n_jobs > 1:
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
            n_pool = min(workers - 1, len(jobs) - 1)
            # next chunk, stop flag, reports, and this process (a pool process stops claiming
            # when it is gone, e.g. killed: no orphan goes on baking)
            shared = (ctx.Value("l", 0), ctx.Value("b", 0), ctx.Queue(), os.getpid())
            with _job_inbox(ctx, make_job is not None) as inbox, \
                    ProcessPoolExecutor(max_workers=n_pool, mp_context=ctx,
                                        initializer=_pool_init,
                                        initargs=(inbox and inbox.queue, *shared)) as pool:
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
                            inbox.post(job, n_pool)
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


_POLL = 0.05            # s between looks at a Dask cluster's finished chunks
NO_WORKER_NOTICE = 30.0  # s between the notices that a Dask cluster has no worker
_ASK_EVERY = 2.0        # s between asking the scheduler whether it has a worker


def _dask_result(fut, address: str):
    """A finished chunk's result; what the cluster did to it, as one line (UsageError, as for
    a scheduler that cannot be reached) instead of Dask's traceback. A chunk's own error (an
    OutputError on a worker, say) is raised as it is."""
    from distributed import KilledWorker
    from distributed.client import FutureCancelledError
    from distributed.comm.core import CommClosedError

    from lw_usd.errors import UsageError

    rerun = "the chunks written so far are kept, and running the bake again finishes it"
    try:
        return fut.result()
    except FutureCancelledError as exc:
        reason = getattr(exc, "reason", None) or "cancelled"
        what = ("lost the connection to the Dask scheduler at " + address
                if "connection-lost" in reason else
                f"the Dask cluster at {address} cancelled a chunk ({reason})")
        raise UsageError(f"--scheduler: {what}; {rerun}") from None
    except KilledWorker:
        raise UsageError(f"--scheduler: a chunk ended every Dask worker of {address} that ran "
                         f"it (killed, or out of memory?); {rerun}") from None
    except CommClosedError as exc:
        raise UsageError(f"--scheduler: lost the Dask cluster at {address} ({exc}); "
                         f"{rerun}") from None


class _NoWorkers:
    """Says on stderr, at once and then every :data:`NO_WORKER_NOTICE` seconds, that the Dask
    cluster has no worker to run the chunks (its workers not up yet, or all gone): the bake
    waits for one, as a cluster that scales up needs, but not in silence."""

    def __init__(self, client):
        self.client = client
        self.address = getattr(getattr(client, "scheduler", None), "address", None) or "?"
        self.since = None       # when the cluster was first seen without a worker
        self.told = None        # when that was last said
        self.asked = None       # when the scheduler was last asked

    def check(self) -> None:
        now = time.monotonic()
        if self.asked is not None and now - self.asked < _ASK_EVERY:
            return
        self.asked = now
        try:    # one worker's information is enough (a big cluster's all would be a lot)
            try:
                info = self.client.scheduler_info(n_workers=1)
            except TypeError:                 # distributed before n_workers (2025)
                info = self.client.scheduler_info()
            n = len(info.get("workers", {}))
        except Exception:  # noqa: BLE001 - a client losing its scheduler raises on result()
            return
        if n:
            self.since = self.told = None
            return
        if self.since is None:
            self.since = now
        if self.told is None or now - self.told >= NO_WORKER_NOTICE:
            waited = now - self.since
            more = f" (none for {waited:.0f} s)" if waited >= 1.0 else ""
            sys.stderr.write(f"lw bake: the Dask cluster at {self.address} has no worker"
                             f"{more}; waiting for one (Ctrl-C stops the bake)\n")
            sys.stderr.flush()
            self.told = now


JOB_FILE = "lw-bake-job.pickle"   # the temporary files of the pool's jobs are named for it


class _JobPost:
    """How this process's job reaches the pool processes: pickled once and written to a
    temporary file in ``folder`` (default: the system's temporary folder, local where the
    shot may be on a network share), whose name each pool process gets through the queue and
    reads; where the folder cannot be written, the pickle goes through the queue itself. The
    default head's job is 25 MB: through the queue's pipe it reached the pool process
    0.1-0.13 s after it was sent (this process baking meanwhile), which is that much of its
    share of the chunks left to this process. A pool process that cannot read the file builds
    its own job. The file goes with the pool; a killed bake's (its writer's pid is gone) is
    removed by the next bake that posts a job."""

    def __init__(self, ctx, folder=None) -> None:
        import tempfile

        self.queue = ctx.Queue()
        self.folder = tempfile.gettempdir() if folder is None else folder
        self.path = None

    def post(self, job: bytes | None, n: int) -> None:
        """Hand ``job`` (None: each builds its own) to ``n`` pool processes."""
        message = job
        if job is not None:
            from pathlib import Path

            from lw_usd.procs import remove_stale_temporaries, temporary_path

            remove_stale_temporaries(self.folder, Path(JOB_FILE).stem)   # of killed bakes
            try:                      # readable by this user alone (a shared /tmp)
                path = temporary_path(Path(self.folder) / JOB_FILE)
                fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL
                             | getattr(os, "O_BINARY", 0), 0o600)
                self.path = path
                with os.fdopen(fd, "wb") as fh:
                    fh.write(job)
                message = os.fspath(path)
            except OSError:
                message = job
        for _ in range(n):
            self.queue.put(message)

    def close(self) -> None:
        """Once the pool is gone. A job no process read (one that did not start, or died
        before reading it) must not hold up this process's exit: a queue's feeder thread is
        joined at exit, and it would wait forever to write the job into a pipe nobody reads
        (``lw bake`` printed its error, then hung)."""
        self.queue.cancel_join_thread()
        self.queue.close()
        if self.path is not None:
            try:
                self.path.unlink(missing_ok=True)
            except OSError:           # removed by a later bake (a stale temporary)
                pass


def _read_job(message):
    """The job a pool process got (:class:`_JobPost`): the pickle itself, or the name of the
    file holding it; None if there is none or the file cannot be read."""
    if isinstance(message, str):
        try:
            with open(message, "rb") as fh:
                return fh.read()
        except OSError:
            return None
    return message


@contextmanager
def _job_inbox(ctx, wanted: bool):
    """The :class:`_JobPost` that hands this process's job to the pool processes (None if
    not ``wanted``), closed once the pool is gone."""
    inbox = _JobPost(ctx) if wanted else None
    try:
        yield inbox
    finally:
        if inbox is not None:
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


class _PoolTerminated(BaseException):
    """SIGTERM in a pool process that is writing a chunk (see :func:`_on_sigterm`)."""


def _on_sigterm(signum, frame) -> None:
    """A pool process's SIGTERM (a farm stopping the bake's whole process group): while it
    writes a chunk, unwind it, so the chunk's temporary file goes (the writers remove theirs
    on the way out), then die of the signal as the default would (:func:`_pool_loop`); idle,
    die at once."""
    if _POOL.get("busy"):
        raise _PoolTerminated
    _die_of(signum)


def _die_of(signum: int) -> None:
    import signal

    signal.signal(signum, signal.SIG_DFL)
    os.kill(os.getpid(), signum)
    os._exit(128 + signum)          # should the signal not have ended it yet


def _pool_init(inbox, *shared) -> None:
    """Pool initializer: keep the shared counter, stop flag and results queue, then wait for
    the parent's job (see :func:`executor`)."""
    import signal

    _POOL["shared"] = shared
    if hasattr(signal, "SIGTERM") and sys.platform != "win32":
        signal.signal(signal.SIGTERM, _on_sigterm)
    _watch_owner(shared[3])
    _preload()                 # while the parent builds the job (else unpickling it imports)
    job = _read_job(inbox.get()) if inbox is not None else None
    if job is not None:
        import pickle

        from pipeline.bake import _install_job

        _install_job(*pickle.loads(job))


# what the fork server imports for the pool processes: numpy, the evaluator, the bake (and
# this module through it)
# ~0.2 s; no scipy: the job comes pickled by lw_usd.hbspline.csr), and pxr's modules the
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


def start_forkserver() -> None:
    """Start the process that pool processes are forked from, now, importing :data:`_PRELOAD`
    while this process composes and reads the inputs (the pool processes themselves are
    started by a thread, see :func:`executor`), so a pool process starts with most of its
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
    import signal

    shared = _POOL["shared"]
    n = 0
    try:
        while (i := _claim(shared, len(jobs))) is not None:
            _POOL["busy"] = True
            path = fn(*jobs[i])
            _POOL["busy"] = False
            shared[2].put((i, path))
            n += 1
    except _PoolTerminated:
        _die_of(signal.SIGTERM)
    finally:
        _POOL["busy"] = False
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
