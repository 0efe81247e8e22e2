"""Vectorized z-buffer rasterizer with per-pixel smooth shading (pure numpy).

Triangles are binned by the size of their pixel bounding box (rounded up to 1, 2, 3, 4,
6, 8, 12, 16, ...); each bin is processed in numpy batches that evaluate the edge functions
of every triangle over every pixel of its padded box at once. Fragments go into one z-buffer
shared by all meshes (``np.minimum.at``); then each covered sample is shaded once
(deferred shading) with the interpolated vertex normal: ambient + Lambert from a key and a
fill light + a soft Blinn-Phong highlight. Anti-aliasing is by supersampling on a regular grid.

Shading is two-sided: a triangle seen from behind (its normals point away from the camera,
e.g. the inside of the mouth) is lit with flipped normals and dimmed by
:attr:`Lighting.back_face_dim`. Triangles with a vertex behind the camera are not drawn.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from lw_usd.errors import UsageError
from lw_usd.render.camera import Camera, camera_basis, project_points
from lw_usd.render.mesh import MeshDraw

__all__ = ["Lighting", "RenderLayers", "render", "render_layers", "DEFAULT_BACKGROUND"]

#: Default background colour of :func:`render`, display RGB in [0, 1].
DEFAULT_BACKGROUND = (0.16, 0.17, 0.19)

# Samples evaluated per batch (triangles x padded box pixels); bounds the temporary memory.
_BATCH_SAMPLES = 1 << 20
# Covered samples shaded at once: shading takes ~60 bytes of temporaries a sample, so a
# 4096 x 4096 frame (67 M samples at 2 x 2 supersampling) shaded at once peaked at 5.7 GB.
_SHADE_SAMPLES = 1 << 21
# Barycentric tolerance so pixel centres exactly on a shared edge are never missed.
_EDGE_EPS = 1e-9
# Nearest depth drawn by a perspective camera, cm.
_NEAR = 1e-3


@dataclass(frozen=True)
class Lighting:
    """Lights and material of the preview shader, fixed to the camera.

    Directions point from the surface towards the light in camera space: x to the image's
    right, y up, z towards the viewer. Colours are display RGB; results are clipped to [0, 1].

    Attributes
    ----------
    key_direction, fill_direction : tuple of 3 float
        Need not be unit length.
    key_intensity, fill_intensity, ambient : float
        Diffuse weights: ``albedo * (ambient + key * max(n.l_key, 0) + fill * max(n.l_fill, 0))``.
    specular : float
        Weight of the white Blinn-Phong highlight of the key light.
    shininess : float
        Blinn-Phong exponent (low = soft).
    back_face_dim : float
        Multiplier for surfaces seen from behind.
    """

    key_direction: tuple[float, float, float] = (-0.45, 0.55, 0.70)
    key_intensity: float = 0.72
    fill_direction: tuple[float, float, float] = (0.70, -0.10, 0.45)
    fill_intensity: float = 0.25
    ambient: float = 0.18
    specular: float = 0.14
    shininess: float = 20.0
    back_face_dim: float = 0.7


@dataclass(frozen=True, eq=False)
class RenderLayers:
    """What :func:`render_layers` returns.

    Attributes
    ----------
    rgb : (h, w, 3) float32
        Shaded colour premultiplied by coverage (composite as ``rgb + (1 - alpha) * bg``).
    alpha : (h, w) float32
        Fraction of the pixel's samples covered by a mesh, in [0, 1].
    depth : (h, w) float32, cm
        Nearest covered sample's distance along the viewing direction; ``inf`` where empty.
    """

    rgb: np.ndarray
    alpha: np.ndarray
    depth: np.ndarray


def render(
    meshes: MeshDraw | Sequence[MeshDraw],
    camera: Camera,
    *,
    supersample: int = 2,
    background: tuple[float, float, float] = DEFAULT_BACKGROUND,
    lighting: Lighting | None = None,
) -> np.ndarray:
    """Render meshes sharing one z-buffer over a plain background.

    Parameters
    ----------
    meshes : MeshDraw or sequence of MeshDraw
    camera : Camera
    supersample : int
        Samples per pixel along each axis (2 gives 2x2 anti-aliasing; 1 none).
    background : (3,) float in [0, 1]
        Display RGB.
    lighting : Lighting, optional
        Defaults to ``Lighting()``.

    Returns
    -------
    (camera.height, camera.width, 3) float32
        Display RGB in [0, 1].
    """
    bg = np.asarray(background, dtype=np.float32).reshape(-1)
    if bg.shape != (3,) or not np.isfinite(bg).all():
        raise UsageError(f"background must be 3 finite numbers; got {background!r}")
    layers = render_layers(meshes, camera, supersample=supersample, lighting=lighting)
    out = layers.rgb + (1.0 - layers.alpha)[..., None] * np.clip(bg, 0.0, 1.0)
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def render_layers(
    meshes: MeshDraw | Sequence[MeshDraw],
    camera: Camera,
    *,
    supersample: int = 2,
    lighting: Lighting | None = None,
) -> RenderLayers:
    """Render meshes to premultiplied colour, coverage and depth layers.

    Parameters
    ----------
    meshes : MeshDraw or sequence of MeshDraw
    camera : Camera
    supersample : int
        Samples per pixel along each axis, 1 to 8.
    lighting : Lighting, optional

    Returns
    -------
    RenderLayers
    """
    if (
        isinstance(supersample, bool)
        or int(supersample) != supersample
        or not (1 <= supersample <= 8)
    ):
        raise UsageError(f"supersample must be an integer from 1 to 8; got {supersample!r}")
    s = int(supersample)
    light = Lighting() if lighting is None else lighting
    draws = [meshes] if isinstance(meshes, MeshDraw) else list(meshes)
    for draw in draws:
        if not isinstance(draw, MeshDraw):
            raise UsageError(f"render needs MeshDraw objects; got {type(draw).__name__}")
    width, height = camera.width * s, camera.height * s
    samples = _rasterize_and_shade(draws, camera, width, height, s, light)
    rgb_s, covered_s, depth_s = samples
    shape = (camera.height, s, camera.width, s)
    scale = np.float32(1.0 / (s * s))
    rgb = rgb_s.reshape(*shape, 3).sum(axis=3).sum(axis=1) * scale
    alpha = covered_s.reshape(shape).sum(axis=3).sum(axis=1) * scale
    depth = depth_s.reshape(shape).min(axis=3).min(axis=1)
    return RenderLayers(rgb=rgb, alpha=alpha, depth=depth.astype(np.float32))


class _Triangles(NamedTuple):
    """Triangles that reach the image, with their barycentric and depth planes."""

    vertices: np.ndarray  # (t, 3) int64 indices into the gathered points
    coef_a: np.ndarray  # (t, 3): w_i(px, py) = a_i px + b_i py + c_i
    coef_b: np.ndarray
    coef_c: np.ndarray
    plane: np.ndarray  # (t, 3): depth key = p0 px + p1 py + p2 (ortho: cm; perspective: -1/cm)
    col0: np.ndarray  # (t,) int64: first and last pixel column and row of the box
    col1: np.ndarray
    row0: np.ndarray
    row1: np.ndarray


def _gather(draws: list[MeshDraw]) -> tuple[np.ndarray, ...]:
    """Concatenate meshes into one vertex and triangle list."""
    points, triangles, normals, colors = [], [], [], []
    offset = 0
    for draw in draws:
        n = len(draw.points)
        points.append(draw.points)
        triangles.append(draw.triangles + offset)
        normals.append(draw.normals)
        colors.append(np.broadcast_to(draw.colors, (n, 3)))
        offset += n
    if not draws:
        empty = np.zeros((0, 3))
        return empty, np.zeros((0, 3), dtype=np.int64), empty, empty
    return (
        np.concatenate(points),
        np.concatenate(triangles),
        np.concatenate(normals),
        np.concatenate(colors),
    )


def _rasterize_and_shade(
    draws: list[MeshDraw], camera: Camera, width: int, height: int, s: int, light: Lighting
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-sample premultiplied colour (width*height, 3), coverage and depth."""
    n_samples = width * height
    rgb = np.zeros((n_samples, 3), dtype=np.float32)
    depth_out = np.full(n_samples, np.inf)
    points, tris, normals, colors = _gather(draws)
    if len(tris) == 0:
        return rgb, np.zeros(n_samples, dtype=np.float32), depth_out
    xy, dist = project_points(camera, points, supersample=s)
    perspective = camera.projection == "perspective"
    q = -1.0 / np.where(dist > 0, dist, np.nan) if perspective else dist
    x, y, qz = xy[tris, 0], xy[tris, 1], q[tris]
    d_tri = dist[tris]
    area2 = (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (y[:, 1] - y[:, 0]) * (x[:, 2] - x[:, 0])
    col_min = np.ceil(x.min(axis=1) - 0.5)
    col_max = np.floor(x.max(axis=1) - 0.5)
    row_min = np.ceil(y.min(axis=1) - 0.5)
    row_max = np.floor(y.max(axis=1) - 0.5)
    with np.errstate(invalid="ignore"):
        keep = (
            np.isfinite(x).all(axis=1)
            & np.isfinite(y).all(axis=1)
            & np.isfinite(qz).all(axis=1)
            & (d_tri.min(axis=1) > (_NEAR if perspective else 0.0))
            & (np.abs(area2) > 1e-12)
            & (col_max >= 0)
            & (row_max >= 0)
            & (col_min <= width - 1)
            & (row_min <= height - 1)
        )
    keep &= (np.minimum(col_max, width - 1) >= np.maximum(col_min, 0)) & (
        np.minimum(row_max, height - 1) >= np.maximum(row_min, 0)
    )
    ids = np.flatnonzero(keep)
    if ids.size == 0:
        return rgb, np.zeros(n_samples, dtype=np.float32), depth_out
    x, y, qz, area2 = x[ids], y[ids], qz[ids], area2[ids]
    # Barycentric plane coefficients: w_i(px, py) = a_i px + b_i py + c_i, sum_i w_i = 1.
    j, k = [1, 2, 0], [2, 0, 1]
    coef_a = -(y[:, k] - y[:, j]) / area2[:, None]
    coef_b = (x[:, k] - x[:, j]) / area2[:, None]
    coef_c = ((y[:, k] - y[:, j]) * x[:, j] - (x[:, k] - x[:, j]) * y[:, j]) / area2[:, None]
    plane = np.stack(
        [(coef_a * qz).sum(axis=1), (coef_b * qz).sum(axis=1), (coef_c * qz).sum(axis=1)], axis=1
    )
    setup = _Triangles(
        vertices=tris[ids],
        coef_a=coef_a,
        coef_b=coef_b,
        coef_c=coef_c,
        plane=plane,
        col0=np.clip(col_min[ids], 0, width - 1).astype(np.int64),
        col1=np.clip(col_max[ids], 0, width - 1).astype(np.int64),
        row0=np.clip(row_min[ids], 0, height - 1).astype(np.int64),
        row1=np.clip(row_max[ids], 0, height - 1).astype(np.int64),
    )
    zbuf = np.full(n_samples, np.inf)
    tbuf = np.full(n_samples, -1, dtype=np.int64)
    box_w = setup.col1 - setup.col0 + 1
    box_h = setup.row1 - setup.row0 + 1
    for sel, pad_w, pad_h in _batches(box_w, box_h):
        _raster_batch(setup, sel, pad_w, pad_h, width, zbuf, tbuf)
    covered = np.flatnonzero(tbuf >= 0)
    for i in range(0, len(covered), _SHADE_SAMPLES):    # each sample shades on its own
        part = covered[i:i + _SHADE_SAMPLES]
        rgb[part] = _shade(
            setup, part, tbuf[part], width, dist, points, normals, colors, camera, light
        )
    depth_out[covered] = -1.0 / zbuf[covered] if perspective else zbuf[covered]
    return rgb, (tbuf >= 0).astype(np.float32), depth_out


def _padded_size(n: np.ndarray) -> np.ndarray:
    """Round box sizes up to 1, 2, 3, 4, 6, 8, 12, 16, 24, ... (at most 1.5x larger)."""
    power = np.left_shift(1, np.floor(np.log2(n)).astype(np.int64))
    three_halves = power * 3 // 2
    return np.where(
        n == power, power, np.where((n <= three_halves) & (power >= 2), three_halves, 2 * power)
    )


def _batches(box_w: np.ndarray, box_h: np.ndarray):
    """Yield (triangle selection, padded box width, padded box height) batches."""
    key = _padded_size(box_w) * (1 << 32) + _padded_size(box_h)
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    bounds = np.flatnonzero(np.diff(sorted_key)) + 1
    starts = np.concatenate([[0], bounds])
    ends = np.concatenate([bounds, [len(order)]])
    for start, end in zip(starts, ends, strict=True):
        pad_w, pad_h = divmod(int(sorted_key[start]), 1 << 32)
        step = max(1, _BATCH_SAMPLES // (pad_w * pad_h))
        for first in range(start, end, step):
            yield order[first : min(first + step, end)], pad_w, pad_h


def _raster_batch(
    setup: _Triangles,
    sel: np.ndarray,
    pad_w: int,
    pad_h: int,
    width: int,
    zbuf: np.ndarray,
    tbuf: np.ndarray,
) -> None:
    """Z-test the samples of a batch of triangles over their padded boxes, in place."""
    off_x = np.tile(np.arange(pad_w), pad_h)
    off_y = np.repeat(np.arange(pad_h), pad_w)
    px = setup.col0[sel, None] + off_x
    py = setup.row0[sel, None] + off_y
    inside = (px <= setup.col1[sel, None]) & (py <= setup.row1[sel, None])
    fx = px + 0.5
    fy = py + 0.5
    for i in range(3):
        w = setup.coef_a[sel, i, None] * fx
        w += setup.coef_b[sel, i, None] * fy
        w += setup.coef_c[sel, i, None]
        inside &= w >= -_EDGE_EPS
    rows, cols = np.nonzero(inside)
    if rows.size == 0:
        return
    tri = sel[rows]
    sx, sy = fx[rows, cols], fy[rows, cols]
    plane = setup.plane
    z = plane[tri, 0] * sx + plane[tri, 1] * sy + plane[tri, 2]
    pix = py[rows, cols] * width + px[rows, cols]
    np.minimum.at(zbuf, pix, z)
    win = z <= zbuf[pix]
    tbuf[pix[win]] = tri[win]


def _shade(
    setup: _Triangles,
    covered: np.ndarray,
    t: np.ndarray,
    width: int,
    dist: np.ndarray,
    points: np.ndarray,
    normals: np.ndarray,
    colors: np.ndarray,
    camera: Camera,
    light: Lighting,
) -> np.ndarray:
    """Shade covered samples; returns (len(covered), 3) float32 display RGB."""
    perspective = camera.projection == "perspective"
    sx = (covered % width + 0.5)[:, None]
    sy = (covered // width + 0.5)[:, None]
    bary = np.clip(setup.coef_a[t] * sx + setup.coef_b[t] * sy + setup.coef_c[t], 0.0, None)
    tris = setup.vertices
    vid = tris[t]
    if perspective:
        bary /= dist[vid]
    bary /= np.maximum(bary.sum(axis=1, keepdims=True), 1e-300)
    # Structure of arrays in float32 from here: (3, samples).
    weights = np.ascontiguousarray(bary.T, dtype=np.float32)
    corner = np.ascontiguousarray(vid.T)

    def interpolate(values: np.ndarray) -> np.ndarray:
        by_row = np.ascontiguousarray(values.T, dtype=np.float32)
        out = weights[0] * by_row[:, corner[0]]
        out += weights[1] * by_row[:, corner[1]]
        out += weights[2] * by_row[:, corner[2]]
        return out

    basis = camera_basis(camera)
    towards_viewer = basis[2]
    normal = interpolate(normals)
    albedo = interpolate(colors)
    if perspective:
        view = np.asarray(camera.eye, dtype=np.float32)[:, None] - interpolate(points)
        view /= np.maximum(np.sqrt((view * view).sum(axis=0)), 1e-12)
    else:
        view = towards_viewer.astype(np.float32)[:, None]
    # Two-sided: a triangle whose (winding-agreeing) normals face away is seen from behind.
    p = points[tris]
    geometric = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    vertex_sum = normals[tris].sum(axis=1)
    orient = np.where(np.einsum("tc,tc->t", geometric, vertex_sum) < 0, -1.0, 1.0)
    to_eye = np.asarray(camera.eye) - p.mean(axis=1) if perspective else towards_viewer[None]
    to_eye = np.broadcast_to(to_eye, geometric.shape)
    back = (np.einsum("tc,tc->t", geometric * orient[:, None], to_eye) < 0)[t]
    normal *= np.where(back, np.float32(-1.0), np.float32(1.0))
    # Normals still pointing away (near silhouettes) are bent into the visible hemisphere.
    n_dot_v = (normal * view).sum(axis=0)
    normal -= np.minimum(n_dot_v, 0.0) * view
    length = np.sqrt((normal * normal).sum(axis=0))
    normal = np.where(length > 1e-6, normal / np.maximum(length, 1e-6), view)
    key = _unit(np.asarray(light.key_direction, dtype=np.float64) @ basis).astype(np.float32)
    fill = _unit(np.asarray(light.fill_direction, dtype=np.float64) @ basis).astype(np.float32)
    n_key = key @ normal
    diffuse = light.ambient + light.key_intensity * np.maximum(n_key, 0.0)
    diffuse += light.fill_intensity * np.maximum(fill @ normal, 0.0)
    half = view + key[:, None]
    half /= np.maximum(np.sqrt((half * half).sum(axis=0)), 1e-12)
    highlight = np.maximum((normal * half).sum(axis=0), 0.0) ** np.float32(light.shininess)
    highlight *= np.float32(light.specular) * (n_key > 0)
    dim = np.where(back, np.float32(light.back_face_dim), np.float32(1.0))
    shaded = (albedo * diffuse + highlight) * dim
    return np.clip(shaded, 0.0, 1.0).T


def _unit(v: np.ndarray) -> np.ndarray:
    length = float(np.linalg.norm(v))
    if length == 0.0:
        raise UsageError("light directions must not be zero vectors")
    return v / length
