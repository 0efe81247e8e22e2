"""``lw bake``'s executors end to end: pool processes and Dask workers give the bytes of one
process; a pool that cannot start, a pool process that dies, the bake killed or terminated."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from bake_helpers import bake_ok, tree_bytes

from pipeline.cli import main


def test_workers_and_determinism_give_identical_bytes(small_shot_inputs, tmp_path):
    head, anim = small_shot_inputs
    outs = []
    for name, extra in (("w1", ()), ("w2", ("--workers", "2")), ("again", ())):
        folder = tmp_path / name
        folder.mkdir()
        bake_ok(head, anim, folder / "shot.usd", "--chunk", "2", *extra)
        outs.append(tree_bytes(folder))
    assert outs[0] == outs[1] == outs[2]


def test_dask_local_cluster_gives_identical_bytes(small_shot_inputs, tmp_path):
    distributed = pytest.importorskip("distributed")
    head, anim = small_shot_inputs
    (tmp_path / "local").mkdir()
    (tmp_path / "dask").mkdir()
    bake_ok(head, anim, tmp_path / "local" / "shot.usd", "--chunk", "3")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        bake_ok(head, anim, tmp_path / "dask" / "shot.usd", "--chunk", "3", "--scheduler",
              cluster.scheduler_address)
        with distributed.Client(cluster.scheduler_address) as client:   # preloaded on each
            got = client.run(lambda dask_worker: (
                "langwidere-preload" in dask_worker.plugins,
                "lw_usd.usd.shot_io" in __import__("sys").modules))
    assert tree_bytes(tmp_path / "local") == tree_bytes(tmp_path / "dask")
    assert len(got) == 2 and set(got.values()) == {(True, True)}


def test_dask_workers_that_cannot_bake_are_said_at_once(small_shot_inputs, tmp_path, capsys,
                                                         monkeypatch):
    """A worker that cannot import what a chunk needs fails the bake before any chunk, with
    one line naming the scheduler (here a cluster in this process, whose import fails)."""
    distributed = pytest.importorskip("distributed")
    from pipeline import bake, executors

    def broken():
        raise ImportError("No module named 'pxr'")

    monkeypatch.setattr(executors, "_preload", broken)
    head, anim = small_shot_inputs
    out = tmp_path / "shot.usd"
    with distributed.LocalCluster(n_workers=1, processes=False,
                                  dashboard_address=None) as cluster:
        assert main(["bake", str(head), str(anim), "-o", str(out), "--chunk", "3",
                     "--scheduler", cluster.scheduler_address]) == 2
    err = capsys.readouterr().err
    assert "cannot bake: ImportError: No module named 'pxr'" in err
    assert cluster.scheduler_address in err and len(err.strip().splitlines()) == 1
    assert not out.exists() and not bake.chunk_folder(out).exists()


def test_a_dask_cluster_with_no_worker_is_said_and_waited_for(small_shot_inputs, tmp_path,
                                                                capsys):
    """A scheduler whose workers are not up yet: the bake says so at once and waits, then
    bakes when one joins (it used to wait in silence)."""
    distributed = pytest.importorskip("distributed")
    import threading

    head, anim = small_shot_inputs
    (tmp_path / "local").mkdir()
    (tmp_path / "dask").mkdir()
    bake_ok(head, anim, tmp_path / "local" / "shot.usd", "--chunk", "3")
    capsys.readouterr()
    with distributed.LocalCluster(n_workers=0, processes=False,
                                  dashboard_address=None) as cluster:
        later = threading.Timer(1.5, lambda: cluster.scale(1))
        later.start()
        try:
            assert main(["bake", str(head), str(anim), "-o", str(tmp_path / "dask" / "shot.usd"),
                         "--chunk", "3", "--quiet", "--scheduler",
                         cluster.scheduler_address]) == 0
        finally:
            later.cancel()
    err = capsys.readouterr().err
    assert f"the Dask cluster at {cluster.scheduler_address} has no worker" in err
    assert err.count("has no worker") == 1
    assert tree_bytes(tmp_path / "local") == tree_bytes(tmp_path / "dask")


def test_losing_the_dask_scheduler_ends_in_one_line(small_shot_inputs, tmp_path, capsys):
    """The scheduler gone mid-bake: one line and exit 2, not Dask's tracebacks."""
    distributed = pytest.importorskip("distributed")
    import threading

    head, anim = small_shot_inputs
    out = tmp_path / "shot.usd"
    cluster = distributed.LocalCluster(n_workers=0, processes=False, dashboard_address=None)
    address = cluster.scheduler_address
    gone = threading.Timer(1.0, cluster.close)
    gone.start()
    try:
        assert main(["bake", str(head), str(anim), "-o", str(out), "--chunk", "3", "--quiet",
                     "--scheduler", address]) == 2
    finally:
        gone.cancel()
        cluster.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == (f"lw bake: error: --scheduler: lost the connection to the Dask "
                       f"scheduler at {address}; the chunks written so far are kept, and "
                       f"running the bake again finishes it")
    assert not any("Traceback" in line for line in err)


