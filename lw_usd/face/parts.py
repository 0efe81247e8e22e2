"""The separate rigid parts of the head: eyeballs and the upper and lower teeth.

Eyeballs are UV spheres looking down +Z with the sclera, iris and pupil as vertex colours.
The teeth are two arches of rounded blocks (superellipsoids) that follow the dental arch of
the mouth cavity: the upper arch is bound to the skull, the lower one to the jaw.
"""

from __future__ import annotations

import numpy as np

from lw_usd.face.model import MeshPart

__all__ = [
    "SCLERA",
    "IRIS",
    "PUPIL",
    "TOOTH",
    "make_eyeball",
    "make_teeth",
    "uv_sphere",
]

SCLERA = (0.93, 0.92, 0.88)
IRIS = (0.30, 0.45, 0.62)
PUPIL = (0.03, 0.03, 0.04)
TOOTH = (0.94, 0.92, 0.84)

#: angular radii (degrees from the optical axis) of the iris and the pupil
_IRIS_DEG = 33.0
_PUPIL_DEG = 14.0


def uv_sphere(n_lon: int = 24, n_lat: int = 12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A unit UV sphere whose poles lie on +Z (front) and -Z (back).

    Returns
    -------
    points : (n, 3) float64          unit vectors
    counts : (f,) int32              3 (pole fans) or 4
    indices : (sum(counts),) int32   right-handed, normals point outward
    """
    lat = np.linspace(0.0, np.pi, n_lat + 1)[1:-1]
    lon = np.linspace(0.0, 2.0 * np.pi, n_lon, endpoint=False)
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    ring = np.stack([np.sin(la) * np.cos(lo), np.sin(la) * np.sin(lo), np.cos(la)], -1)
    pts = np.concatenate([[[0.0, 0.0, 1.0]], ring.reshape(-1, 3), [[0.0, 0.0, -1.0]]])
    front, back = 0, len(pts) - 1

    def idx(r, c):
        return 1 + r * n_lon + (c % n_lon)

    c = np.arange(n_lon)
    tris_f = np.stack([np.full(n_lon, front), idx(0, c + 1), idx(0, c)], 1)
    tris_b = np.stack([np.full(n_lon, back), idx(n_lat - 2, c), idx(n_lat - 2, c + 1)], 1)
    r, cc = np.meshgrid(np.arange(n_lat - 2), c, indexing="ij")
    quads = np.stack([idx(r, cc), idx(r, cc + 1), idx(r + 1, cc + 1), idx(r + 1, cc)], -1)
    quads = quads.reshape(-1, 4)
    counts = np.concatenate([np.full(n_lon, 3), np.full(len(quads), 4), np.full(n_lon, 3)])
    indices = np.concatenate([tris_f.ravel(), quads.ravel(), tris_b.ravel()])
    return pts, counts.astype(np.int32), indices.astype(np.int32)


def make_eyeball(name: str, center: np.ndarray, radius: float, binding: str, *,
                 n_lon: int = 32, n_lat: int = 20) -> MeshPart:
    """An eyeball looking down +Z.

    Parameters
    ----------
    name : str                      prim name, e.g. ``EyeL``
    center : (3,) float64, cm
    radius : float, cm
    binding : ``"eye_L"`` or ``"eye_R"``
    """
    unit, counts, indices = uv_sphere(n_lon, n_lat)
    polar = np.degrees(np.arccos(np.clip(unit[:, 2], -1.0, 1.0)))
    colors = np.tile(np.asarray(SCLERA, np.float32), (len(unit), 1))
    colors[polar < _IRIS_DEG] = IRIS
    colors[polar < _PUPIL_DEG] = PUPIL
    pts = np.asarray(center, dtype=np.float64) + radius * unit
    return MeshPart(name, pts, counts, indices, colors.astype(np.float32), binding)


def _tooth_block(center: np.ndarray, frame: np.ndarray, size: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A rounded block: a superellipsoid with half sizes ``size`` in ``frame`` (3, 3) columns."""
    unit, counts, indices = uv_sphere(10, 6)
    e = 0.45  # squareness: < 1 gives a rounded box
    blob = np.sign(unit) * np.abs(unit) ** e
    pts = center + (blob * size) @ frame.T
    return pts, counts, indices


def make_teeth(name: str, binding: str, *, arch_front: np.ndarray, half_width: float,
               depth: float, y_range: tuple[float, float], n_per_side: int = 7,
               scale: float = 1.0) -> MeshPart:
    """One arch of teeth: blocks along the parabola ``z = z0 - depth (x / half_width)^2``.

    Parameters
    ----------
    name : str                        ``TeethUpper`` or ``TeethLower``
    binding : ``"skull"`` or ``"jaw"``
    arch_front : (3,) float64, cm     front middle of the arch (between the central incisors),
                                      its y is ignored (``y_range`` gives the crowns)
    half_width : float, cm            half the arch width at its back end
    depth : float, cm                 how far the back molars sit behind the front
    y_range : (float, float), cm      bottom and top of the crowns
    n_per_side : int                  teeth on each side of the midline
    scale : float                     uniform shrink of the arch about its centre (fitting)
    """
    x0, _, z0 = np.asarray(arch_front, dtype=np.float64)
    # arc-length spaced positions along the parabola, incisors small, molars large
    t = np.linspace(0.0, 1.0, 400)
    xs = t * half_width
    zs = -depth * t**2
    seg = np.hypot(np.diff(xs), np.diff(zs))
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    widths = np.linspace(0.45, 0.95, n_per_side)
    ends = np.cumsum(widths)
    ends *= arc[-1] / ends[-1]
    mids = ends - 0.5 * widths * arc[-1] / np.sum(widths)
    pts_all, counts_all, idx_all = [], [], []
    base = 0
    y0, y1 = y_range
    yc = 0.5 * (y0 + y1)
    for side in (1.0, -1.0):
        for m, w in zip(mids, widths * arc[-1] / np.sum(widths)):
            k = int(np.searchsorted(arc, m).clip(1, len(arc) - 1))
            px, pz = xs[k], zs[k]
            tang = np.array([side * (xs[k] - xs[k - 1]), 0.0, zs[k] - zs[k - 1]])
            tang /= np.linalg.norm(tang)
            up = np.array([0.0, 1.0, 0.0])
            out = np.cross(up, tang) * side
            frame = np.stack([tang, up, out], axis=1)
            thick = 0.22 + 0.25 * (w - 0.45) / 0.5
            centre = np.array([x0 + side * px, yc, z0 + pz])
            size = np.array([0.46 * w, 0.5 * (y1 - y0), thick])
            p, c, i = _tooth_block(centre, frame, size)
            pts_all.append(p)
            counts_all.append(c)
            idx_all.append(i + base)
            base += len(p)
    pts = np.concatenate(pts_all)
    centre = np.array([x0, yc, z0 - 0.5 * depth])
    pts = centre + scale * (pts - centre)
    colors = np.tile(np.asarray(TOOTH, np.float32), (len(pts), 1))
    return MeshPart(name, pts, np.concatenate(counts_all).astype(np.int32),
                    np.concatenate(idx_all).astype(np.int32), colors, binding)
