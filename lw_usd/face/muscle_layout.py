"""The default head's muscles: the spec-notes §4.1 table placed by anatomy on the neutral skin.

Every muscle is described once, for the character's left side, by **anatomical 3-D queries**:
points built from the head's landmarks (their neutral skin positions) plus small offsets in
centimetres scaled by the head's size (the distance between the eyes). Each query point is
turned into a surface parameter ``(u, v)`` by one of two searches on the neutral outer skin:

* ``front``: the most forward skin point in front of ``(x, y)`` (a projection along +Z, as
  :mod:`lw_usd.face.landmarks` does for the face landmarks);
* ``near``: the skin point nearest to a 3-D position (for the sides of the face and the neck).

The right side is the mirror in parameter space ``(18 - u, v)``. Muscles keep their
parameters when the head is edited (variants, expressions), so the same layout works on every
character built from the default head; ``default_muscles`` can also be called on any head with
the default parameterization and landmarks and then re-places every muscle on that head.

Kinds, contraction types and levels follow the paper (§2.3): short muscles contract with
Type I (pull plus a skin bulge), the long frontalis sliding over the curved forehead with
Type III; the orbicularis oculi are sphincters, the orbicularis oris floating segments, the
depressor anguli oris triangular, the compressor naris pinned. Attachments lie on the bone
level 1 (level 0 for the jaw muscles: mentalis, the depressors and platysma attach where the
jaw weight is high, so they follow the jaw); the muscles move the skin levels 2-4: level 2 for
the broad muscles around the mouth (smooth, no creases at the lip line), 3 for the forehead,
brows, cheeks and nose, 4 for the lids, the lip sphincter segments and the nostrils.
Sphincters and floating segments have no bony origin: their ends lie on their own level.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from lw_usd.errors import FaceError
from lw_usd.face import shape
from lw_usd.face.landmarks import eyelid_points, mirror_uv
from lw_usd.face.model import Head
from lw_usd.face.names import MUSCLE_BASES
from lw_usd.hbspline import evaluate_net, make_operators, push_down
from lw_usd.muscles.model import Muscle, make_muscle

if TYPE_CHECKING:   # scipy is imported where a sparse matrix is made (it costs ~0.13 s)
    from scipy.spatial import cKDTree

__all__ = [
    "MUSCLE_BASES",
    "MuscleSpec",
    "SkinQuery",
    "default_muscles",
    "make_skin_query",
    "muscle_specs",
]

#: distance between the upper eyelids (cm) of a head on which the placement offsets below are
#: centimetres; on other heads they scale with that distance
_REF_EYE_DISTANCE = 6.4
_FRONT_RADIUS = 0.3     # cm: search radius of a front projection
_V_FACE = 2.75          # outer skin up to (and a little past) the neck


@dataclass(frozen=True)
class SkinQuery:
    """Neutral outer-skin samples of a head for anatomical placement.

    Attributes
    ----------
    uv : (n, 2) float64        sample parameters (level-0 patch units)
    points : (n, 3) float64    neutral skin points, cm
    landmarks : dict str -> (3,) float64   landmark skin points, cm
    landmarks_uv : dict str -> (2,) float64  landmark parameters
    scale : float              head size relative to the default head (eye distance ratio)
    """

    uv: np.ndarray
    points: np.ndarray
    landmarks: dict
    landmarks_uv: dict
    scale: float
    _tree: cKDTree

    def lm(self, name: str, offset=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Landmark ``name`` plus ``offset`` (cm on the default head, scaled), (3,)."""
        if name not in self.landmarks:
            raise FaceError(f"muscle layout: expected landmark {name!r}, got "
                            f"{', '.join(sorted(self.landmarks))}")
        return self.landmarks[name] + self.scale * np.asarray(offset, dtype=np.float64)

    def landmark_uv(self, name: str) -> np.ndarray:
        """``(u, v)`` of landmark ``name`` (a copy)."""
        self.lm(name)
        return np.array(self.landmarks_uv[name], dtype=np.float64)

    def near(self, point: np.ndarray) -> np.ndarray:
        """``(u, v)`` of the skin sample nearest to ``point (3,)``."""
        return self.uv[self._tree.query(np.asarray(point, dtype=np.float64))[1]].copy()

    def front(self, point: np.ndarray) -> np.ndarray:
        """``(u, v)`` of the most forward skin point in front of ``point``'s ``(x, y)``."""
        p = np.asarray(point, dtype=np.float64)
        d = np.hypot(self.points[:, 0] - p[0], self.points[:, 1] - p[1])
        sel = np.flatnonzero((d < _FRONT_RADIUS * self.scale) & (self.points[:, 2] > 0.0))
        if len(sel) == 0:
            raise FaceError(f"muscle layout: no skin in front of ({p[0]:.2f}, {p[1]:.2f}) cm")
        return self.uv[sel[np.argmax(self.points[sel, 2])]].copy()


