"""``lw preview``: shaded preview frames of a shot (a head, or a rig) with eyes and teeth.

    lw preview SHOT -o OUT.png [--frames A:B[:STEP]|LIST] [--sheet] [--size WxH]
               [--view front|three-quarter|profile|back|top] [--json] [--quiet]

One frame writes one image; several frames write a contact sheet (``--sheet`` forces a sheet
even for one frame), or one image per frame when OUT contains ``#`` (``shot.####.png``).
PNG or EXR by extension (OpenImageIO). All frames share one camera framed on every frame.
A blend-shape rig (``lw blendshapes``) is posed by pxr's UsdSkel, as any application plays it.
"""

from __future__ import annotations

import re
import sys

from pipeline.common import Progress, check_output, make_parser, print_json

__all__ = ["main", "parse_frames", "iter_frames"]


def _parser():
    p = make_parser("lw preview", __doc__.strip().splitlines()[0])
    p.add_argument("shot", help="baked shot, head asset, any stage composing a head, or a "
                   "blend-shape rig (lw blendshapes)")
    p.add_argument("-o", "--output", required=True, help="image to write (.png or .exr)")
    p.add_argument("--frames", help="A:B[:STEP] or a comma list (default: 12 frames evenly "
                   "over the shot, or frame 0 of a head)")
    p.add_argument("--sheet", action="store_true", help="write a contact sheet")
    p.add_argument("--size", default="512x512", help="WxH of each frame (default 512x512)")
    p.add_argument("--view", default="front",
                   choices=("front", "three-quarter", "profile", "back", "top"))
    p.add_argument("--columns", type=int, help="contact sheet columns")
    p.add_argument("--json", action="store_true", help="JSON summary on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return p


def parse_frames(text: str | None, start: float, end: float, default_count: int = 12
                 ) -> list[float]:
    """Frames from ``A:B[:STEP]``, ``a,b,c`` or None (``default_count`` evenly spaced)."""
    from lw_usd.errors import UsageError

    if text is None:
        if end <= start:
            return [float(start)]
        n = min(default_count, int(end - start) + 1)
        step = (end - start) / max(n - 1, 1)
        return sorted({float(round(start + i * step)) for i in range(n)})
    try:
        if ":" in text:
            parts = [float(x) for x in text.split(":")]
            if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] <= 0):
                raise ValueError
            a, b = parts[:2]
            step = parts[2] if len(parts) == 3 else 1.0
            if b < a:
                raise ValueError
            out, t = [], a
            while t <= b + 1e-9:
                out.append(t)
                t += step
            return out
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"--frames: expected A:B, A:B:STEP or a comma list of numbers, "
                         f"got {text!r}") from None


def _size(text: str) -> tuple[int, int]:
    from lw_usd.errors import UsageError

    m = re.fullmatch(r"(\d+)[xX](\d+)", text.strip())
    if not m or not (16 <= int(m[1]) <= 8192 and 16 <= int(m[2]) <= 8192):
        raise UsageError(f"--size: expected WxH with 16..8192 pixels each, got {text!r}")
    return int(m[1]), int(m[2])


#: Most pixels of one contact sheet (all its frames are held at once): 256 megapixels.
MAX_SHEET_PIXELS = 256 * 2**20


def geometry_bounds(geometry):
    """The box around every point of every frame of a ShotGeometry, ``(2, 3)``."""
    from lw_usd.render import bounds_of

    return bounds_of([m["points"].reshape(-1, 3) for m in geometry.meshes])


def iter_frames(geometry, *, view: str, size: tuple[int, int], camera=None):
    """The rendered frames of a :class:`~lw_usd.usd.shot_io.ShotGeometry`, one at a time, with
    one camera framing every frame (or ``camera``)."""
    import numpy as np

    from lw_usd.render import MeshDraw, catmull_clark_limit, make_camera, render

    cam = camera if camera is not None else \
        make_camera(view, geometry_bounds(geometry), size=size)
    # a catmullClark cage (lw bake --form cage) is drawn at its limit points, the surface
    # usdview shows, not as its control net
    limits = [catmull_clark_limit(m["counts"], m["indices"], m["points"].shape[1])
              if m.get("subdivision") == "catmullClark" else None for m in geometry.meshes]
    for f in range(len(geometry.frames)):
        draws = []
        for m, limit in zip(geometry.meshes, limits):
            points = np.asarray(m["points"][f], np.float64)
            normals = m["normals"][f] if m["normals"] is not None else None
            if limit is not None:
                points, normals = limit @ points, None
            draws.append(MeshDraw(points, m["indices"], counts=m["counts"], normals=normals,
                                  colors=m["colors"], name=m["name"]))
        yield render(draws, cam)


