"""The bake's evaluator cache folder: reused across processes, never stale, never in the way."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from bake_helpers import bake_ok

from pipeline import bake
from pipeline.common import cache_dir


def _fresh() -> None:
    """As a new process: nothing cached in this one."""
    bake._EVALUATORS.clear()
    bake._JOB_CACHE.clear()


def _files(folder: Path) -> list[Path]:
    return sorted((folder / "evaluators").glob("*.pickle"))


def test_cache_folder_from_the_environment(monkeypatch, tmp_path):
    for off in ("off", "0", "", "None"):
        monkeypatch.setenv("LW_CACHE_DIR", off)
        assert cache_dir() is None
    monkeypatch.setenv("LW_CACHE_DIR", str(tmp_path / "c"))
    assert cache_dir() == tmp_path / "c"
    monkeypatch.delenv("LW_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "langwidere"
    monkeypatch.delenv("XDG_CACHE_HOME")

    def no_home():
        raise RuntimeError("Could not determine home directory.")

    monkeypatch.setattr(Path, "home", staticmethod(no_home))
    assert cache_dir() is None                   # no home folder: no cache, no error


def test_a_cached_evaluator_bakes_the_same_bytes(small_shot_inputs, tmp_path, monkeypatch):
    """A second process (here: the per-process cache emptied) loads the evaluator instead of
    building it, and the shot is byte-identical to one baked with no cache."""
    import lw_usd.face.evaluate as evaluate

    head, anim = small_shot_inputs
    _fresh()
    bake_ok(head, anim, tmp_path / "plain.usd")                    # cache off (conftest)
    folder = tmp_path / "cache"
    monkeypatch.setenv("LW_CACHE_DIR", str(folder))
    _fresh()
    bake_ok(head, anim, tmp_path / "first.usd")
    assert len(_files(folder)) == 1
    _fresh()

    def no_build(*a, **k):
        raise AssertionError("built an evaluator the cache holds")

    monkeypatch.setattr(evaluate, "make_head_evaluator", no_build)
    bake_ok(head, anim, tmp_path / "second.usd")
    data = [(tmp_path / f"{n}.usd").read_bytes() for n in ("plain", "first", "second")]
    assert data[0] == data[1] == data[2]
    # another density is another evaluator
    monkeypatch.undo()
    monkeypatch.setenv("LW_CACHE_DIR", str(folder))
    _fresh()
    bake_ok(head, anim, tmp_path / "dense.usd", "--samples", "4")
    assert len(_files(folder)) == 2


def test_a_damaged_cache_file_is_rebuilt_and_an_unusable_folder_ignored(small_shot_inputs,
                                                                         tmp_path, monkeypatch):
    head, anim = small_shot_inputs
    folder = tmp_path / "cache"
    monkeypatch.setenv("LW_CACHE_DIR", str(folder))
    _fresh()
    bake_ok(head, anim, tmp_path / "a.usd")
    (path,) = _files(folder)
    path.write_bytes(path.read_bytes()[:1000])                   # truncated
    _fresh()
    bake_ok(head, anim, tmp_path / "b.usd")
    assert (tmp_path / "a.usd").read_bytes() == (tmp_path / "b.usd").read_bytes()
    assert path.stat().st_size > 1000                            # rewritten whole
    assert not [p for p in (folder / "evaluators").iterdir() if ".tmp" in p.name]
    blocked = tmp_path / "not_a_folder"
    blocked.write_text("")
    monkeypatch.setenv("LW_CACHE_DIR", str(blocked))
    _fresh()
    bake_ok(head, anim, tmp_path / "c.usd")
    assert (tmp_path / "a.usd").read_bytes() == (tmp_path / "c.usd").read_bytes()


def test_the_cache_keeps_the_most_recently_used(small_shot_inputs, tmp_path, monkeypatch):
    head, anim = small_shot_inputs
    folder = tmp_path / "cache"
    monkeypatch.setenv("LW_CACHE_DIR", str(folder))
    monkeypatch.setattr(bake, "_MAX_CACHED_FILES", 2)
    _fresh()
    bake_ok(head, anim, tmp_path / "a.usd")
    (kept,) = _files(folder)
    os.utime(kept, (1, 1))                                       # long unused
    for s in ("4", "5"):
        _fresh()
        bake_ok(head, anim, tmp_path / f"s{s}.usd", "--samples", s)
    names = _files(folder)
    assert len(names) == 2 and kept not in names
    # the temporary file of a writer killed mid-write goes, a live writer's stays
    import subprocess
    import sys

    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    old = folder / "evaluators" / f".a.{gone}-0a1b2c.tmp.pickle"
    live = folder / "evaluators" / f".b.{os.getpid()}-0a1b2c.tmp.pickle"
    old.write_bytes(b"x")
    live.write_bytes(b"x")
    _fresh()
    bake_ok(head, anim, tmp_path / "s6.usd", "--samples", "6")
    assert not old.exists() and live.exists()


@pytest.mark.parametrize("change", ["code", "head"])
def test_a_changed_rig_or_head_is_another_file(small_shot_inputs, monkeypatch, change):
    """The file name covers the head's content and the source of the code that builds
    evaluators: a fixed rig never loads an evaluator built by the old one."""
    import pickle

    from lw_usd.usd import read_head
    from lw_usd.usd.stage_io import open_stage

    head_path, _ = small_shot_inputs
    monkeypatch.setenv("LW_CACHE_DIR", "/nonexistent/cache")
    head = read_head(open_stage(str(head_path)))
    key = (pickle.dumps(head), "mesh", None)
    before = bake._evaluator_file(key)
    if change == "code":
        monkeypatch.setattr(bake, "_CODE", ["0" * 16])
        after = bake._evaluator_file(key)
    else:
        after = bake._evaluator_file((pickle.dumps(head) + b"x", "mesh", None))
    assert before.parent == after.parent and before != after


def test_a_read_only_cache_folder_is_read(small_shot_inputs, tmp_path, monkeypatch):
    """A cache folder the user cannot write (a studio's shared, prepared one) still serves its
    evaluators."""
    import lw_usd.face.evaluate as evaluate

    head, anim = small_shot_inputs
    folder = tmp_path / "cache"
    monkeypatch.setenv("LW_CACHE_DIR", str(folder))
    _fresh()
    bake_ok(head, anim, tmp_path / "a.usd")

    def refuse(*a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(os, "utime", refuse)
    monkeypatch.setattr(evaluate, "make_head_evaluator",
                        lambda *a, **k: pytest.fail("built an evaluator the cache holds"))
    _fresh()
    bake_ok(head, anim, tmp_path / "b.usd")
    assert (tmp_path / "a.usd").read_bytes() == (tmp_path / "b.usd").read_bytes()


def test_a_bake_from_the_cache_imports_no_scipy(small_shot_inputs, tmp_path, package_env):
    """A process that loads its evaluator never imports scipy (~0.13 s of a cold bake; where
    the compiled kernels are built, else the numpy path's products are scipy's), and bakes the
    bytes of the process that built it, alone or with a pool."""
    import subprocess
    import sys

    from lw_usd.hbspline import hierarchy

    head, anim = small_shot_inputs
    env = dict(package_env, LW_CACHE_DIR=str(tmp_path / "cache"))
    code = ("import sys; from pipeline.cli import main\n"
            "assert main(sys.argv[1:]) == 0\n"
            "sys.exit(3 if 'scipy.sparse' in sys.modules else 0)\n")

    def run(out, *extra):
        return subprocess.run([sys.executable, "-c", code, "bake", str(head), str(anim), "-o",
                               str(tmp_path / out), "--quiet", "--chunk", "3", *extra],
                              env=env, capture_output=True, text=True, cwd=tmp_path)

    assert run("built.usd").returncode == 3               # built: scipy made its operators
    assert _files(tmp_path / "cache")
    for out, extra in (("loaded.usd", ()), ("pool.usd", ("--workers", "2"))):
        r = run(out, *extra)
        assert r.returncode == (0 if hierarchy._kernels is not None else 3), (out, r.stderr)
        built = bake.chunk_folder(tmp_path / "built.usd")
        for f in sorted(built.iterdir()):
            assert (bake.chunk_folder(tmp_path / out) / f.name).read_bytes() == f.read_bytes()