def test_workers_auto_starts_the_processes_the_frames_left_pay_for(small_shot_inputs, tmp_path,
                                                                   monkeypatch):
    """``--workers auto`` bakes a short shot in this process alone (a pool would start after it
    had nearly finished); with more output left per process it starts a pool, whose bytes are
    one process's; the summary says how many processes baked."""
    from pipeline import bake

    head, anim = small_shot_inputs
    monkeypatch.setattr(bake, "_workers", lambda text: bake.AutoWorkers(2))  # a 2-CPU machine
    ran = {}
    for name in ("short", "long"):
        if name == "long":
            monkeypatch.setattr(bake, "AUTO_BYTES_PER_PROCESS", 1)
        out = tmp_path / name / "shot.usd"
        out.parent.mkdir()
        args = bake._parser().parse_args([str(head), str(anim), "-o", str(out), "--chunk", "2",
                                          "--workers", "auto", "--quiet"])
        ran[name] = bake.run_bake(args)["workers"]
    assert ran == {"short": 1, "long": 2}
    assert tree_bytes(tmp_path / "short") == tree_bytes(tmp_path / "long")


def test_workers_share_the_parents_evaluator_and_resume_alike(small_shot_inputs, tmp_path):
    """The pool and this process claim chunks from one counter: a bake stopped with some
    chunks done by either resumes to the same bytes."""
    head, anim = small_shot_inputs
    (tmp_path / "ref").mkdir()
    (tmp_path / "run").mkdir()
    bake_ok(head, anim, tmp_path / "ref" / "shot.usd", "--chunk", "1")
    bake_ok(head, anim, tmp_path / "run" / "shot.usd", "--chunk", "1", "--workers", "2")
    chunks = sorted((tmp_path / "run" / "shot.chunks").glob("chunk_*.usdc"))
    for p in (chunks[0], chunks[-1], chunks[3]):   # whichever process made them
        p.unlink()
    bake_ok(head, anim, tmp_path / "run" / "shot.usd", "--chunk", "1", "--workers", "3")
    assert tree_bytes(tmp_path / "ref") == tree_bytes(tmp_path / "run")


def test_a_failing_parent_job_does_not_hang_the_pool(small_shot_inputs, tmp_path, monkeypatch):
    """If this process cannot build the job it hands the pool, the workers are released (they
    build their own) and the error reaches the caller."""
    from pipeline import bake

    head, anim = small_shot_inputs

    def broken(*args, **kwargs):
        raise RuntimeError("no job here")

    monkeypatch.setattr(bake, "_job", broken)
    args = bake._parser().parse_args([str(head), str(anim), "-o", str(tmp_path / "s.usd"),
                                      "--chunk", "2", "--workers", "2", "--quiet"])
    with pytest.raises(RuntimeError, match="no job here"):
        bake.run_bake(args)


