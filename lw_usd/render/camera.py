"""Preview cameras: named views of a bounding box, orthographic or mild perspective.

Conventions: centimetres, Y up, the face looks down +Z. The front camera sits on +Z looking
towards -Z, so the character's left (+X) appears on the image's right. "three-quarter" turns
the camera about Y towards the character's left side, "profile" looks at the character's left
side from +X, "back" looks from -Z and "top" looks down from +Y with the face towards the
bottom of the image.

Image coordinates: pixel ``(row, col)`` covers ``x in [col, col + 1)``, ``y in [row, row + 1)``;
row 0 is the top of the image.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from lw_usd.errors import UsageError

__all__ = [
    "VIEWS",
    "PROJECTIONS",
    "THREE_QUARTER_DEG",
    "Camera",
    "make_camera",
    "bounds_of",
    "camera_basis",
    "project_points",
]

#: Turn of the "three-quarter" view about +Y, towards the character's left (+X), degrees.
THREE_QUARTER_DEG = 37.5

#: Named views: direction from the target towards the camera, and the image's up vector.
VIEWS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "front": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
    "three-quarter": (
        (math.sin(math.radians(THREE_QUARTER_DEG)), 0.0, math.cos(math.radians(THREE_QUARTER_DEG))),
        (0.0, 1.0, 0.0),
    ),
    "profile": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "back": ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),
    "top": ((0.0, 1.0, 0.0), (0.0, 0.0, -1.0)),
}

PROJECTIONS = ("orthographic", "perspective")


@dataclass(frozen=True)
class Camera:
    """A pinhole or orthographic camera looking from ``eye`` at ``target``.

    Attributes
    ----------
    eye, target : tuple of 3 float, cm
        Camera position and the point it looks at (the centre of the image).
    up : tuple of 3 float
        Approximate image-up direction; it is made orthogonal to the viewing direction.
    width, height : int
        Image size in pixels.
    projection : {"orthographic", "perspective"}
    half_height : float, cm
        Orthographic only: half of the visible height.
    fov_deg : float, degrees
        Perspective only: vertical field of view.
    """

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float]
    width: int
    height: int
    projection: str = "orthographic"
    half_height: float = 10.0
    fov_deg: float = 20.0

    def __post_init__(self) -> None:
        if self.projection not in PROJECTIONS:
            raise UsageError(
                f"camera projection must be one of {', '.join(PROJECTIONS)}; "
                f"got {self.projection!r}"
            )
        if int(self.width) < 1 or int(self.height) < 1:
            raise UsageError(f"image size must be positive; got {self.width}x{self.height}")
        if not self.half_height > 0.0 or not 0.0 < self.fov_deg < 170.0:
            raise UsageError(
                "camera needs half_height > 0 and 0 < fov_deg < 170; "
                f"got half_height={self.half_height}, fov_deg={self.fov_deg}"
            )
        forward = np.subtract(self.target, self.eye)
        if not np.linalg.norm(forward) > 0.0:
            raise UsageError(f"camera eye and target coincide at {self.eye}")
        if np.linalg.norm(np.cross(forward, self.up)) <= 1e-9 * np.linalg.norm(forward):
            raise UsageError(f"camera up {self.up} is parallel to the viewing direction")

    @property
    def aspect(self) -> float:
        """Width over height."""
        return self.width / self.height


def camera_basis(camera: Camera) -> np.ndarray:
    """Rows right, up, back (towards the viewer) of the camera frame.

    Returns
    -------
    (3, 3) float64
        Orthonormal, right-handed: ``right x up = back``.
    """
    forward = np.subtract(camera.target, camera.eye).astype(np.float64)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, camera.up)
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return np.stack([right, up, -forward])


def project_points(
    camera: Camera, points: np.ndarray, *, supersample: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Project world points to pixel coordinates.

    Parameters
    ----------
    camera : Camera
    points : (n, 3) float, cm
    supersample : int
        Scale of the pixel grid (the rasterizer works on ``supersample`` times the image size).

    Returns
    -------
    xy : (n, 2) float64
        Pixel coordinates ``(x = column, y = row)``; ``(0, 0)`` is the top-left corner of the
        image and pixel centres sit at half-integers.
    depth : (n,) float64, cm
        Distance in front of the camera along the viewing direction (negative behind it).
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    local = (pts - np.asarray(camera.eye, dtype=np.float64)) @ camera_basis(camera).T
    depth = -local[:, 2]
    if camera.projection == "orthographic":
        half_h = camera.half_height
        ndc_x = local[:, 0] / (half_h * camera.aspect)
        ndc_y = local[:, 1] / half_h
    else:
        tan_h = math.tan(math.radians(camera.fov_deg) / 2.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            ndc_x = local[:, 0] / (depth * tan_h * camera.aspect)
            ndc_y = local[:, 1] / (depth * tan_h)
    w = camera.width * supersample
    h = camera.height * supersample
    xy = np.stack([(ndc_x + 1.0) * 0.5 * w, (1.0 - ndc_y) * 0.5 * h], axis=1)
    return xy, depth


def bounds_of(*geometry: object) -> np.ndarray:
    """Axis-aligned box around points, arrays of frames of points, or meshes.

    Parameters
    ----------
    *geometry : array_like (..., 3) float, cm, objects with a ``points`` attribute (such as
        :class:`~lw_usd.render.MeshDraw`), or lists of such objects
        Everything the box must hold: e.g. every frame of an animation as one
        ``(frames, n, 3)`` array, to give all frames one camera. Non-finite points are ignored.

    Returns
    -------
    (2, 3) float64, cm
        Row 0 the minimum corner, row 1 the maximum corner.
    """
    lows, highs = [], []
    for item in _flatten(geometry):
        pts = np.asarray(getattr(item, "points", item), dtype=np.float64)
        if pts.size == 0:
            continue
        if pts.shape[-1] != 3:
            raise UsageError(f"bounds_of needs points of shape (..., 3); got {pts.shape}")
        pts = pts.reshape(-1, 3)
        finite = pts[np.isfinite(pts).all(axis=1)]
        if len(finite):
            lows.append(finite.min(axis=0))
            highs.append(finite.max(axis=0))
    if not lows:
        raise UsageError("bounds_of got no finite points")
    return np.stack([np.min(lows, axis=0), np.max(highs, axis=0)])


def _flatten(items: Iterable[object]) -> Iterable[object]:
    for item in items:
        if (
            isinstance(item, list | tuple)
            and item
            and (hasattr(item[0], "points") or isinstance(item[0], np.ndarray))
        ):
            yield from item
        else:
            yield item


def make_camera(
    view: str,
    bounds: np.ndarray,
    size: tuple[int, int] = (512, 512),
    *,
    projection: str = "perspective",
    fov_deg: float = 20.0,
    margin: float = 0.06,
) -> Camera:
    """Camera for a named view that frames a box.

    Parameters
    ----------
    view : {"front", "three-quarter", "profile", "back", "top"}
    bounds : (2, 3) float, cm
        Box to frame (minimum corner, maximum corner), e.g. from :func:`bounds_of`. Pass the
        box of a whole animation to give every frame the same camera.
    size : (width, height) int
        Image size in pixels.
    projection : {"perspective", "orthographic"}
    fov_deg : float, degrees
        Vertical field of view of the perspective camera (mild by default).
    margin : float
        Empty border around the framed box, as a fraction of the frame's half size.

    Returns
    -------
    Camera
        Looks along the view's direction at the centre of the box's projection; the whole box
        is inside the image.
    """
    if view not in VIEWS:
        raise UsageError(f"unknown view {view!r}; expected one of {', '.join(VIEWS)}")
    if projection not in PROJECTIONS:
        raise UsageError(
            f"unknown projection {projection!r}; expected one of {', '.join(PROJECTIONS)}"
        )
    box = np.asarray(bounds, dtype=np.float64)
    if box.shape != (2, 3) or not np.isfinite(box).all() or (box[1] < box[0]).any():
        raise UsageError(f"bounds must be a finite (2, 3) box with min <= max; got {box.tolist()}")
    width, height = (int(v) for v in size)
    if width < 1 or height < 1:
        raise UsageError(f"image size must be positive; got {width}x{height}")
    if not margin >= 0.0:
        raise UsageError(f"margin must be >= 0; got {margin}")
    back = np.asarray(VIEWS[view][0], dtype=np.float64)
    up_hint = VIEWS[view][1]
    right = np.cross(-back, up_hint)
    right /= np.linalg.norm(right)
    up = np.cross(right, -back)
    corners = np.array(
        [[box[i, 0], box[j, 1], box[k, 2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)]
    )
    on_right, on_up, on_back = corners @ right, corners @ up, corners @ back
    half_w = max(0.5 * (on_right.max() - on_right.min()), 1e-6)
    half_h = max(0.5 * (on_up.max() - on_up.min()), 1e-6)
    half = max(half_h, half_w / (width / height)) * (1.0 + margin)
    depth_half = 0.5 * (on_back.max() - on_back.min())
    centre = (
        right * 0.5 * (on_right.max() + on_right.min())
        + up * 0.5 * (on_up.max() + on_up.min())
        + back * 0.5 * (on_back.max() + on_back.min())
    )
    if projection == "orthographic":
        distance = 2.0 * depth_half + 2.0 * half + 1.0
    else:
        # The nearest face of the box is the widest in the image; fit it.
        distance = half / math.tan(math.radians(fov_deg) / 2.0) + depth_half
    return Camera(
        eye=_tuple(centre + back * distance),
        target=_tuple(centre),
        up=_tuple(up),
        width=width,
        height=height,
        projection=projection,
        half_height=float(half),
        fov_deg=float(fov_deg),
    )


def _tuple(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))
