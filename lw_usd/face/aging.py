"""Growth and aging of a head: proportions at the coarse levels, wrinkles at the fine ones.

:func:`age_head` turns a head of ``reference`` years (the default head is an adult of 35)
into the same character at ``years``:

* **Proportions** (levels 0-2, edit points placed at landmarks; those levels are fully
  populated, so they add no offsets). A child (growth weight :func:`youth_weight`, 1 at 8
  years) has a larger cranium relative to a shorter, narrower lower face, a smaller jaw and
  chin, a small upturned nose with a low bridge, small ears, round cheeks and a short neck.
  An old head (:func:`senescence_weight`, 1 at 80) has a longer drooping nose and longer
  ears, sagging cheeks, jowls and a wattle, hollow temples and thinner lips.
* **Wrinkles and folds** (levels 3-4): offsets along the normal of the coarser surface
  (reference + offset), with a groove profile around curves placed by landmarks in
  parameter space: three forehead lines, three crow's feet per eye, the nasolabial folds
  (groove plus the sagging cheek bulge above it), marionette lines and lower-lid bags. Being
  parameter-space offsets in local frames, they follow every variant and every expression.
  Wrinkles are only added (``years > reference``), never carved out of a younger head.

The parameterization, the landmarks, the muscles (same names, same parameter-space
geometry) and the bones (eye pivots re-seated, jaw pivot following the mouth) are kept, so
rigs, FACS tables and animations work on an aged head without retuning. The wrinkles add at
most :data:`WRINKLE_OFFSET_ALLOWANCE` offsets (about 530 at 80 years) to the head's own.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from lw_usd.errors import FaceError
from lw_usd.face import shape
from lw_usd.face.landmarks import mirror_uv
from lw_usd.face.model import Head
from lw_usd.face.variants import apply_edits
from lw_usd.hbspline import HierarchicalSurface, evaluate_net, make_operators, push_down

__all__ = [
    "AGE_RANGE",
    "CHILD_EDITS",
    "ELDER_EDITS",
    "WRINKLE_OFFSET_ALLOWANCE",
    "Wrinkle",
    "WRINKLES",
    "age_head",
    "age_edits",
    "add_wrinkles",
    "youth_weight",
    "senescence_weight",
]

#: ages (years) :func:`age_head` accepts
AGE_RANGE = (5.0, 95.0)
#: wrinkle offsets a head may gain on top of its own (~530 at 80 years, ~550 at 95)
WRINKLE_OFFSET_ALLOWANCE = 600

# (where, (dx, dy, dz) cm, level): where = landmark or (u, v); left-side entries (landmark
# "_L" or u off the midline) are mirrored to the right
_Edit = tuple[str | tuple[float, float], tuple[float, float, float], int]

#: proportions of an 8-year-old relative to an adult head (youth weight 1)
CHILD_EDITS: tuple[_Edit, ...] = (
    ("Crown", (0.0, 1.3, -0.3), 1),
    ((0.0, 2.3), (0.0, 0.6, -0.9), 1),
    ((2.5, 2.0), (0.5, 0.6, 0.0), 1),
    ("Forehead", (0.0, 0.4, 0.5), 1),
    ("Chin", (0.0, 0.85, -0.5), 1),
    ("Jaw_L", (-0.5, 0.45, -0.1), 1),
    ("Throat", (0.0, 0.6, -0.3), 1),
    ((9.0, 2.2), (0.0, 0.5, -0.3), 1),
    ("NoseTip", (0.0, 0.1, -0.35), 2),
    ("NoseBridge", (0.0, 0.0, -0.15), 2),
    ("Cheek_L", (0.35, -0.2, 0.45), 1),
    ("Ear_L", (-0.25, 0.3, 0.0), 1),
)

#: proportions of an 80-year-old relative to an adult head (senescence weight 1)
ELDER_EDITS: tuple[_Edit, ...] = (
    ("Cheek_L", (0.15, -0.6, -0.15), 1),
    ("Jaw_L", (0.4, -0.55, 0.1), 1),
    ("Chin", (0.0, -0.3, -0.25), 1),
    ("NoseTip", (0.0, -0.4, 0.25), 1),
    ("Ear_L", (0.25, -0.7, 0.0), 1),
    ("Throat", (0.0, -0.45, 0.45), 1),
    ((9.0, 2.2), (0.0, -0.3, 0.35), 1),
    ((2.2, 1.75), (-0.2, 0.0, -0.15), 1),
    ("Forehead", (0.0, 0.0, -0.2), 1),
    # thinner lips: the vermilion recedes
    ((1.0, 0.3), (0.0, 0.0, -0.12), 2),
    ((8.0, 0.3), (0.0, 0.0, -0.1), 2),
)


@dataclass(frozen=True)
class Wrinkle:
    """A crease or fold: an offset field along the normal around a parameter-space curve.

    Parameters
    ----------
    name : str
    anchors : tuple of (landmark name, (du, dv))   the curve's polyline in parameter space,
        each vertex a landmark's ``(u, v)`` plus a parameter delta (left side; mirrored)
    depth : float, cm       groove depth at 80 years (> 0 carves into the skin)
    width : float, cm       Gaussian half-width of the groove across the curve
    level : int             level whose offsets carry it (3 or 4)
    bulge : float, cm       height of a fold beside the groove (sagging tissue), 0 for none
    bulge_side : float      +1: the fold lies on the side away from the mouth (larger v),
                            -1: towards it
    """

    name: str
    anchors: tuple[tuple[str, tuple[float, float]], ...]
    depth: float
    width: float
    level: int = 4
    bulge: float = 0.0
    bulge_side: float = 1.0


#: the wrinkles of an 80-year-old (left side; every wrinkle is mirrored)
WRINKLES: tuple[Wrinkle, ...] = (
    *(Wrinkle(f"forehead_{i}", (("Glabella", (0.0, g)), ("InnerBrow_L", (0.125 - 0.02 * i, b)),
                                ("OuterBrow_L", (-0.19 - 0.05 * i, o))),
              depth=0.13, width=0.3)
      for i, (g, b, o) in enumerate(((0.167, 0.125, -0.02), (0.292, 0.229, 0.083),
                                     (0.396, 0.312, 0.167)))),
    *(Wrinkle(f"crows_feet_{i}", (("OuterBrow_L", a), ("OuterBrow_L", b)),
              depth=0.07, width=0.14)
      for i, (a, b) in enumerate((((0.375, -0.042), (0.355, 0.042)),
                                  ((0.542, -0.104), (0.605, -0.021)),
                                  ((0.605, -0.167), (0.75, -0.146))))),
    Wrinkle("nasolabial", (("Nostril_L", (0.271, 0.104)), ("Nostril_L", (1.062, -0.041)),
                           ("MouthCorner_L", (-1.833, 0.562)),
                           ("MouthCorner_L", (-0.9, 0.62))),
            depth=0.16, width=0.35, level=3, bulge=0.25, bulge_side=1.0),
    Wrinkle("marionette", (("MouthCorner_L", (0.312, 0.583)), ("MouthCorner_L", (1.438, 1.146))),
            depth=0.08, width=0.3),
    Wrinkle("eye_bag", (("LowerEyelid_L", (-0.187, -0.167)), ("LowerEyelid_L", (0.146, -0.083)),
                        ("LowerEyelid_L", (0.334, 0.042))),
            depth=-0.12, width=0.35, level=3),
)

_CUTOFF = 0.004  # cm: smaller wrinkle offsets are not stored
_SAMPLES = 48  # samples per curve
_LIP_FADE = (0.55, 0.8)  # v over which wrinkles fade in away from the mouth


def youth_weight(years: float) -> float:
    """Growth weight: 1 at 8 years, 0 from 20 on (1.25 at 5)."""
    return float(np.clip((20.0 - years) / 12.0, 0.0, 1.25))


def senescence_weight(years: float) -> float:
    """Aging weight: 0 up to 30 years, 1 at 80 (1.3 at 95)."""
    return float(np.clip((years - 30.0) / 50.0, 0.0, 1.3))


def _check_age(value: float, what: str) -> float:
    lo, hi = AGE_RANGE
    if not np.isfinite(value) or not lo <= value <= hi:
        raise FaceError(f"{what}: expected an age in {lo:g}..{hi:g} years, got {value}")
    return float(value)


def _mirror_edits(head: Head, table: tuple[_Edit, ...], weight: float
                  ) -> list[tuple[np.ndarray, np.ndarray, int]]:
    out = []
    for where, delta, level in table:
        uv = np.asarray(head.landmarks[where] if isinstance(where, str) else where, float)
        d = np.asarray(delta, np.float64) * weight
        out.append((uv, d, level))
        u = float(np.mod(uv[0], shape.NU))
        on_midline = min(u, shape.NU - u) < 1e-9 or abs(u - 0.5 * shape.NU) < 1e-9
        if (where.endswith("_L") if isinstance(where, str) else not on_midline):
            out.append((mirror_uv(uv), d * np.array([-1.0, 1.0, 1.0]), level))
    return out


def age_edits(head: Head, years: float, *, reference: float = 35.0
              ) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """The proportion edit points of aging ``head`` from ``reference`` to ``years``.

    Returns
    -------
    list of ``(uv (2,), delta (3,) cm, level)``, for :func:`lw_usd.face.variants.apply_edits`
    """
    wy = youth_weight(years) - youth_weight(reference)
    ws = senescence_weight(years) - senescence_weight(reference)
    edits = []
    if wy != 0.0:
        edits += _mirror_edits(head, CHILD_EDITS, wy)
    if ws != 0.0:
        edits += _mirror_edits(head, ELDER_EDITS, ws)
    return edits


def _curve_uv(landmarks: dict[str, np.ndarray], wrinkle: Wrinkle) -> list[np.ndarray]:
    """Parameter samples ``(_SAMPLES, 2)`` along a wrinkle's polyline and its mirror image.

    A curve that starts on the midline (``u = 0`` or ``u = 9``) continues into its mirror
    image as one curve, so it does not fade out at the midline.
    """
    pts = np.array([np.asarray(landmarks[n], float) + np.asarray(d, float)
                    for n, d in wrinkle.anchors])
    u0 = float(np.mod(pts[0, 0], shape.NU))
    mid = min(u0, shape.NU - u0) < 1e-9 or abs(u0 - 0.5 * shape.NU) < 1e-9
    mirror = np.column_stack([2 * u0 - pts[:, 0], pts[:, 1]])
    polys = [np.concatenate([mirror[::-1], pts[1:]])] if mid else [pts, mirror]
    if not mid:
        polys[1] = np.column_stack([shape.NU - pts[:, 0], pts[:, 1]])
    out = []
    for poly in polys:
        seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        t = np.linspace(0.0, s[-1], _SAMPLES * (2 if mid else 1))
        c = np.stack([np.interp(t, s, poly[:, 0]), np.interp(t, s, poly[:, 1])], 1)
        out.append(np.mod(c, [shape.NU, shape.NV]))
    return out


def _wrinkle_field(net: np.ndarray, nodes: np.ndarray, node_pts: np.ndarray,
                   curve: np.ndarray, w: Wrinkle, level: int, scale: float) -> np.ndarray:
    """Normal offsets (n,) cm at the level's CV nodes for one wrinkle curve."""
    from scipy.spatial import cKDTree

    cp = evaluate_net(net, curve, level=level)
    d, i = cKDTree(cp).query(node_pts, distance_upper_bound=4.0 * w.width)
    near = np.isfinite(d)
    out = np.zeros(len(node_pts))
    if not near.any():
        return out
    d, i = d[near], i[near]
    s = i / (len(curve) - 1.0)
    taper = np.sin(np.pi * np.clip(s, 0.0, 1.0)) ** 0.5       # fades at both ends
    g = np.exp(-(d / w.width) ** 2)
    field = -w.depth * g
    if w.bulge:
        # the side of the curve away from the mouth (larger v) or towards it
        side = np.sign(nodes[near, 1] - curve[i, 1])
        bump = np.exp(-((d - 1.6 * w.width) / w.width) ** 2)
        field = field + w.bulge * bump * (side == w.bulge_side)
    out[near] = scale * field * taper
    return out


