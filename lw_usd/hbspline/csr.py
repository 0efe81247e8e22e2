"""A CSR matrix as four plain arrays, for evaluators that travel between processes.

Importing ``scipy.sparse`` costs ~0.13 s (its array-API shim loads numpy.testing, f2py, ma
and random), a tenth of a cold 240-frame ``lw bake``. An evaluator is built with scipy's
matrices, but one loaded from the cache folder or handed to a pool process carries every
CSR matrix as a :class:`Csr` (:func:`dumps`), whose products, row selections and dense
copies are done here with the same sums in the same order as scipy's (the compiled kernel
where it is built, else scipy itself), so a bake with a loaded evaluator imports no scipy and
writes the same bytes. Anything else asked of a :class:`Csr` is answered by the scipy matrix,
made on first use.
"""

from __future__ import annotations

import io
import pickle
import sys
from typing import Any

import numpy as np

__all__ = ["Csr", "dumps", "dump"]


class Csr:
    """``shape`` CSR matrix ``(data, indices, indptr)``: what a bake asks of a sparse operator
    (``@`` a dense array, rows by index, :meth:`toarray`, the arrays themselves for
    :func:`~lw_usd.hbspline.spmm`) without scipy; any other attribute comes from
    :meth:`scipy`."""

    __slots__ = ("data", "indices", "indptr", "shape", "_sp")

    def __init__(self, data: np.ndarray, indices: np.ndarray, indptr: np.ndarray,
                 shape: tuple[int, int]):
        self.data, self.indices, self.indptr = data, indices, indptr
        self.shape = (int(shape[0]), int(shape[1]))
        self._sp = None

    def __reduce__(self):
        return Csr, (self.data, self.indices, self.indptr, self.shape)

    @property
    def dtype(self) -> np.dtype:
        return self.data.dtype

    @property
    def nnz(self) -> int:
        return int(self.indptr[-1])

    @property
    def ndim(self) -> int:
        return 2

    def scipy(self):
        """The same matrix as a ``scipy.sparse.csr_matrix`` (sharing the arrays)."""
        if self._sp is None:
            import scipy.sparse as sp

            self._sp = sp.csr_matrix((self.data, self.indices, self.indptr), shape=self.shape,
                                     copy=False)
        return self._sp

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.scipy(), name)

    def astype(self, dtype) -> Csr:
        dt = np.dtype(dtype)
        if dt == self.data.dtype:
            return self
        return Csr(self.data.astype(dt), self.indices, self.indptr, self.shape)

    def toarray(self) -> np.ndarray:
        """The dense matrix (entries of a row in their order; repeated columns summed)."""
        out = np.zeros(self.shape, self.data.dtype)
        rows = np.repeat(np.arange(self.shape[0]), np.diff(self.indptr))
        np.add.at(out, (rows, self.indices), self.data)
        return out

    def __getitem__(self, key) -> Any:
        """Rows ``key`` (integers or a boolean mask), in that order, as a :class:`Csr` with the
        entries of each row in their order, as scipy's row indexing gives; any other key goes
        to scipy."""
        rows = np.asarray(key) if isinstance(key, (list, np.ndarray)) else None
        if rows is None or rows.ndim != 1 or rows.dtype.kind not in "biu":
            return self.scipy()[key]
        if rows.dtype.kind == "b":
            if len(rows) != self.shape[0]:
                raise IndexError(f"boolean row mask of length {len(rows)} for "
                                 f"{self.shape[0]} rows")
            rows = np.flatnonzero(rows)
        rows = rows.astype(np.int64)
        if len(rows) and (rows.min() < -self.shape[0] or rows.max() >= self.shape[0]):
            raise IndexError(f"row index out of range for {self.shape[0]} rows")
        rows = rows % max(self.shape[0], 1)
        start, count = self.indptr[rows].astype(np.int64), np.diff(self.indptr)[rows]
        indptr = np.zeros(len(rows) + 1, self.indptr.dtype)
        np.cumsum(count, out=indptr[1:])
        take = np.repeat(start - indptr[:-1], count) + np.arange(int(indptr[-1]))
        return Csr(self.data[take], self.indices[take], indptr, (len(rows), self.shape[1]))

    def __matmul__(self, x) -> np.ndarray:
        if not isinstance(x, np.ndarray) or x.ndim not in (1, 2):
            return self.scipy() @ x
        from lw_usd.hbspline.hierarchy import spmm

        dt = np.result_type(self.data.dtype, x.dtype)
        x2 = np.ascontiguousarray(x.reshape(len(x), -1), dtype=dt)
        out = spmm(self.astype(dt), x2, np.empty((self.shape[0], x2.shape[1]), dt))
        return out if x.ndim == 2 else out.reshape(-1)

    def __rmatmul__(self, x) -> Any:
        return x @ self.scipy()

    def __repr__(self) -> str:
        return f"<Csr {self.shape[0]}x{self.shape[1]} {self.data.dtype}, {self.nnz} entries>"


class _Pickler(pickle.Pickler):
    def reducer_override(self, obj):
        sp = sys.modules.get("scipy.sparse")
        if sp is not None and sp.issparse(obj) and obj.format == "csr" and obj.ndim == 2:
            return Csr, (obj.data, obj.indices, obj.indptr, obj.shape)
        return NotImplemented


def dump(obj, fh) -> None:
    """Pickle ``obj`` (protocol 5) to ``fh`` with every scipy CSR matrix as a :class:`Csr`."""
    _Pickler(fh, protocol=5).dump(obj)


def dumps(obj) -> bytes:
    """:func:`dump` to bytes."""
    buf = io.BytesIO()
    dump(obj, buf)
    return buf.getvalue()
