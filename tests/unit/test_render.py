"""Tests of the preview renderer: cameras, rasterizer, shading, contact sheets, image files."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from lw_usd.errors import FileNotFound, LangwidereError, OutputError, UsageError
from lw_usd.render import (
    VIEWS,
    Camera,
    Lighting,
    MeshDraw,
    bounds_of,
    compute_vertex_normals,
    contact_sheet,
    draw_text,
    image_io,
    make_camera,
    project_points,
    read_image,
    render,
    render_layers,
    render_views,
    sheet_columns,
    text_size,
    triangulate,
    write_image,
)

FLAT = Lighting(
    key_direction=(0.0, 0.0, 1.0),
    key_intensity=0.0,
    fill_intensity=0.0,
    ambient=1.0,
    specular=0.0,
    back_face_dim=1.0,
)


def make_uv_sphere(radius: float = 1.0, nu: int = 48, nv: int = 24) -> MeshDraw:
    """Closed UV sphere of quads and pole triangles, outward normals."""
    theta = np.linspace(0.0, np.pi, nv + 1)[1:-1]
    phi = np.linspace(0.0, 2.0 * np.pi, nu, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    ring = np.stack([np.sin(t) * np.sin(p), np.cos(t), np.sin(t) * np.cos(p)], -1).reshape(-1, 3)
    unit = np.vstack([[0.0, 1.0, 0.0], ring, [0.0, -1.0, 0.0]])
    i = np.arange(nv - 2)[:, None]
    j = np.arange(nu)[None, :]
    a, d = 1 + i * nu + j, 1 + i * nu + (j + 1) % nu
    b, c = a + nu, d + nu
    quads = np.stack([a, b, c, d], -1).reshape(-1, 4)
    top = np.stack([np.zeros(nu, int), 1 + np.arange(nu), 1 + (np.arange(nu) + 1) % nu], 1)
    last = len(unit) - 1
    base = 1 + (nv - 2) * nu
    bottom = np.stack([np.full(nu, last), base + (np.arange(nu) + 1) % nu, base + np.arange(nu)], 1)
    counts = np.r_[np.full(len(quads), 4), np.full(2 * nu, 3)]
    indices = np.r_[quads.reshape(-1), top.reshape(-1), bottom.reshape(-1)]
    return MeshDraw(unit * radius, indices, counts=counts, normals=unit, name="sphere")


def make_quad(
    centre: tuple[float, float, float],
    half: float,
    color: tuple[float, float, float],
    facing: float = 1.0,
) -> MeshDraw:
    """Square in a z = const plane; facing=+1 winds it towards +Z, -1 towards -Z."""
    cx, cy, cz = centre
    pts = np.array(
        [
            [cx - half, cy - half, cz],
            [cx + half, cy - half, cz],
            [cx + half, cy + half, cz],
            [cx - half, cy + half, cz],
        ]
    )
    faces = np.array([[0, 1, 2, 3]]) if facing > 0 else np.array([[0, 3, 2, 1]])
    return MeshDraw(pts, faces, colors=color)


def ortho_camera(width: int = 64, height: int = 64, half: float = 2.0, view: str = "front"):
    back, up = VIEWS[view]
    eye = tuple(100.0 * np.asarray(back))
    return Camera(
        eye=eye,
        target=(0.0, 0.0, 0.0),
        up=up,
        width=width,
        height=height,
        projection="orthographic",
        half_height=half,
    )


# --- meshes --------------------------------------------------------------------------------


def test_triangulate_fans_quads_and_polygons():
    tris = triangulate([4, 3, 5], [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11])
    assert tris.tolist() == [
        [0, 1, 2],
        [0, 2, 3],
        [4, 5, 6],
        [7, 8, 9],
        [7, 9, 10],
        [7, 10, 11],
    ]


def test_computed_normals_point_out_of_a_sphere():
    sphere = make_uv_sphere()
    normals = compute_vertex_normals(sphere.points, sphere.triangles)
    radial = sphere.points / np.linalg.norm(sphere.points, axis=1, keepdims=True)
    assert np.einsum("ij,ij->i", normals, radial).min() > 0.99


@pytest.mark.parametrize(
    ("kwargs", "match", "reason"),
    [
        ({"points": np.zeros((3, 2)), "faces": [[0, 1, 2]]}, "points must be", "2-D points"),
        ({"points": np.zeros((3, 3)), "faces": [[0, 1, 3]]}, "out of range", "index too big"),
        ({"points": np.zeros((3, 3)), "faces": [[0, -1, 2]]}, "negative", "negative index"),
        ({"points": np.zeros((3, 3)), "faces": [0, 1, 2], "counts": [4]}, "add up", "counts"),
        ({"points": np.zeros((3, 3)), "faces": [0, 1], "counts": [2]}, "at least 3", "digon"),
        ({"points": np.zeros((3, 3)), "faces": [[0, 1, 2, 0, 1]]}, "faces must be", "5 columns"),
        ({"points": np.zeros((3, 3)), "faces": [[0.0, 1.0, 2.0]]}, "integers", "float faces"),
        ({"points": [[0, 0, np.nan]] * 3, "faces": [[0, 1, 2]]}, "not finite", "nan point"),
        (
            {"points": np.zeros((3, 3)), "faces": [[0, 1, 2]], "normals": np.ones((2, 3))},
            "normals must be",
            "normal count",
        ),
        (
            {"points": np.zeros((3, 3)), "faces": [[0, 1, 2]], "colors": (1, 0)},
            "colors must be",
            "colour shape",
        ),
    ],
)
def test_mesh_draw_rejects_bad_input(kwargs, match, reason):
    with pytest.raises(UsageError, match=match):
        MeshDraw(**kwargs)


# --- cameras -------------------------------------------------------------------------------


def test_front_view_puts_character_left_on_image_right():
    camera = make_camera("front", [[-1, -1, -1], [1, 1, 1]], (100, 100))
    xy, depth = project_points(camera, [[0.8, 0, 0], [0, 0.8, 0], [0, 0, 0]])
    assert xy[0, 0] > 50 + 10 and abs(xy[0, 1] - 50) < 1e-9  # +X right
    assert xy[1, 1] < 50 - 10  # +Y up (smaller row)
    assert np.allclose(xy[2], [50, 50]) and depth[2] > 0


@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_named_views_orient_as_documented(projection):
    box = [[-1, -1, -1], [1, 1, 1]]
    markers = np.array([[0.8, 0, 0], [0, 0, 0.8], [0, 0.8, 0], [-0.8, 0, 0]])  # +X, +Z, +Y, -X

    def place(view):
        return project_points(make_camera(view, box, (100, 100), projection=projection), markers)

    xy, _ = place("back")
    assert xy[0, 0] < 45  # +X on the left seen from behind
    xy, depth = place("profile")
    assert xy[1, 0] < 45 and depth[0] < depth[1]  # nose points left, +X side nearest
    xy, _ = place("top")
    assert xy[1, 1] > 55 and xy[0, 0] > 55 and abs(xy[2, 0] - 50) < 1e-6  # nose down, +X right
    xy, depth = place("three-quarter")
    assert xy[0, 0] > 55 and depth[0] < depth[3]  # the character's left turned towards us
    camera = make_camera("three-quarter", box, projection=projection)
    direction = np.subtract(camera.eye, camera.target)
    turn = math.degrees(math.atan2(direction[0], direction[2]))
    assert 35.0 <= turn <= 40.0 and abs(direction[1]) < 1e-9


@pytest.mark.parametrize("view", sorted(VIEWS))
@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_auto_framing_keeps_the_whole_box_in_the_image(view, projection):
    box = np.array([[-3.0, -8.0, -5.0], [7.0, 12.0, 4.0]])
    camera = make_camera(view, box, (160, 90), projection=projection)
    corners = np.array([[x, y, z] for x in box[:, 0] for y in box[:, 1] for z in box[:, 2]])
    xy, depth = project_points(camera, corners)
    assert (depth > 0).all()
    assert (xy[:, 0] >= 0).all() and (xy[:, 0] <= 160).all()
    assert (xy[:, 1] >= 0).all() and (xy[:, 1] <= 90).all()
    # Tight along at least one image axis (margin only).
    span = np.ptp(xy, axis=0) / np.array([160, 90])
    assert span.max() > 0.8


def test_fixed_framing_box_gives_every_frame_the_same_camera():
    rng = np.random.default_rng(7)
    frames = rng.normal(size=(5, 40, 3))
    box = bounds_of(frames)
    assert np.allclose(box, [frames.reshape(-1, 3).min(0), frames.reshape(-1, 3).max(0)])
    cams = {make_camera("front", box, (64, 64)) for _ in frames}
    assert len(cams) == 1
    mesh = MeshDraw(frames[0], [[0, 1, 2]])
    assert np.allclose(bounds_of([mesh], frames[1]), bounds_of(frames[:2]))


@pytest.mark.parametrize(
    ("args", "kwargs", "match"),
    [
        (("side", [[0, 0, 0], [1, 1, 1]]), {}, "front, three-quarter, profile, back, top"),
        (("front", [[0, 0, 0], [1, 1, 1]]), {"projection": "fisheye"}, "orthographic"),
        (("front", [[1, 1, 1], [0, 0, 0]]), {}, "min <= max"),
        (("front", [[0, 0, 0], [1, 1, 1]], (0, 10)), {}, "positive"),
    ],
)
def test_make_camera_rejects_bad_arguments(args, kwargs, match):
    with pytest.raises(UsageError, match=match):
        make_camera(*args, **kwargs)


# --- rasterizer ----------------------------------------------------------------------------


@pytest.mark.parametrize("supersample", [1, 2, 3])
def test_sphere_silhouette_is_a_disk_of_the_right_area(supersample):
    radius, half, size = 1.5, 2.0, 96
    layers = render_layers(
        make_uv_sphere(radius, 96, 48), ortho_camera(size, size, half), supersample=supersample
    )
    pixel = 2.0 * half / size
    expected = math.pi * (radius / pixel) ** 2
    assert abs(layers.alpha.sum() - expected) / expected < 0.02
    rows, cols = np.nonzero(layers.alpha > 0.5)
    assert abs(rows.mean() - size / 2 + 0.5) < 0.5 and abs(cols.mean() - size / 2 + 0.5) < 0.5
    assert np.isfinite(layers.depth[layers.alpha > 0]).all()
    assert np.isinf(layers.depth[layers.alpha == 0]).all()


def test_supersampling_anti_aliases_edges():
    layers = render_layers(make_uv_sphere(1.5), ortho_camera(48, 48), supersample=2)
    partial = (layers.alpha > 0) & (layers.alpha < 1)
    assert partial.sum() > 20
    assert set(np.unique(layers.alpha * 4).round(6)) <= {0.0, 1.0, 2.0, 3.0, 4.0}


def test_shading_is_brighter_towards_the_light():
    key_right = Lighting(
        key_direction=(1.0, 0.0, 0.3),
        key_intensity=1.0,
        fill_intensity=0.0,
        ambient=0.05,
        specular=0.0,
    )
    image = render(
        make_uv_sphere(1.5), ortho_camera(64, 64), lighting=key_right, background=(0, 0, 0)
    )
    grey = image.mean(axis=2)
    assert grey[:, 40:].mean() > 2.0 * grey[:, :24].mean()
    row, col = np.unravel_index(np.argmax(grey), grey.shape)
    assert col > 40 and abs(row - 32) < 6
    # Default lights: the key is at the upper left.
    default = render(make_uv_sphere(1.5), ortho_camera(64, 64)).mean(axis=2)
    assert default[10:32, 10:32].mean() > default[32:54, 32:54].mean()


def test_z_buffer_keeps_the_nearest_surface_in_any_order():
    near = make_quad((0.5, 0.0, 1.0), 1.0, (1.0, 0.0, 0.0))
    far = make_quad((-0.5, 0.0, 0.0), 1.0, (0.0, 0.0, 1.0))
    camera = ortho_camera(64, 64)
    a = render([near, far], camera, lighting=FLAT, supersample=1, background=(0, 0, 0))
    b = render([far, near], camera, lighting=FLAT, supersample=1, background=(0, 0, 0))
    assert np.array_equal(a, b)
    assert np.allclose(a[32, 32], [1, 0, 0])  # overlap: the near red quad
    assert np.allclose(a[32, 12], [0, 0, 1])  # only the blue quad
    assert np.allclose(a[32, 52], [1, 0, 0])
    assert np.allclose(a[4, 32], [0, 0, 0])
    depth = render_layers([far, near], camera, supersample=1).depth
    assert depth[32, 32] == pytest.approx(99.0) and depth[32, 12] == pytest.approx(100.0)


def test_perspective_depth_and_interpolation_are_correct():
    plane = make_quad((0.0, 0.0, -5.0), 50.0, (0.5, 0.5, 0.5))
    camera = Camera(
        eye=(0.0, 0.0, 10.0),
        target=(0.0, 0.0, 0.0),
        up=(0.0, 1.0, 0.0),
        width=32,
        height=32,
        projection="perspective",
        fov_deg=40.0,
    )
    layers = render_layers(plane, camera, supersample=1)
    assert layers.depth[15:17, 15:17] == pytest.approx(15.0, abs=1e-4)  # centre ray
    assert layers.alpha.min() == 1.0
    # A tilted plane: depth along the viewing axis is an affine function of the world x.
    pts = np.array([[-40, -40, -40], [40, -40, 0], [40, 40, 0], [-40, 40, -40]], float)
    tilted = MeshDraw(pts, [[0, 1, 2, 3]])
    depth = render_layers(tilted, camera, supersample=1).depth.astype(np.float64)
    xs = (np.arange(32) + 0.5) / 16.0 - 1.0
    tan_h = math.tan(math.radians(20.0))
    # The ray through column c at depth d is x = xs * tan_h * d, z = 10 - d; it meets the
    # plane z = 0.5 * x - 20 where 10 - d = 0.5 * xs * tan_h * d - 20.
    expected = 30.0 / (1.0 + 0.5 * xs * tan_h)
    assert np.allclose(depth[16], expected, rtol=1e-4)


def test_back_faces_are_lit_two_sided_and_dimmed():
    camera = ortho_camera(32, 32)
    light = Lighting(back_face_dim=0.5, specular=0.0)
    front = render(
        make_quad((0, 0, 0), 1.0, (0.8, 0.8, 0.8)), camera, lighting=light, supersample=1
    )
    back = render(
        make_quad((0, 0, 0), 1.0, (0.8, 0.8, 0.8), facing=-1.0),
        camera,
        lighting=light,
        supersample=1,
    )
    assert front[16, 16].mean() > 0.3
    assert np.allclose(back[16, 16], 0.5 * front[16, 16], atol=1e-6)


def test_inside_of_an_open_shell_is_drawn():
    sphere = make_uv_sphere(1.5, 48, 24)
    quads = sphere.triangles
    keep = sphere.points[quads].mean(axis=1)[:, 2] < 0.5
    bowl = MeshDraw(sphere.points, quads[keep], normals=sphere.normals)
    image = render(bowl, ortho_camera(64, 64), background=(0, 0, 0))
    assert image[32, 32].mean() > 0.1  # the inner wall, seen through the opening


def naive_coverage(triangles_xy: np.ndarray, depths: np.ndarray, size: int):
    """Reference: loop over pixels and triangles, nearest inside triangle per pixel centre."""
    best = np.full((size, size), np.inf)
    owner = np.full((size, size), -1)
    for row in range(size):
        for col in range(size):
            p = np.array([col + 0.5, row + 0.5])
            for t, (tri, z) in enumerate(zip(triangles_xy, depths, strict=True)):
                v0, v1, v2 = tri
                m = np.array([v1 - v0, v2 - v0]).T
                l1, l2 = np.linalg.solve(m, p - v0)
                l0 = 1.0 - l1 - l2
                if min(l0, l1, l2) >= 0.0:
                    depth = l0 * z[0] + l1 * z[1] + l2 * z[2]
                    if depth < best[row, col]:
                        best[row, col], owner[row, col] = depth, t
    return owner, best


def test_rasterizer_matches_a_naive_reference():
    rng = np.random.default_rng(1234)
    size, n = 24, 12
    camera = ortho_camera(size, size, half=1.0)
    centres = rng.uniform(-0.8, 0.8, size=(n, 1, 3))
    pts = (centres + rng.normal(scale=0.35, size=(n, 3, 3))).reshape(-1, 3)
    mesh = MeshDraw(
        pts,
        np.arange(3 * n).reshape(n, 3),
        colors=np.repeat(rng.uniform(0.2, 1.0, size=(n, 3)), 3, axis=0),
    )
    layers = render_layers(mesh, camera, supersample=1, lighting=FLAT)
    xy, depth = project_points(camera, pts)
    owner, best = naive_coverage(xy.reshape(n, 3, 2), depth.reshape(n, 3), size)
    assert np.array_equal(layers.alpha > 0, owner >= 0)
    hit = owner >= 0
    assert np.allclose(layers.depth[hit], best[hit], atol=1e-4)
    colors = mesh.colors.reshape(n, 3, 3)[:, 0]
    assert np.allclose(layers.rgb[hit], colors[owner[hit]], atol=1e-6)


def test_render_is_deterministic():
    meshes = [make_uv_sphere(1.2), make_quad((1.0, 0.5, 0.5), 0.5, (0.2, 0.4, 0.9))]
    camera = make_camera("three-quarter", bounds_of(meshes), (80, 60))
    first = render(meshes, camera)
    second = render(meshes, camera)
    assert first.dtype == np.float32 and first.shape == (60, 80, 3)
    assert first.tobytes() == second.tobytes()
    assert 0.0 <= first.min() and first.max() <= 1.0


def test_marker_at_plus_x_renders_on_the_right_in_front_view():
    meshes = [make_uv_sphere(1.0), make_quad((2.5, 0.0, 0.0), 0.4, (0.0, 1.0, 0.0))]
    image = render(
        meshes,
        make_camera("front", bounds_of(meshes), (90, 60)),
        background=(0, 0, 0),
        lighting=FLAT,
    )
    green = (image[:, :, 1] > 0.9) & (image[:, :, 0] < 0.1)
    assert green.any() and np.nonzero(green)[1].min() > 60


def test_empty_and_off_screen_scenes_render_background():
    camera = ortho_camera(16, 16)
    assert np.allclose(render([], camera, background=(0.1, 0.2, 0.3)), [0.1, 0.2, 0.3])
    away = make_quad((50.0, 0.0, 0.0), 1.0, (1, 1, 1))
    assert render_layers(away, camera).alpha.max() == 0.0


def test_render_rejects_bad_arguments():
    with pytest.raises(UsageError, match="supersample"):
        render([], ortho_camera(), supersample=0)
    with pytest.raises(UsageError, match="MeshDraw"):
        render([np.zeros((3, 3))], ortho_camera())
    with pytest.raises(UsageError, match="background"):
        render([], ortho_camera(), background=(1, 2))


def test_vertex_colours_are_interpolated_across_triangles():
    pts = np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [-1.0, 1.0, 0.0]])
    colors = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    quad = MeshDraw(pts, [[0, 1, 2, 3]], colors=colors)
    red = render_layers(quad, ortho_camera(32, 32, half=1.0), lighting=FLAT).rgb[16, :, 0]
    assert np.allclose(red, (np.arange(32) + 0.5) / 32.0, atol=1e-5)


def test_bounds_of_rejects_empty_input():
    with pytest.raises(UsageError, match="no finite points"):
        bounds_of(np.zeros((0, 3)))
    with pytest.raises(UsageError, match=r"\(\.\.\., 3\)"):
        bounds_of(np.zeros((4, 2)))


def test_renderer_does_not_import_pxr():
    code = "import sys, lw_usd.render; sys.exit(int(any(m.startswith('pxr') for m in sys.modules)))"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


# --- contact sheets and text ---------------------------------------------------------------


def test_contact_sheet_tiles_in_a_grid_with_separators():
    tiles = [np.full((10, 20, 3), v, dtype=np.float32) for v in (0.2, 0.4, 0.6, 0.8, 1.0)]
    sheet = contact_sheet(tiles, 3, gap=2, gap_color=(0, 0, 0))
    assert sheet.shape == (22, 64, 3)
    assert np.allclose(sheet[0:10, 0:20], 0.2) and np.allclose(sheet[0:10, 22:42], 0.4)
    assert np.allclose(sheet[12:22, 22:42], 1.0)
    assert np.allclose(sheet[10:12], 0.0) and np.allclose(sheet[:, 20:22], 0.0)
    assert np.allclose(sheet[12:22, 44:64], 0.0)  # unused cell
    assert contact_sheet(tiles[:4], gap=2).shape == (22, 42, 3)  # 2 x 2 by default


def test_sheet_columns_leave_the_fewest_cells_empty():
    got = {n: sheet_columns(n) for n in range(1, 17)}
    assert got == {1: 1, 2: 2, 3: 3, 4: 2, 5: 5, 6: 3, 7: 4, 8: 4, 9: 3, 10: 5, 11: 4, 12: 4,
                   13: 5, 14: 5, 15: 5, 16: 4}
    for n, c in got.items():                  # never more empty cells than the square's
        square = -(-n // int(np.ceil(np.sqrt(n)))) * int(np.ceil(np.sqrt(n))) - n
        assert -(-n // c) * c - n <= square


def test_contact_sheet_labels_and_uint8_tiles():
    tiles = [np.zeros((30, 60, 3), dtype=np.uint8), np.full((30, 60, 3), 255, np.uint8)]
    sheet = contact_sheet(tiles, 2, labels=["A1", ""], label_scale=1, gap=0)
    assert sheet[:, :60].max() == 1.0  # white text on the black tile
    assert np.allclose(sheet[:, 60:], 1.0)
    with pytest.raises(UsageError, match="labels"):
        contact_sheet(tiles, labels=["one"])
    with pytest.raises(UsageError, match="at least one"):
        contact_sheet([])


def test_render_views_tiles_one_camera_per_view():
    meshes = [make_uv_sphere(1.0), make_quad((1.5, 0.0, 0.0), 0.3, (0.0, 1.0, 0.0))]
    sheet = render_views(meshes, ("front", "back"), size=(40, 30), gap=2, labels=False)
    assert sheet.shape == (30, 82, 3)
    box = bounds_of(meshes)
    front = render(meshes, make_camera("front", box, (40, 30)))
    back = render(meshes, make_camera("back", box, (40, 30)))
    assert np.array_equal(sheet[:, :40], front) and np.array_equal(sheet[:, 42:], back)
    labelled = render_views(meshes, ("front",), size=(40, 30))
    assert not np.array_equal(labelled, front)
    with pytest.raises(UsageError, match="unknown view"):
        render_views(meshes, ("side",))


def test_draw_text_draws_glyphs_inside_its_box():
    image = np.zeros((20, 40, 3), dtype=np.float32)
    out = draw_text(image, "Hi 7", x=3, y=4, scale=2)
    width, height = text_size("Hi 7", 2)
    assert (width, height) == (46, 14)
    rows, cols = np.nonzero(out[:, :, 0] > 0)
    assert rows.min() >= 4 and rows.max() < 4 + height and cols.min() >= 3
    assert image.max() == 0.0  # the input is not modified
    # "H" at scale 1: two full columns joined by a bar on row 3.
    h = draw_text(np.zeros((7, 5, 3)), "h", x=0, y=0)[:, :, 0] > 0
    assert h[:, 0].all() and h[:, 4].all() and h[3].all() and not h[0, 2]


# --- image files ---------------------------------------------------------------------------


def test_png_round_trip_and_deterministic_bytes(tmp_path):
    rng = np.random.default_rng(3)
    rgb = rng.uniform(size=(9, 13, 3)).astype(np.float32)
    first, second = tmp_path / "a.png", tmp_path / "b.png"
    write_image(first, rgb)
    write_image(second, rgb)
    assert first.read_bytes() == second.read_bytes()
    back = read_image(first)
    assert back.shape == (9, 13, 3) and back.dtype == np.float32
    assert np.abs(back - rgb).max() <= 0.5 / 255 + 1e-6
    as_bytes = (back * 255).round().astype(np.uint8)
    write_image(tmp_path / "c.png", as_bytes)
    assert np.array_equal(read_image(tmp_path / "c.png"), back)


@pytest.mark.parametrize(("exr_type", "tol"), [("half", 1e-3), ("float", 0.0)])
def test_exr_round_trip(tmp_path, exr_type, tol):
    rng = np.random.default_rng(4)
    rgb = rng.uniform(size=(8, 6, 3)).astype(np.float32)
    path = write_image(tmp_path / "frame.EXR", rgb, exr_type=exr_type)
    assert np.abs(read_image(path) - rgb).max() <= tol
    again = tmp_path / "again.exr"
    write_image(again, rgb, exr_type=exr_type)
    assert path.read_bytes() == again.read_bytes()


def test_write_is_atomic_and_leaves_no_temporary_file(tmp_path, monkeypatch):
    target = tmp_path / "out.png"
    write_image(target, np.zeros((4, 4, 3)))
    assert sorted(os.listdir(tmp_path)) == ["out.png"]
    before = target.read_bytes()

    def fail(name, *args):
        with open(name, "wb") as handle:
            handle.write(b"partial")
        raise OutputError("simulated failure")

    monkeypatch.setattr(image_io, "_write_oiio", fail)
    with pytest.raises(OutputError, match="simulated"):
        write_image(target, np.ones((4, 4, 3)))
    assert sorted(os.listdir(tmp_path)) == ["out.png"] and target.read_bytes() == before


@pytest.mark.parametrize(
    ("name", "rgb", "match", "reason"),
    [
        ("missing/x.png", np.zeros((2, 2, 3)), "does not exist", "no such folder"),
        ("x.jpg", np.zeros((2, 2, 3)), r"\.png, \.exr", "unknown extension"),
        ("x.png", np.zeros((2, 2)), "must be", "grey array"),
        ("x.png", np.full((2, 2, 3), np.nan), "non-finite", "nan pixels"),
        ("x.exr", np.zeros((2, 2, 3), dtype=np.int32), "float or uint8", "int pixels"),
    ],
)
def test_write_image_errors(tmp_path, name, rgb, match, reason):
    with pytest.raises(OutputError, match=match):
        write_image(tmp_path / name, rgb)
    assert not any(p.name.startswith(".") for p in tmp_path.rglob("*"))


def test_write_image_to_a_folder_or_unwritable_place_fails(tmp_path, monkeypatch):
    (tmp_path / "dir.png").mkdir()
    with pytest.raises(OutputError, match="is a folder"):
        write_image(tmp_path / "dir.png", np.zeros((2, 2, 3)))

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(image_io, "create_temporary", refuse)  # as in a read-only folder
    with pytest.raises(OutputError, match="cannot write to .*Permission denied"):
        write_image(tmp_path / "x.png", np.zeros((2, 2, 3)))


def test_read_image_errors(tmp_path):
    with pytest.raises(FileNotFound, match="does not exist"):
        read_image(tmp_path / "none.png")
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image")
    with pytest.raises(LangwidereError, match="cannot read"):
        read_image(junk)


def _torus_quads(nu: int, nv: int) -> np.ndarray:
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = i * nv + j
    b = (i + 1) % nu * nv + j
    c = (i + 1) % nu * nv + (j + 1) % nv
    d = i * nv + (j + 1) % nv
    return np.stack([a, b, c, d], -1).reshape(-1, 4)


def test_catmull_clark_limit_of_a_regular_cage_is_the_bicubic_spline_at_its_knots():
    from lw_usd.render import catmull_clark_limit

    nu, nv = 8, 6
    quads = _torus_quads(nu, nv)
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(nu * nv, 3))
    w = catmull_clark_limit(np.full(len(quads), 4), quads.ravel(), nu * nv)
    grid = pts.reshape(nu, nv, 3)
    s = np.array([1.0, 4.0, 1.0]) / 6.0
    want = sum(s[a] * s[b] * np.roll(grid, (1 - a, 1 - b), axis=(0, 1))
               for a in range(3) for b in range(3))
    np.testing.assert_allclose(w @ pts, want.reshape(-1, 3), atol=1e-12)


def test_catmull_clark_limit_is_none_for_meshes_it_does_not_cover():
    from lw_usd.render import catmull_clark_limit

    quads = _torus_quads(4, 4)
    assert catmull_clark_limit(np.full(len(quads), 4), quads[:-1].ravel(), 16) is None  # hole
    open_grid = np.array([[0, 1, 4, 3], [1, 2, 5, 4]])
    assert catmull_clark_limit(np.full(2, 4), open_grid.ravel(), 6) is None             # edge
    assert catmull_clark_limit(np.array([3]), np.array([0, 1, 2]), 3) is None          # tri
