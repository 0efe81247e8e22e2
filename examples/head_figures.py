"""Render the default head's figures of ``docs/head.md``: views, levels and close-ups.

    python examples/head_figures.py [-o docs/img]

Writes ``head_param.png`` (isoparametric lines: blue ``u`` integer, orange ``v`` a multiple of
0.25, green ``u = 0``, red the lip contact line ``v = 0``; front, profile, back and from
below), ``head_views.png`` (front, three-quarter and profile with eyes and teeth),
``head_levels.png`` (the surface of levels 0..k, k = 0..4: each adds its offsets) and
``head_closeups.png`` (an eye, the closed lips, the jaw open 30 degrees, the mouth interior
and the head pitched 20 degrees).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from lw_usd.face.bones import pose_parts
from lw_usd.face.build import build_head
from lw_usd.face.colors import SKIN_COLOR, skin_colors
from lw_usd.hbspline import make_operators, make_tessellation, push_down
from lw_usd.muscles import make_muscle_rig
from lw_usd.render import MeshDraw, bounds_of, camera, contact_sheet, make_camera, render
from lw_usd.render.image_io import write_image

SKIN = SKIN_COLOR
SAMPLES = 24                 # tessellation samples per patch (finer than a bake's 16)


def _colors(tess) -> np.ndarray:
    """The assets' skin colours: lips and mouth tinted (lw_usd.face.colors)."""
    return skin_colors(tess.st, (18, 4))


def _draws(head, net, tess, jaw=0.0, neck=None, parts=True) -> list[MeshDraw]:
    """The skin of the finest net ``net`` and, posed alike, the head's rigid parts."""
    pts, nrm = tess.points_and_normals(net)
    draws = [MeshDraw(pts, tess.face_vertex_indices, counts=tess.face_vertex_counts,
                      normals=nrm, colors=_colors(tess), name="skin")]
    if parts:
        xf = pose_parts(head, jaw, neck)
        for part in head.parts:
            t = xf[part.name]
            draws.append(MeshDraw(part.points @ t[:3, :3].T + t[:3, 3], part.face_vertex_indices,
                                  counts=part.face_vertex_counts, colors=part.colors,
                                  name=part.name))
    return draws


def _param_colors(tess) -> np.ndarray:
    """Skin with the isoparametric lines of :func:`param` painted on (per vertex)."""
    u, v = tess.st[:, 0] * 18.0, tess.st[:, 1] * 4.0
    col = np.tile(np.asarray(SKIN, np.float32), (len(u), 1))
    du = np.abs(u - np.round(u))
    dv = np.abs(v * 4.0 - np.round(v * 4.0)) / 4.0
    col[dv < 0.012] = (0.93, 0.62, 0.15)                        # v = k / 4
    col[du < 0.03] = (0.2, 0.25, 0.8)                           # u integer
    col[np.minimum(u, 18.0 - u) < 0.03] = (0.15, 0.65, 0.25)   # u = 0
    col[np.minimum(v, 4.0 - v) < 0.012] = (0.85, 0.15, 0.15)   # v = 0, the lips' contact
    return col


def param(head, size: int) -> np.ndarray:
    """The parameterization on the neutral skin (finer samples, so the lines are thin)."""
    hs = head.surface
    tess = make_tessellation(hs, 48)
    pts, nrm = tess.points_and_normals(push_down(make_operators(hs))[-1])
    draws = [MeshDraw(pts, tess.face_vertex_indices, counts=tess.face_vertex_counts,
                      normals=nrm, colors=_param_colors(tess), name="skin")]
    camera.VIEWS.setdefault("below", ((0.35, -0.8, 0.5), (0.0, 1.0, 0.0)))
    box = bounds_of([pts])
    chin = bounds_of([pts[pts[:, 1] < 1.0]])         # from below: the jaw and the neck
    names = ("front", "profile", "back", "below")
    tiles = [render(draws, make_camera(v, chin if v == "below" else box,
                                       (size, int(size * 1.15)))) for v in names]
    return contact_sheet(tiles, 4, labels=["FRONT", "PROFILE", "BACK", "FROM BELOW"],
                         label_scale=1)


def views(head, tess, size: int) -> np.ndarray:
    net = push_down(make_operators(head.surface))[-1]
    draws = _draws(head, net, tess)
    box = bounds_of([d.points for d in draws])
    names = ("front", "three-quarter", "profile")
    tiles = [render(draws, make_camera(v, box, (size, int(size * 0.85)))) for v in names]
    return contact_sheet(tiles, 3, labels=[v.upper() for v in names])


def levels(head, tess, size: int) -> np.ndarray:
    """Level k's tile: the surface with the offsets of levels 0..k only (no parts: the eyes
    belong to the finished skin)."""
    hs = head.surface
    dense = hs.dense_offsets()
    tiles, box = [], None
    for k in range(hs.levels):
        upto = hs.with_dense_offsets([d if j <= k else np.zeros_like(d)
                                      for j, d in enumerate(dense)])
        draws = _draws(head, push_down(make_operators(upto))[-1], tess, parts=False)
        box = bounds_of([draws[0].points]) if box is None else box
        tiles.append(render(draws, make_camera("three-quarter", box, (size, int(size * 1.15)))))
    return contact_sheet(tiles, hs.levels, labels=[f"LEVEL {k}" for k in range(hs.levels)],
                         label_scale=1)


def closeups(head, tess, size: int) -> np.ndarray:
    rig = make_muscle_rig(head.surface, head.muscles, head.bones)
    rest = np.zeros(len(rig.muscle_names))
    eye = np.asarray(head.bones.eye_centers[0], dtype=np.float64)
    shots = [
        ("EYE", 0.0, None, "front", np.array([eye - (1.9, 1.5, 0.0), eye + (1.9, 1.5, 2.6)])),
        ("CLOSED LIPS", 0.0, None, "front", np.array([[-3.2, -1.6, 7.5], [3.2, 1.4, 10.5]])),
        ("JAW 30 DEG", 30.0, None, "three-quarter", None),
        ("MOUTH INTERIOR", 30.0, None, "front", np.array([[-3.4, -4.2, 6.0], [3.4, 1.2, 10.5]])),
        ("PITCH 20 DEG", 0.0, (20.0, 0.0, 0.0), "profile", None),
    ]
    tiles = []
    for _, jaw, neck, view, box in shots:
        net = rig.evaluate(rest, jaw, None if neck is None else np.asarray(neck, float))
        draws = _draws(head, net, tess, jaw, None if neck is None else np.asarray(neck, float))
        frame = bounds_of([d.points for d in draws]) if box is None else box
        tiles.append(render(draws, make_camera(view, frame, (size, size))))
    return contact_sheet(tiles, len(shots), labels=[s[0] for s in shots], label_scale=1)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default="docs/img", help="folder of the three images")
    ap.add_argument("--size", type=int, default=400, help="width of a view's tile, pixels")
    args = ap.parse_args(argv)
    out = Path(args.output)
    head = build_head()
    tess = make_tessellation(head.surface, SAMPLES)
    for name, image in (("head_param.png", param(head, args.size * 3 // 4)),
                        ("head_views.png", views(head, tess, args.size)),
                        ("head_levels.png", levels(head, tess, args.size * 13 // 20)),
                        ("head_closeups.png", closeups(head, tess, args.size * 4 // 5))):
        write_image(out / name, np.asarray(image))
        print(f"wrote {out / name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
