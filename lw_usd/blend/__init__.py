"""Muscle-driven blend-shape rigs (numpy/scipy only; the UsdSkel writer is lw_usd.usd.rig_io).

:func:`build_rig` bakes the shapes of a set (muscles, FACS, ARKit, visemes) from the exact
head with inbetweens where the response is not linear, derives the animation's weights, adds
corrective combination shapes until the reconstruction is within tolerance, and reports the
error. :func:`solve_weights` finds bounded weights for any point animation. See
docs/blendshapes.md.
"""

from lw_usd.blend.correct import CorrectiveFit, corrective_weights, fit_correctives
from lw_usd.blend.rig import DEFAULT_TOLERANCE, BlendRig, RigOptions, build_rig, rig_points
from lw_usd.blend.sets import NAME_STYLES, SETS, Recipe, alias_name, make_recipes
from lw_usd.blend.shapes import Shape, bake_shapes, deform, segment_coefficients
from lw_usd.blend.skel import JOINTS, PART_JOINT
from lw_usd.blend.solve import solve_weights, support_points

__all__ = [
    "BlendRig",
    "CorrectiveFit",
    "DEFAULT_TOLERANCE",
    "JOINTS",
    "NAME_STYLES",
    "PART_JOINT",
    "Recipe",
    "RigOptions",
    "SETS",
    "Shape",
    "alias_name",
    "bake_shapes",
    "build_rig",
    "corrective_weights",
    "deform",
    "fit_correctives",
    "make_recipes",
    "rig_points",
    "segment_coefficients",
    "solve_weights",
    "support_points",
]
