"""Contraction of the muscles of one level: stacked fields, types I-III, interaction.

All muscles of a level are stacked into one set of (muscle, vertex) entries sorted by vertex;
a frame is a few sparse products (node points, derivatives, muscle ends) and a few dozen
vectorized operations over the entries, whatever the number of muscles. See
:mod:`lw_usd.muscles.rig` for the order of operations and ``docs/muscles.md`` for the model.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from lw_usd.errors import MuscleError
from lw_usd.hbspline import HierarchicalSurface, spmm
from lw_usd.hbspline.portable import matmul, norm
from lw_usd.muscles.closure import rotate_entries
from lw_usd.muscles.fields import MAX_SHORTENING, MuscleField, node_parameters
from lw_usd.muscles.model import Muscle

if TYPE_CHECKING:   # scipy is imported where a sparse matrix is made (it costs ~0.13 s)
    import scipy.sparse as sp

__all__ = [
    "TYPE_III_MAX_STRETCH",
    "LevelPlan",
    "thickening",
    "combine_displacements",
    "build_level_plan",
    "subset_plan",
    "level_displacements",
    "interact",
    "plan_workspace",
    "workspace_views",
    "calibrate_level",
    "basis_rows",
]

#: Type III keeps the pull's length after projecting it on the tangent plane, but never
#: stretches the projection by more than this factor (pulls nearly along the normal)
TYPE_III_MAX_STRETCH = 3.0
_TINY = 1e-30


def thickening(activation: np.ndarray) -> np.ndarray:
    """Relative thickening ``0.25 a / (1 - 0.25 a)`` of a muscle at activation ``a``.

    Constant volume with the width held by the surrounding tissue: thickness ~ 1 / length, and
    the length is ``(1 - 0.25 a) L``; 0 at rest, 1/3 at full contraction.
    """
    s = MAX_SHORTENING * np.asarray(activation, dtype=np.float64)
    return s / (1.0 - s)


def combine_displacements(d: np.ndarray, axis: int = 0) -> np.ndarray:
    """The paper's interaction rule over the muscle ``axis`` of ``d (..., M, ..., 3)``.

    Direction of the vector sum, length ``min(largest single length, length of the sum)``;
    zero where the sum is zero. Independent of the order of the muscles.
    """
    d = np.asarray(d, dtype=np.float64)
    total = d.sum(axis=axis)
    largest = np.linalg.norm(d, axis=-1).max(axis=axis)
    length = np.linalg.norm(total, axis=-1)
    scale = np.minimum(largest, length) / np.maximum(length, _TINY)
    return total * scale[..., None]


def basis_rows(hs: HierarchicalSurface, k: int, uv: np.ndarray, deriv=(0, 0)) -> sp.csr_matrix:
    """Sparse ``(n, n_k)`` evaluation of the level-k surface at scattered ``uv (n, 2)``."""
    import scipy.sparse as sp

    bu, bv = hs.bases[k]
    iu, wu = bu.locate(uv[:, 0], deriv[0])
    iv, wv = bv.locate(uv[:, 1], deriv[1])
    nv = bv.n_cv
    cols = (iu[:, :, None] * nv + iv[:, None, :]).reshape(len(uv), 16)
    vals = (wu[:, :, None] * wv[:, None, :]).reshape(len(uv), 16)
    rows = np.repeat(np.arange(len(uv)), 16)
    m = sp.csr_matrix((vals.ravel(), (rows, cols.ravel())), shape=(len(uv), bu.n_cv * nv))
    m.sum_duplicates()
    m.eliminate_zeros()              # at a node a cubic has 3 weights, not 4
    return m


@dataclass(frozen=True)
class LevelPlan:
    """All muscles of one level, stacked: entries are (muscle, vertex) pairs sorted by vertex."""

    level: int
    muscles: np.ndarray          # (Mk,) indices into the rig's muscles
    vertices: np.ndarray         # (nU,) flat level-k vertex indices touched by any muscle
    starts: np.ndarray           # (nU,) first entry of each vertex
    ent_vertex: np.ndarray       # (E,) index into ``vertices``
    ent_muscle: np.ndarray       # (E,) index into ``muscles``
    w_target: np.ndarray         # (E, 1, 1)
    w_axis: np.ndarray
    w_linear: np.ndarray         # already divided by L
    bulge: np.ndarray            # (E, 1) Type I profile
    type_i: np.ndarray           # (E, 1) 0/1
    type_ii_sign: np.ndarray     # (E, 1) 0 / +1 / -1 (pinned flattens)
    type_iii: np.ndarray         # (E, 1) bool
    stencil: sp.csr_matrix       # (3 nU, n_k) position, d/du, d/dv at the touched vertices
    ends: tuple[tuple[int, sp.csr_matrix, np.ndarray], ...]   # (level, rows, slots of 2 Mk)
    target_ratio: np.ndarray     # (Mk, 1, 1)
    #: Type III sphincters (lw_usd.muscles.closure): their entries, rotation at activation 1
    #: (E_r, 1) and pivots in the nodes' frames (E_r, 3)
    rot_entries: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    rot_phi: np.ndarray = field(default_factory=lambda: np.zeros((0, 1)))
    rot_pivot: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @cached_property
    def has_axis(self) -> bool:
        return bool(np.any(self.w_axis))

    @cached_property
    def has_type_i(self) -> bool:
        return bool(np.any(self.type_i))

    @cached_property
    def has_type_ii(self) -> bool:
        return bool(np.any(self.type_ii_sign))

    @cached_property
    def has_type_iii(self) -> bool:
        return bool(np.any(self.type_iii))

    @cached_property
    def type_iii_entries(self) -> np.ndarray:
        return np.flatnonzero(self.type_iii[:, 0])

    @cached_property
    def type_i_bulge(self) -> np.ndarray:
        return self.type_i * self.bulge


def _workspace_rows(plan: LevelPlan) -> dict[str, tuple[int, bool]]:
    """Rows of each buffer of :func:`plan_workspace`, and whether it holds 3-vectors."""
    e, nu, mk = len(plan.ent_vertex), len(plan.vertices), len(plan.muscles)
    rows = {"N": (nu, True), "total": (nu, True), "largest": (nu, False),
            "length": (nu, False), "target": (mk, True), "axis": (mk, True),
            "ends": (2 * mk, True), "end_rows": (2 * mk, True)}
    rows.update({name: (e, True) for name in ("pull", "normal", "out")})
    rows.update({name: (e, False) for name in ("s1", "s2", "s3", "s4")})
    return rows


def plan_workspace(plan: LevelPlan, nf: int) -> dict[str, np.ndarray]:
    """Preallocated buffers for :func:`level_displacements` over ``nf`` frames."""
    ws = {"PD": np.empty((3 * len(plan.vertices), nf * 3))}
    for name, (rows, vec) in _workspace_rows(plan).items():
        ws[name] = np.empty((rows, nf, 3) if vec else (rows, nf))
    return ws


def workspace_views(ws: dict[str, np.ndarray], plan: LevelPlan) -> dict[str, np.ndarray]:
    """The buffers of a subset ``plan`` (:func:`subset_plan`) as the leading rows of its full
    plan's workspace ``ws`` (same number of frames): however many sets of active muscles a
    take goes through, a level keeps one workspace, touched once."""
    out = {"PD": ws["PD"][: 3 * len(plan.vertices)]}
    for name, (rows, _) in _workspace_rows(plan).items():
        if rows > len(ws[name]):
            raise MuscleError(f"workspace_views: {name} needs {rows} rows, the workspace "
                              f"has {len(ws[name])}")
        out[name] = ws[name][:rows]
    return out


def interact(d: np.ndarray, starts: np.ndarray, ws: dict[str, np.ndarray]) -> np.ndarray:
    """Combine per-entry displacements ``(E, F, 3)`` sorted by vertex into ``(nU, F, 3)``.

    The result lives in ``ws["total"]`` (overwritten by the next call).
    """
    total, largest, length, lens = ws["total"], ws["largest"], ws["length"], ws["s1"]
    np.add.reduceat(d, starts, axis=0, out=total)
    _norm(d, lens)
    np.maximum.reduceat(lens, starts, axis=0, out=largest)
    _norm(total, length)
    np.minimum(largest, length, out=largest)
    np.maximum(length, _TINY, out=length)
    largest /= length
    total *= largest[..., None]
    return total


def _norm(v: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Lengths of the vectors ``v (..., 3)`` into ``out (...)``."""
    np.einsum("...i,...i->...", v, v, out=out)
    return np.sqrt(out, out=out)


