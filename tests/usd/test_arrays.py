"""lw_usd.usd.arrays.to_vt: the same Vt arrays as FromNumpy, made by one memmove."""

import numpy as np
import pytest
from pxr import Vt

from lw_usd.usd.arrays import _LAYOUT, to_vt


@pytest.mark.parametrize("cls", list(_LAYOUT), ids=lambda c: c.__name__)
def test_equals_from_numpy(cls):
    dtype, tail = _LAYOUT[cls]
    rng = np.random.default_rng(7)
    a = (rng.standard_normal((1000, *tail)) * 100).astype(dtype)
    got = to_vt(cls, a)
    assert type(got) is cls
    assert got == cls.FromNumpy(a)
    assert np.array_equal(np.asarray(got), a)


def test_converts_dtype_and_layout_as_from_numpy():
    a = np.random.default_rng(1).standard_normal((6, 50, 3))     # float64, strided slice
    src = a[:, 7]
    assert not src.flags.c_contiguous
    assert to_vt(Vt.Vec3fArray, src) == Vt.Vec3fArray.FromNumpy(
        np.ascontiguousarray(src, np.float32))


def test_owns_its_storage():
    a = np.ones((4, 3), np.float32)
    first, second = to_vt(Vt.Vec3fArray, a), to_vt(Vt.Vec3fArray, a)
    a[:] = 5                              # the source changes: the arrays do not
    assert first == second == Vt.Vec3fArray.FromNumpy(np.ones((4, 3), np.float32))
    addr = [np.frombuffer(v, np.float32).ctypes.data for v in (first, second)]
    assert addr[0] != addr[1]


def test_empty_and_wrong_shape():
    assert len(to_vt(Vt.Vec3fArray, np.zeros((0, 3)))) == 0
    with pytest.raises(ValueError, match=r"Vec3fArray: expected an array of shape \(n, 3\)"):
        to_vt(Vt.Vec3fArray, np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"FloatArray: .*shape \(n\), got \(4, 2\)"):
        to_vt(Vt.FloatArray, np.zeros((4, 2)))
