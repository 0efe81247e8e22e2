"""Shape sets: what each blendshape target is, as muscle activations and a jaw angle at weight 1.

Four sets (``--set``):

- ``muscles``: one shape per muscle of the head (activation 1) plus ``jawOpen``;
- ``facs``: one shape per FACS action unit of ``lw_usd/face/data/facs.json`` (``AU12``);
- ``arkit``: Apple's 52 ARKit shapes; a shape's activations are its recipe in
  ``lw_usd/anim/data/arkit.json`` scaled so that its strongest muscle is fully active, the
  pose shapes follow the same table (``jawOpen``: the jaw at its ``degrees``); shapes the head
  cannot make on its skin (gaze ``eyeLook*``, ``jawForward``/``Left``/``Right``, ``tongueOut``)
  are kept as null shapes so every name exists;
- ``visemes``: the 15 Meta visemes (``viseme_sil`` .. ``viseme_ou``) through the viseme ->
  articulation -> muscles tables of :mod:`lw_usd.anim.speech`.

Numpy only; no pxr.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from lw_usd.errors import UsageError

__all__ = ["Recipe", "SETS", "NAME_STYLES", "JAW_SHAPE", "make_recipes", "alias_name",
           "recipe_matrix"]

SETS = ("muscles", "facs", "arkit", "visemes")
NAME_STYLES = ("apple", "suffix", "pascal")
#: the jaw-opening shape of the muscles set (an ARKit name)
JAW_SHAPE = "jawOpen"
#: jaw opening (degrees) of ``jawOpen`` in the muscles set unless the animation opens wider
JAW_DEGREES = 30.0


@dataclass(frozen=True)
class Recipe:
    """One target: the exact head state it stands for at weight 1.

    Parameters
    ----------
    name : str                          the shape's token / prim name
    activations : dict str -> float     muscle activations in [0, 1] at weight 1
    jaw : float, degrees                jaw opening at weight 1
    null : bool                         the head has no skin response for it (kept for names)
    neck : (3,) degrees                 head rotation (pitch, yaw, roll) at weight 1 (the
                                        neck shapes that correct the skin's linear blending)
    """

    name: str
    activations: dict = field(default_factory=dict)
    jaw: float = 0.0
    null: bool = False
    neck: tuple = (0.0, 0.0, 0.0)


def alias_name(name: str, style: str) -> str:
    """An ARKit-style name in one naming style.

    ``apple``: ``eyeBlinkLeft``; ``suffix``: ``eyeBlink_L`` (ARKit's raw strings, Meta);
    ``pascal``: ``EyeBlinkLeft`` (Audio2Face, Live Link). Names without Left/Right only
    change case in ``pascal``.
    """
    if style not in NAME_STYLES:
        raise UsageError(f"--names: expected one of {', '.join(NAME_STYLES)}, got {style!r}")
    if style == "apple":
        return name
    if style == "suffix":
        return re.sub(r"(Left|Right)$", lambda m: "_" + m.group(1)[0], name)
    return name[:1].upper() + name[1:]


def _both(name: str, muscles: tuple[str, ...]) -> list[str]:
    if name in muscles:
        return [name]
    return [m for m in (f"{name}_L", f"{name}_R") if m in muscles]


def _facs(muscles: tuple[str, ...]) -> list[Recipe]:
    from lw_usd.face.facs import au_table

    out = []
    for au, table in sorted(au_table().items(), key=lambda kv: int(kv[0])):
        acts: dict[str, float] = {}
        jaw = 0.0
        for target, w in table.items():
            if target == "jaw":
                jaw += float(w)
                continue
            for m in _both(target, muscles):
                acts[m] = min(1.0, acts.get(m, 0.0) + float(w))
        out.append(Recipe(f"AU{au}", acts, jaw, null=not acts and jaw == 0.0))
    return out


def _arkit(muscles: tuple[str, ...], style: str) -> list[Recipe]:
    from lw_usd.anim.arkit import ARKIT_NAMES, load_arkit_table

    table = load_arkit_table()
    recipes = table["recipes"]
    jaw_deg = float(table["pose"]["jawOpen"]["degrees"])
    out = []
    for name in ARKIT_NAMES:
        acts: dict[str, float] = {}
        jaw = 0.0
        if name in recipes:
            top = max(recipes[name].values())
            acts = {m: float(w) / top for m, w in recipes[name].items() if m in muscles}
        elif name == "jawOpen":
            jaw = jaw_deg
        out.append(Recipe(alias_name(name, style), acts, jaw,
                          null=not acts and jaw == 0.0))
    return out


def _visemes(muscles: tuple[str, ...]) -> list[Recipe]:
    from lw_usd.anim.channels import VISEMES
    from lw_usd.anim.speech import articulation_to_muscles, load_viseme_data

    targets = load_viseme_data()["target_array"]
    out = []
    for i, v in enumerate(VISEMES):
        acts_t, jaw_t = articulation_to_muscles(targets[i][None])
        acts = {m: float(a[0]) for m, a in acts_t.items() if m in muscles and a[0] > 0}
        jaw = float(jaw_t[0])
        out.append(Recipe(f"viseme_{v}", acts, jaw, null=not acts and jaw == 0.0))
    return out


def make_recipes(set_name: str, muscles: tuple[str, ...], *, style: str = "apple",
                 jaw_degrees: float = JAW_DEGREES) -> tuple[Recipe, ...]:
    """The targets of a set for a head with ``muscles`` (its rig's names).

    Parameters
    ----------
    set_name : one of :data:`SETS`
    muscles : tuple of str       the head's muscle names
    style : one of :data:`NAME_STYLES` (ARKit names and ``jawOpen``)
    jaw_degrees : float          the jaw opening of ``jawOpen`` in the muscles set

    Raises
    ------
    UsageError   unknown set or naming style
    """
    if set_name not in SETS:
        raise UsageError(f"--set: expected one of {', '.join(SETS)}, got {set_name!r}")
    alias_name("jawOpen", style)  # validates the style
    if set_name == "muscles":
        out = [Recipe(m, {m: 1.0}) for m in muscles]
        out.append(Recipe(alias_name(JAW_SHAPE, style), {}, float(jaw_degrees)))
        return tuple(out)
    if set_name == "facs":
        return tuple(_facs(muscles))
    if set_name == "arkit":
        return tuple(_arkit(muscles, style))
    return tuple(_visemes(muscles))


def recipe_matrix(recipes: tuple[Recipe, ...], muscles: tuple[str, ...]
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Activations ``(S, M)`` and jaw degrees ``(S,)`` of every recipe at weight 1."""
    col = {m: j for j, m in enumerate(muscles)}
    a = np.zeros((len(recipes), len(muscles)))
    jaw = np.zeros(len(recipes))
    for i, r in enumerate(recipes):
        for m, w in r.activations.items():
            a[i, col[m]] = w
        jaw[i] = r.jaw
    return a, jaw