def make_skin_query(head: Head, *, per_patch: int = 32) -> SkinQuery:
    """Sample the neutral outer skin of ``head`` (the finest level) for placement.

    Parameters
    ----------
    head : Head                 a head with the default parameterization and landmarks
    per_patch : int             samples per level-0 patch along each direction
    """
    from scipy.spatial import cKDTree

    hs = head.surface
    net = push_down(make_operators(hs))[-1]
    top = hs.levels - 1
    nu, _ = hs.patch_dims
    uu, vv = np.meshgrid(np.arange(nu * per_patch) / per_patch,
                         np.arange(int(_V_FACE * per_patch)) / per_patch, indexing="ij")
    uv = np.stack([uu.ravel(), vv.ravel()], -1)
    pts = evaluate_net(net, uv, periodic=hs.periodic, level=top)
    names = list(head.landmarks)
    luv = np.array([head.landmarks[n] for n in names], dtype=np.float64)
    lp = evaluate_net(net, luv, periodic=hs.periodic, level=top)
    lms = dict(zip(names, lp))
    scale = 1.0
    if "UpperEyelid_L" in lms and "UpperEyelid_R" in lms:
        scale = float(np.linalg.norm(lms["UpperEyelid_L"] - lms["UpperEyelid_R"])
                      / _REF_EYE_DISTANCE)
    luvs = {n: np.array(u, dtype=np.float64) for n, u in zip(names, luv)}
    return SkinQuery(uv, pts, lms, luvs, scale, cKDTree(pts))


@dataclass(frozen=True)
class MuscleSpec:
    """How to place one left-side muscle.

    ``ends(query) -> (attachment uv, insertion uv)`` (for a sphincter: its two foci);
    the remaining fields are :class:`~lw_usd.muscles.model.Muscle` parameters.
    """

    base: str
    kind: str
    contraction: str
    level: int
    attachment_level: int
    ends: Callable[[SkinQuery], tuple[np.ndarray, np.ndarray]]
    angle: float = 40.0
    width: float = 0.3
    length: float = 1.3
    skin_thickness: float = 0.3
    anatomy: str = ""


def _f(name: str, offset=(0.0, 0.0, 0.0)) -> Callable[[SkinQuery], np.ndarray]:
    return lambda q: q.front(q.lm(name, offset))


def _n(name: str, offset=(0.0, 0.0, 0.0)) -> Callable[[SkinQuery], np.ndarray]:
    return lambda q: q.near(q.lm(name, offset))


def _uv(name: str, duv=(0.0, 0.0)) -> Callable[[SkinQuery], np.ndarray]:
    return lambda q: q.landmark_uv(name) + np.asarray(duv, dtype=np.float64)