def test_pool_processes_stop_when_the_bake_is_killed(tmp_path):
    """kill -9 of ``lw bake --workers 2``: its pool process bakes no further chunks and exits
    (a process pool's worker would otherwise go on claiming chunks, then wait forever)."""
    import signal
    import subprocess
    import sys
    import time

    from usd_fixtures import make_small_head, make_small_performance

    from lw_usd.usd import write_animation, write_head

    head, anim = tmp_path / "head.usda", tmp_path / "anim.usda"
    write_head(make_small_head(samples_per_patch=6), head)
    write_animation(make_small_performance(3000), anim)
    chunks = tmp_path / "shot.chunks"
    p = subprocess.Popen([sys.executable, "-m", "pipeline", "bake", str(head), str(anim), "-o",
                          str(tmp_path / "shot.usd"), "--chunk", "5", "--workers", "2",
                          "--quiet"], stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while len(list(chunks.glob("chunk_*.usdc"))) < 6:        # both processes at work
            assert p.poll() is None and time.monotonic() < deadline, "bake ended too early"
            time.sleep(0.05)
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait()
    time.sleep(2.5)                           # the pool's watch notices within ~1 s
    settled = len(list(chunks.glob("chunk_*.usdc")))
    time.sleep(2.0)
    assert len(list(chunks.glob("chunk_*.usdc"))) == settled < 600


def test_sigterm_stops_a_bake_cleanly_and_the_rerun_finishes_it(tmp_path):
    """SIGTERM (a farm preempting the job) of ``lw bake --workers 2``: it says 'terminated',
    exits 143, leaves no temporary file, lock or shot, keeps the chunks written, and the
    rerun reuses them."""
    import json
    import signal
    import subprocess
    import time

    cmd, chunks = _long_bake(tmp_path, workers=2)
    p = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while len(list(chunks.glob("chunk_*.usdc"))) < 6:        # both processes at work
            assert p.poll() is None and time.monotonic() < deadline, "bake ended too early"
            time.sleep(0.05)
        p.send_signal(signal.SIGTERM)
        err = p.communicate(timeout=60)[1]
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 143 and err.strip().splitlines()[-1] == "lw bake: terminated"
    left = sorted(x.name for x in tmp_path.rglob("*") if ".tmp" in x.name or "lock" in x.name)
    assert left == [] and not (tmp_path / "shot.usd").exists()
    written = len(list(chunks.glob("chunk_*.usdc")))
    assert 6 <= written < 600
    done = subprocess.run([*cmd[:-1], "--json"], capture_output=True, text=True, check=True)
    summary = json.loads(done.stdout)
    assert summary["chunks"] == 600 and summary["chunks_reused"] == written


@pytest.mark.skipif(not hasattr(os, "killpg"), reason="process groups are POSIX")
def test_sigterm_of_the_process_group_stops_the_bake_cleanly(tmp_path):
    """A farm stops a job by signalling its whole process group: the pool processes get
    SIGTERM too. The bake says 'terminated', exits 143 and leaves no temporary file."""
    import signal
    import subprocess
    import time

    cmd, chunks = _long_bake(tmp_path, workers=3)
    p = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while len(list(chunks.glob("chunk_*.usdc"))) < 9:        # all three at work
            assert p.poll() is None and time.monotonic() < deadline, "bake ended too early"
            time.sleep(0.05)
        os.killpg(p.pid, signal.SIGTERM)
        err = p.communicate(timeout=60)[1]
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 143, err
    assert err.strip().splitlines()[-1] == "lw bake: terminated"
    left = sorted(x.name for x in tmp_path.rglob("*") if ".tmp" in x.name or "lock" in x.name)
    assert left == [] and not (tmp_path / "shot.usd").exists()


@pytest.mark.skipif(not hasattr(os, "killpg"), reason="POSIX signals")
def test_a_pool_process_terminated_mid_chunk_removes_its_temporary_file(tmp_path):
    """SIGTERM while a pool process writes a chunk: the write unwinds (its temporary file is
    removed) and the process then dies of the signal, as a pool process killed outright
    does. Before, it died at once and left the temporary file for the rerun to sweep."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent(f"""
        import multiprocessing as mp, os, signal, time
        from pipeline import executors
        from lw_usd.procs import atomic_path

        def write(i):
            with atomic_path({str(tmp_path / "chunk.usdc")!r}) as tmp:
                tmp.write_bytes(b"half a chunk")
                os.kill(os.getpid(), signal.SIGTERM)    # the farm stops the job here
                time.sleep(5)
                tmp.write_bytes(b"a whole chunk")

        shared = (mp.Value("l", 0), mp.Value("b", 0), mp.Queue(), os.getpid())
        executors._pool_init(None, *shared)
        executors._pool_loop(write, [(0,)])
        """)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == -15, run.stderr          # died of SIGTERM
    assert run.stderr == "" and sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_pool_that_cannot_start_leaves_the_chunks_to_this_process(small_shot_inputs, tmp_path,
                                                                    monkeypatch, capsys):
    """The pool processes are started by a thread; when they cannot be (process limits), the
    bake's own process bakes every chunk, says so once, and the shot is the same."""
    from concurrent.futures import ProcessPoolExecutor

    head, anim = small_shot_inputs
    for name in ("one", "two"):
        (tmp_path / name).mkdir()
    bake_ok(head, anim, tmp_path / "one" / "shot.usd", "--chunk", "3")

    def refuse(self, *a, **k):
        raise OSError("Resource temporarily unavailable")

    monkeypatch.setattr(ProcessPoolExecutor, "submit", refuse)
    bake_ok(head, anim, tmp_path / "two" / "shot.usd", "--chunk", "3", "--workers", "2")
    err = capsys.readouterr().err
    assert err.count("could not start the pool processes (Resource temporarily unavailable)") == 1
    assert tree_bytes(tmp_path / "one") == tree_bytes(tmp_path / "two")


def test_the_fork_servers_preload_starts_no_pxr_threads():
    """The fork server imports executors._PRELOAD, then forks the pool processes: none of it may
    register our schema plugin (which starts pxr's worker threads, lost in a fork); numpy's
    BLAS thread is the only other thread."""
    import subprocess
    import sys

    from pipeline import executors

    if not os.path.isdir("/proc/self/task"):
        pytest.skip("needs /proc")
    code = ("import os, sys, importlib\n"
            f"for m in {executors._PRELOAD!r}: importlib.import_module(m)\n"
            "print(len(os.listdir('/proc/self/task')), 'lw_usd.usd' in sys.modules)")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="2")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True, env=env).stdout.split()
    assert int(out[0]) <= 2 and out[1] == "False"


