"""Contact sheets: many images tiled in a grid, with separators and optional labels."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from lw_usd.errors import UsageError
from lw_usd.render.camera import bounds_of, make_camera
from lw_usd.render.font import draw_text
from lw_usd.render.mesh import MeshDraw
from lw_usd.render.raster import DEFAULT_BACKGROUND, Lighting, render

__all__ = ["contact_sheet", "render_views", "sheet_columns"]


def sheet_columns(n: int) -> int:
    """Default columns of a sheet of ``n`` tiles: of ``ceil(sqrt(n))`` to two more, the one
    that leaves the fewest cells empty, the fewest columns among equals (3 tiles: 3 x 1, not
    2 x 2 with one empty; 8: 4 x 2; 12: 4 x 3)."""
    first = math.ceil(math.sqrt(max(n, 1)))
    return min(range(first, min(first + 2, max(n, 1)) + 1),
               key=lambda c: (math.ceil(n / c) * c - n, c))


def contact_sheet(
    images: Sequence[np.ndarray],
    columns: int | None = None,
    *,
    gap: int = 4,
    gap_color: tuple[float, float, float] = (0.06, 0.06, 0.07),
    labels: Sequence[str] | None = None,
    label_scale: int = 2,
    label_color: tuple[float, float, float] = (1.0, 1.0, 1.0),
    label_box: tuple[float, float, float] | None = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """Tile images row by row into one picture.

    Parameters
    ----------
    images : sequence of (h_i, w_i, 3) float in [0, 1] or uint8
        Tiles, left to right then top to bottom. Every cell is as large as the largest
        image; smaller images are centred on ``gap_color``.
    columns : int, optional
        Tiles per row; default :func:`sheet_columns` (as square as it can be with the
        fewest empty cells).
    gap : int
        Width in pixels of the separators between cells (none around the outside).
    gap_color : (3,) float
        Colour of separators and of unused cells.
    labels : sequence of str, optional
        One short line per image (``""`` for none), drawn at the cell's top-left corner with
        the built-in 5x7 font.
    label_scale : int
        Font pixel size.
    label_color, label_box : (3,) float
        Text colour and the backing rectangle's colour (``None`` for no rectangle).

    Returns
    -------
    (rows * cell_h + (rows - 1) * gap, columns * cell_w + (columns - 1) * gap, 3) float32
    """
    tiles = [_as_float_rgb(image, i) for i, image in enumerate(images)]
    if not tiles:
        raise UsageError("contact_sheet needs at least one image")
    if columns is None:
        columns = sheet_columns(len(tiles))
    if int(columns) != columns or columns < 1:
        raise UsageError(f"columns must be a positive integer; got {columns!r}")
    if int(gap) != gap or gap < 0:
        raise UsageError(f"gap must be a non-negative integer; got {gap!r}")
    if labels is not None and len(labels) != len(tiles):
        raise UsageError(f"got {len(labels)} labels for {len(tiles)} images")
    columns, gap = int(columns), int(gap)
    rows = math.ceil(len(tiles) / columns)
    cell_h = max(t.shape[0] for t in tiles)
    cell_w = max(t.shape[1] for t in tiles)
    sheet = np.empty(
        (rows * cell_h + (rows - 1) * gap, columns * cell_w + (columns - 1) * gap, 3),
        dtype=np.float32,
    )
    sheet[:] = np.asarray(gap_color, dtype=np.float32)
    for index, tile in enumerate(tiles):
        row, col = divmod(index, columns)
        top = row * (cell_h + gap) + (cell_h - tile.shape[0]) // 2
        left = col * (cell_w + gap) + (cell_w - tile.shape[1]) // 2
        sheet[top : top + tile.shape[0], left : left + tile.shape[1]] = tile
        if labels is not None and labels[index]:
            cell = sheet[top : top + tile.shape[0], left : left + tile.shape[1]]
            margin = 2 * label_scale
            cell[:] = draw_text(
                cell,
                str(labels[index]),
                x=margin,
                y=margin,
                color=label_color,
                scale=label_scale,
                box=label_box,
            )
    return sheet


def _as_float_rgb(image: np.ndarray, index: int) -> np.ndarray:
    array = np.asarray(image)
    if array.ndim != 3 or array.shape[2] != 3 or 0 in array.shape:
        raise UsageError(f"image {index} must be (h, w, 3); got shape {array.shape}")
    if array.dtype == np.uint8:
        return array.astype(np.float32) / 255.0
    if not np.issubdtype(array.dtype, np.floating):
        raise UsageError(f"image {index} must be float or uint8; got {array.dtype}")
    return np.clip(array, 0.0, 1.0).astype(np.float32)


def render_views(
    meshes: MeshDraw | Sequence[MeshDraw],
    views: Sequence[str] = ("front", "three-quarter", "profile"),
    *,
    bounds: np.ndarray | None = None,
    size: tuple[int, int] = (512, 512),
    projection: str = "perspective",
    supersample: int = 2,
    background: tuple[float, float, float] = DEFAULT_BACKGROUND,
    lighting: Lighting | None = None,
    labels: bool = True,
    columns: int | None = None,
    gap: int = 4,
) -> np.ndarray:
    """Render the same meshes from several named views into one contact sheet.

    Parameters
    ----------
    meshes : MeshDraw or sequence of MeshDraw
    views : sequence of str
        Names from :data:`~lw_usd.render.VIEWS`, one tile each.
    bounds : (2, 3) float, cm, optional
        Box every view frames; default the meshes' own box (pass one box for all frames of
        an animation to keep the cameras fixed).
    size : (width, height) int
        Size of each tile.
    projection, supersample, background, lighting
        As for :func:`~lw_usd.render.make_camera` and :func:`~lw_usd.render.render`.
    labels : bool
        Write each view's name in its tile.
    columns : int, optional
        Tiles per row; default all views in one row.
    gap : int
        Separator width in pixels.

    Returns
    -------
    (h, w, 3) float32
        Display RGB in [0, 1].
    """
    if not views:
        raise UsageError("render_views needs at least one view")
    box = bounds_of(meshes) if bounds is None else bounds
    tiles = [
        render(
            meshes,
            make_camera(view, box, size, projection=projection),
            supersample=supersample,
            background=background,
            lighting=lighting,
        )
        for view in views
    ]
    return contact_sheet(
        tiles,
        len(tiles) if columns is None else columns,
        gap=gap,
        labels=list(views) if labels else None,
    )