def _canthus(side: str, corner: float) -> Callable[[SkinQuery], np.ndarray]:
    """The medial (``corner = -1``) or lateral (``+1``) canthus of eye ``side``: where the
    lid margins meet on the aperture of :data:`lw_usd.face.shape.APERTURE`, placed relative
    to the upper-lid landmark (so it scales with the head)."""
    h0, v0, ah, _, _ = np.radians(shape.APERTURE)
    r = shape.EYE_RADIUS + shape.LID_THICKNESS
    h = h0 + corner * ah
    corner_pt = shape.EYE_CENTERS[0] + r * np.array([np.sin(h) * np.cos(v0), np.sin(v0),
                                                     np.cos(h) * np.cos(v0)])
    offset = corner_pt - eyelid_points()["UpperEyelid_L"]

    def at(q: SkinQuery) -> np.ndarray:
        return q.near(q.lm(f"UpperEyelid_{side}", offset))
    return at


def _pair(a, b) -> Callable[[SkinQuery], tuple[np.ndarray, np.ndarray]]:
    return lambda q: (a(q), b(q))


def muscle_specs() -> tuple[MuscleSpec, ...]:
    """The placement recipes of the 23 left-side muscles (see ``docs/facs.md``)."""
    return (
        # --- forehead and brows --------------------------------------------------------
        MuscleSpec("FrontalisMedial", "sheet", "typeIII", 3, 1,
                   _pair(_f("InnerBrow_L", (0.2, 2.7, 0)), _f("InnerBrow_L", (0.1, 0.3, 0))),
                   width=0.8, length=1.4, skin_thickness=0.0,
                   anatomy="epicranial aponeurosis -> skin of the medial eyebrow"),
        MuscleSpec("FrontalisLateral", "sheet", "typeIII", 3, 1,
                   _pair(_f("OuterBrow_L", (-0.6, 2.6, 0)), _f("OuterBrow_L", (-0.3, 0.2, 0))),
                   width=0.8, length=1.4, skin_thickness=0.0,
                   anatomy="epicranial aponeurosis -> skin of the lateral eyebrow"),
        MuscleSpec("CorrugatorSupercilii", "fan", "typeI", 3, 1,
                   _pair(_f("InnerBrow_L", (-0.9, -0.6, 0)), _f("InnerBrow_L", (0.9, 0.25, 0))),
                   angle=70.0, length=1.5, skin_thickness=0.4,
                   anatomy="medial superciliary arch -> skin of the mid-eyebrow"),
        MuscleSpec("Procerus", "fan", "typeI", 3, 1,
                   _pair(_f("NoseBridge", (0.35, -0.8, 0)), _f("InnerBrow_L", (-0.35, 0.1, 0))),
                   angle=45.0, length=1.3, skin_thickness=0.2,
                   anatomy="nasal bone -> skin between the brows"),
        # --- eyes ----------------------------------------------------------------------
        MuscleSpec("LevatorPalpebrae", "sheet", "typeI", 4, 1,
                   _pair(_f("UpperEyelid_L", (0.0, 1.2, 0)), _uv("UpperEyelid_L")),
                   width=0.45, length=1.15, skin_thickness=0.0,
                   anatomy="lesser wing of the sphenoid (orbit roof) -> upper lid"),
        MuscleSpec("OrbicularisOculiOrbital", "sphincter", "typeI", 3, 3,
                   _pair(_n("LowerEyelid_L", (-1.3, -0.4, 0.3)),
                         _n("LowerEyelid_L", (1.4, -0.4, -0.3))),
                   length=1.9, width=0.8, skin_thickness=0.25,
                   anatomy="nasal frontal bone, maxilla, medial palpebral ligament -> "
                           "around the orbit"),
        MuscleSpec("OrbicularisOculiPalpebral", "sphincter", "typeIII", 4, 4,
                   _pair(_canthus("L", -1.0), _canthus("L", 1.0)),
                   length=2.8, width=0.8, skin_thickness=0.0,
                   anatomy="medial palpebral ligament -> lateral palpebral raphe (lids)"),
        # --- nose and upper lip --------------------------------------------------------
        MuscleSpec("LevatorLabiiSuperiorisAlaequeNasi", "fan", "typeI", 3, 1,
                   _pair(_f("NoseBridge", (0.75, 0.2, 0)), _f("Nostril_L", (0.3, -0.5, 0))),
                   angle=35.0, length=1.25, skin_thickness=0.3,
                   anatomy="frontal process of the maxilla -> alar cartilage, upper lip"),
        MuscleSpec("LevatorLabiiSuperioris", "sheet", "typeI", 2, 1,
                   _pair(_f("LowerEyelid_L", (-1.1, -1.2, 0)),
                         _f("MouthCorner_L", (-1.0, 0.85, 0))),
                   width=0.7, length=1.2, skin_thickness=0.3,
                   anatomy="infraorbital margin of the maxilla -> upper lip"),
        MuscleSpec("ZygomaticMinor", "fan", "typeI", 3, 1,
                   _pair(_f("Cheek_L", (0.8, 0.9, 0)), _f("MouthCorner_L", (-0.6, 0.75, 0))),
                   angle=30.0, length=1.2, skin_thickness=0.3,
                   anatomy="zygomatic bone -> lateral upper lip"),
        MuscleSpec("ZygomaticMajor", "fan", "typeI", 2, 1,
                   _pair(_n("Cheek_L", (1.5, 0.7, -2.4)), _uv("MouthCorner_L", (0.0, 0.06))),
                   angle=40.0, length=1.25, skin_thickness=0.3,
                   anatomy="zygomatic bone (zygomaticotemporal suture) -> modiolus"),
        MuscleSpec("LevatorAnguliOris", "fan", "typeI", 2, 1,
                   _pair(_f("Cheek_L", (-0.9, -0.1, 0)), _uv("MouthCorner_L", (0.0, 0.08))),
                   angle=35.0, length=1.2, skin_thickness=0.3,
                   anatomy="canine fossa of the maxilla -> modiolus"),
        MuscleSpec("Buccinator", "sheet", "typeI", 2, 1,
                   _pair(_n("MouthCorner_L", (2.6, 0.0, -2.6)), _uv("MouthCorner_L", (0.0, 0.1))),
                   width=0.3, length=1.2, skin_thickness=0.1,
                   anatomy="alveolar processes (molars), pterygomandibular raphe -> modiolus"),
        # --- lower lip and chin (jaw) --------------------------------------------------
        MuscleSpec("DepressorAnguliOris", "triangular", "typeI", 2, 0,
                   _pair(_f("MouthCorner_L", (0.35, -3.1, 0)), _uv("MouthCorner_L", (0.0, 0.06))),
                   angle=80.0, length=1.6, skin_thickness=0.2,
                   anatomy="oblique line of the mandible -> modiolus"),
        MuscleSpec("DepressorLabiiInferioris", "sheet", "typeI", 2, 0,
                   _pair(_f("Chin", (0.9, -0.2, 0)), _f("LowerLipMid", (0.9, -0.25, 0))),
                   width=0.8, length=1.2, skin_thickness=0.1,
                   anatomy="mandible between symphysis and mental foramen -> lower lip"),
        MuscleSpec("Mentalis", "sheet", "typeI", 2, 0,
                   _pair(_f("Chin", (0.45, 1.3, 0)), _f("Chin", (0.45, -0.5, 0))),
                   width=0.6, length=1.3, skin_thickness=0.1,
                   anatomy="incisive fossa of the mandible -> skin of the chin"),
        MuscleSpec("Risorius", "fan", "typeI", 2, 1,
                   _pair(_n("MouthCorner_L", (3.6, -0.6, -3.2)), _uv("MouthCorner_L", (0.0, 0.06))),
                   angle=30.0, length=1.2, skin_thickness=0.15,
                   anatomy="parotid / masseteric fascia -> modiolus"),
        MuscleSpec("Platysma", "sheet", "typeI", 3, 0,
                   _pair(_f("MouthCorner_L", (0.6, -3.3, 0)), _f("MouthCorner_L", (0.15, -0.5, 0))),
                   width=0.5, length=1.2, skin_thickness=0.1,
                   anatomy="fascia over pectoralis / deltoid (taken where its fibres cross the "
                           "lower border of the mandible) -> lower lip, mouth corner"),
        # --- lips ----------------------------------------------------------------------
        MuscleSpec("Incisivus", "fan", "typeI", 2, 1,
                   _pair(_f("UpperLipMid", (0.6, -0.4, 0)), _uv("MouthCorner_L", (0.0, 0.06))),
                   angle=40.0, length=1.3, skin_thickness=0.8,
                   anatomy="incisive fossae of maxilla and mandible -> modiolus"),
        MuscleSpec("OrbicularisOrisUpper", "floating", "typeI", 4, 4,
                   _pair(_uv("UpperLipMid", (0.0, -0.12)), _uv("MouthCorner_L", (-0.05, 0.12))),
                   width=0.3, length=1.3, skin_thickness=0.4,
                   anatomy="no bony origin; fibres from the modiolus -> upper lip"),
        MuscleSpec("OrbicularisOrisLower", "floating", "typeI", 4, 4,
                   _pair(_uv("LowerLipMid", (0.0, -0.10)), _uv("MouthCorner_L", (0.05, 0.12))),
                   width=0.3, length=1.3, skin_thickness=0.4,
                   anatomy="no bony origin; fibres from the modiolus -> lower lip"),
        # --- nostrils ------------------------------------------------------------------
        MuscleSpec("CompressorNaris", "pinned", "typeI", 4, 1,
                   _pair(_f("Nostril_L", (0.55, 0.6, 0)), _f("NoseBridge", (0.05, -0.9, 0))),
                   width=0.35, skin_thickness=0.2,
                   anatomy="maxilla above the canine -> nasal dorsum aponeurosis"),
        MuscleSpec("DilatorNaris", "fan", "typeI", 4, 1,
                   _pair(_f("Nostril_L", (0.95, -0.2, 0)), _f("Nostril_L", (0.1, 0.15, 0))),
                   angle=50.0, length=1.3, skin_thickness=0.3,
                   anatomy="maxilla above the lateral incisor -> alar cartilage"),
    )


