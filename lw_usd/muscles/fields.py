"""Areas of influence and pull fields of the six muscle kinds, on the nodes of a level.

Every muscle is laid out in a flat **chart** of its own level's neutral surface: parameter
differences ``(du, dv)`` (wrapped across periodic seams) are mapped to the tangent plane at the
muscle's centre by the surface's first derivatives, ``q = [t1 t2]^T [S_u S_v] (du, dv)``, so
distances are in centimetres and angles are true angles there, and the zone stays on the
parameter sheet it belongs to (the lower lip is never inside an upper-lip muscle, however close
in 3-D). Chart coordinates are then divided by the chart length ``s = |q_I - q_A|``, putting the
attachment at ``(0, 0)`` and the insertion at ``(1, 0)``; ``x`` runs along the muscle, ``y``
across it. The weights below are fixed on the neutral surface; the directions they multiply are
taken from the posed surface every frame (:mod:`lw_usd.muscles.rig`).

Profiles (all C1, zero with zero slope at the edge of the area, so no creases)::

    rise(t)          = sin^2(pi/2 t)                      0 -> 1 on [0, 1]
    fade(t; t0, t1)  = 1 (t <= t0), cos^2(pi/2 (t - t0)/(t1 - t0)), 0 (t >= t1)
    lat(y; W)        = cos^2(pi/2 |y|/W) for |y| <= W, else 0
    ang(a; O)        = cos^2(pi/2 a/O)   for a <= O,   else 0

Per kind, with ``l = length``, ``W = width``, ``O = angle/2`` (radians), and per-frame 3-D
points ``A`` (attachment), ``B`` (insertion), ``P`` (the vertex's surface point), ``e`` the unit
vector from A to B, the pull direction field ``d`` (scaled per muscle by the calibrated gain
and the activation):

- fan:        w = rise-then-fade(|q|) * ang(angle at A);   d = w * unit(A - P)
- sheet:      w = rise-then-fade(x) * lat(y);               d = -w * e          (parallel)
- triangular: apex V = A + l (B - A) beyond the insertion; w = rise(|q - V|/(l-1)) up to the
              insertion then fade to the attachment, * ang(angle at V);  d = w * unit(P - V)
              (fibres converge towards the insertion and spread towards the bony base)
- pinned:     s = -2 sin^3(pi x) cos(pi x)/c * lat(y), x in [0, 1];      d = s * e
              (towards A on the A half, towards B on the B half, zero at both fixed ends and
              the middle; the bulge sign is negative: the muscle flattens the skin)
- floating:   t = 2x - 1, s = -t fade(|t|; 1, 2l - 1) * lat(y);          d = s * e
              (linear contraction about the midpoint, faded beyond the ends)
- sphincter:  ellipse from the foci and the string ``l |F1 - F2|``; r = elliptic radius;
              w = fade(r; 1/2, 1);  d = w (C - P) / L,  C = centre of the foci on the surface
              (linear contraction towards the centre inside r < 1/2, faded to the rim);
              a Type III sphincter over an eyeball instead turns its lids round the eye
              centre onto the line of its foci (:mod:`lw_usd.muscles.closure`)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from lw_usd.hbspline import HierarchicalSurface, evaluate_net, frames_from_derivatives
from lw_usd.hbspline.portable import arctan2, matmul, norm, solve2
from lw_usd.muscles.model import Muscle

if TYPE_CHECKING:  # closure uses this module's profiles; it is imported where it is used
    from lw_usd.muscles.closure import Closure

__all__ = [
    "MuscleField",
    "MAX_SHORTENING",
    "SPHINCTER_PLATEAU",
    "PINNED_PEAK",
    "make_field",
    "wrap_uv",
    "node_parameters",
    "rise",
    "fade",
]

#: a fully contracted muscle shortens by this fraction of its rest length (paper §2.3.4)
MAX_SHORTENING = 0.25
#: elliptic radius inside which a sphincter contracts linearly (then fades to the rim)
SPHINCTER_PLATEAU = 0.5
#: position (fraction of A->B) of the strongest pull of a pinned muscle's B half
PINNED_PEAK = 2.0 / 3.0
_PINNED_NORM = 2.0 * math.sin(math.pi / 3) ** 3 * math.cos(math.pi / 3)
_CUT = 1e-12


def rise(t: np.ndarray) -> np.ndarray:
    """``sin^2(pi/2 t)`` on [0, 1], 0 below, 1 above (C1)."""
    t = np.clip(t, 0.0, 1.0)
    return np.sin(0.5 * np.pi * t) ** 2


def fade(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """1 up to ``t0``, ``cos^2`` down to 0 at ``t1``, 0 beyond (C1)."""
    s = np.clip((np.asarray(t, dtype=np.float64) - t0) / (t1 - t0), 0.0, 1.0)
    return np.cos(0.5 * np.pi * s) ** 2 * (s < 1.0)


def _lat(y: np.ndarray, w: float) -> np.ndarray:
    return fade(np.abs(y), 0.0, w)


def _ang(a: np.ndarray, half: float) -> np.ndarray:
    return fade(a, 0.0, half)


def wrap_uv(hs: HierarchicalSurface, duv: np.ndarray) -> np.ndarray:
    """Parameter differences ``(..., 2)`` wrapped to the nearest copy across periodic seams."""
    duv = np.array(duv, dtype=np.float64)
    for axis, per in enumerate(hs.periodic):
        if per:
            p = float(hs.patch_dims[axis])
            duv[..., axis] = (duv[..., axis] + 0.5 * p) % p - 0.5 * p
    return duv


def node_parameters(hs: HierarchicalSurface, k: int) -> np.ndarray:
    """Node parameters ``(n_k, 2)`` of the level-k control vertices, row-major, level-0 units."""
    bu, bv = hs.bases[k]
    uu, vv = np.meshgrid(bu.nodes(), bv.nodes(), indexing="ij")
    return np.stack([uu.ravel(), vv.ravel()], -1)


@dataclass(frozen=True)
class MuscleField:
    """One muscle's precomputed influence on the vertices of its level.

    Attributes
    ----------
    vertices : (e,) int64        flat level-k vertex indices inside the area of influence
    weight : (e,) float64        unsigned influence in (0, 1] (what the pictures show)
    w_target, w_axis, w_linear : (e,) float64
        coefficients of ``unit(T - P)``, of the axis ``e`` and of ``(T - P) / L`` in ``d``
    bulge : (e,) float64         Type I profile (sign: + outwards, - flattening)
    target_ratio : float         ``T = A + target_ratio (B - A)`` (triangular apex, else 0)
    ends_uv : (2, 2) float64     parameters of A and B
    ends_level : (2,) int        level whose surface carries A and B
    ref_uv : (2,) float64        where the calibration measures the pull
    ref_travel : float           pull there at activation 1, as a fraction of ``L``; -1 for a
                                 sphincter (25% of the reference point's distance to the centre)
    bulge_uv : (2,) float64      where the Type I bulge is ``skin_thickness * L * thickening``
    closure : Closure or None    a Type III sphincter's rotation about its bulge
                                 (:mod:`lw_usd.muscles.closure`), aligned with ``vertices``
    """

    vertices: np.ndarray = field(repr=False)
    weight: np.ndarray = field(repr=False)
    w_target: np.ndarray = field(repr=False)
    w_axis: np.ndarray = field(repr=False)
    w_linear: np.ndarray = field(repr=False)
    bulge: np.ndarray = field(repr=False)
    target_ratio: float
    ends_uv: np.ndarray = field(repr=False)
    ends_level: tuple[int, int]
    ref_uv: np.ndarray = field(repr=False)
    ref_travel: float
    bulge_uv: np.ndarray = field(repr=False)
    closure: Closure | None = field(default=None, repr=False)


def _chart(hs: HierarchicalSurface, net_k: np.ndarray, k: int, centre: np.ndarray
           ) -> np.ndarray:
    """2x2 map from wrapped ``(du, dv)`` to tangent-plane coordinates (cm) at ``centre``."""
    uv = centre.reshape(1, 2)
    su = evaluate_net(net_k, uv, periodic=hs.periodic, level=k, deriv=(1, 0))[0]
    sv = evaluate_net(net_k, uv, periodic=hs.periodic, level=k, deriv=(0, 1))[0]
    t1 = su / max(norm(su), 1e-300)
    t2 = sv - matmul(sv, t1) * t1
    t2 = t2 / max(norm(t2), 1e-300)
    return np.array([[matmul(t1, su), matmul(t1, sv)], [matmul(t2, su), matmul(t2, sv)]])


def make_field(hs: HierarchicalSurface, net_k: np.ndarray, m: Muscle,
               bulges: np.ndarray | None = None) -> MuscleField:
    """The influence of muscle ``m`` on the nodes of its level, from the neutral level net.

    ``net_k`` is the neutral ``(nu_k, nv_k, 3)`` net of level ``m.level``; ``bulges (n, 3)``
    are the centres a Type III sphincter can close round (the eyeballs; the nearest to its
    foci is used).
    """
    k = m.level
    uv = node_parameters(hs, k)
    ln = m.length
    if m.kind == "sphincter":
        f1, f2 = m.foci
        centre = f1 + 0.5 * wrap_uv(hs, f2 - f1)
        g = _chart(hs, net_k, k, centre)
        q = matmul(wrap_uv(hs, uv - centre), g.T)
        qf = matmul(wrap_uv(hs, m.foci - centre), g.T)
        c = 0.5 * norm(qf[1] - qf[0])
        a = ln * c
        b = math.sqrt(a * a - c * c)
        e1 = (qf[1] - qf[0]) / (2.0 * c)
        x = matmul(q, e1)
        y = matmul(q, np.array([-e1[1], e1[0]]))
        r = np.sqrt((x / a) ** 2 + (y / b) ** 2)
        w = fade(r, SPHINCTER_PLATEAU, 1.0)
        zero = np.zeros_like(w)
        pivot = _over_bulge(hs, net_k, m, bulges) if m.contraction == "typeIII" else None
        if pivot is not None:
            rot = np.array([e1, [-e1[1], e1[0]]]) / c

            def to_chart(at: np.ndarray) -> np.ndarray:
                return matmul(matmul(wrap_uv(hs, at - centre), g.T), rot.T)
            return _closure_field(hs, net_k, m, uv, r, to_chart, pivot)
        ref_q = SPHINCTER_PLATEAU * a * e1
        ref_uv = centre + solve2(g, ref_q)
        return _pack(w, zero, zero, w, w, 0.0, np.stack([centre, centre]), (k, k),
                     ref_uv, -1.0, centre)
    att, ins = m.attachment, m.insertion
    d_ai = wrap_uv(hs, ins - att)
    centre = att + 0.5 * d_ai
    g = _chart(hs, net_k, k, centre)
    qa = matmul(wrap_uv(hs, att - centre), g.T)
    qi = matmul(wrap_uv(hs, ins - centre), g.T)
    s = norm(qi - qa)
    e1 = (qi - qa) / s
    e2 = np.array([-e1[1], e1[0]])
    q = matmul(wrap_uv(hs, uv - centre), g.T) - qa
    x = matmul(q, e1) / s
    y = matmul(q, e2) / s
    zero = np.zeros_like(x)
    half = math.radians(m.angle) / 2.0
    ends = np.stack([att, att + d_ai])
    if m.kind == "fan":
        dist = np.hypot(x, y)
        radial = np.where(dist <= 1.0, rise(dist), fade(dist, 1.0, ln))
        w = radial * _ang(arctan2(np.abs(y), x), half)
        return _pack(w, w, zero, zero, w, 0.0, ends, (m.attachment_level, k), ends[1],
                     MAX_SHORTENING, ends[1])
    if m.kind == "sheet":
        radial = np.where(x <= 1.0, rise(x), fade(x, 1.0, ln))
        w = radial * _lat(y, m.width)
        return _pack(w, zero, -w, zero, w, 0.0, ends, (m.attachment_level, k), ends[1],
                     MAX_SHORTENING, ends[1])
    if m.kind == "triangular":
        reach = ln - 1.0
        dist = np.hypot(ln - x, y)
        radial = np.where(dist <= reach, rise(dist / reach), fade(dist, reach, ln))
        w = radial * _ang(arctan2(np.abs(y), ln - x), half)
        return _pack(w, -w, zero, zero, w, ln, ends, (m.attachment_level, k), ends[1],
                     MAX_SHORTENING, ends[1])
    lat = _lat(y, m.width)
    if m.kind == "pinned":
        inside = (x > 0.0) & (x < 1.0)
        sx = np.sin(np.pi * np.clip(x, 0.0, 1.0))
        cx = np.cos(np.pi * np.clip(x, 0.0, 1.0))
        s_ax = np.where(inside, -2.0 * (sx * sx * sx) * cx / _PINNED_NORM, 0.0) * lat
        bulge = -np.where(inside, sx**2, 0.0) * lat
        ref = att + PINNED_PEAK * d_ai
        mid = att + 0.5 * d_ai
        return _pack(np.maximum(np.abs(s_ax), -bulge), zero, s_ax, zero, bulge, 0.0, ends,
                     (m.attachment_level, m.attachment_level), ref,
                     (1.0 - PINNED_PEAK) * MAX_SHORTENING, mid)
    # floating
    t = 2.0 * x - 1.0
    env = fade(np.abs(t), 1.0, 2.0 * ln - 1.0) * lat
    s_ax = -t * env
    mid = att + 0.5 * d_ai
    return _pack(env, zero, s_ax, zero, env, 0.0, ends, (k, k), ends[1], 0.5 * MAX_SHORTENING,
                 mid)


def _over_bulge(hs: HierarchicalSurface, net_k: np.ndarray, m: Muscle, bulges
                ) -> np.ndarray | None:
    """The bulge centre (eyeball) a sphincter lies over, or None: the nearest of ``bulges``
    to the midpoint of its foci, if it is nearer than the foci are apart."""
    if bulges is None or len(bulges) == 0:
        return None
    foci = evaluate_net(net_k, m.foci, periodic=hs.periodic, level=m.level)
    b = np.asarray(bulges, dtype=np.float64).reshape(-1, 3)
    d = np.linalg.norm(b - foci.mean(0), axis=1)
    j = int(np.argmin(d))
    return b[j] if d[j] < norm(foci[1] - foci[0]) else None


def _closure_field(hs: HierarchicalSurface, net_k: np.ndarray, m: Muscle, uv: np.ndarray,
                   r: np.ndarray, to_chart, pivot: np.ndarray) -> MuscleField:
    """A Type III sphincter: the rotation of :mod:`lw_usd.muscles.closure` inside its ellipse.

    ``r`` is the elliptic radius of the sphincter's ellipse at the nodes ``uv``; ``to_chart``
    maps parameters to chart coordinates in units of half the focal distance; ``pivot`` is
    the eye centre it turns the lids about (:func:`_over_bulge`).
    """
    from lw_usd.muscles.closure import Closure, closure_geometry

    k = m.level
    idx = np.flatnonzero(r < 1.0)
    kw = dict(periodic=hs.periodic, level=k)

    def frames(at: np.ndarray):
        fr = frames_from_derivatives(evaluate_net(net_k, at, deriv=(1, 0), **kw),
                                     evaluate_net(net_k, at, deriv=(0, 1), **kw))
        return evaluate_net(net_k, at, **kw), tuple(np.ascontiguousarray(fr[..., i])
                                                     for i in range(3))

    f1, f2 = m.foci
    centre = f1 + 0.5 * wrap_uv(hs, f2 - f1)
    # the lid margins are found on the surface sampled four times finer than the nodes
    duv = wrap_uv(hs, uv[idx] - centre)
    step = 0.25 / np.array([hs.bases[k][0].n_cv, hs.bases[k][1].n_cv]) * \
        np.asarray(hs.patch_dims, dtype=np.float64)
    axes = [np.arange(duv[:, i].min(), duv[:, i].max() + step[i], step[i]) for i in range(2)]
    su_, sv_ = np.meshgrid(*axes, indexing="ij")
    suv = centre + np.stack([su_.ravel(), sv_.ravel()], -1)
    for i, per in enumerate(hs.periodic):
        if per:
            suv[:, i] = np.mod(suv[:, i], hs.patch_dims[i])
    sq = to_chart(suv)
    inside = np.hypot(*sq.T) < 3.0 * m.length
    suv, sq = suv[inside], sq[inside]
    spts, (_, _, sn) = frames(suv)
    pts, frm = frames(uv[idx])
    foci = evaluate_net(net_k, m.foci, **kw)
    q = to_chart(uv[idx])
    cl = closure_geometry(m.name, pts, frm, q[:, 0], q[:, 1],
                          fade(r[idx], SPHINCTER_PLATEAU, 1.0), (spts, sn, sq[:, 1]),
                          foci, pivot)
    keep = np.abs(cl.phi) > _CUT
    sel = idx[keep]
    w = np.abs(cl.phi[keep]) / max(float(np.abs(cl.phi).max()), _CUT)
    zero = np.zeros(len(sel))
    closure = Closure(cl.phi[keep], cl.pivot[keep])
    return MuscleField(sel.astype(np.int64), w, zero, zero, zero, zero, 0.0,
                       np.stack([f1, f1 + wrap_uv(hs, f2 - f1)]), (k, k),
                       np.asarray(centre, dtype=np.float64), 0.0, np.asarray(centre),
                       closure)


def _pack(weight, w_target, w_axis, w_linear, bulge, target_ratio, ends_uv, ends_level,
          ref_uv, ref_travel, bulge_uv) -> MuscleField:
    keep = (np.abs(weight) > _CUT) | (np.abs(w_axis) > _CUT) | (np.abs(bulge) > _CUT)
    idx = np.flatnonzero(keep)
    return MuscleField(idx.astype(np.int64), np.asarray(weight)[idx], np.asarray(w_target)[idx],
                       np.asarray(w_axis)[idx], np.asarray(w_linear)[idx],
                       np.asarray(bulge)[idx], float(target_ratio),
                       np.asarray(ends_uv, dtype=np.float64), (int(ends_level[0]),
                                                               int(ends_level[1])),
                       np.asarray(ref_uv, dtype=np.float64), float(ref_travel),
                       np.asarray(bulge_uv, dtype=np.float64))
