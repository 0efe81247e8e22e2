"""Meshes to draw: points, polygons (triangulated on construction), normals and colours."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lw_usd.errors import UsageError

__all__ = ["MeshDraw", "triangulate", "compute_vertex_normals", "catmull_clark_limit"]


def triangulate(counts: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Fan-triangulate polygons given USD-style face vertex counts and indices.

    Parameters
    ----------
    counts : (f,) int
        Vertices of each polygon, each >= 3.
    indices : (sum(counts),) int
        Point index of each face vertex.

    Returns
    -------
    (t, 3) int64
        Triangles ``(v0, vk, vk+1)`` for ``k = 1 .. count-2`` of each polygon, in face order;
        a quad ``(a, b, c, d)`` gives ``(a, b, c), (a, c, d)``.
    """
    counts = np.asarray(counts, dtype=np.int64).reshape(-1)
    indices = np.asarray(indices, dtype=np.int64).reshape(-1)
    if counts.size and counts.min() < 3:
        bad = int(np.flatnonzero(counts < 3)[0])
        raise UsageError(f"face {bad} has {counts[bad]} vertices; polygons need at least 3")
    if int(counts.sum()) != indices.size:
        raise UsageError(
            f"face vertex counts add up to {int(counts.sum())} but {indices.size} indices given"
        )
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    per_face = counts - 2
    face_of_tri = np.repeat(np.arange(counts.size), per_face)
    first_tri = np.concatenate([[0], np.cumsum(per_face)[:-1]]).astype(np.int64)
    k = np.arange(face_of_tri.size) - first_tri[face_of_tri] + 1
    base = starts[face_of_tri]
    corners = np.stack([base, base + k, base + k + 1], axis=1)
    return indices[corners]


def catmull_clark_limit(counts: np.ndarray, indices: np.ndarray, n_points: int):
    """The matrix taking a closed all-quad Catmull-Clark cage's points to the limit surface's
    points at its vertices (scipy CSR, ``(n_points, n_points)``), or None for any other mesh
    (a triangle or n-gon, a boundary or non-manifold edge, an unused point).

    A vertex of valence ``n`` goes to ``(n^2 v + 4 sum(e) + sum(f)) / (n (n + 5))``, ``e`` its
    edge neighbours and ``f`` the opposite corners of its quads; on a regular grid (``n = 4``)
    that is the bicubic B-spline's ``(1, 4, 1) x (1, 4, 1) / 36``, i.e. the exact spline
    surface at the knots of a ``lw bake --form cage`` shot.
    """
    import scipy.sparse as sp

    counts = np.asarray(counts, dtype=np.int64).reshape(-1)
    quads = np.asarray(indices, dtype=np.int64).reshape(-1)
    if counts.size == 0 or (counts != 4).any() or quads.size != 4 * counts.size:
        return None
    quads = quads.reshape(-1, 4)
    edges = np.sort(np.stack([quads, np.roll(quads, -1, axis=1)], -1).reshape(-1, 2), axis=1)
    _, uses = np.unique(edges, axis=0, return_counts=True)
    if (uses != 2).any():
        return None                                        # an open or non-manifold cage
    valence = np.bincount(quads.ravel(), minlength=n_points).astype(np.float64)
    if (valence == 0).any():
        return None
    rows, cols, vals = [], [], []
    for i in range(4):       # corner i of every quad: its two edge neighbours, the opposite
        v = quads[:, i]
        for j, w in (((i + 1) % 4, 2.0), ((i + 3) % 4, 2.0), ((i + 2) % 4, 1.0)):
            rows.append(v)
            cols.append(quads[:, j])
            vals.append(np.full(len(v), w))
    rows.append(np.arange(n_points))
    cols.append(np.arange(n_points))
    vals.append(valence ** 2)
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    vals = vals / (valence * (valence + 5.0))[rows]
    return sp.csr_matrix((vals, (rows, cols)), shape=(n_points, n_points))


