"""ARKit's 52 blendshape names, their aliases, and retargeting captures onto muscles.

Names follow Apple's ``ARFaceAnchor.BlendShapeLocation`` spelling (``eyeBlinkLeft``).
:func:`canonical_arkit_name` also accepts the raw ARKit strings (``eyeBlink_L``), PascalCase
(``EyeBlinkLeft``, Live Link Face / Audio2Face) and snake case (``eye_blink_left``).
"Left" is the character's left, i.e. our ``_L``.

Retargeting (:func:`retarget_take`) inverts the recipes of ``data/arkit.json``
(``weight[shape] = sum_m recipe[shape][m] * activation[m]``) per frame with
``scipy.optimize.lsq_linear`` (bounds [0, 1]) plus a small ridge term; frames whose
unconstrained solution is already inside the bounds skip the iterative solve.
``jawOpen`` drives the jaw, ``eyeLook*`` the gaze, the head columns the neck.
"""

from __future__ import annotations

import json
import re
from functools import lru_cache
from importlib import resources
from typing import TYPE_CHECKING

import numpy as np

from lw_usd.anim.channels import MUSCLE_NAMES
from lw_usd.anim.performance import Performance, make_performance_data
from lw_usd.errors import AnimationError

if TYPE_CHECKING:
    from lw_usd.anim.capture import CaptureTake

__all__ = [
    "ARKIT_NAMES",
    "canonical_arkit_name",
    "load_arkit_table",
    "recipe_matrix",
    "retarget_weights",
    "retarget_take",
    "synthesize_weights",
]

#: the 52 ARKit blendshapes, Apple's names and documentation order
ARKIT_NAMES: tuple[str, ...] = (
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft",
    "eyeSquintLeft", "eyeWideLeft",
    "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight", "eyeLookUpRight",
    "eyeSquintRight", "eyeWideRight",
    "jawForward", "jawLeft", "jawRight", "jawOpen",
    "mouthClose", "mouthFunnel", "mouthPucker", "mouthLeft", "mouthRight",
    "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthFrownRight",
    "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight",
    "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper",
    "mouthPressLeft", "mouthPressRight", "mouthLowerDownLeft", "mouthLowerDownRight",
    "mouthUpperUpLeft", "mouthUpperUpRight",
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight",
    "noseSneerLeft", "noseSneerRight",
    "tongueOut",
)
_BY_KEY = {n.lower(): n for n in ARKIT_NAMES}
_INDEX = {n: i for i, n in enumerate(ARKIT_NAMES)}


def canonical_arkit_name(name: str, *, strict: bool = True) -> str | None:
    """Apple's spelling of an ARKit shape name given any common alias.

    Accepts ``eyeBlinkLeft``, ``eyeBlink_L``, ``EyeBlinkLeft``, ``eye_blink_left``,
    ``EyeBlink_L`` (case-insensitive), with optional ``blendShapes.`` / ``ARKit.`` prefixes.

    Raises
    ------
    AnimationError
        ``strict`` and the name is not an ARKit shape (``None`` is returned otherwise).
    """
    key = name.strip().split(".")[-1]
    key = re.sub(r"_([LlRr])$", lambda m: "left" if m.group(1) in "Ll" else "right", key)
    key = key.replace("_", "").lower()
    canon = _BY_KEY.get(key)
    if canon is None and strict:
        raise AnimationError(f"expected an ARKit blendshape name (e.g. eyeBlinkLeft), "
                             f"got {name!r}")
    return canon


@lru_cache(maxsize=1)
def load_arkit_table() -> dict:
    """The parsed ``lw_usd/anim/data/arkit.json`` (recipes, pose shapes, regularization)."""
    text = resources.files("lw_usd.anim").joinpath("data/arkit.json").read_text("utf-8")
    table = json.loads(text)
    for shape, recipe in table["recipes"].items():
        if shape not in _INDEX:
            raise AnimationError(f"@arkit.json@: recipes: expected ARKit names, got {shape!r}")
        bad = set(recipe) - set(MUSCLE_NAMES)
        if bad:
            raise AnimationError(f"@arkit.json@: recipes.{shape}: expected muscle names, "
                                 f"got {sorted(bad)}")
    return table


def recipe_matrix(table: dict | None = None) -> tuple[tuple[str, ...], np.ndarray]:
    """The shapes driven by muscles and their recipe matrix.

    Returns
    -------
    shapes : tuple of s str
    matrix : (s, 46) float64     ``weights[shapes] = matrix @ activations[MUSCLE_NAMES]``
    """
    table = table or load_arkit_table()
    shapes = tuple(n for n in ARKIT_NAMES if n in table["recipes"])
    col = {m: j for j, m in enumerate(MUSCLE_NAMES)}
    a = np.zeros((len(shapes), len(MUSCLE_NAMES)))
    for i, s in enumerate(shapes):
        for m, w in table["recipes"][s].items():
            a[i, col[m]] = w
    return shapes, a


