"""The muscle definition: a small frozen dataclass, validated on construction.

Geometry lives in the (u, v) parameter space of the hierarchy (level-0 patch units), so a
muscle rides on the surface whatever its shape; sizes are dimensionless ratios of the rest
length, so the same muscle means the same thing on a head of any scale (paper §2.3.4).

Parameters (the USD attribute ``lw:muscle:<name>`` in brackets)
----------------------------------------------------------------
name : str
    Anatomical name with side suffix, e.g. ``ZygomaticMajor_L``.
kind : {"fan", "sheet", "sphincter", "triangular", "pinned", "floating"}   [kind]
contraction : {"typeI", "typeII", "typeIII"}                               [contraction]
    A ``typeIII`` sphincter whose foci lie over an eyeball of the rig's bones closes its
    fissure by turning the lids round the eye (:mod:`lw_usd.muscles.closure`).
level : int
    Level of the hierarchy whose control vertices the muscle moves.        [level]
attachment_level : int
    Bone level whose surface carries the attachment point.                 [attachmentLevel]
attachment, insertion : (2,) float
    (u, v) in level-0 patch units. For a sphincter the two are unused
    except for drawing; its geometry is ``foci``. The attachment lies on the
    surface of ``attachment_level``, the insertion on the surface of
    ``level`` (a pinned muscle has both ends on ``attachment_level``, a
    floating one both on ``level``).                                       [attachment, insertion]
angle : float
    Full opening angle of the fan / triangular zone, degrees, (0, 180).    [angle]
width : float
    Half-width of a sheet, pinned or floating band, as a fraction of the
    rest length L (> 0). Unused by fan and triangular (they use ``angle``)
    and by a sphincter, whose ellipse the foci and ``length`` fix (minor /
    major semi-axis = sqrt(1 - 1/length^2)); a sphincter's width must still
    be in (0, 1].                                                          [width]
length : float
    Reach of the zone along the muscle, as a multiple of L (> 1): fan and
    sheet zones end at length * L from the attachment; a triangular zone's
    apex lies (length - 1) * L beyond the insertion; a floating zone fades
    out (length - 1) * L beyond either end; a pinned zone ends at its two
    bony ends (length unused). For a sphincter the "string" length, i.e.
    the ellipse is {p : |p-F1| + |p-F2| <= length * |F1-F2|}, > 1.         [length]
skin_thickness : float
    Type I bulge scale, as a fraction of L (>= 0).                         [skinThickness]
foci : (2, 2) float
    Sphincter foci (u, v) on the surface of ``level``; must not coincide.  [foci]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lw_usd.errors import MuscleError

__all__ = ["Muscle", "KINDS", "CONTRACTIONS", "make_muscle"]

KINDS = ("fan", "sheet", "sphincter", "triangular", "pinned", "floating")
CONTRACTIONS = ("typeI", "typeII", "typeIII")


def coincide(a, b) -> bool:
    """Whether two finite points are the same: ``np.allclose(a, b, atol=1e-9)``, the same
    test (``|a - b| <= 1e-9 + 1e-5 |b|`` everywhere) without its overhead (a head reads ~90)."""
    b = np.asarray(b, dtype=np.float64)
    return bool((np.abs(np.asarray(a, dtype=np.float64) - b) <= 1e-9 + 1e-5 * np.abs(b)).all())


def _vec2(name: str, param: str, value) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (2,):
        raise MuscleError(f'muscle {name!r}: "{param}" must be (u, v), got shape {arr.shape}')
    if not np.isfinite(arr).all():
        raise MuscleError(f'muscle {name!r}: "{param}" must be finite, got {arr.tolist()}')
    return arr


@dataclass(frozen=True)
class Muscle:
    """One simulated muscle; build with :func:`make_muscle` (which validates)."""

    name: str
    kind: str
    contraction: str
    level: int
    attachment_level: int
    attachment: np.ndarray = field(repr=False)
    insertion: np.ndarray = field(repr=False)
    angle: float = 40.0
    width: float = 0.3
    length: float = 1.3
    skin_thickness: float = 0.5
    foci: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)), repr=False)

    def __post_init__(self) -> None:
        n = self.name
        if not isinstance(n, str) or not n:
            raise MuscleError(f"muscle name must be a non-empty string, got {n!r}")
        if self.kind not in KINDS:
            raise MuscleError(
                f'muscle {n!r}: unknown "kind" {self.kind!r}; valid: {", ".join(KINDS)}'
            )
        if self.contraction not in CONTRACTIONS:
            raise MuscleError(
                f'muscle {n!r}: unknown "contraction" {self.contraction!r}; '
                f'valid: {", ".join(CONTRACTIONS)}'
            )
        for p in ("level", "attachment_level"):
            v = getattr(self, p)
            if not isinstance(v, (int, np.integer)) or v < 0:
                raise MuscleError(f'muscle {n!r}: "{p}" must be an integer >= 0, got {v!r}')
        object.__setattr__(self, "attachment", _vec2(n, "attachment", self.attachment))
        object.__setattr__(self, "insertion", _vec2(n, "insertion", self.insertion))
        for p in ("angle", "width", "length", "skin_thickness"):
            v = getattr(self, p)
            try:
                fv = float(v)
            except (TypeError, ValueError):
                raise MuscleError(f'muscle {n!r}: "{p}" must be a number, got {v!r}') from None
            if not math.isfinite(fv):
                raise MuscleError(f'muscle {n!r}: "{p}" must be finite, got {fv}')
            object.__setattr__(self, p, fv)
        if self.kind in ("fan", "triangular") and not 0.0 < self.angle < 180.0:
            raise MuscleError(
                f'muscle {n!r}: "angle" must be in (0, 180) degrees, got {self.angle}'
            )
        if self.width <= 0.0:
            raise MuscleError(f'muscle {n!r}: "width" must be > 0, got {self.width}')
        if self.kind == "sphincter" and self.width > 1.0:
            raise MuscleError(
                f'muscle {n!r}: "width" of a sphincter (minor/major axis) must be in (0, 1], '
                f"got {self.width}"
            )
        if self.length <= 1.0:
            raise MuscleError(f'muscle {n!r}: "length" must be > 1, got {self.length}')
        if self.skin_thickness < 0.0:
            raise MuscleError(
                f'muscle {n!r}: "skin_thickness" must be >= 0, got {self.skin_thickness}'
            )
        foci = np.asarray(self.foci, dtype=np.float64)
        if foci.shape != (2, 2):
            raise MuscleError(f'muscle {n!r}: "foci" must be two (u, v) points, got {foci.shape}')
        if not np.all(np.isfinite(foci)):
            raise MuscleError(f'muscle {n!r}: "foci" must be finite, got {foci.tolist()}')
        object.__setattr__(self, "foci", foci)
        if self.kind == "sphincter":
            if coincide(foci[0], foci[1]):
                raise MuscleError(f'muscle {n!r}: "foci" coincide at {foci[0].tolist()}')
        elif coincide(self.attachment, self.insertion):
            raise MuscleError(
                f'muscle {n!r}: "attachment" and "insertion" coincide at '
                f"{self.attachment.tolist()}"
            )


def make_muscle(name: str, kind: str, *, contraction: str = "typeI", level: int = 1,
                attachment_level: int = 0, attachment=(0.0, 0.0), insertion=(0.0, 1.0),
                angle: float = 40.0, width: float = 0.3, length: float = 1.3,
                skin_thickness: float = 0.5, foci=((0.0, 0.0), (0.0, 0.0))) -> Muscle:
    """Build and validate a :class:`Muscle` (keyword-only options, see the module doc)."""
    return Muscle(name=name, kind=kind, contraction=contraction, level=int(level),
                  attachment_level=int(attachment_level), attachment=attachment,
                  insertion=insertion, angle=angle, width=width, length=length,
                  skin_thickness=skin_thickness, foci=foci)
