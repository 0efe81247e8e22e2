"""Simulated muscles on the hierarchical skin: six kinds, contraction types I-III, bones.

Numpy/scipy only. Build a :class:`MuscleRig` once per head with :func:`make_muscle_rig`, then
evaluate batches of frames with :meth:`MuscleRig.evaluate`. See ``docs/muscles.md``.
"""

from lw_usd.muscles.bones import Bones
from lw_usd.muscles.contract import TYPE_III_MAX_STRETCH, combine_displacements, thickening
from lw_usd.muscles.fields import MAX_SHORTENING, MuscleField, make_field
from lw_usd.muscles.model import CONTRACTIONS, KINDS, Muscle, make_muscle
from lw_usd.muscles.pose import (
    bone_corrections,
    bone_hook,
    head_transform,
    jaw_transform,
    part_transforms,
    pose_base_points,
    pose_eyes,
)
from lw_usd.muscles.rig import MuscleRig, MuscleWarning, make_muscle_rig

__all__ = [
    "Bones",
    "CONTRACTIONS",
    "bone_corrections",
    "bone_hook",
    "KINDS",
    "MAX_SHORTENING",
    "Muscle",
    "MuscleField",
    "MuscleRig",
    "MuscleWarning",
    "TYPE_III_MAX_STRETCH",
    "combine_displacements",
    "head_transform",
    "jaw_transform",
    "make_field",
    "make_muscle",
    "make_muscle_rig",
    "part_transforms",
    "pose_base_points",
    "pose_eyes",
    "thickening",
]
