"""Tessellation of a hierarchical surface into a quad mesh, and the Catmull–Clark cage.

The tessellation samples a regular parameter grid, so evaluation is separable: the net is
contracted with the 1-D v basis, then with the 1-D u basis, for points and both derivatives;
normals are ``S_u x S_v`` normalized. Along a periodic direction the samples of each level-0
patch (in a few groups) see only a short window of CVs, so each contraction is a batch of small
dense products on windows of a padded copy of the net (no work on the zeros of the bases; a
clamped direction is one dense product). The full sparse basis ``(n_points, n_cv)`` is also
available, so a re-evaluation is one sparse product per array.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from lw_usd.errors import SurfaceError
from lw_usd.hbspline.basis import UniformBasis
from lw_usd.hbspline.hierarchy import (  # _kernels: or None
    HierarchicalSurface,
    _kernels,
    sized_buffers,
    spmm,
)
from lw_usd.hbspline.stencil import (
    Stencil,
    kernel_program,
    make_stencil,
    normal_scale,
    run_ops,
    stencil_ops,
)

if TYPE_CHECKING:   # scipy is imported where a sparse matrix is made (it costs ~0.13 s)
    import scipy.sparse as sp

__all__ = ["Tessellation", "make_tessellation", "cage_topology", "grid_quads"]

_MAX_WORKSPACES = 4           # per tessellation (one per thread and dtype in use)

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
    _patches: tuple[int, int] = field(default=(1, 1), repr=False)
    _periodic: tuple[bool, bool] = field(default=(False, False), repr=False)
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __getstate__(self) -> dict:
        """Pickled with what is derived once (the kernel's programs, the sparse operators)
        but without the per-thread workspaces (a worker makes its own)."""
        state = dict(self.__dict__)
        state["_cache"] = {k: v for k, v in self._cache.items() if k[0] in ("kprog", "sep")}
        return state

    @property
    def n_points(self) -> int:
        return self.shape[0] * self.shape[1]

    @property
    def st(self) -> np.ndarray:
        """Texture coordinates ``(n, 2)`` float64: ``uv`` over the level-0 patch counts, so the
        whole surface spans ``[0, 1)`` (or ``[0, 1]`` along a clamped direction)."""
        return np.asarray(self.uv, np.float64) / np.asarray(self._patches, np.float64)

    @cached_property
    def basis(self) -> sp.csr_matrix:
        """Sparse ``(n_points, n_cv)`` basis: ``points = basis @ net.reshape(-1, 3)``."""
        import scipy.sparse as sp

        return sp.kron(self._bu[0], sp.csr_matrix(self._bv[0]), format="csr")

    @cached_property
    def basis_du(self) -> sp.csr_matrix:
        import scipy.sparse as sp

        return sp.kron(self._bu[1], sp.csr_matrix(self._bv[0]), format="csr")

    @cached_property
    def basis_dv(self) -> sp.csr_matrix:
        import scipy.sparse as sp

        return sp.kron(self._bu[0], sp.csr_matrix(self._bv[1]), format="csr")

    def _check(self, net: np.ndarray) -> np.ndarray:
        net = np.asarray(net)
        nu, nv = self.net_shape
        if net.shape[-3:] == (nu, nv, 3):
            return net
        if net.shape[-2:] == (nu * nv, 3):
            return net.reshape(*net.shape[:-2], nu, nv, 3)
        raise SurfaceError(f"net must have shape (..., {nu}, {nv}, 3), got {net.shape}")

    @cached_property
    def _plan(self) -> tuple[_Axis, _Axis]:
        """Banded block structure of the u and v bases (see :class:`_Axis`)."""
        return (_make_axis(self._bu[0].toarray(), self._bu[1].toarray(), self._patches[0],
                           self._periodic[0]),
                _make_axis(self._bv[0], self._bv[1], self._patches[1], self._periodic[1]))

    def _workspace(self, dtype) -> dict:
        """Per-thread, per-dtype scratch arrays and weights (fresh memory is expensive, reused
        memory is not)."""
        key = ("ws", threading.get_ident(), np.dtype(dtype).str)
        ws = self._cache.get(key)
        if ws is None:
            ws = self._make_workspace(np.dtype(dtype))
            old = [k for k in list(self._cache) if k[0] == "ws"]
            for k in old[: max(0, len(old) - _MAX_WORKSPACES + 1)]:
                self._cache.pop(k, None)       # bounded: threads come and go
            self._cache[key] = ws
        return ws

    def _make_workspace(self, dt: np.dtype) -> dict:
        au, av = self._plan
        nu, nv = self.net_shape
        nus, nvs = self.shape
        npu, npv = len(au.src), len(av.src)
        comp = np.arange(3)[:, None, None]
        gather = (au.src[None, :, None] * nv + av.src[None, None, :]) * 3 + comp
        ws = {"gather": gather.ravel(), "x": np.empty((nu, nv, 3), dt),
              "xp": np.empty((3, npu, npv), dt),
              "z0": np.empty((3, npu, nvs), dt), "z1": np.empty((3, npu, nvs), dt),
              "zi": np.empty((npu, nvs, 3), dt), "pi": np.empty((nus, nvs, 3), dt),
              "pu": np.empty((3, nus, nvs), dt), "pv": np.empty((3, nus, nvs), dt),
              "n": np.empty((3, nus, nvs), dt),
              "s": np.empty((nus, nvs), dt), "t": np.empty((nus, nvs), dt)}
        xp, z0, z1, zi = ws["xp"], ws["z0"], ws["z1"], ws["zi"]
        # every product as (weights, read-only window view, output view), built once
        ws["v0"] = _v_products(av, xp, z0, 0, dt)
        ws["v1"] = _v_products(av, xp, z1, 1, dt)
        cm = (3, npu * nvs, nvs, nvs)                  # component-major slabs
        ws["p"] = _u_products(au, zi, (1, 0, 3 * nvs, 3 * nvs), None, (0, 3 * nvs), 0, dt)
        ws["su"] = _u_products(au, z0, cm, ws["pu"], (nus * nvs, nvs), 1, dt)
        ws["sv"] = _u_products(au, z1, cm, ws["pv"], (nus * nvs, nvs), 0, dt)
        return ws

    def _evaluate_one(self, net: np.ndarray, normals: bool, dtype, out_p: np.ndarray,
                      out_n: np.ndarray | None) -> None:
        """Write points (and normals) ``(n, 3)`` of one net ``(nu, nv, 3)`` into the outputs.

        Separable and banded: the net is gathered into a padded component-major copy; along v
        and then along u, each group of samples of a level-0 patch is a small dense product
        with the window of CVs it touches (batched over the patches), so almost no work is
        spent on the zeros of the bases. Points go straight into the interleaved output;
        ``S_u`` and ``S_v`` are component-major so the normals are contiguous elementwise
        passes. Every intermediate lives in a workspace.
        """
        ws = self._workspace(dtype)
        x = np.asarray(net)
        if x.dtype != ws["x"].dtype or not x.flags.c_contiguous:
            ws["x"][...] = x.reshape(ws["x"].shape)
            x = ws["x"]
        self._tessellate(x.reshape(-1), ws["gather"], ws, normals, dtype, out_p, out_n)

    def _tessellate(self, src: np.ndarray, gather: np.ndarray, ws: dict, normals: bool, dtype,
                    out_p: np.ndarray, out_n: np.ndarray | None) -> None:
        """:meth:`_evaluate_one` from the net's values ``src[gather]`` (any layout)."""
        nus, nvs = self.shape
        xp, z0, zi = ws["xp"], ws["z0"], ws["zi"]
        np.take(src, gather, out=xp.reshape(-1), mode="clip")
        run_ops(ws["v0"])
        for c in range(3):
            zi[..., c] = z0[c]
        direct = out_p.dtype == np.dtype(dtype) and out_p.flags.c_contiguous
        target = out_p if direct else ws["pi"]
        au = self._plan[0]
        for (_, w, win, _), (r0, r1, *_) in zip(ws["p"], au.groups):
            np.matmul(w, win, out=_u_output(au, target, (0, 3 * nvs), 1, 3 * nvs, r0, r1))
        if not direct:
            out_p.reshape(nus, nvs, 3)[...] = target
        if not normals:
            return
        run_ops(ws["v1"])
        run_ops(ws["su"])
        run_ops(ws["sv"])
        normal_scale(ws["pu"], ws["pv"], ws["n"], ws["t"], ws["s"], out_n.reshape(nus, nvs, 3))

    def evaluate_point_major(self, x: np.ndarray, nf: int, out: tuple[np.ndarray, ...], *,
                             dtype=np.float32, extent: np.ndarray | None = None
                             ) -> tuple[np.ndarray, ...]:
        """Points (and unit normals) of ``nf`` nets given point-major, into ``out``.

        ``x (n_cv, nf * 3)`` C-contiguous float: frame ``f``'s control vertex ``i`` is
        ``x[i, 3 f : 3 f + 3]`` (the muscle rig's layout); ``out`` is ``(points,)`` or
        ``(points, normals)``, each ``(nf, n, 3)`` C-contiguous of ``dtype``; ``extent``, if
        given, ``(nf, 2, 3)``, receives each frame's bounds of the points (min, max).

        Where both directions are periodic (a head), the 1-D bases are stencils
        (:class:`Stencil`): a couple of frames at a time are copied component-major into a
        net padded with its wrapped rows and columns, and every product is a few whole-array
        operations on shifted slices of it, all in cache (see :meth:`_stencil_batch`).
        Otherwise, all frames at once, one coordinate at a time: each coordinate of the nets is
        copied out as ``(n_cv, nf)`` (frames side by side), the separable basis is applied as sparse
        products (along v, ``kron(I, B_v)``, then along u, ``kron(B_u, I)``; 13 products per
        vertex and coordinate for the points and both derivatives at the default density),
        so the normals are contiguous elementwise passes, and each coordinate is copied into
        the frame-major outputs. Each frame's values are independent of the other frames of
        the batch (sparse products sum per column in a fixed order).
        """
        nu, nv = self.net_shape
        x = np.asarray(x)
        if x.shape != (nu * nv, nf * 3) or not x.flags.c_contiguous:
            raise SurfaceError(f"point-major nets must be C-contiguous ({nu * nv}, {nf * 3}), "
                               f"got {x.shape}")
        dt = np.dtype(dtype)
        for o in out:
            if o.shape != (nf, self.n_points, 3) or o.dtype != dt or not o.flags.c_contiguous:
                raise SurfaceError(f"outputs must be C-contiguous ({nf}, {self.n_points}, 3) "
                                   f"{dt}, got {o.shape} {o.dtype}")
        if self._stencils is not None:
            if _kernels is not None and dt == np.float32 and x.dtype == np.float64:
                for f0 in range(0, nf, _KERNEL_SUB):
                    self._kernel_batch(x, nf, f0, min(nf, f0 + _KERNEL_SUB), out, extent)
                return out
            for f0 in range(0, nf, _SUB):
                self._stencil_batch(x, nf, f0, min(nf, f0 + _SUB), dt, out, extent)
            return out
        ops = self._separable(dt)
        ws = self._batch_workspace(dt, nf)
        xc, a, p = ws["x"], ws["a"], ws["p"]                 # (3, rows, nf) each
        x3 = x.reshape(nu * nv, nf, 3)
        for c in range(3):
            np.copyto(xc[c], x3[..., c], casting="unsafe")
            spmm(ops["v0"], xc[c], a[c])
            spmm(ops["u0"], a[c], p[c])
            _coordinate_into(p[c], out[0], c)
            if extent is not None:     # bounds of every frame at once (exact: min and max)
                extent[:, 0, c] = _fold(np.minimum, p[c], ws["fold"])
                extent[:, 1, c] = _fold(np.maximum, p[c], ws["fold"])
        if len(out) < 2:
            return out
        d, su, sv = ws["d"], ws["su"], ws["sv"]
        for c in range(3):
            spmm(ops["v1"], xc[c], d[c])
            spmm(ops["u1"], a[c], su[c])
            spmm(ops["u0"], d[c], sv[c])
        nn, s = ws["n"], ws["s"]
        normal_scale(su, sv, nn, ws["t"], s)
        for c in range(3):
            nn[c] *= s
            _coordinate_into(nn[c], out[1], c)
        return out

    @cached_property
    def _stencils(self) -> tuple[Stencil, Stencil] | None:
        """The u and v bases as stencils, or None unless both directions are periodic."""
        if not all(self._periodic):
            return None
        su = make_stencil(self._bu[0].toarray(), self._bu[1].toarray())
        sv = make_stencil(np.asarray(self._bv[0]), np.asarray(self._bv[1]))
        return None if su is None or sv is None else (su, sv)

    @property
    def _padded_net_shape(self) -> tuple[int, int]:
        """The net with the stencils' wrapped rows and columns around it."""
        su, sv = self._stencils
        return self.net_shape[0] + sum(su.pad), self.net_shape[1] + sum(sv.pad)

    def _stencil_batch(self, x: np.ndarray, nf: int, f0: int, f1: int, dt: np.dtype,
                       out: tuple[np.ndarray, ...], extent: np.ndarray | None) -> None:
        """Frames ``f0 .. f1 - 1`` of :meth:`evaluate_point_major` with the stencils.

        The frames' nets are copied component-major into a padded net ``(3, b, nu + pads,
        nv + pads)`` and its wrapped rows and columns filled; the v stencils make the
        v-smoothed and v-differentiated nets over every padded row, the u stencils the points
        and both derivatives. The stencils' common scales are left out of the products and the
        points are scaled as they are written (a derivative's positive scale does not change
        the normal). ``extent`` is the scaled min and max of the unscaled points, which is
        exactly the bounds of the points written (rounding is monotonic).
        """
        nu, nv = self.net_shape
        nus, nvs = self.shape
        b = f1 - f0
        ws = self._stencil_workspace(dt, b)
        su, sv = self._stencils
        (pu0, pu1), (pv0, pv1) = su.pad, sv.pad
        xp = ws["xp"]
        np.copyto(xp[:, :, pu0:pu0 + nu, pv0:pv0 + nv],
                  x.reshape(nu, nv, nf, 3)[:, :, f0:f1].transpose(3, 2, 0, 1), casting="unsafe")
        rows = xp[:, :, pu0:pu0 + nu]                      # wrap v, then u (corners too)
        rows[..., :pv0] = rows[..., nv:nv + pv0]
        rows[..., pv0 + nv:] = rows[..., pv0:pv0 + pv1]
        xp[:, :, :pu0] = xp[:, :, nu:nu + pu0]
        xp[:, :, pu0 + nu:] = xp[:, :, pu0:pu0 + pu1]
        run_ops(ws["v0"])
        p = ws["p"]
        run_ops(ws["u0"])
        k = dt.type(su.scale[0] * sv.scale[0])
        po = out[0][f0:f1].reshape(b, nus, nvs, 3)
        for c in range(3):
            np.multiply(p[c], k, out=po[..., c])
            if extent is not None:
                flat = p[c].reshape(b, -1)
                extent[f0:f1, 0, c] = flat.min(axis=1) * k        # in dt, as the points
                extent[f0:f1, 1, c] = flat.max(axis=1) * k
        if len(out) < 2:
            return
        run_ops(ws["v1"])
        run_ops(ws["u1"])
        run_ops(ws["du"])
        normal_scale(ws["su"], ws["sv"], ws["n"], ws["t"], ws["s"],
                      out[1][f0:f1].reshape(b, nus, nvs, 3))

    def _kernel_batch(self, x: np.ndarray, nf: int, f0: int, f1: int,
                      out: tuple[np.ndarray, ...], extent: np.ndarray | None) -> None:
        """:meth:`_stencil_batch` (float64 nets, float32 outputs) by the compiled kernel
        (``_kernels.c``): the same program, the same float32 operations in the same order,
        so the same bits, in one pass over the block's nets instead of a dozen."""
        nu, nv = self.net_shape
        su, sv = self._stencils
        npu, npv = self._padded_net_shape
        b = f1 - f0
        row = self.shape[1] * 3 * b
        got = self._cache.get(("kprog",))
        if got is None:
            progs = tuple(kernel_program(st, d) for st in (sv, su) for d in (0, 1))
            got = self._cache[("kprog",)] = (progs, _kernels.stencil_window(*progs[2:]))
        progs, win = got
        work = sized_buffers(self._cache, ("kws", threading.get_ident(), b), lambda: np.empty(
            npv * 3 * b + (2 * win + 6) * row, np.float32))
        k = float(np.float32(su.scale[0] * sv.scale[0]))
        _kernels.stencil_surface(x, nu, nv, npu, npv, nf, f0, f1, *progs, k, out[0],
                                 out[1] if len(out) > 1 else None, extent, work)

    def _stencil_workspace(self, dt: np.dtype, b: int) -> dict:
        """Per-thread buffers and operation lists of :meth:`_stencil_batch` for ``b`` frames."""
        return sized_buffers(self._cache, ("sws", threading.get_ident(), dt.str, b),
                              lambda: self._make_stencil_workspace(dt, b))

    def _make_stencil_workspace(self, dt: np.dtype, b: int) -> dict:
        su, sv = self._stencils
        nus, nvs = self.shape
        npu, npv = self._padded_net_shape
        ws = {"xp": np.empty((3, b, npu, npv), dt)}
        for name in ("a", "d", "ta"):
            ws[name] = np.empty((3, b, npu, nvs), dt)
        for name in ("p", "su", "sv", "n", "tu"):
            ws[name] = np.empty((3, b, nus, nvs), dt)
        ws["t"], ws["s"] = np.empty((b, nus, nvs), dt), np.empty((b, nus, nvs), dt)
        ws["v0"] = stencil_ops(sv, 0, ws["xp"], ws["a"], ws["ta"], -1, dt)
        ws["v1"] = stencil_ops(sv, 1, ws["xp"], ws["d"], ws["ta"], -1, dt)
        ws["u0"] = stencil_ops(su, 0, ws["a"], ws["p"], ws["tu"], -2, dt)
        ws["u1"] = stencil_ops(su, 1, ws["a"], ws["su"], ws["tu"], -2, dt)
        ws["du"] = stencil_ops(su, 0, ws["d"], ws["sv"], ws["tu"], -2, dt)
        return ws

    def _separable(self, dt: np.dtype) -> dict:
        """The 1-D bases as sparse operators on point-major nets (cached per dtype)."""
        import scipy.sparse as sp

        key = ("sep", dt.str)
        ops = self._cache.get(key)
        if ops is None:
            nu, nv = self.net_shape
            nvs = self.shape[1]

            def csr(m):
                m = sp.csr_matrix(m, dtype=dt)
                m.eliminate_zeros()
                m.sort_indices()
                return m

            eye_u, eye_s = sp.identity(nu, format="csr"), sp.identity(nvs, format="csr")
            ops = {"v0": csr(sp.kron(eye_u, sp.csr_matrix(self._bv[0]))),
                   "v1": csr(sp.kron(eye_u, sp.csr_matrix(self._bv[1]))),
                   "u0": csr(sp.kron(self._bu[0], eye_s)),
                   "u1": csr(sp.kron(self._bu[1], eye_s))}
            self._cache[key] = ops
        return ops

    def _batch_workspace(self, dt: np.dtype, nf: int) -> dict:
        """Per-thread buffers of :meth:`evaluate_point_major` (two batch sizes kept)."""
        nu, nv = self.net_shape
        nvs = self.shape[1]
        n = self.n_points
        return sized_buffers(self._cache, ("bws", threading.get_ident(), dt.str, nf), lambda: {
            "x": np.empty((3, nu * nv, nf), dt), "a": np.empty((3, nu * nvs, nf), dt),
            "d": np.empty((3, nu * nvs, nf), dt), "p": np.empty((3, n, nf), dt),
            "su": np.empty((3, n, nf), dt), "sv": np.empty((3, n, nf), dt),
            "n": np.empty((3, n, nf), dt), "t": np.empty((n, nf), dt),
            "s": np.empty((n, nf), dt), "fold": np.empty(((n + 1) // 2, nf), dt)})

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
        views = [o.reshape(-1, n, 3) for o in out[: 2 if normals else 1]]
        # a batch of non-contiguous outputs may not flatten to a view: write through a copy
        views = [v if np.shares_memory(v, o) else np.empty(v.shape, o.dtype)
                 for v, o in zip(views, out)]
        ns = views[1] if normals else [None] * len(flat)
        for f in range(flat.shape[0]):
            self._evaluate_one(flat[f], normals, dtype, views[0][f], ns[f])
        for v, o in zip(views, out):
            if not np.shares_memory(v, o):
                o[...] = v.reshape(o.shape)
        return tuple(out[: 2 if normals else 1])


_SUB = 2          # frames per stencil batch: its working set (~4 MB) stays in cache
_KERNEL_SUB = 12  # frames per call of the compiled kernel (~5 MB of smoothed rows here)


@dataclass(frozen=True)
class _Axis:
    """One direction of a tessellation as small dense products on windows of a padded CV axis.

    Padded CV ``r`` is CV ``src[r]`` (periodic wrap). Sample block ``p`` is rows
    ``p*s .. p*s+s-1``; its rows ``r0 .. r1-1`` (a *group*) depend only on the padded CVs
    ``p*stride + c0 .. p*stride + c0 + w - 1``, with weights ``w0[p]``/``w1[p]``
    ``(r1 - r0, w)`` (basis, derivative). A basis without that structure is one block and one
    group spanning every CV.
    """

    src: np.ndarray
    stride: int
    blocks: int
    s: int
    groups: tuple[tuple[int, int, int, np.ndarray, np.ndarray], ...]   # (r0, r1, c0, w0, w1)


def _make_axis(b0: np.ndarray, b1: np.ndarray, patches: int, periodic: bool) -> _Axis:
    n_s, n_cv = b0.shape
    best = None
    if periodic and patches >= 1 and n_s % patches == 0 and n_cv % patches == 0:
        s, m = n_s // patches, n_cv // patches
        for g in range(1, min(6, s) + 1):
            cut = np.linspace(0, s, g + 1).round().astype(int)
            axis = _grouped_axis(b0, b1, patches, s, m, list(zip(cut[:-1], cut[1:])))
            if axis is None:
                break
            cost = sum((r1 - r0) * w0.shape[2] for r0, r1, _, w0, _ in axis.groups) + 2 * s * g
            if best is None or cost < best[0]:
                best = (cost, axis)
    if best is not None:
        return best[1]
    return _Axis(np.arange(n_cv), 0, 1, n_s, ((0, n_s, 0, b0[None], b1[None]),))


def _grouped_axis(b0: np.ndarray, b1: np.ndarray, patches: int, s: int, m: int,
                  cuts: list[tuple[int, int]]) -> _Axis | None:
    """The grouped form of a periodic basis, or None if a window would wrap onto itself."""
    n_s, n_cv = b0.shape
    rows, cols = np.nonzero((b0 != 0) | (b1 != 0))
    rel = (cols - (rows // s) * m + n_cv // 2) % n_cv - n_cv // 2
    phase = rows % s
    if not len(rel):
        return None
    lo = int(rel.min())
    groups, hi = [], lo
    rr = np.arange(n_s).reshape(patches, s)
    back0, back1 = np.zeros_like(b0), np.zeros_like(b1)
    for r0, r1 in cuts:
        sel = (phase >= r0) & (phase < r1)
        if not sel.any():
            return None
        glo, ghi = int(rel[sel].min()), int(rel[sel].max())
        w = ghi - glo + 1
        if w > n_cv:
            return None
        win = (np.arange(patches)[:, None] * m + glo + np.arange(w)) % n_cv
        ri = rr[:, r0:r1, None]
        w0, w1 = b0[ri, win[:, None, :]], b1[ri, win[:, None, :]]
        back0[ri, win[:, None, :]] = w0
        back1[ri, win[:, None, :]] = w1
        groups.append((int(r0), int(r1), glo - lo, w0, w1))
        hi = max(hi, ghi)
    if not (np.array_equal(back0, b0) and np.array_equal(back1, b1)):
        return None
    src = (lo + np.arange((patches - 1) * m + hi - lo + 1)) % n_cv
    return _Axis(src, m, patches, s, tuple(groups))


def _strided(base: np.ndarray, offset: int, shape: tuple, strides: tuple) -> np.ndarray:
    """A view of the C-contiguous ``base`` (offset and strides in elements; bounds-checked)."""
    isz = base.itemsize
    return np.ndarray(shape, base.dtype, buffer=base, offset=offset * isz,
                      strides=tuple(st * isz for st in strides))


def _v_products(av: _Axis, xp: np.ndarray, z: np.ndarray, deriv: int, dt: np.dtype) -> list:
    """Products contracting the padded net ``xp (3, npu, npv)`` along v into
    ``z (3, npu, nvs)``: per group, ``(blocks, rows, w) @ (blocks, w, r1 - r0)``."""
    rows, npv = xp.shape[0] * xp.shape[1], xp.shape[2]
    nvs = z.shape[2]
    out = []
    for r0, r1, c0, w0, w1 in av.groups:
        wt = np.ascontiguousarray((w1 if deriv else w0).transpose(0, 2, 1), dtype=dt)
        win = _strided(xp, c0, (av.blocks, rows, wt.shape[1]), (av.stride, npv, 1))
        dst = _strided(z, r0, (av.blocks, rows, r1 - r0), (av.s, nvs, 1))
        out.append((np.matmul, win, wt, dst))
    return out


def _u_products(au: _Axis, z: np.ndarray, zs: tuple[int, int, int, int], o: np.ndarray | None,
                os_: tuple[int, int], deriv: int, dt: np.dtype) -> list:
    """Products contracting along u. ``z`` holds ``k`` slabs of rows of ``cols`` contiguous
    values, ``zs = (k, slab stride, row stride, cols)`` in elements; ``o`` the output slabs
    (``os_ = (slab stride, row stride)``). Per group: ``(blocks, r1 - r0, w) @ (k, blocks, w,
    cols)``. With ``o`` None the caller makes the output views (:func:`_u_output`)."""
    k, zslab, zrow, cols = zs
    out = []
    for r0, r1, c0, w0, w1 in au.groups:
        w = np.ascontiguousarray(w1 if deriv else w0, dtype=dt)
        win = _strided(z, c0 * zrow, (k, au.blocks, w.shape[2], cols),
                       (zslab, au.stride * zrow, zrow, 1))
        dst = None if o is None else _u_output(au, o, os_, k, cols, r0, r1)
        out.append((np.matmul, w, win, dst))
    return out


def _u_output(au: _Axis, o: np.ndarray, os_: tuple[int, int], k: int, cols: int, r0: int,
              r1: int) -> np.ndarray:
    oslab, orow = os_
    return _strided(o, r0 * orow, (k, au.blocks, r1 - r0, cols), (oslab, au.s * orow, orow, 1))


def _fold(op: np.ufunc, a: np.ndarray, tmp: np.ndarray) -> np.ndarray:
    """``op`` (``np.minimum``/``np.maximum``) over the rows of ``a (m, c)``, by halving: long
    contiguous passes instead of ``m`` short ones (``tmp``: ``((m + 1) // 2, c)`` scratch)."""
    cur, m = a, a.shape[0]
    while m > 1:
        h = m // 2
        op(cur[:h], cur[h:2 * h], out=tmp[:h])
        if m % 2:
            op(tmp[0], cur[2 * h], out=tmp[0])
        cur, m = tmp, h
    return cur[0]


def _coordinate_into(src: np.ndarray, dst: np.ndarray, c: int) -> None:
    """``dst[f, i, c] = src[i, f]``: one coordinate ``(n, nf)`` into frame-major ``(nf, n, 3)``."""
    n, nf = src.shape
    np.copyto(dst.reshape(nf, n, 3)[:, :, c], src.T)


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
                        quads.ravel(), level, (bu.n_cv, bv.n_cv), bu_m, bv_m,
                        hs.patch_dims, hs.periodic)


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