def test_a_pool_process_that_dies_leaves_its_chunks_to_the_bake(small_shot_inputs, tmp_path,
                                                               package_env):
    """A pool process killed (the OOM killer, kill -9) breaks the pool: the bake's own
    process bakes every chunk not written yet, with one warning, and exits 0 with the bytes of
    a one-worker bake. Here the pool processes die before reading the job the bake hands
    them, which also hung the process at exit (the queue's feeder thread writing the job into
    a pipe nobody read). In a subprocess: its pool processes are forks of it (monkeypatched)."""
    import subprocess
    import sys

    head, anim = small_shot_inputs
    bake_ok(head, anim, tmp_path / "ref.usd", "--chunk", "2")
    code = ("import os, sys\n"
            "from pipeline import executors\n"
            "from pipeline.cli import main\n"
            "executors._start_method = lambda: 'fork'\n"
            "executors._preload = lambda: os._exit(1)   # every pool process dies at start\n"
            "sys.exit(main(sys.argv[1:]))\n")
    run = subprocess.run([sys.executable, "-c", code, "bake", str(head), str(anim), "-o",
                          str(tmp_path / "shot.usd"), "--chunk", "2", "--workers", "3",
                          "--quiet"], capture_output=True, text=True, timeout=120,
                         cwd=tmp_path, env=package_env)
    assert run.returncode == 0, run.stderr
    assert len(run.stderr.strip().splitlines()) == 1, run.stderr
    (line,) = run.stderr.strip().splitlines()
    assert line.startswith("lw bake: warning: a pool process ended abruptly")
    ref = {p.name: p.read_bytes() for p in (tmp_path / "ref.chunks").iterdir()}
    assert {p.name: p.read_bytes() for p in (tmp_path / "shot.chunks").iterdir()} == ref


