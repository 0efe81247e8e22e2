"""Character variants made from the default head by a few dozen coarse edits (paper Figs 10-12).

Each variant is a list of edit points: a surface parameter (a landmark or an explicit
``(u, v)``), a world displacement (cm) and the level whose vertices carry it (0, 1 or 2).
Levels 0-2 are fully populated on the default head, so a variant adds no offsets: the fine
detail rides along on the moved coarse surface (reference + offset). Landmarks and the
parameterization are unchanged; the eyes and teeth are re-seated on the new shape. Edits on
the character's left are mirrored to the right automatically.

Edits shape the face and the head, never the inside: the change an edit makes to a level's
vertices fades out over ``v`` in :data:`EDIT_FADE` and is zero from there to the lips, over
the neck-base rim, the throat and the mouth cavity. At the rim the outer skin turns into the
throat and the two sheets lie close, so moving one and not the other folded them through each
other (120-470 crossing triangle pairs per variant before).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from lw_usd.errors import FaceError
from lw_usd.face import shape
from lw_usd.face.landmarks import mirror_uv
from lw_usd.face.model import Head
from lw_usd.hbspline import HierarchicalSurface, evaluate_net, make_operators, push_down
from lw_usd.hbspline.edit import edit_points

__all__ = ["VARIANTS", "EDIT_FADE", "variant_edits", "make_variant", "apply_edits", "edit_weight"]

# (where, (dx, dy, dz) cm, level); where = landmark name or (u, v); "_L" edits are mirrored
_Edit = tuple[str | tuple[float, float], tuple[float, float, float], int]

VARIANTS: dict[str, tuple[_Edit, ...]] = {
    # exaggerated: tall skull, big nose, round cheeks, small chin, big ears
    "cartoon": (
        ("Crown", (0.0, 2.4, 0.0), 1),
        ((0.0, 2.3), (0.0, 1.0, -0.8), 1),
        ("Forehead", (0.0, 0.8, 0.6), 1),
        ((2.0, 1.75), (0.7, 0.6, 0.0), 1),
        ("NoseTip", (0.0, -0.1, 1.1), 2),         # level 2: the lip below stays closed
        ("Cheek_L", (0.9, -0.1, 0.5), 1),
        ("Jaw_L", (-0.3, 0.1, 0.0), 1),
        ("Chin", (0.0, 0.3, -0.6), 1),
        ((4.5, 2.2), (0.3, 0.0, 0.0), 1),
        ((3.0, 2.3), (0.8, 0.8, 0.0), 1),
        ((6.5, 2.2), (0.6, 0.0, -0.6), 1),
        ((1.2, 2.0), (0.4, 0.8, 0.2), 1),
        ((0.0, 2.55), (0.0, 0.0, -1.0), 1),
    ),
    # ageing: sagging cheeks and jowls, longer nose and ears, receding forehead, wattle
    "elderly": (
        ("Cheek_L", (0.2, -0.7, -0.2), 1),
        ("Jaw_L", (0.45, -0.6, 0.1), 1),
        ("Chin", (0.0, -0.4, -0.3), 1),
        ("NoseTip", (0.0, -0.45, 0.25), 1),
        ("Ear_L", (0.3, -0.7, 0.0), 1),
        ("Forehead", (0.0, 0.0, -0.35), 1),
        ("Throat", (0.0, -0.5, 0.5), 1),
        ((9.0, 2.2), (0.0, -0.3, 0.2), 1),       # more forward folds it as the jaw opens
        ((3.0, 1.0), (0.25, -0.4, 0.0), 1),
        ((2.2, 1.75), (-0.2, 0.0, -0.2), 1),
        ("Crown", (0.0, -0.5, 0.0), 0),
        ((3.0, 2.3), (-0.2, -0.3, 0.0), 1),
        ((6.5, 2.2), (0.2, -0.3, 0.0), 1),
        ((1.2, 2.0), (-0.2, 0.0, -0.2), 1),
    ),
    # long domed cranium, gaunt cheeks, narrow jaw, flat nose and ears, thin neck
    "alien": (
        ("Crown", (0.0, 3.0, -1.5), 1),
        ((0.0, 2.3), (0.0, 1.5, -2.2), 1),
        ((1.5, 2.1), (0.6, 1.6, -1.0), 1),
        ((4.5, 2.0), (0.8, 0.8, -0.6), 1),
        ("Forehead", (0.0, 1.2, 0.4), 1),
        ("Cheek_L", (-0.7, 0.0, -0.4), 1),
        ("Jaw_L", (-0.35, 0.2, 0.0), 1),
        ("Chin", (0.0, 0.3, -0.5), 1),
        ("NoseTip", (0.0, 0.0, -0.9), 2),         # level 2: the upper lip stays unfolded
        ((2.5, 1.9), (0.5, 0.4, 0.0), 1),
        ((3.5, 2.35), (0.5, 0.6, -0.6), 1),      # more folds the throat as the jaw opens
        ((6.5, 2.2), (0.3, 0.5, -0.8), 1),
        ((0.0, 2.55), (0.0, 0.8, -1.5), 1),
    ),
}


#: overall strength of the variant edits (1 = the tabulated displacements)
_STRENGTH = 0.8
#: ``v`` over which an edit's change to the vertices fades from 1 to 0 (neck towards its base);
#: from its end to the lips (``v = 4``: neck-base rim, throat, mouth cavity) edits change nothing
EDIT_FADE = (2.0, 2.7)


def edit_weight(v: np.ndarray) -> np.ndarray:
    """How much of an edit a vertex at parameter ``v`` takes: 1 on the face and the head,
    a smooth fade over :data:`EDIT_FADE`, 0 inside (see the module doc)."""
    v = np.mod(np.asarray(v, dtype=np.float64), shape.NV)
    t = np.clip((v - EDIT_FADE[0]) / (EDIT_FADE[1] - EDIT_FADE[0]), 0.0, 1.0)
    return 1.0 - t * t * (3.0 - 2.0 * t)


def _mirror_delta(d: np.ndarray) -> np.ndarray:
    return np.array([-d[0], d[1], d[2]])


def variant_edits(head: Head, name: str) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """The edit points of a variant: a list of ``(uv (2,), delta (3,) cm, level)``."""
    if name not in VARIANTS:
        raise FaceError(f"unknown head variant {name!r}; expected one of "
                        f"{', '.join(['default', *VARIANTS])}")
    out = []
    for where, delta, level in VARIANTS[name]:
        uv = np.asarray(head.landmarks[where] if isinstance(where, str) else where, float)
        d = np.asarray(delta, dtype=np.float64) * _STRENGTH
        out.append((uv, d, level))
        u = float(np.mod(uv[0], shape.NU))
        on_midline = min(u, shape.NU - u) < 1e-9 or abs(u - 0.5 * shape.NU) < 1e-9
        mirrored = where.endswith("_L") if isinstance(where, str) else not on_midline
        if mirrored:
            out.append((mirror_uv(uv), _mirror_delta(d), level))
    return out


def apply_edits(hs: HierarchicalSurface, edits: list[tuple[np.ndarray, np.ndarray, int]]
                ) -> HierarchicalSurface:
    """Apply edit points level by level (coarsest first); each level's edits are solved
    jointly, and the change to each vertex is scaled by :func:`edit_weight` of its row."""
    for level in sorted({e[2] for e in edits}):
        sel = [e for e in edits if e[2] == level]
        new = edit_points(hs, np.array([e[0] for e in sel]), np.array([e[1] for e in sel]),
                          level)
        nu, nv = hs.grid_shape(level)
        w = edit_weight(np.arange(nv) * (shape.NV / nv))[None, :, None]
        if level == 0:
            hs = hs.with_base_points(hs.base_points + w * (new.base_points - hs.base_points))
        else:
            dense = hs.dense_offsets()
            dense[level] = dense[level] + w * (new.dense_offsets()[level] - dense[level])
            hs = hs.with_dense_offsets(dense)
    return hs


def _displacement(old: HierarchicalSurface, new: HierarchicalSurface, uv: np.ndarray
                  ) -> np.ndarray:
    a = push_down(make_operators(old))[-1]
    b = push_down(make_operators(new))[-1]
    L = old.levels - 1
    return evaluate_net(b, uv, level=L) - evaluate_net(a, uv, level=L)


def make_variant(head: Head, name: str) -> Head:
    """A variant of ``head`` (normally the default head) by name (see :data:`VARIANTS`)."""
    from lw_usd.face.build import seat_parts

    hs = apply_edits(head.surface, variant_edits(head, name))
    # the eyes follow their sockets, the teeth the mouth
    u, v = np.meshgrid(np.linspace(-0.6, 0.6, 9), np.linspace(-0.3, 0.3, 7), indexing="ij")
    ring = np.stack([u.ravel(), v.ravel()], 1)
    eye_shift = np.array([
        _displacement(head.surface, hs, ring + np.array([eu, shape.EYE_UV[1]])).mean(axis=0)
        for eu in (shape.EYE_UV[0], shape.NU - shape.EYE_UV[0])])
    mouth_uv = np.array([[0.0, 3.9], [9.0, 3.9], [4.5, 3.9], [13.5, 3.9]])
    mouth_shift = _displacement(head.surface, hs, mouth_uv).mean(axis=0)
    parts, centres = seat_parts(hs, eye_centers=head.bones.eye_centers + eye_shift,
                                mouth_shift=mouth_shift)
    bones = replace(head.bones, eye_centers=centres,
                    jaw_pivot=head.bones.jaw_pivot + mouth_shift * np.array([0.0, 1.0, 0.0]))
    return Head(name=name, surface=hs, muscles=head.muscles, landmarks=dict(head.landmarks),
                bones=bones, parts=parts, samples_per_patch=head.samples_per_patch)
