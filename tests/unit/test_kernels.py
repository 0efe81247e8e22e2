"""The compiled kernels (lw_usd/hbspline/_kernels.c) give the bits of the numpy/scipy paths."""

from __future__ import annotations

import shutil
import sys

import numpy as np
import pytest
import scipy.sparse as sp
from geometry_fixtures import bumpy_hierarchy, point_major

from lw_usd.hbspline import hierarchy as hier
from lw_usd.hbspline import make_operators, make_tessellation, push_down, stencil
from lw_usd.hbspline import tessellate as tessmod

kernels = hier._kernels
needs_kernels = pytest.mark.skipif(kernels is None, reason="compiled kernels not built")


def test_kernels_are_built_where_a_compiler_is():
    """`pip install` builds the kernels where it finds a C compiler (the extension is
    optional, so a missing build would otherwise only show as a slower bake)."""
    from lw_usd import kernels_turned_off

    if kernels_turned_off():
        pytest.skip("LW_KERNELS=off: the numpy path is used")
    if not sys.platform.startswith("linux") or not any(
            shutil.which(c) for c in ("cc", "gcc", "clang")):
        pytest.skip("no C compiler here: the numpy path is used")
    assert kernels is not None
    assert tessmod._kernels is kernels


def test_kernels_are_not_older_than_their_source():
    """In a working tree (editable install) the extension is built in place beside its source:
    a kernel older than `_kernels.c` is a stale build (run `pip install -e .` again)."""
    from pathlib import Path

    if kernels is None:
        pytest.skip("compiled kernels not built")
    built = Path(kernels.__file__)
    source = built.with_name("_kernels.c")
    if not source.exists():
        pytest.skip("an installed package: its source is not beside it")
    assert built.stat().st_mtime >= source.stat().st_mtime, (
        f"{built.name} is older than {source.name}: rebuild it with `pip install -e .`")


def _numpy_path(tess, x, nf, normals=True, extent=True):
    n = tess.n_points
    out = tuple(np.full((nf, n, 3), 7.0, np.float32) for _ in range(2 if normals else 1))
    ext = np.full((nf, 2, 3), 7.0, np.float32) if extent else None
    for f0 in range(0, nf, tessmod._SUB):
        tess._stencil_batch(x, nf, f0, min(nf, f0 + tessmod._SUB), np.dtype(np.float32), out,
                            ext)
    return out, ext


def _kernel_path(tess, x, nf, normals=True, extent=True):
    n = tess.n_points
    out = tuple(np.full((nf, n, 3), 7.0, np.float32) for _ in range(2 if normals else 1))
    ext = np.full((nf, 2, 3), 7.0, np.float32) if extent else None
    tess.evaluate_point_major(x, nf, out, dtype=np.float32, extent=ext)
    return out, ext


@needs_kernels
@pytest.mark.parametrize("samples, level, frames", [
    (4, 3, 1), (5, 3, 5), (8, 2, 13), (3, 3, 12), (12, 2, 2), (16, 3, 25)])
def test_stencil_kernel_gives_the_numpy_bits(samples, level, frames):
    """Points, normals and extents of the compiled stencil tessellation equal the numpy
    stencil path bit for bit: any samples per patch, blocks longer than a kernel call and a
    remainder, a net with a degenerate (zero) normal."""
    hs = bumpy_hierarchy()
    net = push_down(make_operators(hs))[level]
    tess = make_tessellation(hs, samples, level=level)
    assert tess._stencils is not None
    rng = np.random.default_rng(samples)
    nets = np.stack([net + rng.normal(0.0, 0.05, net.shape) for _ in range(frames)])
    nets[0, 2:10] = nets[0, 2]      # rows of equal CVs: points between them have S_u = 0
    x = point_major(nets)
    for normals, extent in ((True, True), (False, True), (True, False)):
        (p0, *n0), e0 = _numpy_path(tess, x, frames, normals, extent)
        (p1, *n1), e1 = _kernel_path(tess, x, frames, normals, extent)
        assert np.array_equal(p0, p1)
        if normals:
            assert np.array_equal(n0[0], n1[0])
        if extent:
            assert np.array_equal(e0, e1)
    zero = np.all(n1[0] == 0.0, axis=2) if normals else None
    assert zero is None or zero.any()          # the degenerate normals are there, and 0


