"""Display colours of the skin: lips and mouth tinted on the Langwidere torus.

The colours are a function of the surface parameters alone (the tessellation's ``st``), so a
mesh of any density, the Catmull-Clark cage and every head built on the 18 x 4 torus
(variants, aged heads) get the same tint in the same place, and it moves with the skin. A
head on any other base grid has no lips to find: it keeps one skin colour.

Where (parameters of :mod:`lw_usd.face.shape`): the lips' vermilion is the band of rings
``v < border(u)`` round the contact line ``v = 0`` (upper lip 0.38, lower lip 0.33 at the
midlines, narrowing to nothing at the corners ``u = 4.5, 13.5``, where the rings turn round
the end of the slit); inside, the mouth (``v`` from the pharynx on) is darker and the inner
lips take the lip colour again towards ``v = 4``.
"""

from __future__ import annotations

import numpy as np

from lw_usd.face import shape

__all__ = ["SKIN_COLOR", "LIP_COLOR", "MOUTH_COLOR", "skin_colors"]

#: linear RGB in [0, 1]
SKIN_COLOR = (0.8, 0.62, 0.52)
LIP_COLOR = (0.71, 0.42, 0.40)
MOUTH_COLOR = (0.58, 0.30, 0.30)

_UPPER_BORDER = 0.38   # v of the vermilion border at the upper lip's midline
_LOWER_BORDER = 0.33   # and at the lower lip's
_BORDER_SOFT = 0.05    # width of the blend across the border, in v
_MOUTH_FROM = (3.3, 3.5)  # v over which the inside turns from skin to mouth colour
_INNER_LIP_FROM = (3.8, 3.92)  # and from mouth to lip colour (the inner lips)


def skin_colors(st: np.ndarray, patch_dims: tuple[int, int]) -> np.ndarray | None:
    """Per-vertex display colours ``(n, 3)`` float32 of skin vertices at texture coordinates
    ``st`` (``(n, 2)``, the parameters over the patch counts, as the tessellation's ``st``),
    or ``None`` when the surface is not the 18 x 4 Langwidere torus (one skin colour then)."""
    if tuple(int(d) for d in patch_dims) != (shape.NU, shape.NV):
        return None
    st = np.asarray(st, dtype=np.float64).reshape(-1, 2)
    u = np.mod(st[:, 0] * shape.NU, shape.NU)
    v = np.mod(st[:, 1] * shape.NV, shape.NV)
    nu = 0.5 * np.pi - 2.0 * np.pi * u / shape.NU       # +-pi/2 at the midlines, 0 at corners
    upper = np.sin(nu) > 0.0
    border = np.where(upper, _UPPER_BORDER, _LOWER_BORDER) * np.sqrt(np.abs(np.sin(nu)))
    outer = v <= shape.V_RIM
    ramp = shape.smoothstep
    lip = np.where(outer, 1.0 - ramp((v - border) / _BORDER_SOFT + 0.5), 0.0)
    mouth = np.where(outer, 0.0, ramp((v - _MOUTH_FROM[0]) / (_MOUTH_FROM[1] - _MOUTH_FROM[0])))
    inner_lip = np.where(outer, 0.0, ramp((v - _INNER_LIP_FROM[0])
                                          / (_INNER_LIP_FROM[1] - _INNER_LIP_FROM[0])))
    skin, lips, cavity = (np.asarray(c, np.float64) for c in (SKIN_COLOR, LIP_COLOR,
                                                               MOUTH_COLOR))
    inside = cavity + inner_lip[:, None] * (lips - cavity)
    out = skin + lip[:, None] * (lips - skin)
    out = out + mouth[:, None] * (inside - out)
    return out.astype(np.float32)
