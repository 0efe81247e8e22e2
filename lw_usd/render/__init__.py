"""Pure-numpy preview renderer: cameras, a z-buffer rasterizer, contact sheets, image files.

OpenImageIO is used only by :mod:`lw_usd.render.image_io`.
"""

from lw_usd.render.camera import (
    PROJECTIONS,
    THREE_QUARTER_DEG,
    VIEWS,
    Camera,
    bounds_of,
    camera_basis,
    make_camera,
    project_points,
)
from lw_usd.render.font import draw_text, text_size
from lw_usd.render.image_io import IMAGE_FORMATS, read_image, write_image
from lw_usd.render.mesh import MeshDraw, catmull_clark_limit, compute_vertex_normals, triangulate
from lw_usd.render.raster import (
    DEFAULT_BACKGROUND,
    Lighting,
    RenderLayers,
    render,
    render_layers,
)
from lw_usd.render.sheet import contact_sheet, render_views, sheet_columns

__all__ = [
    "PROJECTIONS",
    "THREE_QUARTER_DEG",
    "VIEWS",
    "Camera",
    "bounds_of",
    "camera_basis",
    "make_camera",
    "project_points",
    "MeshDraw",
    "catmull_clark_limit",
    "compute_vertex_normals",
    "triangulate",
    "DEFAULT_BACKGROUND",
    "Lighting",
    "RenderLayers",
    "render",
    "render_layers",
    "contact_sheet",
    "sheet_columns",
    "render_views",
    "draw_text",
    "text_size",
    "IMAGE_FORMATS",
    "read_image",
    "write_image",
]