@needs_kernels
def test_stencil_kernel_propagates_nan_like_numpy():
    hs = bumpy_hierarchy()
    net = push_down(make_operators(hs))[2]
    tess = make_tessellation(hs, 4, level=2)
    nets = np.stack([net, net])
    nets[1, 3, 2, 1] = np.nan
    x = point_major(nets)
    (p0, n0), e0 = _numpy_path(tess, x, 2)
    (p1, n1), e1 = _kernel_path(tess, x, 2)
    assert np.array_equal(p0, p1, equal_nan=True) and np.array_equal(n0, n1, equal_nan=True)
    assert np.array_equal(e0, e1, equal_nan=True)
    assert np.isnan(e1[1, :, 1]).all() and np.isfinite(e1[0]).all()


@needs_kernels
def test_stencil_kernel_refuses_what_it_cannot_do():
    hs = bumpy_hierarchy()
    tess = make_tessellation(hs, 4, level=2)
    net = push_down(make_operators(hs))[2]
    x = point_major(net[None])
    nu, nv = tess.net_shape
    su, sv = tess._stencils
    npu, npv = nu + sum(su.pad), nv + sum(sv.pad)
    progs = [stencil.kernel_program(st, d) for st in (sv, su) for d in (0, 1)]
    n = tess.n_points
    pts = np.empty((1, n, 3), np.float32)
    work = np.empty(10**6, np.float32)
    args = (x, nu, nv, npu, npv, 1, 0, 1)
    kernels.stencil_surface(*args, *progs, 1.0, pts, None, None, work)
    bad = list(progs[0])
    bad[5] = bad[5].copy()
    bad[5][1] = npv + 5                                   # a tap past the padded axis
    with pytest.raises(ValueError, match="reads past"):
        kernels.stencil_surface(*args, tuple(bad), *progs[1:], 1.0, pts, None, None, work)
    with pytest.raises(ValueError, match="workspace too small"):
        kernels.stencil_surface(*args, *progs, 1.0, pts, None, None, work[:10])
    with pytest.raises(ValueError, match="inconsistent shapes"):
        kernels.stencil_surface(*args, *progs, 1.0, pts[:, :-1], None, None, work)
    with pytest.raises(ValueError, match="inconsistent shapes"):         # no room for pads
        kernels.stencil_surface(x, nu, nv, nu, npv, 1, 0, 1, *progs, 1.0, pts, None, None,
                                work)
    with pytest.raises((ValueError, BufferError, TypeError)):
        kernels.stencil_surface(x[:, ::2], *args[1:], *progs, 1.0, pts, None, None, work)
    other = list(progs[3])
    other[1] += 1                               # u derivative stepping unlike the u basis
    with pytest.raises(ValueError, match="inconsistent shapes"):
        kernels.stencil_surface(*args, *progs[:3], tuple(other), 1.0, pts, None, None, work)
    # the workspace the tessellation sizes (two rings of stencil_window rows) is exactly enough
    row = tess.shape[1] * 3
    need = npv * 3 + (2 * kernels.stencil_window(*progs[2:]) + 6) * row
    kernels.stencil_surface(*args, *progs, 1.0, pts, None, None, work[:need])
    with pytest.raises(ValueError, match="workspace too small"):
        kernels.stencil_surface(*args, *progs, 1.0, pts, None, None, work[:need - 1])
    with pytest.raises(TypeError):
        kernels.stencil_window((1, 2), progs[3])
    broken = list(progs[2])
    broken[4] = broken[4][:-1]                              # starts one short
    with pytest.raises(ValueError, match="malformed u program"):
        kernels.stencil_window(tuple(broken), progs[3])


@needs_kernels
@pytest.mark.parametrize("samples", [1, 3, 4, 8])
def test_kernel_window_is_one_past_the_farthest_row_read(samples):
    """The ring of smoothed rows the kernel keeps holds every row one output row reads:
    one more than the farthest tap of the u programs, decoded from their instructions."""
    tess = make_tessellation(bumpy_hierarchy(), samples, level=2)
    su = tess._stencils[0]
    far = 0
    for d in (0, 1):
        for phase in stencil.stencil_program(su, d):
            for op, a, b, _ in phase:
                if op == stencil._SCALE:
                    continue
                far = max(far, a, b if op in (stencil._ADD2, stencil._SUB2) else 0)
    progs = [stencil.kernel_program(su, d) for d in (0, 1)]
    assert kernels.stencil_window(*progs) == far + 1
    assert 3 <= far + 1 <= 8                    # a cubic stencil: a few rows, not the net


