"""Named surface points of the head, in parameter space ``(u, v)`` (level-0 patch units).

Landmarks are found once on the default head (by anatomical queries on its tessellation)
and then kept as parameters, so they ride along on every variant and every expression.
The mouth corners are exact by construction of the parameterization: ``u = 4.5`` (left) and
``u = 13.5`` (right) on the lip contact line ``v = 0``.
"""

from __future__ import annotations

import numpy as np

from lw_usd.errors import FaceError
from lw_usd.face import shape
from lw_usd.hbspline import HierarchicalSurface, evaluate_net, make_operators, push_down

__all__ = [
    "LANDMARK_NAMES",
    "eyelid_points",
    "find_landmarks",
    "landmark_points",
    "mirror_uv",
]

#: every landmark a head carries, left/right twins next to each other
LANDMARK_NAMES = (
    "MouthCorner_L", "MouthCorner_R", "UpperLipMid", "LowerLipMid", "Philtrum",
    "UpperEyelid_L", "UpperEyelid_R", "LowerEyelid_L", "LowerEyelid_R",
    "InnerBrow_L", "InnerBrow_R", "OuterBrow_L", "OuterBrow_R", "Glabella", "Forehead",
    "NoseBridge", "NoseTip", "Nostril_L", "Nostril_R", "Cheek_L", "Cheek_R", "Chin",
    "Jaw_L", "Jaw_R", "Ear_L", "Ear_R", "Crown", "Throat", "Palate", "Tongue",
)

# front projections (x, y): the most forward skin point on the line through (x, y) along Z
_FRONT = {
    "Philtrum": (0.0, 2.1),
    "InnerBrow_L": (1.5, 8.5),
    "OuterBrow_L": (4.6, 8.4),
    "Glabella": (0.0, 7.9),
    "Forehead": (0.0, 11.5),
    "NoseBridge": (0.0, 6.4),
    "Cheek_L": (3.9, 3.2),
    "Chin": (0.0, -4.2),
}
# nearest skin point to a 3-D position (cm), searched on the outer (o) or inner (i) skin
_NEAREST = {
    "Nostril_L": ((0.62, 2.9, 10.0), "o"),
    "Jaw_L": ((5.0, -3.0, 1.0), "o"),
    "Ear_L": ((8.0, 4.2, -1.4), "o"),
    "Throat": ((0.0, -8.0, 5.0), "o"),
    "Palate": ((0.0, 2.0, 5.0), "i"),
    "Tongue": ((0.0, -1.0, 5.5), "i"),
}


def mirror_uv(uv: np.ndarray) -> np.ndarray:
    """The parameter of the mirror-image point (x -> -x): ``(18 - u, v)``."""
    uv = np.asarray(uv, dtype=np.float64)
    return np.array([np.mod(shape.NU - uv[0], shape.NU), uv[1]])


def _samples(hs: HierarchicalSurface, per_patch: int) -> tuple[np.ndarray, np.ndarray]:
    nu, nv = hs.patch_dims
    uu, vv = np.meshgrid(np.arange(nu * per_patch) / per_patch,
                         np.arange(nv * per_patch) / per_patch, indexing="ij")
    uv = np.stack([uu.ravel(), vv.ravel()], -1)
    net = push_down(make_operators(hs))[-1]
    return uv, evaluate_net(net, uv, periodic=hs.periodic, level=hs.levels - 1)


def eyelid_points() -> dict[str, np.ndarray]:
    """The left lid midpoints of the target shape (cm): where the margins of
    :data:`~lw_usd.face.shape.APERTURE` meet the eyeball's vertical through its centre."""
    h0, v0, _, av_up, av_dn = np.radians(shape.APERTURE)
    out = {}
    r = shape.EYE_RADIUS + shape.LID_THICKNESS
    for tag, tv in (("UpperEyelid_L", v0 + av_up), ("LowerEyelid_L", v0 - av_dn)):
        d = np.array([np.sin(h0) * np.cos(tv), np.sin(tv), np.cos(h0) * np.cos(tv)])
        out[tag] = shape.EYE_CENTERS[0] + r * d
    return out


def find_landmarks(hs: HierarchicalSurface, *, per_patch: int = 24) -> dict[str, np.ndarray]:
    """Locate every landmark of :data:`LANDMARK_NAMES` on a head surface.

    Parameters
    ----------
    hs : HierarchicalSurface   the default head (18 x 4 torus, parameterized as in shape)
    per_patch : int            search density (samples per level-0 patch and direction)

    Returns
    -------
    dict name -> (2,) float64 ``(u, v)``; right-side landmarks are the mirror parameters of
    the left ones.
    """
    uv, pts = _samples(hs, per_patch)
    outer = uv[:, 1] < shape.V_RIM
    inner = ~outer
    out: dict[str, np.ndarray] = {
        "MouthCorner_L": np.array([4.5, 0.0]),
        "UpperLipMid": np.array([0.0, 0.0]),
        "LowerLipMid": np.array([9.0, 0.0]),
    }
    # lip midpoints: the most prominent point of each lip on its midline
    for name, u0 in (("UpperLipMid", 0.0), ("LowerLipMid", 9.0)):
        sel = outer & (np.abs(uv[:, 0] - u0) < 1e-9) & (uv[:, 1] < 0.5)
        i = np.flatnonzero(sel)[np.argmax(pts[sel, 2])]
        out[name] = uv[i].copy()
    front = outer & (pts[:, 2] > 0.0)
    for name, (x, y) in _FRONT.items():
        sel = front & (np.hypot(pts[:, 0] - x, pts[:, 1] - y) < 0.35)
        if not sel.any():
            raise FaceError(f"landmark {name}: no skin point in front of ({x}, {y}) cm")
        i = np.flatnonzero(sel)[np.argmax(pts[sel, 2])]
        out[name] = uv[i].copy()
    nose = outer & (np.abs(pts[:, 0]) < 1.0) & (pts[:, 1] > 1.0) & (pts[:, 1] < 8.0)
    out["NoseTip"] = uv[np.flatnonzero(nose)[np.argmax(pts[nose, 2])]].copy()
    out["Crown"] = uv[np.flatnonzero(outer)[np.argmax(pts[outer, 1])]].copy()
    targets = {k: (np.asarray(p), s) for k, (p, s) in _NEAREST.items()}
    targets.update({k: (p, "o") for k, p in eyelid_points().items()})
    for name, (p, where) in targets.items():
        sel = outer if where == "o" else inner
        i = np.flatnonzero(sel)[np.argmin(np.linalg.norm(pts[sel] - p, axis=1))]
        out[name] = uv[i].copy()
    for name in list(out):
        if name.endswith("_L"):
            out[name[:-2] + "_R"] = mirror_uv(out[name])
    return {name: out[name] for name in LANDMARK_NAMES}


def landmark_points(hs: HierarchicalSurface, landmarks: dict[str, np.ndarray]
                    ) -> dict[str, np.ndarray]:
    """World positions ``(3,)`` cm of landmarks on a (possibly different) surface."""
    net = push_down(make_operators(hs))[-1]
    names = list(landmarks)
    uv = np.array([landmarks[n] for n in names], dtype=np.float64)
    p = evaluate_net(net, uv, periodic=hs.periodic, level=hs.levels - 1)
    return dict(zip(names, p))