def test_spawned_pool_processes_bake_the_same_bytes(small_shot_inputs, tmp_path, monkeypatch):
    """Where pool processes are spawned, not forked (macOS, Windows), they import everything
    themselves and get the job pickled: the same bytes as a one-worker bake."""
    from pipeline import executors

    head, anim = small_shot_inputs
    bake_ok(head, anim, tmp_path / "ref.usd", "--chunk", "1")
    monkeypatch.setattr(executors, "_start_method", lambda: "spawn")
    bake_ok(head, anim, tmp_path / "sp.usd", "--chunk", "1", "--workers", "3")
    ref = {p.name: p.read_bytes() for p in (tmp_path / "ref.chunks").iterdir()}
    assert {p.name: p.read_bytes() for p in (tmp_path / "sp.chunks").iterdir()} == ref
    assert len(ref) == 8


def _long_bake(tmp_path, workers: int):
    """``lw bake`` of 3,000 frames of the small head in 600 chunks with ``workers`` processes,
    as a subprocess command line, and its chunk folder (for tests that stop it midway)."""
    import sys

    from usd_fixtures import make_small_head, make_small_performance

    from lw_usd.usd import write_animation, write_head

    head, anim = tmp_path / "head.usda", tmp_path / "anim.usda"
    write_head(make_small_head(samples_per_patch=6), head)
    write_animation(make_small_performance(3000), anim)
    cmd = [sys.executable, "-m", "pipeline", "bake", str(head), str(anim), "-o",
           str(tmp_path / "shot.usd"), "--chunk", "5", "--workers", str(workers), "--quiet"]
    return cmd, tmp_path / "shot.chunks"


def test_the_job_reaches_the_pool_through_a_file_removed_with_the_pool(tmp_path):
    """The parent's job is written once to a temporary file, each pool process gets its name
    and reads it; the file goes when the pool does, and a killed bake's with the next post.
    Where the folder cannot be written the pickle goes through the queue; a file that cannot
    be read leaves the pool process to build its own job (None)."""
    import multiprocessing as mp

    from lw_usd.procs import stale_temporaries
    from pipeline import executors

    ctx = mp.get_context()
    job = b"a pickled job" * 1000
    killed = tmp_path / ".lw-bake-job.999999999-00.tmp.pickle"   # a pid nobody has
    killed.write_bytes(b"left by a killed bake")
    post = executors._JobPost(ctx, tmp_path)
    post.post(job, 2)
    assert not killed.exists()
    names = [post.queue.get(timeout=10) for _ in range(2)]
    assert names[0] == names[1] and isinstance(names[0], str)
    assert Path(names[0]).parent == tmp_path
    assert Path(names[0]).name.startswith(".lw-bake-job.")
    assert executors._read_job(names[0]) == job
    if os.name == "posix":                                # this user's alone
        assert Path(names[0]).stat().st_mode & 0o077 == 0
    assert stale_temporaries(tmp_path) == []             # a live writer's file is not stale
    post.close()
    assert list(tmp_path.iterdir()) == []
    assert executors._read_job(names[0]) is None          # gone: the pool process builds its own

    post = executors._JobPost(ctx, tmp_path / "missing")  # cannot be written: the queue
    post.post(job, 1)
    assert executors._read_job(post.queue.get(timeout=10)) == job
    post.close()
    post = executors._JobPost(ctx, tmp_path)             # no job: each builds its own
    post.post(None, 1)
    assert executors._read_job(post.queue.get(timeout=10)) is None
    post.close()
    assert list(tmp_path.iterdir()) == []
