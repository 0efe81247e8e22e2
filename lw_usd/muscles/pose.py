"""Posing the bone levels: jaw, head (neck) and eyes, vectorized over a leading frame axis.

Conventions (centimetres, Y up, the face looks down +Z, the character's left is +X):

- Rotations follow the right-hand rule about their axis. A positive pitch (about +X) turns
  the face (or the gaze) down, a positive yaw (about +Y) turns it towards the character's
  left (+X), a positive roll (about +Z) tilts the top of the head towards the character's
  right (-X).
- The head rotation is ``Ry(yaw) @ Rx(pitch) @ Rz(roll)`` about ``Bones.neck_pivot``.
- 4x4 transforms act on column vectors: ``p' = T[:3, :3] @ p + T[:3, 3]`` (transpose them for
  USD's row-vector matrices).

The jaw rotates each level-0 control vertex about the hinge axis by ``weight * angle`` and
translates it forward (+Z) by ``weight * jaw_forward * angle / 30``; then the head rotates each
vertex about the neck pivot by ``neck_weight * (pitch, yaw, roll)``. Finer levels follow through
the hierarchy (paper §2.3.2), so the muscles attached to a moved level move with it.

The bones act on the coarse level through its weights, but the coarse net of a small head
is too coarse for the jaw: a whole level-0 row span holds the throat and the mouth cavity,
and the level-1 and level-2 offsets there, turned with the partly rotated frames of the
coarser surface, fold the floor of the mouth. So the posed levels ``1 .. BONE_LEVEL`` are the
neutral nets of those levels moved by the same bone weights, refined (the subdivision of the
level-0 weight map), and finer levels ride along in their frames:
:func:`bone_corrections` gives what a push-down of the posed level-0 net must add to the
levels ``1 .. BONE_LEVEL``, and :func:`bone_hook` adds it in :func:`lw_usd.hbspline.push_down`.
"""

from __future__ import annotations

import functools

import numpy as np

from lw_usd.errors import MuscleError
from lw_usd.hbspline import LevelOperators, push_down, refine_level
from lw_usd.hbspline.hierarchy import _kernels  # the compiled kernels, or None (numpy path)
from lw_usd.hbspline.portable import matmul, norm
from lw_usd.muscles.bones import Bones

__all__ = [
    "BONE_LEVEL",
    "JAW_FORWARD_REFERENCE_DEG",
    "bone_corrections",
    "bone_hook",
    "pose_levels",
    "axis_angle_matrices",
    "euler_matrices",
    "pose_base_points",
    "pose_eyes",
    "jaw_transform",
    "head_transform",
    "part_transforms",
]

#: the jaw opening (degrees) at which the forward translation equals ``Bones.jaw_forward``
JAW_FORWARD_REFERENCE_DEG = 30.0

#: the finest level the bones move rigidly (through the refined weights); finer levels follow
BONE_LEVEL = 2

_FORWARD = np.array([0.0, 0.0, 1.0])
_X, _Y, _Z = np.eye(3)


def _frames(values, width: int | None, what: str) -> tuple[np.ndarray, bool]:
    """Values as ``(F,)`` or ``(F, width)`` float64 and whether the input had a frame axis."""
    arr = np.asarray(0.0 if values is None else values, dtype=np.float64)
    if width is None:
        batched = arr.ndim == 1
        if arr.ndim > 1:
            raise MuscleError(f'"{what}" must be a number or (F,) per frame, got shape {arr.shape}')
        arr = arr.reshape(-1)
    else:
        if values is None:
            arr = np.zeros(width)
        batched = arr.ndim == 2
        if arr.shape[-1:] != (width,) or arr.ndim > 2:
            raise MuscleError(f'"{what}" must be ({width},) or (F, {width}) degrees, '
                              f"got shape {arr.shape}")
        arr = arr.reshape(-1, width)
    if not np.all(np.isfinite(arr)):
        raise MuscleError(f'"{what}" must be finite degrees, got {arr.tolist()}')
    return arr, batched


