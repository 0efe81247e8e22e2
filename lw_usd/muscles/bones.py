"""Bone regions of the coarse level: the data that lets the jaw and the head move.

The coarse levels of the hierarchy stand in for bone (paper §2.3.2): each level-0 control
vertex carries a weight for the jaw and for the head (skull) rotation about the neck pivot.
:mod:`lw_usd.muscles.pose` applies them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Bones"]


@dataclass(frozen=True)
class Bones:
    """Coarse-level bone regions and pivots (paper §2.3.2: coarse levels act as skull and jaw).

    Parameters
    ----------
    jaw_weights : (nu0, nv0) float64 in [0, 1]
        How much each level-0 control vertex follows the jaw (1 = rigidly).
    neck_weights : (nu0, nv0) float64 in [0, 1]
        How much each level-0 control vertex follows the head rotation about the neck pivot
        (1 = skull, 0 = neck base, blended in between).
    jaw_pivot : (3,) float64, cm     a point on the hinge (condylar) axis
    jaw_axis : (3,) float64          unit hinge axis (positive rotation opens the mouth)
    jaw_forward : float, cm          forward translation of the jaw at 30 degrees of opening
    neck_pivot : (3,) float64, cm    centre of head rotation (pitch about X, yaw about Y, roll Z)
    eye_centers : (2, 3) float64, cm left, right eyeball centres (gaze pivots)
    """

    jaw_weights: np.ndarray = field(repr=False)
    neck_weights: np.ndarray = field(repr=False)
    jaw_pivot: np.ndarray = field(repr=False)
    jaw_axis: np.ndarray = field(repr=False)
    jaw_forward: float
    neck_pivot: np.ndarray = field(repr=False)
    eye_centers: np.ndarray = field(repr=False)