BATCH = 48      # frames of geometry read at once (a long list would hold every frame's mesh)


def _images(stage, frames: list[float], view: str, size: tuple[int, int]):
    """The frames' images, rendered one at a time; the shot's geometry is read ``BATCH``
    frames at a time (twice when there are more: once for the camera framing them all)."""
    from lw_usd.render import bounds_of, make_camera
    from lw_usd.usd.rig_io import is_rig, read_rig_geometry
    from lw_usd.usd.shot_io import read_shot_geometry

    # a blend-shape rig (lw blendshapes) is posed by pxr's UsdSkel
    read = read_rig_geometry if is_rig(stage) else read_shot_geometry
    batches = [frames[i:i + BATCH] for i in range(0, len(frames), BATCH)]
    if len(batches) == 1:
        yield from iter_frames(read(stage, frames), view=view, size=size)
        return
    boxes = [geometry_bounds(read(stage, b)) for b in batches]
    cam = make_camera(view, bounds_of(boxes), size=size)     # the box around the boxes
    for b in batches:
        yield from iter_frames(read(stage, b), view=view, size=size, camera=cam)


def _counted(images, progress):
    """``images``, updating ``progress`` as each is rendered."""
    for img in images:
        progress.update(1)
        yield img


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    from lw_usd.render import IMAGE_FORMATS, contact_sheet, write_image
    from lw_usd.usd import open_stage

    size = _size(args.size)
    per_frame = "#" in args.output
    # the image's extension, checked before any frame is rendered
    out = check_output(args.output, [args.shot], suffixes=tuple(IMAGE_FORMATS))
    out = None if per_frame else out
    stage = open_stage(args.shot)
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    if not stage.HasAuthoredTimeCodeRange():
        start = end = 0.0
    frames = parse_frames(args.frames, start, end)
    outside = [f for f in frames if not start - 1e-9 <= f <= end + 1e-9]
    if outside and stage.HasAuthoredTimeCodeRange():
        from lw_usd.errors import UsageError

        shown = ", ".join(f"{f:g}" for f in outside[:3]) + (", ..." if len(outside) > 3 else "")
        raise UsageError(f"--frames: {shown} outside the frames of @{args.shot}@ "
                         f"({start:g}..{end:g})")
    pixels = len(frames) * size[0] * size[1]
    if not per_frame and pixels > MAX_SHEET_PIXELS:
        from lw_usd.errors import UsageError

        raise UsageError(f"--frames/--size: {len(frames)} frame(s) of {size[0]}x{size[1]} make "
                         f"a {pixels / 2**20:,.0f}-megapixel sheet; expected at most "
                         f"{MAX_SHEET_PIXELS // 2**20}: ask for fewer frames or a smaller "
                         "--size, or write one file per frame (-o OUT.####.png)")
    progress = Progress(len(frames), quiet=args.quiet or len(frames) == 1, label="render ")
    images = _counted(_images(stage, frames, args.view, size), progress)
    written = []
    if per_frame:
        width = args.output.count("#")
        for f, img in zip(frames, images):
            path = args.output.replace("#" * width, f"{int(round(f)):0{width}d}")
            check_output(path, [args.shot])
            written.append(str(write_image(path, img)))
    else:
        images = list(images)
        if len(images) == 1 and not args.sheet:
            img = images[0]
        else:
            img = contact_sheet(images, columns=args.columns,
                                labels=[f"{f:g}" for f in frames])
        written.append(str(write_image(out, img)))
    if args.json:
        print_json({"outputs": written, "frames": frames, "view": args.view,
                    "size": list(size)})
    else:
        print(f"wrote {', '.join(written)} ({len(frames)} frame(s), {args.view} view)")
    return 0