def _make(spec: MuscleSpec, side: str, ends: tuple[np.ndarray, np.ndarray]) -> Muscle:
    a, b = ends
    if side == "R":
        a, b = mirror_uv(a), mirror_uv(b)
    a = np.array([np.mod(a[0], shape.NU), a[1]])
    b = np.array([np.mod(b[0], shape.NU), b[1]])
    common = dict(contraction=spec.contraction, level=spec.level,
                  attachment_level=spec.attachment_level, angle=spec.angle, width=spec.width,
                  length=spec.length, skin_thickness=spec.skin_thickness)
    if spec.kind == "sphincter":
        return make_muscle(f"{spec.base}_{side}", "sphincter", attachment=a, insertion=b,
                           foci=(a, b), **common)
    return make_muscle(f"{spec.base}_{side}", spec.kind, attachment=a, insertion=b, **common)


def default_muscles(head: Head) -> tuple[Muscle, ...]:
    """The 46 muscles of the default layout placed on ``head``.

    Parameters
    ----------
    head : Head   a head with the default parameterization and landmarks (its muscles are
                  ignored)

    Returns
    -------
    tuple of Muscle   ``<Base>_L`` then ``<Base>_R`` for every base of :data:`MUSCLE_BASES`
    """
    q = make_skin_query(head)
    out: list[Muscle] = []
    for spec in muscle_specs():
        ends = spec.ends(q)
        out += [_make(spec, "L", ends), _make(spec, "R", ends)]
    return tuple(out)