def compute_vertex_normals(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals, oriented by the triangles' counter-clockwise winding.

    Parameters
    ----------
    points : (n, 3) float, cm
    triangles : (t, 3) int

    Returns
    -------
    (n, 3) float64
        Unit normals; points that no triangle uses get ``(0, 0, 0)``.
    """
    pts = np.asarray(points, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64)
    p0, p1, p2 = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
    face = np.cross(p1 - p0, p2 - p0)
    n = len(pts)
    flat = tri.reshape(-1)
    normals = np.empty((n, 3))
    for axis in range(3):
        normals[:, axis] = np.bincount(flat, weights=np.repeat(face[:, axis], 3), minlength=n)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    np.divide(normals, length, out=normals, where=length > 0)
    normals[length[:, 0] == 0] = 0.0
    return normals


@dataclass(frozen=True, eq=False)
class MeshDraw:
    """One mesh to draw; several share one z-buffer in :func:`~lw_usd.render.render`.

    Parameters
    ----------
    points : (n, 3) float, cm
    faces : (f, 3) or (f, 4) int, or (sum(counts),) int with ``counts``
        Triangles or quads, or USD ``faceVertexIndices`` when ``counts`` is given.
    counts : (f,) int, optional
        USD ``faceVertexCounts``; polygons are fan-triangulated.
    normals : (n, 3) float, optional
        Vertex normals (any length; they are normalized). ``None`` computes area-weighted
        normals from the winding (counter-clockwise seen from outside, USD ``rightHanded``).
    colors : (3,) or (n, 3) float in [0, 1]
        One display colour for the mesh or one per vertex.
    name : str
        For messages only.

    Attributes
    ----------
    triangles : (t, 3) int64
        The triangulated faces (computed).
    """

    points: np.ndarray
    faces: np.ndarray
    counts: np.ndarray | None = None
    normals: np.ndarray | None = None
    colors: np.ndarray | tuple[float, float, float] = (0.8, 0.8, 0.8)
    name: str = "mesh"
    triangles: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        points = np.asarray(self.points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise UsageError(f"mesh {self.name!r}: points must be (n, 3); got {points.shape}")
        if not np.isfinite(points).all():
            bad = int(np.flatnonzero(~np.isfinite(points).all(axis=1))[0])
            raise UsageError(f"mesh {self.name!r}: point {bad} is not finite")
        faces = np.asarray(self.faces)
        if faces.size and not np.issubdtype(faces.dtype, np.integer):
            raise UsageError(f"mesh {self.name!r}: faces must be integers; got {faces.dtype}")
        faces = faces.astype(np.int64)
        if self.counts is not None:
            counts = np.asarray(self.counts, dtype=np.int64).reshape(-1)
            try:
                triangles = triangulate(counts, faces.reshape(-1))
            except UsageError as error:
                raise UsageError(f"mesh {self.name!r}: {error}") from None
        elif faces.ndim == 2 and faces.shape[1] in (3, 4):
            counts = np.full(len(faces), faces.shape[1], dtype=np.int64)
            triangles = triangulate(counts, faces.reshape(-1))
        elif faces.size == 0:
            counts = np.zeros(0, dtype=np.int64)
            triangles = np.zeros((0, 3), dtype=np.int64)
        else:
            raise UsageError(
                f"mesh {self.name!r}: faces must be (f, 3), (f, 4) or flat indices with "
                f"counts; got shape {faces.shape}"
            )
        if triangles.size and triangles.min() < 0:
            raise UsageError(f"mesh {self.name!r}: negative face index {int(triangles.min())}")
        if triangles.size and triangles.max() >= len(points):
            raise UsageError(
                f"mesh {self.name!r}: face index {int(triangles.max())} out of range for "
                f"{len(points)} points"
            )
        if self.normals is None:
            normals = compute_vertex_normals(points, triangles)
        else:
            normals = np.asarray(self.normals, dtype=np.float64)
            if normals.shape != points.shape:
                raise UsageError(
                    f"mesh {self.name!r}: normals must be {points.shape} (one per point); "
                    f"got {normals.shape}"
                )
            length = np.linalg.norm(normals, axis=1, keepdims=True)
            normals = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)
        colors = np.asarray(self.colors, dtype=np.float64)
        if colors.shape not in ((3,), points.shape):
            raise UsageError(
                f"mesh {self.name!r}: colors must be (3,) or {points.shape}; got {colors.shape}"
            )
        if not np.isfinite(colors).all():
            raise UsageError(f"mesh {self.name!r}: colors are not finite")
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "faces", faces)
        object.__setattr__(self, "counts", counts)
        object.__setattr__(self, "normals", normals)
        object.__setattr__(self, "colors", np.clip(colors, 0.0, 1.0))
        object.__setattr__(self, "triangles", triangles)
