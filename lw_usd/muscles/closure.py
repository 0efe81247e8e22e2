"""Fissure closure: a Type III sphincter slides its lids round the bulge beneath and shuts.

A sphincter with contraction ``typeIII`` follows the curvature of what it lies on (the schema's
Type III: "along the surface, following its curvature"). Over a convex bulge such as the
eyeball this is the orbicularis oculi, pars palpebralis: its fibres run in arcs from the medial
palpebral ligament to the lateral palpebral raphe, i.e. between the sphincter's two **foci**
(put at the canthi), and contracting them draws both lids round the globe onto the line of the
foci. Each control vertex therefore *rotates* about the axis through the bulge's centre of
curvature parallel to the canthal line ``F2 - F1``:

- the pivot ``C`` is the centre of the eyeball nearest the foci (the rig's bones carry the
  eye centres); the **lid shell** is the nodes in front of it whose normals face away from
  it (the fissure, where the skin turns into the socket and faces the eyeball, is not);
- ``beta`` is a node's angle about that axis from the canthal plane (the plane through the
  axis and the midpoint of the canthi); in the chart of :mod:`lw_usd.muscles.fields`,
  ``x`` runs along the canthal line (``x = +-1`` at the foci) and ``y`` across it;
- the lid margin is the edge of the shell, measured on the neutral surface sampled four
  times finer than the nodes: per side of the foci line and per 1/8 of the canthal distance
  (:data:`MARGIN_BINS`), the shell sample nearest the canthal plane, smoothed and zero at the
  canthi, giving ``beta_m(x)`` per lid; across the foci line the two lids' ``beta_m`` are
  blended over :data:`SIDE_BLEND` (a node on the line must not jump between the lids);
- at activation 1 a node turns by ``phi = -beta_m(x) s r``: ``s = 1`` up to the margin (the
  margin meets the canthal plane: the eye is shut; the socket lining behind it follows) and
  fading (C1) over :data:`LID_STRETCH` of lid beyond it, so the lid skin stretches and nothing
  folds; ``r`` fades with the distance from the eye centre (brow and cheek stay), and the
  sphincter's own ellipse weight bounds it all; at activation ``a`` it turns by ``a phi``.

The pivot is stored per node in the node's own surface frame ``(t_u, t_v, n)``, so it follows
the head and the jaw whatever they do; the axis is the current line between the foci.
Rotation keeps every lid point at its distance from the pivot: the lid never lifts off or cuts
into the eyeball. The margins, arcs over the globe, change length by far less than the 25% a
fully contracted muscle shortens (measured in ``docs/muscles.md``), so the normalization holds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lw_usd.errors import MuscleError
from lw_usd.hbspline import frames_from_derivatives
from lw_usd.hbspline.portable import arctan2, matmul, norm
from lw_usd.muscles.fields import fade

__all__ = ["Closure", "closure_geometry", "rotate_entries"]

#: angle over which the lid skin beyond the margin stretches back to rest (radians)
LID_STRETCH = np.radians(25.0)
#: the lid margin's lip, where the skin turns into the socket: the last samples whose normal
#: still faces away from the eye centre by more than this cosine
MARGIN_FACING = 0.5
#: skin beyond the lid shell (brow, cheek) takes a share of the rotation that fades from the
#: shell radius (times ``SHELL_START``) to this multiple of it
SHELL_START = 1.15
SHELL_REACH = 1.6
#: half-width (chart units: half the focal distance) of the blend between the two lids
SIDE_BLEND = 0.05
#: positions along the canthal line (canthi at -1, +1) where the lid margins are measured
MARGIN_BINS = np.linspace(-1.0, 1.0, 17)
_EPS = 1e-12


@dataclass(frozen=True)
class Closure:
    """Per-node closure data of one Type III sphincter (aligned with its field's vertices).

    phi : (e,) float64      rotation at activation 1, radians (about ``unit(F2 - F1)``)
    pivot : (e, 3) float64  the centre of curvature from the node's surface point, in the
                            node's neutral frame ``(t_u, t_v, n)``, cm
    """

    phi: np.ndarray
    pivot: np.ndarray


def _fade(t: np.ndarray) -> np.ndarray:
    """1 at ``t <= 0``, ``cos^2`` down to 0 at ``t >= 1`` (:func:`~lw_usd.muscles.fields.fade`)."""
    return fade(t, 0.0, 1.0)


def closure_geometry(name: str, pts: np.ndarray, frames: tuple[np.ndarray, ...],
                     x: np.ndarray, y: np.ndarray, zone: np.ndarray, samples,
                     foci: np.ndarray, centre: np.ndarray) -> Closure:
    """Closure data for the nodes of one Type III sphincter.

    Parameters
    ----------
    pts : (e, 3)            neutral surface points at the nodes
    frames : (tu, tv, n)    their neutral unit frames, each (e, 3)
    x, y : (e,)             chart coordinates, ``x = +-1`` at the foci, ``y`` across (the
                            sign of ``y`` tells the two lids apart)
    zone : (e,)             the sphincter's weight (1 on its plateau, 0 at its ellipse)
    samples : (points, normals, y)   the neutral surface sampled finely round the foci
                            (``(s, 3)``, ``(s, 3)``, chart ``y (s,)``): the margins are
                            measured on it
    foci : (2, 3)           the foci (canthi) on the neutral surface
    centre : (3,)           the centre of the bulge (the eyeball) the lids turn about
    """
    k = foci[1] - foci[0]
    half = 0.5 * max(norm(k), _EPS)
    k = k / (2.0 * half)
    mid = 0.5 * (foci[0] + foci[1])
    tu, tv, n = frames
    c = np.asarray(centre, dtype=np.float64)
    e0 = (mid - c) - matmul(mid - c, k) * k
    e0 /= max(norm(e0), _EPS)
    e1 = np.cross(k, e0)

    def angles(p: np.ndarray):
        rel = p - c
        return (arctan2(matmul(rel, e1), matmul(rel, e0)),
                (matmul(rel, k) - matmul(mid - c, k)) / half)

    sp, sn, sy = samples
    sshell = _shell(sp, sn, c, mid, k, half, MARGIN_FACING)
    sbeta, sx3 = angles(sp)
    profiles = []
    for s in (0, 1):
        sel = sshell & ((sy >= 0.0) == bool(s)) & (np.abs(sx3) < 1.0)
        profiles.append(_margin_profile(name, sx3[sel], sbeta[sel]))
    margin = np.array([np.interp(0.0, MARGIN_BINS, p) for p in profiles])
    if not margin[0] * margin[1] < 0.0:
        raise MuscleError(f"muscle {name!r}: its lids do not lie on both sides of the line "
                          "of its foci")
    shell = _shell(pts, n, c, mid, k, half)
    # the lid shell's radius: the margin samples (the shell nearest the canthal plane)
    near_plane = sshell & (np.abs(sx3) < 0.7) & (np.abs(sbeta) < np.abs(margin).max() + 0.1)
    r = float(np.median(np.linalg.norm(sp[near_plane] - c, axis=1)))
    beta, x3 = angles(pts)
    xs = np.where(shell, x3, x)                # the socket wraps round: use the chart there
    # which lid: the side of the foci line, blended across it so that a node on the line
    # (the back of the socket, where the two linings meet) does not jump between the lids
    side1 = 1.0 - _fade(0.5 * (y / SIDE_BLEND + 1.0))
    beta_m = (1.0 - side1) * np.interp(xs, MARGIN_BINS, profiles[0], 0.0, 0.0) + \
        side1 * np.interp(xs, MARGIN_BINS, profiles[1], 0.0, 0.0)
    past = np.abs(beta) - np.abs(beta_m)
    same = np.sign(beta) == np.sign(beta_m)
    s = np.where(shell & same, _fade(past / LID_STRETCH), 1.0)
    dist = np.linalg.norm(pts - c, axis=1)
    # lid shell and the socket lining behind the margins turn; farther skin (brow, cheek)
    # takes a share that fades out with the distance from the eye centre
    radial = _fade((dist - SHELL_START * r) / ((SHELL_REACH - SHELL_START) * r)) * \
        (np.abs(x3) < 1.2)
    phi = -beta_m * s * zone * radial
    off = c - pts
    pivot = np.stack([np.einsum("ij,ij->i", off, tu), np.einsum("ij,ij->i", off, tv),
                      np.einsum("ij,ij->i", off, n)], -1)
    return Closure(phi, pivot)


def _margin_profile(name: str, x3: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """One lid's margin angle at :data:`MARGIN_BINS`: per bin the shell sample nearest the
    canthal plane, smoothed, zero at the canthi (``x = +-1``)."""
    edges = np.concatenate([[-1.0], 0.5 * (MARGIN_BINS[1:] + MARGIN_BINS[:-1]), [1.0]])
    which = np.clip(np.searchsorted(edges, x3) - 1, 0, len(MARGIN_BINS) - 1)
    sign = np.sign(np.median(beta)) if len(beta) else 0.0
    prof = np.full(len(MARGIN_BINS), np.nan)
    for b in range(len(MARGIN_BINS)):
        vals = np.abs(beta[which == b])
        if len(vals):
            prof[b] = vals.min()
    inner = np.abs(MARGIN_BINS) < 0.75
    if sign == 0.0 or np.count_nonzero(~np.isnan(prof[inner])) < 3:
        raise MuscleError(f"muscle {name!r}: no lid shell round the eye along one side of its "
                          "foci; a Type III sphincter closes a fissure between two lids")
    ok = ~np.isnan(prof)
    prof = np.interp(MARGIN_BINS, MARGIN_BINS[ok], prof[ok])
    prof[[0, -1]] = 0.0
    prof = np.convolve(np.pad(prof, 1, mode="edge"), [0.25, 0.5, 0.25], mode="valid")
    prof[[0, -1]] = 0.0
    return sign * prof


def _shell(pts, n, c, mid, k, half, facing: float = 0.5) -> np.ndarray:
    """Nodes of the convex shell round the foci: in front of ``c``, normals facing away
    (``n . unit(p - c) > facing``)."""
    rel = pts - c
    u = rel / np.maximum(np.linalg.norm(rel, axis=1, keepdims=True), _EPS)
    x3 = (matmul(rel, k) - matmul(mid - c, k)) / half
    return ((np.einsum("ij,ij->i", n, u) > facing) & (matmul(rel, mid - c) > 0.0)
            & (np.abs(x3) < 1.2))


def rotate_entries(su: np.ndarray, sv: np.ndarray, axis: np.ndarray, theta: np.ndarray,
                   pivot: np.ndarray) -> np.ndarray:
    """Displacements ``(e, F, 3)`` turning surface points by ``theta (e, F)`` about ``axis``.

    ``su, sv`` are the current derivatives at the points (their frames carry ``pivot``
    ``(e, 3)``), ``axis (e, F, 3)`` unit vectors through the pivots.
    """
    fr = frames_from_derivatives(su, sv)                      # (e, F, 3, [t_u, t_v, n])
    r = -(fr[..., 0] * pivot[:, None, 0:1] + fr[..., 1] * pivot[:, None, 1:2]
          + fr[..., 2] * pivot[:, None, 2:3])
    kr = np.cross(axis, r)
    kkr = np.cross(axis, kr)
    return np.sin(theta)[..., None] * kr + (1.0 - np.cos(theta))[..., None] * kkr
