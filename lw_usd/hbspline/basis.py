"""One-dimensional uniform cubic B-spline bases: periodic (closed) and clamped (open).

Conventions (see ``docs/hbspline.md``): parameters are in level-0 patch units; a basis has knot
spacing ``h``; a periodic basis with ``n`` control vertices has ``n`` spans over ``[0, n h)`` and CV
``i`` has its node (Greville abscissa) at ``i h``; a clamped basis with ``m`` spans has ``m + 3``
CVs, quadruple end knots, domain ``[0, m h]`` and Greville nodes
``(t[i+1] + t[i+2] + t[i+3]) / 3``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from lw_usd.errors import SurfaceError

if TYPE_CHECKING:   # scipy is imported where a sparse matrix is made (it costs ~0.13 s)
    import scipy.sparse as sp

__all__ = ["UniformBasis", "make_basis", "cubic_weights", "design_matrix", "evaluate_net"]


def cubic_weights(x: np.ndarray, deriv: int = 0) -> np.ndarray:
    """Uniform cubic B-spline segment weights.

    Parameters
    ----------
    x : (n,) float64 in [0, 1]
        Local parameter inside a span.
    deriv : {0, 1, 2}
        Derivative order with respect to ``x``.

    Returns
    -------
    (n, 4) float64
        Weights of the CVs ``s-1, s, s+1, s+2`` of span ``s``.
    """
    x = np.asarray(x, dtype=np.float64)
    if deriv == 0:
        x2 = x * x
        x3 = x2 * x
        y = 1 - x
        # products, not ``** 3``: numpy's power is CPU-dispatched (AVX-512 rounds it
        # differently), multiplication is exact IEEE everywhere (lw_usd.hbspline.portable)
        w = np.stack([y * y * y, 3 * x3 - 6 * x2 + 4, -3 * x3 + 3 * x2 + 3 * x + 1, x3], -1)
        return w / 6.0
    if deriv == 1:
        x2 = x * x
        w = np.stack([-(1 - x) ** 2, 3 * x2 - 4 * x, -3 * x2 + 2 * x + 1, x2], -1)
        return w / 2.0
    if deriv == 2:
        return np.stack([1 - x, 3 * x - 2, -3 * x + 1, x], -1)
    raise SurfaceError(f"derivative order must be 0, 1 or 2, got {deriv}")


def _cox_de_boor(knots: np.ndarray, t: np.ndarray, deriv: int) -> tuple[np.ndarray, np.ndarray]:
    """Cubic basis on a general knot vector: span index and (n, 4) weights (vectorized)."""
    k = 3
    n_cv = len(knots) - k - 1
    span = np.searchsorted(knots, t, side="right") - 1
    span = np.clip(span, k, n_cv - 1)
    # de Boor triangle for all values at once, order 0..3
    n = len(t)
    N = np.zeros((n, k + 1, k + 1))  # N[:, p, r] basis of degree p, local index r
    N[:, 0, 0] = 1.0
    left = np.empty((n, k + 1))
    right = np.empty((n, k + 1))
    for j in range(1, k + 1):
        left[:, j] = t - knots[span + 1 - j]
        right[:, j] = knots[span + j] - t
        saved = np.zeros(n)
        for r in range(j):
            den = right[:, r + 1] + left[:, j - r]
            tmp = np.divide(N[:, j - 1, r], den, out=np.zeros(n), where=den != 0)
            N[:, j, r] = saved + right[:, r + 1] * tmp
            saved = left[:, j - r] * tmp
        N[:, j, j] = saved
    if deriv == 0:
        return span - k, N[:, k, :]
    # derivatives from lower-degree bases
    out = N[:, k - deriv, : k - deriv + 1].copy()
    for p in range(k - deriv + 1, k + 1):
        new = np.zeros((n, p + 1))
        for r in range(p + 1):
            if r > 0:
                i = span - p + r
                den = knots[i + p] - knots[i]
                new[:, r] += np.divide(p * out[:, r - 1], den, out=np.zeros(n), where=den != 0)
            if r < p:
                i = span - p + r + 1
                den = knots[i + p] - knots[i]
                new[:, r] -= np.divide(p * out[:, r], den, out=np.zeros(n), where=den != 0)
        out = new
    return span - k, out


@dataclass(frozen=True)
class UniformBasis:
    """A uniform cubic B-spline basis along one direction (build with :func:`make_basis`).

    Attributes
    ----------
    n_cv : int        number of control vertices
    periodic : bool   closed (indices wrap) or clamped (quadruple end knots)
    h : float         knot spacing in level-0 patch units
    """

    n_cv: int
    periodic: bool
    h: float

    @property
    def n_spans(self) -> int:
        return self.n_cv if self.periodic else self.n_cv - 3

    @property
    def length(self) -> float:
        """Length of the parameter domain, level-0 patch units."""
        return self.n_spans * self.h

    @cached_property
    def knots(self) -> np.ndarray:
        """Clamped knot vector ``(n_cv + 4,)`` (periodic bases do not need one)."""
        m = self.n_spans
        inner = np.arange(m + 1) * self.h
        return np.concatenate([[0.0] * 3, inner, [inner[-1]] * 3])

    def nodes(self) -> np.ndarray:
        """Node (Greville abscissa) of every CV, ``(n_cv,)`` float64."""
        if self.periodic:
            return np.arange(self.n_cv) * self.h
        t = self.knots
        return (t[1:-3] + t[2:-2] + t[3:-1]) / 3.0

    def locate(self, t: np.ndarray, deriv: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """CV indices ``(n, 4)`` int64 and weights ``(n, 4)`` float64 of the basis at ``t``.

        Derivatives are with respect to the parameter in level-0 patch units.
        """
        t = np.asarray(t, dtype=np.float64).ravel()
        if not np.all(np.isfinite(t)):
            raise SurfaceError("parameters must be finite")
        if self.periodic:
            s = t / self.h
            s = np.mod(s, self.n_cv)
            span = np.floor(s).astype(np.int64)
            span = np.minimum(span, self.n_cv - 1)
            x = s - span
            w = cubic_weights(x, deriv) / self.h**deriv
            idx = (span[:, None] + np.arange(-1, 3)[None, :]) % self.n_cv
            return idx, w
        lo, hi = 0.0, self.length
        if np.any((t < lo - 1e-9) | (t > hi + 1e-9)):
            raise SurfaceError(
                f"parameter outside the clamped domain [{lo}, {hi}]: "
                f"got range [{t.min()}, {t.max()}]"
            )
        first, w = _cox_de_boor(self.knots, np.clip(t, lo, hi), deriv)
        idx = first[:, None] + np.arange(4)[None, :]
        return idx, w

    def design(self, t: np.ndarray, deriv: int = 0) -> sp.csr_matrix:
        """Sparse collocation matrix ``(len(t), n_cv)``: row r holds the basis at ``t[r]``."""
        import scipy.sparse as sp

        idx, w = self.locate(t, deriv)
        rows = np.repeat(np.arange(idx.shape[0]), 4)
        m = sp.csr_matrix((w.ravel(), (rows, idx.ravel())), shape=(idx.shape[0], self.n_cv))
        m.sum_duplicates()
        return m

    def refined(self) -> UniformBasis:
        """The midpoint-refined basis (half the knot spacing)."""
        if self.periodic:
            return UniformBasis(2 * self.n_cv, True, self.h / 2)
        return UniformBasis(2 * self.n_spans + 3, False, self.h / 2)

    def refinement_matrix(self) -> sp.csr_matrix:
        """Sparse ``(fine.n_cv, n_cv)`` operator: fine CVs that reproduce the same curve.

        Periodic: the Lane–Riesenfeld masks ``(1, 6, 1)/8`` (vertex) and ``(1, 1)/2`` (edge).
        Clamped: exact knot insertion, computed by collocation at the fine Greville nodes.
        """
        import scipy.sparse as sp

        n = self.n_cv
        if self.periodic:
            i = np.arange(n)
            rows = np.concatenate([2 * i, 2 * i, 2 * i, 2 * i + 1, 2 * i + 1])
            cols = np.concatenate([(i - 1) % n, i, (i + 1) % n, i, (i + 1) % n])
            vals = np.concatenate([np.full(n, 1 / 8), np.full(n, 6 / 8), np.full(n, 1 / 8),
                                   np.full(n, 1 / 2), np.full(n, 1 / 2)])
            m = sp.csr_matrix((vals, (rows, cols)), shape=(2 * n, n))
            m.sum_duplicates()
            return m
        fine = self.refined()
        g = fine.nodes()
        a = fine.design(g).toarray()
        b = self.design(g).toarray()
        r = np.linalg.solve(a, b)
        r[np.abs(r) < 1e-13] = 0.0
        return sp.csr_matrix(r)


def make_basis(n_spans: int, *, periodic: bool = True, h: float = 1.0) -> UniformBasis:
    """Build a basis with ``n_spans`` spans of width ``h`` (periodic: ``n_spans`` CVs)."""
    if not isinstance(n_spans, (int, np.integer)) or n_spans < (3 if periodic else 1):
        raise SurfaceError(
            f"a {'periodic' if periodic else 'clamped'} cubic basis needs at least "
            f"{3 if periodic else 1} spans, got {n_spans!r}"
        )
    if not h > 0:
        raise SurfaceError(f"knot spacing must be > 0, got {h}")
    n_cv = int(n_spans) if periodic else int(n_spans) + 3
    return UniformBasis(n_cv, bool(periodic), float(h))


def design_matrix(bu: UniformBasis, bv: UniformBasis, uv: np.ndarray,
                  deriv: tuple[int, int] = (0, 0)) -> sp.csr_matrix:
    """Sparse tensor-product collocation matrix ``(n, bu.n_cv * bv.n_cv)`` at ``uv (n, 2)``.

    Row ``r`` holds the 16 basis values (or derivatives ``deriv``) at ``uv[r]``; columns are the
    row-major CV indices ``i * bv.n_cv + j``.
    """
    import scipy.sparse as sp

    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    iu, wu = bu.locate(uv[:, 0], deriv[0])
    iv, wv = bv.locate(uv[:, 1], deriv[1])
    n = len(uv)
    idx = (iu[:, :, None] * bv.n_cv + iv[:, None, :]).reshape(n, 16)
    w = (wu[:, :, None] * wv[:, None, :]).reshape(n, 16)
    m = sp.csr_matrix((w.ravel(), (np.repeat(np.arange(n), 16), idx.ravel())),
                      shape=(n, bu.n_cv * bv.n_cv))
    m.sum_duplicates()
    return m


def evaluate_net(net: np.ndarray, uv: np.ndarray, *, periodic: tuple[bool, bool] = (True, True),
                 level: int = 0, deriv: tuple[int, int] = (0, 0)) -> np.ndarray:
    """Evaluate the B-spline surface of one net at scattered parameters.

    Parameters
    ----------
    net : (nu_k, nv_k, 3) float64   control net of level ``level``
    uv : (n, 2) float64             parameters, level-0 patch units
    deriv : (du, dv)                derivative orders (0..2 each)

    Returns
    -------
    (n, 3) float64
    """
    net = np.asarray(net, dtype=np.float64)
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    h = 2.0 ** -level
    bu = UniformBasis(net.shape[0], periodic[0], h) if periodic[0] else \
        make_basis((net.shape[0] - 3), periodic=False, h=h)
    bv = UniformBasis(net.shape[1], periodic[1], h) if periodic[1] else \
        make_basis((net.shape[1] - 3), periodic=False, h=h)
    iu, wu = bu.locate(uv[:, 0], deriv[0])
    iv, wv = bv.locate(uv[:, 1], deriv[1])
    g = net[iu[:, :, None], iv[:, None, :]]            # (n, 4, 4, 3)
    return np.einsum("na,nb,nabc->nc", wu, wv, g)
