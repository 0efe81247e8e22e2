"""Hierarchical bicubic B-spline surfaces (Forsey–Bartels overlays), pure numpy/scipy.

See ``docs/hbspline.md`` for the conventions (parameters in level-0 patch units, reference +
offset in orthonormal local frames, sparse offsets).
"""

from lw_usd.hbspline.basis import (
    UniformBasis,
    cubic_weights,
    design_matrix,
    evaluate_net,
    make_basis,
)
from lw_usd.hbspline.edit import edit_point, edit_points, overlay_mask, support_weights
from lw_usd.hbspline.fit import FitReport, fit_hierarchy, sample_grid
from lw_usd.hbspline.hierarchy import (
    HierarchicalSurface,
    LevelOperators,
    apply_sparse,
    flatten_net,
    frames_from_derivatives,
    level_bases,
    local_frames,
    make_hierarchy,
    make_operators,
    push_down,
    refine_level,
    spmm,
    surface_frames,
)
from lw_usd.hbspline.tessellate import Tessellation, cage_topology, grid_quads, make_tessellation

__all__ = [
    "UniformBasis",
    "cubic_weights",
    "design_matrix",
    "make_basis",
    "edit_point",
    "edit_points",
    "overlay_mask",
    "support_weights",
    "FitReport",
    "fit_hierarchy",
    "sample_grid",
    "HierarchicalSurface",
    "LevelOperators",
    "apply_sparse",
    "evaluate_net",
    "flatten_net",
    "frames_from_derivatives",
    "level_bases",
    "local_frames",
    "make_hierarchy",
    "make_operators",
    "push_down",
    "refine_level",
    "spmm",
    "surface_frames",
    "Tessellation",
    "cage_topology",
    "grid_quads",
    "make_tessellation",
]
