"""Render the default head at several ages (front + profile) to ``docs/img/aging.png``.

    python examples/aging_figure.py [--ages 8 35 80] [-o docs/img/aging.png]
"""

from __future__ import annotations

import argparse

import numpy as np

from lw_usd.face.aging import age_head
from lw_usd.face.build import build_head
from lw_usd.face.colors import skin_colors
from lw_usd.hbspline import make_operators, make_tessellation, push_down
from lw_usd.render import MeshDraw, bounds_of, contact_sheet, make_camera, render
from lw_usd.render.image_io import write_image


def head_draws(head) -> list[MeshDraw]:
    """The skin and the rigid parts of a head in its neutral pose."""
    hs = head.surface
    tess = make_tessellation(hs, 24)
    net = push_down(make_operators(hs))[-1]
    pts, nrm = tess.points_and_normals(net)
    draws = [MeshDraw(pts, tess.face_vertex_indices, counts=tess.face_vertex_counts,
                      normals=nrm, colors=skin_colors(tess.st, hs.patch_dims), name="skin")]
    for part in head.parts:
        draws.append(MeshDraw(part.points, part.face_vertex_indices,
                              counts=part.face_vertex_counts, colors=part.colors,
                              name=part.name))
    return draws


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ages", type=float, nargs="+", default=[8.0, 35.0, 80.0])
    ap.add_argument("--size", type=int, default=340)
    ap.add_argument("-o", "--output", default="docs/img/aging.png")
    args = ap.parse_args(argv)
    base = build_head()
    heads = [age_head(base, a) for a in args.ages]
    draws = [head_draws(h) for h in heads]
    box = bounds_of([d.points for ds in draws for d in ds])
    tiles, labels = [], []
    for view in ("front", "profile"):
        cam = make_camera(view, box, (args.size, args.size))
        for age, ds in zip(args.ages, draws):
            tiles.append(render(ds, cam))
            labels.append(f"{age:g} years {view}")
    sheet = contact_sheet(tiles, len(heads), labels=labels)
    write_image(args.output, np.asarray(sheet))
    for age, h in zip(args.ages, heads):
        print(f"{age:g} years: {h.surface.offset_total} offsets")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
