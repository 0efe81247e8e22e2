"""Build the default Langwidere head and its variants (deterministic, a few seconds).

Steps: sample the target shape (:mod:`lw_usd.face.shape`) on the 18 x 4 torus, fit it level
by level with an offset budget (:mod:`lw_usd.face.fitting`), sculpt the lips shut with edit
points on level 2, seat the eyeballs in their sockets and the teeth inside the mouth, attach
the bones and the landmarks, and (when the muscle layout module exists) the muscles.
"""

from __future__ import annotations

import importlib
from dataclasses import replace

import numpy as np

from lw_usd.errors import FaceError
from lw_usd.face import shape
from lw_usd.face.bones import make_bones
from lw_usd.face.fitting import HeadFitReport, fit_head_surface
from lw_usd.face.landmarks import find_landmarks
from lw_usd.face.model import Head, MeshPart
from lw_usd.face.parts import make_eyeball, make_teeth
from lw_usd.hbspline import HierarchicalSurface, evaluate_net, make_operators, push_down
from lw_usd.hbspline.edit import edit_points

__all__ = [
    "FIT_BUDGETS",
    "build_default_head",
    "build_head",
    "fit_default_surface",
    "lip_separation",
    "list_variants",
    "seat_parts",
]

#: offsets allowed per level (level 0 is the 18 x 4 base net itself)
FIT_BUDGETS = (0, 288, 1152, 800, 250)
_FIT_PER_PATCH = 32
#: grid-Laplacian weight of each level's fit: level 1 is smooth, so its frames stay well
#: conditioned when the bones pose level 0 (no frame flips in the throat and the cavity)
_FIT_SMOOTHING = (0.0, 0.1, 0.01, 0.005, 0.005)
_INNER_WEIGHT = 0.35  # the throat and the mouth cavity count less than the face
_LIP_WEIGHT = 6.0  # the lips (both sides of the contact line) count more
_EYE_WEIGHT = 3.0  # and the eye sockets
_EAR_WEIGHT = 3.0  # and the ears (within 3.2 cm of their centres)
_EAR_CENTER = np.array([7.0, 4.2, -1.4])  # |x|, y, z of the ears, cm
_RIM_WEIGHT = 2.0  # so does the rounded neck base, which folds easily
#: v range of the neck base (the bust's cut and the start of the throat) that keeps only its
#: level-0..2 shape: the detail levels' offsets there are dropped after the fit
_PLAIN_NECK_V = (2.7, 3.45)
_DETAIL_FROM = 3  # the first detail level (budgeted, fitted to the normal residual)
_EYE_CLEARANCE = 0.04  # cm between an eyeball and the skin
_TEETH_CLEARANCE = 0.05  # cm between the teeth and the skin
_TEETH_SETBACK = (0.0, 0.2, 0.4, 0.6, 0.8)  # cm behind the default arch front, tried in turn
_g = np.linspace(-0.4, 0.4, 9)
_EYE_SEARCH = np.stack(np.meshgrid(_g, _g, _g, indexing="ij"), -1).reshape(-1, 3)


def _sample_uv(per_patch: int) -> np.ndarray:
    uu, vv = np.meshgrid(np.arange(shape.NU * per_patch) / per_patch,
                         np.arange(shape.NV * per_patch) / per_patch, indexing="ij")
    return np.stack([uu.ravel(), vv.ravel()], -1)


def lip_separation(hs: HierarchicalSurface, u: np.ndarray) -> np.ndarray:
    """Vertical gap (cm) between the lips at upper-lip columns ``u`` (0 < u < 4.5).

    The lowest point of the upper lip near its contact line (``|v| <= 0.15``) minus the
    highest point of the lower lip at the mirrored column ``9 - u``.
    """
    net = push_down(make_operators(hs))[-1]
    band = np.mod(np.linspace(-0.15, 0.15, 9), shape.NV)
    out = []
    for cols, pick in ((u, np.min), (9.0 - u, np.max)):
        uu, vv = np.meshgrid(cols, band, indexing="ij")
        y = evaluate_net(net, np.stack([uu.ravel(), vv.ravel()], 1), level=hs.levels - 1)[:, 1]
        out.append(pick(y.reshape(len(cols), -1), axis=1))
    return out[0] - out[1]


