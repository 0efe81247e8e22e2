"""A bake writes the same bytes on any machine, from the same head and take: its evaluator,
built in the bake's own process, and every frame avoid what numpy and OpenBLAS pick by CPU
(``lw_usd.hbspline.portable``). Each bake here runs in a process of its own that builds its
evaluator (no cache), one with the machine's code paths and one with OpenBLAS's oldest x86
kernels and numpy's baseline SIMD only, as an older or newer CPU of a farm would run them."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from bake_helpers import tree_bytes

build = pytest.importorskip("lw_usd.face.build")


def _numpy_dispatch() -> list[str]:
    """numpy's CPU-dispatched code paths (disabling them leaves its baseline)."""
    for mod in ("numpy._core._multiarray_umath", "numpy.core._multiarray_umath"):
        try:
            m = __import__(mod, fromlist=["__cpu_dispatch__"])
        except ImportError:
            continue
        return list(getattr(m, "__cpu_dispatch__", []))
    return []


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    import numpy as np

    from lw_usd.anim import make_performance, make_resolver
    from lw_usd.anim.performance import make_performance_data
    from lw_usd.face.facs import au_table, emotion_table
    from lw_usd.usd import write_animation, write_head

    d = tmp_path_factory.mktemp("portable")
    write_head(build.build_head("default", samples_per_patch=4), d / "head.usda")
    perf = make_performance(1.0, fps=24, blink=True, say="hello there", audio="none",
                            emotions=[("happiness", 0.7), ("surprise", 0.5)], seed=5,
                            resolver=make_resolver(au_table(), emotion_table=emotion_table()))
    t = np.linspace(0.0, 1.0, len(perf.frames))          # and the head turns: every bone
    neck = np.stack([6 * np.sin(6 * t), -12 * np.sin(4 * t), 4 * np.cos(5 * t)], -1)
    perf = make_performance_data(perf.fps, perf.frames, perf.muscles, perf.jaw, neck, perf.gaze)
    assert perf.jaw.max() > 5.0
    write_animation(perf, d / "anim.usda")
    return d


def _bake(d, name: str, *extra: str, **env) -> dict:
    out = d / name / "shot.usd"
    out.parent.mkdir()
    run = subprocess.run(
        [sys.executable, "-m", "pipeline", "bake", str(d / "head.usda"), str(d / "anim.usda"),
         "-o", str(out), "--chunk", "10", "--quiet", *extra],
        capture_output=True, text=True, timeout=300,
        env={**os.environ, "LW_CACHE_DIR": "off", **env})
    assert run.returncode == 0, run.stderr
    return tree_bytes(out.parent)


@pytest.mark.parametrize("extra", [(), ("--samples", "3")], ids=["mesh", "other-density"])
def test_a_bake_writes_the_same_bytes_whatever_the_cpus_code_paths(inputs, extra):
    """Also at another density than the head's, whose shot authors its own topology and
    neutral points (they came from the tessellation's dense products, BLAS's)."""
    tag = "-".join(extra) or "mesh"
    here = _bake(inputs, f"here{tag}", *extra)
    other = _bake(inputs, f"other{tag}", *extra, OPENBLAS_CORETYPE="Prescott",
                  NPY_DISABLE_CPU_FEATURES=" ".join(_numpy_dispatch()))
    assert sum("chunk_" in name for name in here) == 3     # 25 frames in chunks of 10
    assert here == other


def test_the_portable_products_and_angles_agree_with_numpys():
    import numpy as np

    from lw_usd.hbspline.portable import arctan2, matmul, norm, solve2

    rng = np.random.default_rng(11)
    a, b, v = rng.normal(size=(40, 3)), rng.normal(size=(3, 5)), rng.normal(size=3)
    np.testing.assert_allclose(matmul(a, b), a @ b, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(matmul(a, v), a @ v, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(matmul(v, b), v @ b, rtol=1e-14, atol=1e-14)
    assert matmul(v, v).shape == () and abs(float(matmul(v, v)) - v @ v) < 1e-14
    assert abs(norm(a) - np.linalg.norm(a)) < 1e-12
    m = rng.normal(size=(2, 2)) + 2 * np.eye(2)
    np.testing.assert_allclose(solve2(m, v[:2]), np.linalg.solve(m, v[:2]), rtol=1e-13)
    with pytest.raises(np.linalg.LinAlgError):
        solve2(np.ones((2, 2)), v[:2])
    with pytest.raises(ValueError, match="1 or more dimensions"):
        matmul(np.float64(2.0), v)
    s, t = rng.normal(size=(7, 1, 4, 4)), rng.normal(size=(3, 4, 4))          # stacks
    np.testing.assert_allclose(matmul(s, t), s @ t, rtol=1e-13, atol=1e-13)
    for sy, sx in ((1.0, 1.0), (1e-6, 1e3), (1e3, 1e-6)):       # every quadrant and octant
        y, x = rng.normal(size=(2, 100_000)) * np.array([[sy], [sx]])
        got, want = arctan2(y, x), np.arctan2(y, x)
        assert np.all(np.abs(got - want) <= 2 * np.spacing(np.abs(want)))  # within 2 ulp
    for yy, xx, angle in [(0, 1, 0.0), (0, -1, np.pi), (1, 0, np.pi / 2), (-1, 0, -np.pi / 2),
                          (0, 0, 0.0), (1, 1, np.pi / 4), (-1, -1, -3 * np.pi / 4)]:
        assert float(arctan2(yy, xx)) == pytest.approx(angle, abs=1e-15)