def add_wrinkles(hs: HierarchicalSurface, landmarks: dict[str, np.ndarray], weight: float,
                 wrinkles: tuple[Wrinkle, ...] = WRINKLES) -> HierarchicalSurface:
    """Add wrinkle offsets (along the normal, levels 3-4) to a head surface.

    Parameters
    ----------
    hs : HierarchicalSurface   a head (default parameterization)
    landmarks : dict name -> (2,) float64 (u, v)
    weight : float             1 = the tabulated depths (80 years); <= 0 adds nothing
    wrinkles : tuple of Wrinkle

    Returns
    -------
    HierarchicalSurface        same base and offsets plus the wrinkle offsets (values
                               below 0.004 cm are not stored)
    """
    if weight <= 0.0 or not wrinkles:
        return hs
    net = push_down(make_operators(hs))[-1]
    dense = hs.dense_offsets()
    for level in sorted({w.level for w in wrinkles}):
        bu, bv = hs.bases[level]
        uu, vv = np.meshgrid(bu.nodes(), bv.nodes(), indexing="ij")
        nodes = np.stack([uu.ravel(), vv.ravel()], 1)
        # only nodes on the face (the fields are local; this keeps the queries small)
        face = (nodes[:, 1] > 0.0) & (nodes[:, 1] < 2.1)
        node_pts = evaluate_net(net, nodes[face], level=hs.levels - 1)
        total = np.zeros(len(nodes))
        for w in wrinkles:
            if w.level != level:
                continue
            for c in _curve_uv(landmarks, w):
                total[face] += _wrinkle_field(net, nodes[face], node_pts, c, w,
                                              hs.levels - 1, weight)
        # no wrinkles on the lips and around the mouth corners, where the frames of the
        # coarser surface turn quickly (the rings focus on the corners)
        total *= np.clip((nodes[:, 1] - _LIP_FADE[0]) / (_LIP_FADE[1] - _LIP_FADE[0]), 0, 1)
        total[np.abs(total) < _CUTOFF] = 0.0
        dense[level] = dense[level].copy()
        dense[level][..., 2] += total.reshape(dense[level].shape[:2])
    return hs.with_dense_offsets(dense)