def _close_lips(hs: HierarchicalSurface, *, gap: float = 0.07, level: int = 2,
                iterations: int = 3) -> HierarchicalSurface:
    """Sculpt the lips shut with edit points on the contact line (both lips, both sides).

    Each lip moves vertically by half of its separation minus ``gap`` (apart when the
    fitted lips overlap or touch). Level 2 is fully populated, so the sculpt adds no
    offsets.
    """
    u = np.linspace(0.0, 4.2, 26)            # the midline (u = 0) once, both sides beside it
    cols = np.concatenate([u, shape.NU - u[1:]])
    uv = np.concatenate([np.stack([cols, 0 * cols], 1),
                         np.stack([np.mod(9.0 - cols, shape.NU), 0 * cols], 1)])
    for _ in range(iterations):
        move = 0.5 * (lip_separation(hs, u) - gap)
        move = np.concatenate([move, move[1:]])
        delta = np.zeros((len(uv), 3))
        delta[: len(cols), 1] = -move
        delta[len(cols):, 1] = move
        hs = edit_points(hs, uv, delta, level)
    return hs


def _drop_neck_detail(hs: HierarchicalSurface) -> HierarchicalSurface:
    """``hs`` without its detail-level offsets on the neck base (:data:`_PLAIN_NECK_V`).

    The base turns 180 degrees within 0.2 of v, which levels 0-2 round off and only the
    budgeted levels 3-4 could follow: the fit spent 568 of its 800 level-3 offsets and 104
    of its 250 level-4 ones there, on a few columns at the front, which left a fin under the
    chin and a seam down the front of the neck (and, one-sided, a 2.3 cm asymmetry). They
    are dropped after the fit rather than kept out of it, so the rest of the face keeps the
    offsets it is fitted with (kept out, their budget went to the lips and lids, whose
    margins then moved off the eyelid landmarks and the lower lip pinched).
    """
    dense = [d.copy() for d in hs.dense_offsets()]
    for k in range(_DETAIL_FROM, hs.levels):
        nv = hs.grid_shape(k)[1]
        v = np.arange(nv) * (shape.NV / nv)          # column j sits at v = j h
        dense[k][:, (v >= _PLAIN_NECK_V[0]) & (v <= _PLAIN_NECK_V[1])] = 0.0
    return hs.with_dense_offsets(dense)


def fit_default_surface() -> tuple[HierarchicalSurface, HeadFitReport]:
    """Fit the default head surface to the target shape (about three seconds).

    The report's residuals are the fit's, level by level; its offset counts are the
    surface's, after the neck base's detail is dropped and the lips are closed.
    """
    uv = _sample_uv(_FIT_PER_PATCH)
    fine, coarse = shape.sample_target_pair(uv)
    v = uv[:, 1]
    eyes = shape.eye_region_weight(uv)
    weights = np.where((v > shape.V_RIM + 0.3) & (v < 3.8), _INNER_WEIGHT, 1.0)
    weights = np.where((v < 0.3) | (v > 3.75), _LIP_WEIGHT, weights)
    weights = np.where((v > 2.6) & (v < 3.3), _RIM_WEIGHT, weights)
    weights = weights * (1.0 + (_EYE_WEIGHT - 1.0) * eyes)
    mirrored = np.column_stack([np.abs(coarse[:, 0]), coarse[:, 1:]])
    ears = np.linalg.norm(mirrored - _EAR_CENTER, axis=1)
    weights = np.where(ears < 3.2, weights * _EAR_WEIGHT, weights)
    # fine levels fit the normal residual, except in the eye sockets, whose lining folds
    # back under the lids and needs tangential freedom
    hs, report = fit_head_surface(uv, fine, coarse_points=coarse, weights=weights,
                                  budgets=FIT_BUDGETS, smoothing=_FIT_SMOOTHING, tangential=eyes,
                                  plane_from=_DETAIL_FROM, base_smoothing=0.05)
    hs = _close_lips(_drop_neck_detail(hs))
    offsets = tuple(hs.offset_count(k) for k in range(hs.levels))
    return hs, HeadFitReport(report.rms_error, report.max_normal_error, offsets)


