"""Tessellation of a hierarchical surface into a quad mesh, and the Catmull–Clark cage.

The tessellation samples a regular parameter grid, so evaluation is separable: the net is
contracted with the 1-D v basis (a small dense product), then with the sparse 1-D u basis, for
points and both derivatives; normals are ``S_u x S_v`` normalized. The full sparse basis
``(n_points, n_cv)`` is also available, so a re-evaluation is one sparse product per array.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from lw_usd.errors import SurfaceError
from lw_usd.hbspline.basis import UniformBasis
from lw_usd.hbspline.hierarchy import HierarchicalSurface

try:  # scipy's kernel for csr @ dense that accumulates into a given output
    from scipy.sparse._sparsetools import csr_matvecs as _matvecs
except ImportError:  # pragma: no cover - scipy without the private kernel
    _matvecs = None

__all__ = ["Tessellation", "make_tessellation", "cage_topology", "grid_quads"]


def grid_quads(nu: int, nv: int, periodic: tuple[bool, bool]) -> np.ndarray:
    """Quads ``(f, 4)`` int32 over a ``nu x nv`` vertex grid (row-major ``i*nv + j``).

    Winding (i, j) -> (i+1, j) -> (i+1, j+1) -> (i, j+1) is counter-clockwise about
    ``t_u x t_v``, so the faces are right-handed with respect to the surface normal.
    """
    iu = np.arange(nu if periodic[0] else nu - 1)
    jv = np.arange(nv if periodic[1] else nv - 1)
    i, j = np.meshgrid(iu, jv, indexing="ij")
    i1 = (i + 1) % nu
    j1 = (j + 1) % nv
    q = np.stack([i * nv + j, i1 * nv + j, i1 * nv + j1, i * nv + j1], -1)
    return q.reshape(-1, 4).astype(np.int32)


def _samples(basis: UniformBasis, s: int) -> np.ndarray:
    n = basis.n_spans * (basis.h * s)
    count = int(round(n))
    if basis.periodic:
        return np.arange(count) / s
    return np.arange(count + 1) / s


@dataclass(frozen=True)
class Tessellation:
    """A regular tessellation of one level's surface (build with :func:`make_tessellation`).

    Attributes
    ----------
    uv : (n, 2) float64                surface parameter of each vertex, level-0 patch units
    shape : (nu_s, nv_s)               vertex grid; vertex index is ``i * nv_s + j``
    face_vertex_counts : (f,) int32    all 4
    face_vertex_indices : (4 f,) int32
    level : int                        the level whose net it evaluates
    """

    uv: np.ndarray = field(repr=False)
    shape: tuple[int, int]
    face_vertex_counts: np.ndarray = field(repr=False)
    face_vertex_indices: np.ndarray = field(repr=False)
    level: int
    net_shape: tuple[int, int]
    _bu: tuple[sp.csr_matrix, sp.csr_matrix] = field(repr=False)
    _bv: tuple[np.ndarray, np.ndarray] = field(repr=False)
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_points(self) -> int:
        return self.shape[0] * self.shape[1]

    @cached_property
    def basis(self) -> sp.csr_matrix:
        """Sparse ``(n_points, n_cv)`` basis: ``points = basis @ net.reshape(-1, 3)``."""
        return sp.kron(self._bu[0], sp.csr_matrix(self._bv[0]), format="csr")

    @cached_property
    def basis_du(self) -> sp.csr_matrix:
        return sp.kron(self._bu[1], sp.csr_matrix(self._bv[0]), format="csr")

    @cached_property
    def basis_dv(self) -> sp.csr_matrix:
        return sp.kron(self._bu[0], sp.csr_matrix(self._bv[1]), format="csr")

    def _check(self, net: np.ndarray) -> np.ndarray:
        net = np.asarray(net)
        nu, nv = self.net_shape
        if net.shape[-3:] == (nu, nv, 3):
            return net
        if net.shape[-2:] == (nu * nv, 3):
            return net.reshape(*net.shape[:-2], nu, nv, 3)
        raise SurfaceError(f"net must have shape (..., {nu}, {nv}, 3), got {net.shape}")

    def _workspace(self, dtype) -> dict[str, np.ndarray]:
        key = ("ws", np.dtype(dtype).str)
        ws = self._cache.get(key)
        if ws is None:
            nv = self.net_shape[1]
            nus, nvs = self.shape
            ws = {name: np.empty((nus, nv * 3), dtype) for name in ("y0", "y1")}
            ws.update({name: np.empty((3, nus, nv), dtype) for name in ("c0", "c1")})
            ws.update({name: np.empty((3, nus, nvs), dtype) for name in ("p", "pu", "pv")})
            ws.update({name: np.empty((nus, nvs), dtype) for name in ("nx", "ny", "nz", "s",
                                                                        "tmp")})
            self._cache[key] = ws
        return ws

    def _evaluate_one(self, net: np.ndarray, normals: bool, dtype, out_p: np.ndarray,
                      out_n: np.ndarray | None) -> None:
        """Write points (and normals) ``(n, 3)`` of one net ``(nu, nv, 3)`` into the outputs.

        Separable: the sparse u basis contracts the interleaved net ``(nu, nv*3)``, the dense v
        basis then contracts the component-major result, so every array the normals touch is
        contiguous. Every intermediate lives in a per-dtype workspace: fresh memory is
        expensive (page faults), reused memory is not.
        """
        ws = self._workspace(dtype)
        nu, nv = self.net_shape
        nus, nvs = self.shape
        x = np.ascontiguousarray(net.reshape(nu, nv * 3), dtype=dtype)
        bv0, bv1 = self._bv_t(dtype)
        bu0, bu1 = self._bu_t(dtype)
        y0, c0, p = ws["y0"], ws["c0"], ws["p"]
        _csr_times_dense(bu0, x, y0)
        c0[...] = y0.reshape(nus, nv, 3).transpose(2, 0, 1)
        np.matmul(c0, bv0, out=p)
        out_p.reshape(nus, nvs, 3)[...] = p.transpose(1, 2, 0)
        if not normals:
            return
        y1, c1, pu, pv = ws["y1"], ws["c1"], ws["pu"], ws["pv"]
        _csr_times_dense(bu1, x, y1)
        c1[...] = y1.reshape(nus, nv, 3).transpose(2, 0, 1)
        np.matmul(c1, bv0, out=pu)
        np.matmul(c0, bv1, out=pv)
        pu0, pu1, pu2 = pu
        pv0, pv1, pv2 = pv
        nx, ny, nz, s, tmp = ws["nx"], ws["ny"], ws["nz"], ws["s"], ws["tmp"]
        np.multiply(pu1, pv2, out=nx)
        np.multiply(pu2, pv1, out=tmp)
        nx -= tmp
        np.multiply(pu2, pv0, out=ny)
        np.multiply(pu0, pv2, out=tmp)
        ny -= tmp
        np.multiply(pu0, pv1, out=nz)
        np.multiply(pu1, pv0, out=tmp)
        nz -= tmp
        np.multiply(nx, nx, out=s)
        np.multiply(ny, ny, out=tmp)
        s += tmp
        np.multiply(nz, nz, out=tmp)
        s += tmp
        np.sqrt(s, out=s)
        np.maximum(s, 1e-20, out=s)
        np.divide(1.0, s, out=s)
        nx *= s
        ny *= s
        nz *= s
        on = out_n.reshape(nus, nvs, 3)
        on[..., 0] = nx
        on[..., 1] = ny
        on[..., 2] = nz

    def _bv_t(self, dtype) -> tuple[np.ndarray, np.ndarray]:
        key = ("bv", np.dtype(dtype).str)
        if key not in self._cache:
            self._cache[key] = (np.ascontiguousarray(self._bv[0].T, dtype=dtype),
                                np.ascontiguousarray(self._bv[1].T, dtype=dtype))
        return self._cache[key]

    def _bu_t(self, dtype) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        key = ("bu", np.dtype(dtype).str)
        if key not in self._cache:
            self._cache[key] = (self._bu[0].astype(dtype), self._bu[1].astype(dtype))
        return self._cache[key]

    def points(self, net: np.ndarray, *, dtype=np.float64) -> np.ndarray:
        """Surface points ``(..., n, 3)`` of a net ``(..., nu, nv, 3)`` (or flat)."""
        return self.evaluate(net, normals=False, dtype=dtype)[0]

    def normals(self, net: np.ndarray, *, dtype=np.float64) -> np.ndarray:
        """Unit normals ``(..., n, 3)`` (``S_u x S_v`` normalized)."""
        return self.evaluate(net, normals=True, dtype=dtype)[1]

    def points_and_normals(self, net: np.ndarray, *, dtype=np.float64
                           ) -> tuple[np.ndarray, np.ndarray]:
        """Points and unit normals, each ``(..., n, 3)``."""
        return self.evaluate(net, normals=True, dtype=dtype)

    def evaluate(self, net: np.ndarray, *, normals: bool = True, dtype=np.float64,
                 out: tuple[np.ndarray, ...] | None = None) -> tuple[np.ndarray, ...]:
        """Points (and unit normals) ``(..., n, 3)`` of a net with optional leading batch axes.

        ``dtype=np.float32`` halves memory traffic (about 1e-6 relative error); ``out`` takes
        preallocated ``(points, normals)`` arrays of the result's shape and dtype.
        """
        net = self._check(net)
        lead = net.shape[:-3]
        flat = net.reshape(-1, *net.shape[-3:])
        n = self.n_points
        if out is None:
            out = tuple(np.empty((*lead, n, 3), dtype) for _ in range(2 if normals else 1))
        ps = out[0].reshape(-1, n, 3)
        ns = out[1].reshape(-1, n, 3) if normals else [None] * len(flat)
        for f in range(flat.shape[0]):
            self._evaluate_one(flat[f], normals, dtype, ps[f], ns[f])
        return tuple(out[: 2 if normals else 1])


def _csr_times_dense(m: sp.csr_matrix, x: np.ndarray, y: np.ndarray) -> None:
    """``y[...] = m @ x`` into a preallocated C-contiguous ``y`` (no temporary)."""
    if _matvecs is None or not (x.flags.c_contiguous and y.flags.c_contiguous):
        y[...] = m @ x
        return
    y[...] = 0
    _matvecs(m.shape[0], m.shape[1], x.shape[1], m.indptr, m.indices, m.data, x.ravel(),
             y.ravel())


def make_tessellation(hs: HierarchicalSurface, samples_per_patch: int = 32,
                      level: int | None = None) -> Tessellation:
    """Tessellate level ``level`` (default: the finest) with ``samples_per_patch`` vertices per
    level-0 patch along each direction (periodic directions wrap, clamped ones include the end).
    """
    if not isinstance(samples_per_patch, (int, np.integer)) or samples_per_patch < 1:
        raise SurfaceError(f"samples per patch must be an integer >= 1, got {samples_per_patch!r}")
    level = hs.levels - 1 if level is None else int(level)
    bu, bv = hs.bases[level]
    b0 = hs.bases[0]
    su = _samples(b0[0], samples_per_patch)
    sv = _samples(b0[1], samples_per_patch)
    bu_m = (bu.design(su, 0), bu.design(su, 1))
    bv_m = (bv.design(sv, 0).toarray(), bv.design(sv, 1).toarray())
    uu, vv = np.meshgrid(su, sv, indexing="ij")
    uv = np.stack([uu.ravel(), vv.ravel()], -1)
    quads = grid_quads(len(su), len(sv), hs.periodic)
    return Tessellation(uv, (len(su), len(sv)), np.full(len(quads), 4, np.int32),
                        quads.ravel(), level, (bu.n_cv, bv.n_cv), bu_m, bv_m)


def cage_topology(hs: HierarchicalSurface, level: int | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Face counts and indices of the control net of ``level`` as a quad mesh.

    For a periodic (torus) net every vertex is regular, so the Catmull–Clark limit surface of
    this cage is exactly the bicubic B-spline surface.
    """
    level = hs.levels - 1 if level is None else int(level)
    nu, nv = hs.grid_shape(level)
    quads = grid_quads(nu, nv, hs.periodic)
    return np.full(len(quads), 4, np.int32), quads.ravel()
