"""The rig's skeleton: joints, their rest/bind and animated transforms, and the skin binding.

Joints (UsdSkel paths): ``root`` (the neck base, static), ``root/neck`` (head rotation about
``Bones.neck_pivot``), ``root/neck/jaw`` (hinge about ``Bones.jaw_pivot`` plus the forward
slide), ``root/neck/eye_L`` and ``root/neck/eye_R`` (gaze about the eye centres). Every joint's
bind transform is a pure translation to its pivot, so rest = identity rotation.

Skinning: the skin is bound to ``root`` and ``neck`` with two influences per point
(linear-blend skinning), the neck weight fitted per point to the exact bake's response to head
rotation; the jaw opens the skin through the ``jawOpen`` blend shape (not the jaw joint), so
the muscles' interplay with the jaw can be corrected by combination shapes. Eyes and teeth are
rigid: each is bound with one influence to its part's joint (``skull`` parts to ``neck``).

Conventions: 4x4 matrices here act on column vectors (``p' = T @ [p, 1]``) like
:mod:`lw_usd.muscles.pose`; the USD writer transposes them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lw_usd.muscles.pose import (
    JAW_FORWARD_REFERENCE_DEG,
    axis_angle_matrices,
    euler_matrices,
)

__all__ = ["JOINTS", "PART_JOINT", "SkelPose", "bind_transforms", "rest_transforms",
           "joint_local_transforms", "skinning_transforms", "fit_neck_weights", "skin_points",
           "unpose_points", "matrices_to_quaternions"]

JOINTS = ("root", "root/neck", "root/neck/jaw", "root/neck/eye_L", "root/neck/eye_R")
#: part binding -> joint index
PART_JOINT = {"skull": 1, "jaw": 2, "eye_L": 3, "eye_R": 4}
_PARENT = (-1, 0, 1, 1, 1)

#: neck poses (pitch, yaw, roll) degrees used to fit the skin's neck weights
FIT_POSES = ((12.0, 0.0, 0.0), (0.0, 15.0, 0.0), (0.0, 0.0, 10.0))


@dataclass(frozen=True)
class SkelPose:
    """Animated joint transforms of consecutive frames.

    local : (F, 5, 4, 4) float64   joint-local transforms (column vectors), JOINTS order
    world : (F, 5, 4, 4) float64   skeleton-space transforms
    """

    local: np.ndarray = field(repr=False)
    world: np.ndarray = field(repr=False)


def _pivots(bones) -> np.ndarray:
    """(5, 3) float64 joint pivots, cm."""
    return np.stack([np.zeros(3), np.asarray(bones.neck_pivot, np.float64),
                     np.asarray(bones.jaw_pivot, np.float64),
                     *np.asarray(bones.eye_centers, np.float64).reshape(2, 3)])


def _translate(t: np.ndarray) -> np.ndarray:
    m = np.zeros((*t.shape[:-1], 4, 4))
    m[..., :3, :3] = np.eye(3)
    m[..., :3, 3] = t
    m[..., 3, 3] = 1.0
    return m


def bind_transforms(bones) -> np.ndarray:
    """(5, 4, 4) skeleton-space bind transforms: translations to the joint pivots."""
    return _translate(_pivots(bones))


def rest_transforms(bones) -> np.ndarray:
    """(5, 4, 4) joint-local rest transforms (pivot minus the parent's pivot)."""
    piv = _pivots(bones)
    par = np.array([piv[p] if p >= 0 else np.zeros(3) for p in _PARENT])
    return _translate(piv - par)


def joint_local_transforms(bones, jaw: np.ndarray, neck: np.ndarray, gaze: np.ndarray
                           ) -> SkelPose:
    """Joint transforms that reproduce :class:`~lw_usd.face.evaluate.HeadEvaluator`'s parts.

    Parameters
    ----------
    jaw : (F,) degrees; neck : (F, 3) degrees (pitch, yaw, roll); gaze : (F, 2) degrees
    """
    jaw = np.asarray(jaw, np.float64).reshape(-1)
    neck = np.asarray(neck, np.float64).reshape(-1, 3)
    gaze = np.asarray(gaze, np.float64).reshape(-1, 2)
    f = len(jaw)
    rest = rest_transforms(bones)
    local = np.broadcast_to(rest, (f, 5, 4, 4)).copy()
    local[:, 1, :3, :3] = euler_matrices(neck)
    local[:, 2, :3, :3] = axis_angle_matrices(bones.jaw_axis, np.radians(jaw))
    shift = float(bones.jaw_forward) * (jaw / JAW_FORWARD_REFERENCE_DEG)
    local[:, 2, 2, 3] += shift
    g = np.radians(gaze)
    rot = (axis_angle_matrices(np.array([0.0, 1.0, 0.0]), g[:, 0])
           @ axis_angle_matrices(np.array([1.0, 0.0, 0.0]), g[:, 1]))
    local[:, 3, :3, :3] = rot
    local[:, 4, :3, :3] = rot
    world = np.empty_like(local)
    for j, p in enumerate(_PARENT):
        world[:, j] = local[:, j] if p < 0 else world[:, p] @ local[:, j]
    return SkelPose(local, world)


def skinning_transforms(bones, pose: SkelPose) -> np.ndarray:
    """(F, 5, 4, 4): ``world @ inverse(bind)`` of every joint (what moves a bound point)."""
    inv_bind = np.linalg.inv(bind_transforms(bones))
    return pose.world @ inv_bind[None]


def skin_points(points: np.ndarray, neck_weights: np.ndarray, skin_xf: np.ndarray) -> np.ndarray:
    """Linear-blend skinning of rest points ``(F, n, 3)`` by root (1 - w) and neck (w).

    skin_xf : (F, 5, 4, 4) from :func:`skinning_transforms`
    """
    p = np.asarray(points, np.float64)
    h = skin_xf[:, 1]
    moved = np.einsum("fab,fnb->fna", h[:, :3, :3], p) + h[:, None, :3, 3]
    w = np.asarray(neck_weights, np.float64)[None, :, None]
    return (1.0 - w) * p + w * moved


def unpose_points(points: np.ndarray, neck_weights: np.ndarray, skin_xf: np.ndarray
                  ) -> np.ndarray:
    """Invert :func:`skin_points`: rest-space points ``(F, n, 3)`` float64 for posed ones."""
    p = np.asarray(points, np.float64).copy()
    w = np.asarray(neck_weights, np.float64)
    for f in range(len(p)):
        h = skin_xf[f, 1]
        if np.allclose(h, np.eye(4), atol=1e-12):
            continue
        r, t = h[:3, :3], h[:3, 3]
        full = w >= 1.0 - 1e-9
        part = (w > 1e-9) & ~full
        p[f, full] = (p[f, full] - t) @ r
        if part.any():
            wp = w[part][:, None, None]
            m = (1.0 - wp) * np.eye(3) + wp * r
            rhs = p[f, part] - w[part][:, None] * t
            p[f, part] = np.linalg.solve(m, rhs[..., None])[..., 0]
    return p


def fit_neck_weights(neutral: np.ndarray, posed: np.ndarray, bones) -> np.ndarray:
    """Per-point neck weights ``(n,)`` in [0, 1] that best explain exact head rotations.

    Parameters
    ----------
    neutral : (n, 3) rest skin points; posed : (P, n, 3) the exact skin at :data:`FIT_POSES`

    Least squares per point of ``posed - p = w (H p - p)`` over the poses; points the
    rotation barely moves (near the pivot) get the weight of their nearest fitted neighbour
    along the array order, else 1.
    """
    p = np.asarray(neutral, np.float64)
    neck = np.asarray(FIT_POSES, np.float64)
    pose = joint_local_transforms(bones, np.zeros(len(neck)), neck, np.zeros((len(neck), 2)))
    h = skinning_transforms(bones, pose)[:, 1]
    d = np.einsum("fab,nb->fna", h[:, :3, :3], p) + h[:, None, :3, 3] - p
    y = np.asarray(posed, np.float64) - p
    num = np.einsum("fni,fni->n", d, y)
    den = np.einsum("fni,fni->n", d, d)
    ok = den > 1e-8
    w = np.ones(len(p))
    w[ok] = num[ok] / den[ok]
    return np.clip(w, 0.0, 1.0)


def matrices_to_quaternions(r: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` as (w, x, y, z) of rotation matrices ``(..., 3, 3)``."""
    r = np.asarray(r, np.float64)
    m = r.reshape(-1, 3, 3)
    q = np.empty((len(m), 4))
    tr = np.trace(m, axis1=1, axis2=2)
    cases = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], 1).argmax(1)
    for i, (mm, c) in enumerate(zip(m, cases)):
        if c == 0:
            s = np.sqrt(1.0 + tr[i]) * 2
            q[i] = [0.25 * s, (mm[2, 1] - mm[1, 2]) / s, (mm[0, 2] - mm[2, 0]) / s,
                    (mm[1, 0] - mm[0, 1]) / s]
        elif c == 1:
            s = np.sqrt(1.0 + mm[0, 0] - mm[1, 1] - mm[2, 2]) * 2
            q[i] = [(mm[2, 1] - mm[1, 2]) / s, 0.25 * s, (mm[0, 1] + mm[1, 0]) / s,
                    (mm[0, 2] + mm[2, 0]) / s]
        elif c == 2:
            s = np.sqrt(1.0 + mm[1, 1] - mm[0, 0] - mm[2, 2]) * 2
            q[i] = [(mm[0, 2] - mm[2, 0]) / s, (mm[0, 1] + mm[1, 0]) / s, 0.25 * s,
                    (mm[1, 2] + mm[2, 1]) / s]
        else:
            s = np.sqrt(1.0 + mm[2, 2] - mm[0, 0] - mm[1, 1]) * 2
            q[i] = [(mm[1, 0] - mm[0, 1]) / s, (mm[0, 2] + mm[2, 0]) / s,
                    (mm[1, 2] + mm[2, 1]) / s, 0.25 * s]
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(*r.shape[:-2], 4)
