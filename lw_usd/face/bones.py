"""The head's bones: jaw and neck weights of the level-0 control vertices, pivots, posing.

The level-0 net of the 18 x 4 torus has one control vertex per patch corner: column ``i`` sits
at ``u = i`` (around the mouth: 0 upper-lip midline, 4.5 left corner, 9 lower-lip midline),
row ``j`` at ``v = j`` (0 the lips, 1 the mid face and chin, 2 crown / under-chin, 3 the neck
base rim). The jaw carries the lower half (columns near ``u = 9``) of rows 0 and 1 fully, the
under-chin row partly and nothing of the neck base, with a smooth blend through the cheeks
(``u`` between 1.5 and 7.5 and between 10.5 and 16.5). The head (neck) weight is 1 on the face
and the skull and 0 on the neck base rim; the throat and the neck between them blend
through the B-spline basis.

Posing is :mod:`lw_usd.muscles.pose` (one implementation of the conventions); this module
adds the head-level wrappers. The bones move the levels 0 .. ``BONE_LEVEL`` rigidly with the
refined weights (:func:`posed_nets`): posing level 0 alone turns the big level-1/2 offsets
of the throat and mouth cavity with the sheared coarse frames and folds the floor of the
mouth at full opening.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from lw_usd.face import shape
from lw_usd.face.model import Head
from lw_usd.hbspline import LevelOperators, make_operators, push_down
from lw_usd.muscles.bones import Bones
from lw_usd.muscles.pose import bone_hook, part_transforms
from lw_usd.muscles.pose import pose_base_points as _pose_base_points

__all__ = [
    "JAW_PIVOT",
    "NECK_PIVOT",
    "JAW_FORWARD",
    "jaw_weight_field",
    "make_bones",
    "neck_weight_field",
    "pose_base_points",
    "pose_parts",
    "posed_nets",
]

#: a point on the condylar (hinge) axis, just in front of the ears, cm
JAW_PIVOT = np.array([0.0, 3.0, 0.2])
#: top of the spine, behind and below the ears, cm
NECK_PIVOT = np.array([0.0, 0.8, -2.8])
#: forward slide of the jaw at 30 degrees of opening, cm
JAW_FORWARD = 0.9

_JAW_ROWS = np.array([1.0, 1.0, 0.4, 0.0])  # lips, chin, under-chin (part), throat


def jaw_weight_field(u: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Jaw weight of the level-0 vertex at column parameter ``u`` and row ``j`` (0..3)."""
    du = np.abs(np.mod(np.asarray(u, dtype=np.float64) - 9.0 + 9.0, 18.0) - 9.0)
    # 1 for |u - 9| <= 1.5, 0 for >= 7.5: a wide blend, so the level-0 shear of the small
    # interior rings (throat, cavity) stays gentle and their frames do not flip under a pose
    around = shape.smoothstep((7.5 - du) / 6.0)
    return around * _JAW_ROWS[np.asarray(j)]


def neck_weight_field(u: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Head (neck) weight of the level-0 vertex at ``u`` and row ``j`` (0..3)."""
    u = np.asarray(u, dtype=np.float64)
    j = np.asarray(j)
    row2 = 0.75 + 0.25 * np.cos(np.pi * u / 18.0) ** 2      # crown 1, under-chin 0.75
    return np.select([j <= 1, j == 2], [np.ones_like(u), row2], 0.0)


def make_bones(nu0: int = shape.NU, nv0: int = shape.NV) -> Bones:
    """The default head's bones (weights ``(nu0, nv0)`` for the 18 x 4 level-0 net)."""
    ii, jj = np.meshgrid(np.arange(nu0), np.arange(nv0), indexing="ij")
    return Bones(
        jaw_weights=jaw_weight_field(ii * (shape.NU / nu0), jj),
        neck_weights=neck_weight_field(ii * (shape.NU / nu0), jj),
        jaw_pivot=JAW_PIVOT.copy(),
        jaw_axis=np.array([1.0, 0.0, 0.0]),
        jaw_forward=JAW_FORWARD,
        neck_pivot=NECK_PIVOT.copy(),
        eye_centers=shape.EYE_CENTERS.copy(),
    )


def pose_base_points(head: Head, jaw_deg=0.0, neck_deg3=None, *,
                     base_points: np.ndarray | None = None) -> np.ndarray:
    """Level-0 control vertices posed by the jaw, then by the head rotation.

    Each vertex rotates about the hinge by ``jaw_weight * jaw_deg`` (and slides forward by
    ``jaw_weight * jaw_forward * jaw_deg / 30``), then about the neck pivot by
    ``neck_weight * (pitch, yaw, roll)``.

    Parameters
    ----------
    head : Head
    jaw_deg : float or (F,) float64, degrees      positive opens the mouth
    neck_deg3 : (3,) or (F, 3) float64, degrees   (pitch, yaw, roll), default zero
    base_points : (nu0, nv0, 3) float64, cm       default ``head.surface.base_points``

    Returns
    -------
    (nu0, nv0, 3) or (F, nu0, nv0, 3) float64, cm
    """
    bp = head.surface.base_points if base_points is None else base_points
    return _pose_base_points(head.bones, bp, jaw_deg, neck_deg3)


def posed_nets(head: Head, jaw_deg=0.0, neck_deg3=None, *,
               ops: LevelOperators | None = None, grid: bool = True) -> list[np.ndarray]:
    """Every level's net of the skin posed by the bones (no muscles).

    Level 0 is :func:`pose_base_points`; the levels up to
    :data:`lw_usd.muscles.pose.BONE_LEVEL` get the bone corrections
    (:func:`lw_usd.muscles.pose.bone_corrections`); finer levels follow in their frames.

    Parameters
    ----------
    jaw_deg : float or (F,), degrees;  neck_deg3 : (3,) or (F, 3), degrees
    ops : LevelOperators, optional   of ``head.surface`` (made when not given)

    Returns
    -------
    list of (nu_k, nv_k, 3) or (F, nu_k, nv_k, 3) float64 per level (flat with ``grid=False``)
    """
    ops = make_operators(head.surface) if ops is None else ops
    bp = pose_base_points(head, jaw_deg, neck_deg3)
    return push_down(ops, bp, hook=bone_hook(head.bones, ops, jaw_deg, neck_deg3), grid=grid)


def pose_parts(head: Head, jaw=0.0, neck=None, gaze=None) -> Mapping[str, np.ndarray]:
    """Rigid transforms of the head's parts (column-vector 4x4, ``p' = T[:3,:3] p + T[:3,3]``).

    Eyes rotate about their centres by the gaze (yaw, pitch; degrees) and then follow the
    skull; the upper teeth follow the skull, the lower teeth the jaw and the skull.

    Parameters
    ----------
    jaw : float or (F,), degrees;  neck : (3,) or (F, 3), degrees;  gaze : (2,) or (F, 2)

    Returns
    -------
    dict part name -> (4, 4) or (F, 4, 4) float64
    """
    skull, lower, eyes = part_transforms(head.bones, jaw, neck, gaze)   # the head turned once
    by_binding = {"skull": skull, "jaw": lower, "eye_L": eyes[:, 0], "eye_R": eyes[:, 1]}
    batched = np.ndim(jaw) == 1 or np.ndim(neck) == 2 or np.ndim(gaze) == 2
    return {part.name: np.array(by_binding[part.binding] if batched
                                else by_binding[part.binding][0])
            for part in head.parts}