def _skin_samples(hs: HierarchicalSurface, per_patch: int = 24
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    uv = _sample_uv(per_patch)
    net = push_down(make_operators(hs))[-1]
    L = hs.levels - 1
    p = evaluate_net(net, uv, level=L)
    n = np.cross(evaluate_net(net, uv, level=L, deriv=(1, 0)),
                 evaluate_net(net, uv, level=L, deriv=(0, 1)))
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return uv, p, n


def _clearance(points: np.ndarray, skin: np.ndarray, normals: np.ndarray,
               tree=None) -> np.ndarray:
    """Signed distance-like clearance of points from the skin (> 0 in the air)."""
    from scipy.spatial import cKDTree

    d, i = (cKDTree(skin) if tree is None else tree).query(points)
    side = np.einsum("ij,ij->i", points - skin[i], normals[i])
    return np.where(side >= 0, d, -d)


def _fit_teeth(name: str, binding: str, y_range: tuple[float, float], front: np.ndarray,
               y_shift: float, skin: np.ndarray, nrm: np.ndarray, tree) -> MeshPart:
    """The largest teeth arch (scale 1 .. 0.4) that clears the skin, set back up to 0.8 cm
    behind ``front`` if the inner lips are in the way at its full depth."""
    for scale in np.linspace(1.0, 0.4, 31):
        for back in _TEETH_SETBACK:
            part = make_teeth(name, binding, arch_front=front - np.array([0.0, 0.0, back]),
                              half_width=1.85, depth=2.5,
                              y_range=(y_shift + y_range[0] * scale, y_shift + y_range[1] * scale),
                              scale=scale)
            if _clearance(part.points, skin, nrm, tree).min() > _TEETH_CLEARANCE:
                return part
    raise FaceError(f"{name} do not fit inside the mouth cavity")


def seat_parts(hs: HierarchicalSurface, *, eye_centers: np.ndarray | None = None,
               mouth_shift: np.ndarray | None = None) -> tuple[MeshPart, ...]:
    """Eyeballs in the sockets and teeth in the mouth, sized so they clear the skin.

    Parameters
    ----------
    hs : HierarchicalSurface
    eye_centers : (2, 3) float64, cm     default :data:`shape.EYE_CENTERS`
    mouth_shift : (3,) float64, cm       translation of the teeth arches (variants)

    Returns
    -------
    parts : (EyeL, EyeR, TeethUpper, TeethLower)
    eye_centers : (2, 3) float64, cm   where the eyeballs were seated (the gaze pivots)
    """
    from scipy.spatial import cKDTree

    _, skin, nrm = _skin_samples(hs)
    centres = shape.EYE_CENTERS if eye_centers is None else np.asarray(eye_centers, float)
    shift = np.zeros(3) if mouth_shift is None else np.asarray(mouth_shift, float)
    tree = cKDTree(skin)
    # inscribe the left eyeball: the centre near its socket with the most room; the head is
    # symmetric, so the right one is its mirror image
    cand = centres[0] + _EYE_SEARCH
    room = tree.query(cand)[0] - 0.25 * np.linalg.norm(_EYE_SEARCH, axis=1)
    best = cand[int(np.argmax(room))]
    seated = [best, best * np.array([-1.0, 1.0, 1.0])]
    radius = min(shape.EYE_RADIUS, float(tree.query(seated)[0].min()) - _EYE_CLEARANCE)
    if radius < 0.7:
        raise FaceError(f"eye sockets too small for an eyeball: {radius:.2f} cm")
    parts = [make_eyeball("EyeL", seated[0], radius, "eye_L"),
             make_eyeball("EyeR", seated[1], radius, "eye_R")]
    lip_z = float(shape.sample_target(np.array([[0.0, 0.0]]), detail=False)[0, 2])
    specs = (("TeethUpper", "skull", (0.06, 0.95)), ("TeethLower", "jaw", (-0.95, -0.06)))
    for name, binding, yr in specs:
        part = _fit_teeth(name, binding, yr, np.array([0.0, 0.0, lip_z - 1.1]) + shift,
                          shift[1], skin, nrm, tree)
        parts.append(part)
    return tuple(parts), np.array(seated)


def _muscles(head: Head) -> tuple:
    try:
        layout = importlib.import_module("lw_usd.face.muscle_layout")
    except ModuleNotFoundError:
        return ()
    return tuple(layout.default_muscles(head))


def build_default_head(*, samples_per_patch: int = 16) -> Head:
    """The default Langwidere head.

    Parameters
    ----------
    samples_per_patch : int   tessellation density of the baked mesh (vertices per level-0
                              patch along each direction)

    Returns
    -------
    Head   name ``"default"``; muscles from :mod:`lw_usd.face.muscle_layout` if present
    """
    hs, _ = fit_default_surface()
    parts, eyes = seat_parts(hs)
    bones = replace(make_bones(), eye_centers=eyes)
    head = Head(name="default", surface=hs, muscles=(), landmarks=find_landmarks(hs),
                bones=bones, parts=parts, samples_per_patch=int(samples_per_patch))
    muscles = _muscles(head)
    if muscles:
        head = Head(head.name, head.surface, muscles, head.landmarks, head.bones, head.parts,
                    head.samples_per_patch)
    return head


def list_variants() -> list[str]:
    """Names of the heads :func:`build_head` makes, ``"default"`` first."""
    from lw_usd.face.variants import VARIANTS

    return ["default", *VARIANTS]


def build_head(variant: str = "default", *, samples_per_patch: int = 16) -> Head:
    """Build a head by variant name (see :func:`list_variants`)."""
    names = list_variants()
    if variant not in names:
        raise FaceError(f"unknown head variant {variant!r}; expected one of {', '.join(names)}")
    head = build_default_head(samples_per_patch=samples_per_patch)
    if variant == "default":
        return head
    from lw_usd.face.variants import make_variant

    return make_variant(head, variant)