def axis_angle_matrices(axis: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` about a unit ``axis (3,)`` by ``angle_rad (...)``."""
    kx, kxkx = _cross_matrices(tuple(np.asarray(axis, dtype=np.float64).reshape(3).tolist()))
    a = np.asarray(angle_rad, dtype=np.float64)[..., None, None]
    return _EYE3 + np.sin(a) * kx + (1.0 - np.cos(a)) * kxkx


_EYE3 = np.eye(3)


@functools.lru_cache(maxsize=64)
def _cross_matrices(axis: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """The cross-product matrix of the unit ``axis`` and its square (axes are few: a rig's
    jaw hinge and the coordinate axes; computed once each, the same values every time)."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / norm(k)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    kxkx = matmul(kx, kx)
    kx.flags.writeable = kxkx.flags.writeable = False
    return kx, kxkx


def euler_matrices(pitch_yaw_roll_deg: np.ndarray) -> np.ndarray:
    """``Ry(yaw) @ Rx(pitch) @ Rz(roll)`` as ``(..., 3, 3)`` from ``(..., 3)`` degrees."""
    r = np.radians(np.asarray(pitch_yaw_roll_deg, dtype=np.float64))
    rx = axis_angle_matrices(np.array([1.0, 0.0, 0.0]), r[..., 0])
    ry = axis_angle_matrices(np.array([0.0, 1.0, 0.0]), r[..., 1])
    rz = axis_angle_matrices(np.array([0.0, 0.0, 1.0]), r[..., 2])
    return matmul(matmul(ry, rx), rz)


def _rigid(rot: np.ndarray, pivot: np.ndarray, shift: np.ndarray | None = None) -> np.ndarray:
    """4x4 ``(..., 4, 4)``: rotate ``rot (..., 3, 3)`` about ``pivot``, then add ``shift``."""
    lead = np.broadcast_shapes(rot.shape[:-2], np.shape(pivot)[:-1])
    t = np.zeros((*lead, 4, 4))
    t[..., :3, :3] = rot
    t[..., :3, 3] = pivot - np.einsum("...ab,...b->...a", rot, pivot) + (
        0.0 if shift is None else shift)
    t[..., 3, 3] = 1.0
    return t


def pose_base_points(bones: Bones, base_points: np.ndarray, jaw_deg=0.0, neck_deg=None,
                     *, out: np.ndarray | None = None) -> np.ndarray:
    """Pose the level-0 control vertices by the jaw and the head rotation.

    Parameters
    ----------
    bones : Bones
    base_points : (nu0, nv0, 3) float64, cm   neutral level-0 control vertices
    jaw_deg : float or (F,) float64, degrees   jaw opening (rotation about the hinge axis)
    neck_deg : (3,) or (F, 3) float64, degrees (pitch, yaw, roll) of the head; default zero
    out : (F, nu0, nv0, 3) float64, optional   preallocated result

    Returns
    -------
    (nu0, nv0, 3) float64, cm when neither angle has a frame axis, else (F, nu0, nv0, 3).
    """
    bp = np.asarray(base_points, dtype=np.float64)
    if bp.ndim != 3 or bp.shape[2] != 3 or bp.shape[:2] != np.shape(bones.jaw_weights):
        raise MuscleError(f"base points must be (nu0, nv0, 3) matching the bone weights "
                          f"{np.shape(bones.jaw_weights)}, got {bp.shape}")
    jaw, neck, batched = _frames_of(jaw_deg, neck_deg)
    nf = len(jaw)
    p = _pose_points(bones, bp.reshape(-1, 3), np.asarray(bones.jaw_weights).reshape(-1),
                     np.asarray(bones.neck_weights).reshape(-1), jaw, neck)
    res = p.reshape(nf, *bp.shape)
    if out is not None:
        out[...] = res
        res = out
    return res if batched else res[0]


def _frames_of(jaw_deg, neck_deg) -> tuple[np.ndarray, np.ndarray, bool]:
    jaw, jb = _frames(jaw_deg, None, "jaw")
    neck, nb = _frames(neck_deg, 3, "neck")
    nf = max(len(jaw), len(neck))
    if len(jaw) not in (1, nf) or len(neck) not in (1, nf):
        raise MuscleError(f'"jaw" and "neck" disagree in frames: {len(jaw)} vs {len(neck)}')
    return np.broadcast_to(jaw, (nf,)), np.broadcast_to(neck, (nf, 3)), jb or nb


def _pose_points(bones: Bones, pts: np.ndarray, wj: np.ndarray, wn: np.ndarray,
                 jaw: np.ndarray, neck: np.ndarray) -> np.ndarray:
    """Points ``(n, 3)`` with jaw and neck weights ``(n,)`` posed per frame: ``(F, n, 3)``.

    Computed component-major (``(3, F, n)``, each component contiguous); the three head turns
    are turns about coordinate axes, so each touches two components and leaves the third
    exactly as it was.
    """
    wj = np.asarray(wj, dtype=np.float64)
    wn = np.asarray(wn, dtype=np.float64)
    nf, n = len(jaw), len(pts)
    # jaw: per-vertex rotation by weight * angle about the hinge, plus forward translation
    # (a zero turn is exact identity, so the vertices and frames without one are skipped)
    piv = np.asarray(bones.jaw_pivot, dtype=np.float64)
    p = np.empty((3, nf, n))
    p[...] = (pts - piv).T[:, None, :]
    sel = np.flatnonzero(wj)
    if len(sel) and np.any(jaw):
        ang = np.radians(jaw)[:, None] * wj[None, sel]                 # (F, s)
        k = np.asarray(bones.jaw_axis, dtype=np.float64)
        k = np.ascontiguousarray(k / norm(k))
        c, s = np.cos(ang), np.sin(ang)
        if _kernels is not None:      # in place, the same operations as _rotate
            _kernels.pose_cols(p, nf, n, sel, c, s, -1, k)
        else:
            p[:, :, sel] = _rotate(k, c, s, p[:, :, sel])
    p += piv[:, None, None]
    p[2] += float(bones.jaw_forward) * (jaw[:, None] / JAW_FORWARD_REFERENCE_DEG) * wj[None, :]
    # head: per-vertex rotation by neck_weight * (pitch, yaw, roll) about the neck pivot,
    # Ry(yaw) @ Rx(pitch) @ Rz(roll) applied right to left
    npiv = np.asarray(bones.neck_pivot, dtype=np.float64)
    p -= npiv[:, None, None]
    sel = np.flatnonzero(wn)
    if len(sel) and np.any(neck):
        r = np.radians(neck)[:, :, None] * wn[None, None, sel]          # (F, 3, s)
        # Rz, Rx, Ry; the turn about axis ax moves components (ax + 1, ax + 2) mod 3
        turns = [(ax, np.cos(r[:, ax]), np.sin(r[:, ax])) for ax in (2, 0, 1)
                 if np.any(neck[:, ax])]
        if _kernels is not None:      # in place, the same operations as _turn
            for ax, c, s in turns:
                _kernels.pose_cols(p, nf, n, sel, c, s, ax, _NO_AXIS)
        else:
            q = p[:, :, sel]
            for ax, c, s in turns:
                _turn(q[(ax + 1) % 3], q[(ax + 2) % 3], c, s)
            p[:, :, sel] = q
    p += npiv[:, None, None]
    return p.transpose(1, 2, 0)


_NO_AXIS = np.zeros(0)     # pose_cols' axis argument for the turns about coordinate axes


def _turn(x: np.ndarray, y: np.ndarray, c: np.ndarray, s: np.ndarray) -> None:
    """Turn the pair ``(x, y)`` in place by the angles whose cosines and sines are ``c``,
    ``s`` (right-handed about the third axis)."""
    xs = x * s
    x *= c
    x -= y * s
    y *= c
    y += xs


def _rotate(k: np.ndarray, c: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors ``v (3, F, n)`` (component-major) rotated about the unit axis ``k`` by the
    angles ``(F, n)`` whose cosines and sines are ``c``, ``s`` (Rodrigues)."""
    x, y, z = v
    t = (x * k[0] + y * k[1] + z * k[2]) * (1.0 - c)
    out = np.empty(v.shape)
    out[0] = x * c + (k[1] * z - k[2] * y) * s + t * k[0]
    out[1] = y * c + (k[2] * x - k[0] * z) * s + t * k[1]
    out[2] = z * c + (k[0] * y - k[1] * x) * s + t * k[2]
    return out


def _bone_levels(bones: Bones, ops: LevelOperators, level: int):
    """Neutral flat nets and refined (jaw, neck) weights of levels 0..level (cached)."""
    key = ("bone_levels", level, np.asarray(bones.jaw_weights).tobytes(),
           np.asarray(bones.neck_weights).tobytes())
    got = ops._cache.get(key)
    if got is None:
        # the batched path's bits, the same on every machine (lw_usd.hbspline.portable): a
        # bake's posed levels start from these nets
        nets = push_down(ops, stop=level, grid=False, single_fast=False)
        wj = [np.asarray(bones.jaw_weights, dtype=np.float64).reshape(-1)]
        wn = [np.asarray(bones.neck_weights, dtype=np.float64).reshape(-1)]
        for k in range(level):
            wj.append(ops.refine[k] @ wj[-1])
            wn.append(ops.refine[k] @ wn[-1])
        got = ops._cache[key] = ([np.asarray(n, dtype=np.float64) for n in nets], wj, wn)
    return got


def pose_levels(bones: Bones, ops: LevelOperators, jaw_deg=0.0, neck_deg=None, *,
                level: int = BONE_LEVEL) -> list[np.ndarray]:
    """The rigidly posed levels ``0 .. level``: each level's neutral net posed vertex by
    vertex with that level's (refined) bone weights.

    Returns
    -------
    list of ``level + 1`` arrays ``(F, n_k, 3)`` float64 (flat nets; level 0 is
    :func:`pose_base_points` of the base points). Frames with no pose get the neutral nets.
    """
    jaw, neck, _ = _frames_of(jaw_deg, neck_deg)
    level = min(int(level), ops.levels - 1)
    nets = _bone_levels(bones, ops, level)[0]
    posed, cur = _posed(bones, ops, jaw, neck, level)
    if posed.all():
        return cur
    out = [np.broadcast_to(n, (len(jaw), *n.shape)).copy() for n in nets]
    for o, c in zip(out, cur):
        o[posed] = c
    return out


def _posed(bones: Bones, ops: LevelOperators, jaw: np.ndarray, neck: np.ndarray, level: int):
    """``(mask of the frames with a pose, levels 0..level posed for those frames only)``."""
    nets, wj, wn = _bone_levels(bones, ops, level)
    posed = (jaw != 0.0) | np.any(neck != 0.0, axis=1)
    if not posed.any():
        return posed, [n[None][:0] for n in nets]
    jp, npd = jaw[posed], neck[posed]
    return posed, [_pose_points(bones, nets[k], wj[k], wn[k], jp, npd)
                   for k in range(level + 1)]


def bone_corrections(bones: Bones, ops: LevelOperators, jaw_deg=0.0, neck_deg=None, *,
                     level: int = BONE_LEVEL) -> list[np.ndarray]:
    """What the levels ``1 .. level`` of a push-down of the posed level-0 net must add.

    Level ``k`` of the pose is the neutral level-``k`` net posed vertex by vertex with the
    refined bone weights (:func:`pose_levels`); the correction is that minus the push-down
    step (refinement plus the level-``k`` offsets) of the posed level ``k - 1``. So
    ``refine(X_{k-1}) + C_k`` is the rigidly posed level ``k`` when level ``k - 1`` is, and
    muscle displacements of coarser levels are refined on top. Frames with no pose get exact
    zeros.

    Returns
    -------
    list of ``level + 1`` arrays ``(F, n_k, 3)`` float64 (index 0 is zero: level 0 is
    :func:`pose_base_points`).
    """
    jaw, neck, _ = _frames_of(jaw_deg, neck_deg)
    nf = len(jaw)
    level = min(int(level), ops.levels - 1)
    nets = _bone_levels(bones, ops, level)[0]
    out = [np.zeros((nf, len(nets[k]), 3)) for k in range(level + 1)]
    if level < 1:
        return out
    posed, only = _posed(bones, ops, jaw, neck, level)
    if not posed.any():
        return out
    m = int(posed.sum())
    for k in range(1, level + 1):
        prev, cur = only[k - 1], only[k]
        x = np.ascontiguousarray(prev.transpose(1, 0, 2)).reshape(len(nets[k - 1]), m * 3)
        ref = refine_level(ops, k, x, m, single_fast=False)
        out[k][posed] = cur - ref.reshape(len(nets[k]), m, 3).transpose(1, 0, 2)
    return out


def bone_hook(bones: Bones, ops: LevelOperators, jaw_deg=0.0, neck_deg=None, *,
              level: int = BONE_LEVEL, then=None):
    """A :func:`lw_usd.hbspline.push_down` hook adding :func:`bone_corrections`.

    ``push_down(ops, pose_base_points(bones, bp, jaw, neck), hook=bone_hook(bones, ops,
    jaw, neck))`` is the posed skin; ``then`` (another hook, e.g. the muscles) runs after.
    """
    corr = bone_corrections(bones, ops, jaw_deg, neck_deg, level=level)

    def hook(k: int, net: np.ndarray) -> np.ndarray:
        # net: flat (n_k, 3) or (F, n_k, 3); one pose (F = 1) applies to every frame
        if 1 <= k < len(corr):
            net = net + (corr[k] if net.ndim == 3 else corr[k][0])
        return net if then is None else then(k, net)

    return hook


def jaw_transform(bones: Bones, jaw_deg=0.0, neck_deg=None) -> np.ndarray:
    """Rigid 4x4 of the jaw (the lower teeth), ``(4, 4)`` or ``(F, 4, 4)``.

    With ``neck_deg`` the head rotation is composed on top (``head @ jaw``), which is what a
    part bound to the jaw needs.
    """
    jaw, jb = _frames(jaw_deg, None, "jaw")
    t = _jaw_rigid(bones, jaw)
    if neck_deg is not None:
        h = head_transform(bones, neck_deg)
        hb = h.ndim == 3
        t = matmul(h if hb else h[None], t)
        jb = jb or hb
    return t if jb else t[0]


def _jaw_rigid(bones: Bones, jaw: np.ndarray) -> np.ndarray:
    """``(F, 4, 4)``: the jaw's turn about its hinge and its forward slide, ``jaw (F,)``."""
    rot = axis_angle_matrices(bones.jaw_axis, np.radians(jaw))
    shift = float(bones.jaw_forward) * (jaw / JAW_FORWARD_REFERENCE_DEG)[:, None] * _FORWARD
    return _rigid(rot, np.asarray(bones.jaw_pivot, dtype=np.float64), shift)


def head_transform(bones: Bones, neck_deg=None) -> np.ndarray:
    """Rigid 4x4 of the skull (weight 1) about the neck pivot, ``(4, 4)`` or ``(F, 4, 4)``."""
    neck, nb = _frames(neck_deg, 3, "neck")
    t = _head_rigid(bones, neck)
    return t if nb else t[0]


def _head_rigid(bones: Bones, neck: np.ndarray) -> np.ndarray:
    """``(F, 4, 4)``: the skull's turn about the neck pivot, ``neck (F, 3)`` degrees."""
    return _rigid(euler_matrices(neck), np.asarray(bones.neck_pivot, dtype=np.float64))


def pose_eyes(bones: Bones, gaze_deg=None, neck_deg=None) -> np.ndarray:
    """Per-eye 4x4 transforms: rotate about the eye centre by the gaze, then follow the head.

    Parameters
    ----------
    gaze_deg : (2,) or (F, 2) float64, degrees   (yaw, pitch), the same for both eyes
    neck_deg : (3,) or (F, 3) float64, degrees   (pitch, yaw, roll) of the head

    Returns
    -------
    (2, 4, 4) or (F, 2, 4, 4) float64; index 0 is the left eye (+X), 1 the right eye.
    """
    gaze, gb = _frames(gaze_deg, 2, "gaze")
    h = head_transform(bones, neck_deg)
    hb = h.ndim == 3
    t = _eyes_on(bones, gaze, h if hb else h[None])
    return t if (gb or hb) else t[0]


def _eyes_on(bones: Bones, gaze: np.ndarray, h: np.ndarray) -> np.ndarray:
    """``(F, 2, 4, 4)``: the eyes turned by ``gaze (Fg, 2)`` degrees about their centres,
    then by the head transforms ``h (Fh, 4, 4)`` (one of the two counts 1 or both F)."""
    nf = max(len(gaze), len(h))
    if len(gaze) not in (1, nf) or len(h) not in (1, nf):
        raise MuscleError(f'"gaze" and "neck" disagree in frames: {len(gaze)} vs {len(h)}')
    g = np.radians(gaze)
    rot = matmul(axis_angle_matrices(np.array([0.0, 1.0, 0.0]), g[:, 0]),
                 axis_angle_matrices(np.array([1.0, 0.0, 0.0]), g[:, 1]))   # (Fg, 3, 3)
    centres = np.asarray(bones.eye_centers, dtype=np.float64).reshape(2, 3)
    eye = _rigid(rot[:, None], centres[None])                           # (Fg, 2, 4, 4)
    t = matmul(h[:, None], eye)
    return np.broadcast_to(t, (nf, 2, 4, 4)).copy()


def part_transforms(bones: Bones, jaw: np.ndarray, neck: np.ndarray,
                    gaze: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rigid transforms of a batch of frames, the head's computed once: ``(skull (F, 4,
    4), jaw (F, 4, 4), eyes (F, 2, 4, 4))`` for ``jaw (F,)``, ``neck (F, 3)`` and ``gaze
    (F, 2)`` degrees (or one frame of any of them); the values of :func:`head_transform`,
    :func:`jaw_transform` (with the neck) and :func:`pose_eyes`, as read-only arrays."""
    jaw_a, _ = _frames(jaw, None, "jaw")
    neck_a, _ = _frames(neck, 3, "neck")
    gaze_a, _ = _frames(gaze, 2, "gaze")
    nf = max(len(jaw_a), len(neck_a), len(gaze_a))
    if any(n not in (1, nf) for n in (len(jaw_a), len(neck_a), len(gaze_a))):
        raise MuscleError(f'"jaw", "neck" and "gaze" disagree in frames: {len(jaw_a)}, '
                          f"{len(neck_a)} and {len(gaze_a)}")
    h = _head_rigid(bones, neck_a)
    lower = matmul(h, _jaw_rigid(bones, jaw_a))
    eyes = _eyes_on(bones, gaze_a, h)
    return (np.broadcast_to(h, (nf, 4, 4)), np.broadcast_to(lower, (nf, 4, 4)),
            np.broadcast_to(eyes, (nf, 2, 4, 4)))
