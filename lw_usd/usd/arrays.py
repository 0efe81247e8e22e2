"""numpy arrays as Vt arrays, copied in one ``memmove``.

``Vt.<Type>Array.FromNumpy`` converts element by element: a frame of the default head's skin
(18,432 points, 221 KB) takes it ~0.19 ms, and a bake converts two such arrays a frame (points
and normals), as much as authoring and saving them. A fresh ``Vt`` array of the same length and
one ``memmove`` of the bytes into its storage give the same array in ~0.04 ms.

A fresh ``Vt`` array owns its storage alone (Vt shares storage only between copies of one
array), so filling it before anything else holds it is safe; pxr's buffer protocol hands the
storage out read-only only because Python cannot tell that. Once per process the fast path is
checked against ``FromNumpy``; should a pxr build hand out a copy instead, ``FromNumpy`` is used.
"""

from __future__ import annotations

import ctypes
import functools

import numpy as np
from pxr import Vt

__all__ = ["to_vt"]

# Vt array type -> (numpy dtype, shape of one element)
_LAYOUT = {
    Vt.Vec3fArray: (np.float32, (3,)),
    Vt.Vec2fArray: (np.float32, (2,)),
    Vt.FloatArray: (np.float32, ()),
    Vt.Vec3dArray: (np.float64, (3,)),
    Vt.Vec2dArray: (np.float64, (2,)),
    Vt.DoubleArray: (np.float64, ()),
    Vt.IntArray: (np.int32, ()),
    Vt.Vec2iArray: (np.int32, (2,)),
}


def _fill(cls, a: np.ndarray):
    v = cls(a.shape[0])
    if a.size:
        dst = np.frombuffer(v, a.dtype)          # v's own storage (read-only view)
        if dst.nbytes != a.nbytes:               # pragma: no cover - a layout pxr does not use
            raise ValueError(f"{cls.__name__}: {dst.nbytes} bytes for {a.nbytes}")
        ctypes.memmove(dst.ctypes.data, a.ctypes.data, a.nbytes)
    return v


@functools.cache
def _fills_in_place(cls) -> bool:
    """Whether :func:`_fill` gives what ``FromNumpy`` gives for ``cls`` with this pxr build."""
    dtype, tail = _LAYOUT[cls]
    a = np.arange(5 * int(np.prod(tail, dtype=int)), dtype=dtype).reshape((5, *tail)) + 1
    try:
        return _fill(cls, a) == cls.FromNumpy(a)
    except (ValueError, TypeError, BufferError):  # pragma: no cover - no buffer protocol
        return False


def to_vt(cls, a) -> object:
    """``cls.FromNumpy(a)`` (``cls`` one of the ``Vt`` array types above), the same array,
    for ``a`` of shape ``(n, *element)`` converted to the element's dtype (C order)."""
    dtype, tail = _LAYOUT[cls]
    a = np.ascontiguousarray(a, dtype)
    if a.shape[1:] != tail:
        shape = "".join(f", {d}" for d in tail)
        raise ValueError(f"{cls.__name__}: expected an array of shape (n{shape}), got {a.shape}")
    if not _fills_in_place(cls):                 # pragma: no cover - checked once per type
        return cls.FromNumpy(a)
    return _fill(cls, a)