def synthesize_weights(activations: np.ndarray, *, jaw: np.ndarray | None = None,
                       gaze: np.ndarray | None = None, table: dict | None = None) -> np.ndarray:
    """ARKit weights that the recipes predict for given activations (the forward model).

    Parameters
    ----------
    activations : (f, 46) float64 in [0, 1], MUSCLE_NAMES order
    jaw : (f,) degrees, optional
    gaze : (f, 2) degrees (yaw, pitch), optional

    Returns
    -------
    (f, 52) float64 in [0, 1], ARKIT_NAMES order
    """
    table = table or load_arkit_table()
    x = np.atleast_2d(np.asarray(activations, np.float64))
    shapes, a = recipe_matrix(table)
    out = np.zeros((x.shape[0], len(ARKIT_NAMES)))
    out[:, [_INDEX[s] for s in shapes]] = x @ a.T
    pose = table["pose"]
    if jaw is not None:
        out[:, _INDEX["jawOpen"]] = np.asarray(jaw) / pose["jawOpen"]["degrees"]
    if gaze is not None:
        g = pose["gaze"]
        yaw = np.asarray(gaze)[:, 0] / g["yaw_degrees"]
        pitch = np.asarray(gaze)[:, 1]
        up = np.maximum(pitch, 0) / g["pitch_up_degrees"]
        down = np.maximum(-pitch, 0) / g["pitch_down_degrees"]
        for side, sgn in (("Left", 1.0), ("Right", -1.0)):
            out[:, _INDEX[f"eyeLookOut{side}"]] = np.maximum(sgn * yaw, 0)
            out[:, _INDEX[f"eyeLookIn{side}"]] = np.maximum(-sgn * yaw, 0)
            out[:, _INDEX[f"eyeLookUp{side}"]] = up
            out[:, _INDEX[f"eyeLookDown{side}"]] = down
    return np.clip(out, 0.0, 1.0)


def retarget_weights(weights: np.ndarray, *, table: dict | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Muscle activations, jaw and gaze from ARKit weights.

    Parameters
    ----------
    weights : (f, 52) float64 in [0, 1], ARKIT_NAMES order

    Returns
    -------
    activations : (f, 46) float64 in [0, 1], MUSCLE_NAMES order
    jaw : (f,) float64, degrees
    gaze : (f, 2) float64, degrees (yaw > 0 toward the character's left, pitch > 0 up)
    """
    from scipy.optimize import lsq_linear  # imported here: keeps `import lw_usd.anim` light

    table = table or load_arkit_table()
    w = np.atleast_2d(np.asarray(weights, np.float64))
    if w.shape[1] != len(ARKIT_NAMES):
        raise AnimationError(f"expected (f, 52) ARKit weights, got {w.shape}")
    shapes, a = recipe_matrix(table)
    y = w[:, [_INDEX[s] for s in shapes]]
    lam = float(table.get("regularization", 1e-4))
    n = a.shape[1]
    a_aug = np.vstack([a, np.sqrt(lam) * np.eye(n)])
    # unconstrained ridge solution for every frame at once; bounded solve only where needed
    x = np.linalg.solve(a.T @ a + lam * np.eye(n), a.T @ y.T).T
    bad = np.flatnonzero(np.any((x < -1e-12) | (x > 1 + 1e-12), axis=1))
    zeros = np.zeros(n)
    for i in bad:
        x[i] = lsq_linear(a_aug, np.concatenate([y[i], zeros]), bounds=(0.0, 1.0),
                          method="bvls").x
    x = np.clip(x, 0.0, 1.0)
    pose = table["pose"]
    jaw = w[:, _INDEX["jawOpen"]] * pose["jawOpen"]["degrees"]
    g = pose["gaze"]

    def col(n: str) -> np.ndarray:
        return w[:, _INDEX[n]]

    yaw = 0.5 * ((col("eyeLookOutLeft") - col("eyeLookInLeft"))
                 + (col("eyeLookInRight") - col("eyeLookOutRight"))) * g["yaw_degrees"]
    up = 0.5 * (col("eyeLookUpLeft") + col("eyeLookUpRight")) * g["pitch_up_degrees"]
    down = 0.5 * (col("eyeLookDownLeft") + col("eyeLookDownRight")) * g["pitch_down_degrees"]
    return x, jaw, np.stack([yaw, up - down], axis=1)


def retarget_take(take: CaptureTake, *, fps: float | None = None, table: dict | None = None,
                  use_head: bool = True) -> Performance:
    """A :class:`Performance` from a capture take.

    Parameters
    ----------
    take : CaptureTake
    fps : float, optional
        Output rate; default the take's. Weights are linearly resampled onto frames
        ``0 .. floor(duration * fps)``.
    use_head : bool
        Drive ``neck`` from the take's head columns (see ``data/arkit.json``).
    """
    table = table or load_arkit_table()
    fps = float(fps or take.fps)
    n = int(np.floor(take.times[-1] * fps + 1e-9)) + 1
    frames = np.arange(n, dtype=np.float64)
    t = frames / fps
    w = np.stack([np.interp(t, take.times, take.weights[:, j])
                  for j in range(take.weights.shape[1])], axis=1)
    x, jaw, gaze = retarget_weights(w, table=table)
    neck = np.zeros((n, 3))
    head = table["pose"]["head"]
    if use_head and all(c in take.extras for c in head["columns"]):
        neck = np.stack([np.interp(t, take.times, take.extras[c]) for c in head["columns"]],
                        axis=1) * head["scale_to_degrees"]
    return make_performance_data(fps, frames, dict(zip(MUSCLE_NAMES, x.T)), jaw, neck, gaze)