def _displacement(old: HierarchicalSurface, new: HierarchicalSurface, uv: np.ndarray
                  ) -> np.ndarray:
    a = push_down(make_operators(old))[-1]
    b = push_down(make_operators(new))[-1]
    return evaluate_net(b, uv, level=old.levels - 1) - evaluate_net(a, uv, level=old.levels - 1)


def age_head(head: Head, years: float, *, reference: float = 35.0,
             wrinkles: bool = True) -> Head:
    """The same character at another age.

    Parameters
    ----------
    head : Head          any head built by :func:`lw_usd.face.build.build_head`
    years : float        target age, 5..95 (:data:`AGE_RANGE`)
    reference : float    the age ``head`` represents (default head: 35)
    wrinkles : bool      add the fine-level wrinkles (only when ``years > reference``)

    Returns
    -------
    Head   named ``"<name>_age<years>"``; same landmarks, muscles and parameterization;
           eyes and teeth re-seated; at most :data:`WRINKLE_OFFSET_ALLOWANCE` more offsets

    Raises
    ------
    FaceError   an age outside :data:`AGE_RANGE`
    """
    from lw_usd.face.build import seat_parts

    years = _check_age(years, "age")
    reference = _check_age(reference, "reference age")
    if years == reference:
        return head
    hs = head.surface
    edits = age_edits(head, years, reference=reference)
    if edits:
        hs = apply_edits(hs, edits)
    if wrinkles:
        hs = add_wrinkles(hs, head.landmarks,
                          senescence_weight(years) - senescence_weight(reference))
    # the eyes follow their sockets, the teeth the mouth (as for variants)
    u, v = np.meshgrid(np.linspace(-0.6, 0.6, 9), np.linspace(-0.3, 0.3, 7), indexing="ij")
    ring = np.stack([u.ravel(), v.ravel()], 1)
    eye_uv = [ring + np.array([eu, shape.EYE_UV[1]])
              for eu in (shape.EYE_UV[0], shape.NU - shape.EYE_UV[0])]
    eye_shift = np.array([_displacement(head.surface, hs, e).mean(axis=0) for e in eye_uv])
    mouth_uv = np.array([[0.0, 3.9], [9.0, 3.9], [4.5, 3.9], [13.5, 3.9]])
    mouth_shift = _displacement(head.surface, hs, mouth_uv).mean(axis=0)
    parts, centres = seat_parts(hs, eye_centers=head.bones.eye_centers + eye_shift,
                                mouth_shift=mouth_shift)
    bones = replace(head.bones, eye_centers=centres,
                    jaw_pivot=head.bones.jaw_pivot + mouth_shift * np.array([0.0, 1.0, 0.0]))
    return Head(name=f"{head.name}_age{years:g}", surface=hs, muscles=head.muscles,
                landmarks=dict(head.landmarks), bones=bones, parts=parts,
                samples_per_patch=head.samples_per_patch)
