"""lw_usd.hbspline.csr: the scipy-free CSR of pickled evaluators gives scipy's bits."""

from __future__ import annotations

import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "usd"))

from usd_fixtures import make_small_head  # noqa: E402

from lw_usd.hbspline import csr  # noqa: E402
from lw_usd.hbspline.csr import Csr  # noqa: E402


def _matrix(seed=0, shape=(40, 30), density=0.2) -> sp.csr_matrix:
    rng = np.random.default_rng(seed)
    m = sp.random(*shape, density=density, format="csr", random_state=rng)
    m.data = rng.normal(size=m.nnz)
    m.data[::7] = -0.0                       # signed zeros must survive the products
    m.indices = m.indices.astype(np.int32)
    m.indptr = m.indptr.astype(np.int32)
    return m


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("cols", [None, 1, 3, 36])
def test_products_are_scipys_bits(cols):
    m = _matrix()
    rng = np.random.default_rng(1)
    x = rng.normal(size=(30,) if cols is None else (30, cols))
    x[::5] = -0.0
    c = Csr(m.data, m.indices, m.indptr, m.shape)
    assert _same(c @ x, m @ x)
    assert _same(c @ np.asfortranarray(x), m @ x)            # any layout


def test_rows_and_dense_copies_are_scipys():
    m = _matrix(2)
    c = Csr(m.data, m.indices, m.indptr, m.shape)
    rows = np.array([5, 0, 5, 39, -1, 12])
    for key in (rows, list(rows), rows.astype(np.int32), np.arange(40) % 3 == 0,
                np.array([], np.int64)):
        got, want = c[key], m[key]
        assert isinstance(got, Csr)
        assert got.shape == want.shape
        for name in ("data", "indices", "indptr"):
            assert np.array_equal(getattr(got, name), getattr(want, name)), name
        assert _same(got.toarray(), want.toarray())
    assert _same(c.toarray(), m.toarray())
    with pytest.raises(IndexError):
        c[np.array([40])]
    with pytest.raises(IndexError):
        c[np.ones(39, bool)]
    assert c.astype(np.float64) is c
    assert c.astype(np.float32).dtype == np.float32
    # anything else is the scipy matrix's
    assert _same(c.getrow(3).toarray(), m.getrow(3).toarray())
    assert _same(c[3:9].toarray(), m[3:9].toarray())
    assert (c.nnz, c.ndim, c.dtype) == (m.nnz, 2, m.dtype)


def test_dumps_carries_csr_matrices_as_csr_and_leaves_the_rest():
    m = _matrix(3)
    obj = {"a": m, "b": (m.tocsc(), [m]), "c": np.arange(3)}
    back = pickle.loads(csr.dumps(obj))
    assert isinstance(back["a"], Csr) and isinstance(back["b"][1][0], Csr)
    assert sp.issparse(back["b"][0]) and back["b"][0].format == "csc"
    assert _same(back["a"].toarray(), m.toarray())
    again = pickle.loads(pickle.dumps(back["a"]))
    assert isinstance(again, Csr) and _same(again.toarray(), m.toarray())


def test_a_loaded_evaluator_needs_no_scipy(tmp_path, package_env):
    """An evaluator pickled by csr.dump bakes in a process that never imports scipy (where
    the compiled kernels are built: the numpy path's products are scipy's), and gives the bits
    of the one it was pickled from."""
    from lw_usd.face.evaluate import make_head_evaluator
    from lw_usd.hbspline import hierarchy

    ev = make_head_evaluator(make_small_head(samples_per_patch=3))
    m = len(ev.muscle_names)
    acts = np.linspace(0, 1, 3 * m).reshape(3, m)
    jaw, neck, gaze = np.array([0.0, 5, 10]), np.ones((3, 3)), np.ones((3, 2))
    want = ev.evaluate(acts, jaw, neck, gaze)
    with open(tmp_path / "ev.pickle", "wb") as fh:
        csr.dump(ev, fh)
    np.savez(tmp_path / "in.npz", acts=acts, jaw=jaw, neck=neck, gaze=gaze)
    code = (
        "import sys, pickle, numpy as np\n"
        f"ev = pickle.load(open({str(tmp_path / 'ev.pickle')!r}, 'rb'))\n"
        f"i = np.load({str(tmp_path / 'in.npz')!r})\n"
        "b = ev.evaluate(i['acts'], i['jaw'], i['neck'], i['gaze'])\n"
        "b2 = ev.evaluate(i['acts'][:, ::-1].copy(), i['jaw'], i['neck'], i['gaze'])\n"
        f"np.savez({str(tmp_path / 'out.npz')!r}, p=b.points, n=b.normals, e=b.extent)\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'scipy')\n"
        f"assert {hierarchy._kernels is None} or not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                   cwd=tmp_path, env=package_env)
    got = np.load(tmp_path / "out.npz")
    assert _same(got["p"], want.points) and _same(got["n"], want.normals)
    assert _same(got["e"], want.extent)