def _cross_into(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> np.ndarray:
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def level_displacements(plan: LevelPlan, xs, a: np.ndarray, gains: np.ndarray,
                        bulge_gains: np.ndarray, ws: dict[str, np.ndarray], nf: int,
                        pull_only: bool = False) -> np.ndarray:
    """Per-entry displacements ``(E, F, 3)`` of the muscles of one level.

    Parameters
    ----------
    xs : per-level nets, each ``(n_j, F * 3)`` point-major (``xs[j]`` for every level ``j``
        up to ``plan.level``)
    a : (Mk, F) activations of the level's muscles
    gains, bulge_gains : (Mk,) cm
    ws : buffers from :func:`plan_workspace`; the result is ``ws["out"]``
    pull_only : leave out the Type I/II normal terms (the calibration measures the pull alone)
    """
    xk = xs[plan.level]
    nu = len(plan.vertices)
    p, su, sv = spmm(plan.stencil, xk, ws["PD"]).reshape(3, nu, nf, 3)
    n = _cross_into(su, sv, ws["N"])
    s1, s2, s4 = ws["s1"], ws["s2"], ws["s4"]
    ln = _norm(n, s1[:nu])
    np.maximum(ln, _TINY, out=ln)
    n /= ln[..., None]
    # the muscles' ends on their levels' current surfaces, targets and axes
    ends, scratch = ws["ends"], ws["end_rows"]
    for j, rows, slots in plan.ends:      # scipy's sums, without its per-call overhead
        got = scratch[: rows.shape[0]]
        spmm(rows, xs[j], got.reshape(rows.shape[0], nf * 3))
        ends[slots] = got
    mk = len(plan.muscles)
    ea, eb = ends[:mk], ends[mk:]
    axis, target = ws["axis"], ws["target"]
    np.subtract(eb, ea, out=axis)
    np.multiply(axis, plan.target_ratio, out=target)
    target += ea
    la = _norm(axis, s1[:mk])
    np.maximum(la, _TINY, out=la)
    axis /= la[..., None]
    em, ev = plan.ent_muscle, plan.ent_vertex
    pull, normal, out = ws["pull"], ws["normal"], ws["out"]
    # pull = a * gain * (w_target unit(T - P) + w_linear (T - P) / L + w_axis e)
    np.take(target, em, axis=0, out=pull, mode="clip")
    np.take(p, ev, axis=0, out=out, mode="clip")
    pull -= out
    dist = _norm(pull, s1)
    np.maximum(dist, _TINY, out=dist)
    np.divide(plan.w_target[:, :, 0], dist, out=s1)
    s1 += plan.w_linear[:, :, 0]
    pull *= s1[..., None]
    if plan.has_axis:
        np.take(axis, em, axis=0, out=out, mode="clip")
        out *= plan.w_axis
        pull += out
    np.take(a * gains[:, None], em, axis=0, out=s2, mode="clip")
    pull *= s2[..., None]
    np.take(n, ev, axis=0, out=normal, mode="clip")
    # the displacement is ``out + h n``: ``out`` is the pull (Type III: its tangential part,
    # stretched back towards the pull's length), ``h`` the normal term: bulge (I), |pull| (II).
    # Each entry's arithmetic depends only on its own muscle's kind, never on which other
    # muscles share the plan (so a plan restricted to the active muscles gives the same bits)
    h = s4
    out[...] = pull
    h[...] = 0.0
    if plan.has_type_iii:
        iii = plan.type_iii_entries
        pi, ni = pull[iii], normal[iii]
        pn = np.einsum("efi,efi->ef", pi, ni)
        tang = pi - ni * pn[..., None]
        plen = np.sqrt(np.einsum("efi,efi->ef", pi, pi))
        tlen = np.maximum(np.sqrt(np.einsum("efi,efi->ef", tang, tang)), _TINY)
        ratio = np.minimum(plen / tlen, TYPE_III_MAX_STRETCH)
        tang *= ratio[..., None]
        out[iii] = tang
    if not pull_only:
        if plan.has_type_i:
            np.take(thickening(a) * bulge_gains[:, None], em, axis=0, out=s2, mode="clip")
            s2 *= plan.type_i_bulge
            h += s2
        if plan.has_type_ii:
            _norm(pull, s1)
            np.multiply(s1, plan.type_ii_sign, out=s2)            # |pull| with the sign
            h += s2
    normal *= h[..., None]
    out += normal
    if len(plan.rot_entries) and not pull_only:
        rot = plan.rot_entries
        em_r, ev_r = em[rot], ev[rot]
        theta = a[em_r] * plan.rot_phi
        out[rot] += rotate_entries(su[ev_r], sv[ev_r], axis[em_r], theta, plan.rot_pivot)
    return out


def subset_plan(plan: LevelPlan, keep: np.ndarray) -> LevelPlan:
    """The plan of the muscles ``keep`` ``(Mk,) bool`` of ``plan`` alone (same entry order).

    Every kept entry, vertex row, stencil row and end row is the one of ``plan``, so
    :func:`level_displacements` and :func:`interact` give the same values for them; the
    vertices touched only by dropped muscles (inactive ones: they displace nothing) are left
    out.
    """
    keep = np.asarray(keep, dtype=bool)
    mk = len(plan.muscles)
    new_index = np.cumsum(keep) - 1
    sel = keep[plan.ent_muscle]
    ent_v = plan.ent_vertex[sel]
    used, starts, inv = np.unique(ent_v, return_index=True, return_inverse=True)
    nu = len(plan.vertices)
    rows = np.concatenate([used, nu + used, 2 * nu + used])
    ends = []
    mk2 = int(keep.sum())
    for lev, erows, slots in plan.ends:
        j, side = slots % mk, slots // mk
        ok = keep[j]
        if ok.any():
            ends.append((lev, erows[np.flatnonzero(ok)], side[ok] * mk2 + new_index[j[ok]]))
    return LevelPlan(plan.level, plan.muscles[keep], plan.vertices[used],
                     starts.astype(np.int64), inv.astype(np.int64).ravel(),
                     new_index[plan.ent_muscle[sel]].astype(np.int64),
                     plan.w_target[sel], plan.w_axis[sel], plan.w_linear[sel], plan.bulge[sel],
                     plan.type_i[sel], plan.type_ii_sign[sel], plan.type_iii[sel],
                     plan.stencil[rows], tuple(ends), plan.target_ratio[keep],
                     *_subset_rotation(plan, sel))


def _subset_rotation(plan: LevelPlan, sel: np.ndarray):
    """The rotation entries of :func:`subset_plan` (``sel`` the kept entries, in order)."""
    new_entry = np.cumsum(sel) - 1
    kept = sel[plan.rot_entries]
    return (new_entry[plan.rot_entries[kept]].astype(np.int64), plan.rot_phi[kept],
            plan.rot_pivot[kept])


def build_level_plan(hs: HierarchicalSurface, k: int, idx: list[int],
                     muscles: Sequence[Muscle], fields: list[MuscleField],
                     lengths: np.ndarray) -> LevelPlan:
    """Stack the fields of the level-k muscles ``idx`` into one :class:`LevelPlan`."""
    import scipy.sparse as sp

    mk = len(idx)
    ent_v, ent_m, wt, wa, wl, bu, ti, t2, t3 = ([] for _ in range(9))
    for j, (mi, f) in enumerate(zip(idx, fields)):
        m = muscles[mi]
        e = len(f.vertices)
        ent_v.append(f.vertices)
        ent_m.append(np.full(e, j))
        wt.append(f.w_target)
        wa.append(f.w_axis)
        wl.append(f.w_linear / lengths[mi])
        bu.append(f.bulge)
        ti.append(np.full(e, m.contraction == "typeI", dtype=np.float64))
        sign = -1.0 if m.kind == "pinned" else 1.0
        t2.append(np.full(e, sign if m.contraction == "typeII" else 0.0))
        t3.append(np.full(e, m.contraction == "typeIII"))
    ent_v = np.concatenate(ent_v)
    # sort by vertex, then by muscle name: sums are bitwise independent of the muscle order
    rank = np.argsort(np.argsort([muscles[mi].name for mi in idx], kind="stable"))
    order = np.lexsort((rank[np.concatenate(ent_m)], ent_v))
    ent_v = ent_v[order]
    verts, starts, inv = np.unique(ent_v, return_index=True, return_inverse=True)

    def col(parts, dims=2):
        arr = np.concatenate(parts)[order]
        return arr.reshape(-1, *([1] * (dims - 1)))

    nodes = node_parameters(hs, k)[verts]
    stencil = sp.vstack([basis_rows(hs, k, nodes), basis_rows(hs, k, nodes, (1, 0)),
                         basis_rows(hs, k, nodes, (0, 1))], format="csr")
    # end points, grouped by the level whose surface carries them
    slots_by_level: dict[int, list[tuple[int, np.ndarray]]] = {}
    for j, f in enumerate(fields):
        for s in range(2):
            slots_by_level.setdefault(f.ends_level[s], []).append((s * mk + j, f.ends_uv[s]))
    ends = []
    for lev, items in sorted(slots_by_level.items()):
        slots = np.array([s for s, _ in items])
        uv = np.array([u for _, u in items])
        ends.append((lev, basis_rows(hs, lev, uv), slots))
    tr = np.array([f.target_ratio for f in fields]).reshape(mk, 1, 1)
    phi = np.concatenate([f.closure.phi if f.closure is not None else np.zeros(len(f.vertices))
                          for f in fields])[order]
    piv = np.concatenate([f.closure.pivot if f.closure is not None
                          else np.zeros((len(f.vertices), 3)) for f in fields])[order]
    rotating = np.concatenate([np.full(len(f.vertices), f.closure is not None)
                               for f in fields])[order]
    rot = np.flatnonzero(rotating).astype(np.int64)
    return LevelPlan(k, np.asarray(idx), verts, starts.astype(np.int64), inv.astype(np.int64),
                     np.concatenate(ent_m)[order].astype(np.int64),
                     col(wt, 3), col(wa, 3), col(wl, 3), col(bu), col(ti), col(t2),
                     col(t3).astype(bool), stencil, tuple(ends), tr,
                     rot, phi[rot].reshape(-1, 1), np.ascontiguousarray(piv[rot]))


def calibrate_level(hs: HierarchicalSurface, plan: LevelPlan, neutral: list[np.ndarray],
                    muscles: Sequence[Muscle], fields: Sequence[MuscleField],
                    lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pull gains and Type I bulge gains ``(Mk,)`` of one level, on the neutral surface.

    The pull gain makes each muscle's pull at its reference point (on its level's surface)
    the normalized travel; the bulge gain makes the Type I bulge at the insertion
    ``skin_thickness * L`` per unit thickening.
    """
    k = plan.level
    mk = len(muscles)
    xs = [n.reshape(-1, 3) for n in neutral]
    d = level_displacements(plan, xs, np.ones((mk, 1)), np.ones(mk), np.zeros(mk),
                            plan_workspace(plan, 1), 1, pull_only=True)[:, 0].copy()
    gains = np.ones(mk)
    bulge = np.zeros(mk)
    verts = plan.vertices[plan.ent_vertex]
    for j, (m, f) in enumerate(zip(muscles, fields)):
        if f.closure is not None:      # a rotation in radians: nothing to calibrate
            continue
        sel = plan.ent_muscle == j
        ref = basis_rows(hs, k, f.ref_uv[None])
        w = np.asarray(ref[:, verts[sel]].todense()).ravel()
        moved = norm(matmul(w, d[sel]))
        if f.ref_travel < 0:      # sphincter: contract the reference ring by 25%
            centre = basis_rows(hs, k, f.ends_uv[:1]) @ xs[k]
            travel = MAX_SHORTENING * norm(ref @ xs[k] - centre)
        else:
            travel = f.ref_travel * lengths[j]
        if not moved > 1e-12 * lengths[j]:
            raise MuscleError(f"muscle {m.name!r}: it does not move its reference point; its "
                              f"area of influence is too small for level {k}")
        gains[j] = travel / moved
        wb = np.asarray(basis_rows(hs, k, f.bulge_uv[None])[:, verts[sel]].todense()).ravel()
        level_bulge = abs(float(matmul(wb, plan.bulge[sel, 0])))
        bulge[j] = m.skin_thickness * lengths[j] / max(level_bulge, 1e-12)
    return gains, bulge