@needs_kernels
def test_csr_kernel_gives_scipy_bits():
    """The compiled sparse product equals scipy's, bit for bit (signed zeros, empty rows and
    the refinement operators of a hierarchy included)."""
    rng = np.random.default_rng(5)
    mats = [sp.random(300, 200, density=0.03, format="csr", random_state=1)]
    mats[0].data -= 0.5
    mats.append(sp.csr_matrix((np.array([1.0, -2.0]), ([0, 3], [7, 7])), shape=(6, 200)))
    ops = make_operators(bumpy_hierarchy())
    plans = hier._plans(ops, np.dtype(np.float64))
    mats += [plans[k][name] for k in range(1, len(plans)) for name in ("refine_v", "refine_u")
             if name in plans[k]]
    for m in mats:
        m = sp.csr_matrix(m)
        for width in (1, 3, 36):
            x = rng.standard_normal((m.shape[1], width))
            x[7] = -0.0
            a = np.full((m.shape[0], width), 9.0)
            b = np.full((m.shape[0], width), 9.0)
            hier.spmm(m, x, a)
            hier._spmm_scipy(m, x, b)
            assert np.array_equal(a, b)
            assert np.array_equal(np.signbit(a), np.signbit(b))
    m = mats[0]
    x = rng.standard_normal((m.shape[1], 4))
    with pytest.raises(ValueError, match="inconsistent shapes"):
        kernels.csr_matmul(m.shape[0], m.shape[1] - 1, 4, m.indptr, m.indices, m.data,
                           x[:-1], np.empty((m.shape[0], 4)))


@needs_kernels
def test_pose_kernel_gives_the_numpy_bits(monkeypatch):
    """The bones' turns done in place by the kernel equal the numpy path's gathered turns bit
    for bit: jaw about a tilted hinge, all three head turns, one turn idle for a block, zero
    and partial weights, signed zeros among the points."""
    from types import SimpleNamespace

    from lw_usd.muscles import pose

    rng = np.random.default_rng(11)
    n, nf = 400, 12
    pts = rng.standard_normal((n, 3)) * 5.0
    pts[:5] = -0.0
    wj = np.where(rng.random(n) < 0.4, 0.0, rng.random(n))
    wn = np.where(rng.random(n) < 0.2, 0.0, rng.random(n))
    wj[:3], wn[:3] = 1.0, 1.0
    bones = SimpleNamespace(jaw_pivot=(0.0, 1.5, -2.0), jaw_axis=(1.0, 0.1, -0.05),
                            jaw_forward=0.3, neck_pivot=(0.0, -6.0, -1.0))
    jaw = rng.uniform(-5.0, 25.0, nf)
    jaw[2] = 0.0
    neck = rng.uniform(-20.0, 20.0, (nf, 3))
    neck[4] = 0.0
    cases = [(jaw, neck), (jaw, neck * [1.0, 0.0, 1.0]), (np.zeros(nf), neck),
             (jaw, np.zeros((nf, 3))), (jaw[:1], neck[:1])]
    for j, k in cases:
        got = pose._pose_points(bones, pts, wj, wn, j, k)
        monkeypatch.setattr(pose, "_kernels", None)
        want = pose._pose_points(bones, pts, wj, wn, j, k)
        monkeypatch.undo()
        assert np.array_equal(got, want) and np.array_equal(np.signbit(got), np.signbit(want))
    p = np.zeros((3, 2, 4))
    sel = np.array([0, 4])                                       # a column past the end
    with pytest.raises(ValueError, match="inconsistent shapes"):
        kernels.pose_cols(p, 2, 4, sel, np.ones((2, 2)), np.zeros((2, 2)), 0, np.zeros(0))
    with pytest.raises(ValueError, match="inconsistent shapes"):        # no axis for Rodrigues
        kernels.pose_cols(p, 2, 4, sel[:1], np.ones((2, 1)), np.zeros((2, 1)), -1, np.zeros(2))
