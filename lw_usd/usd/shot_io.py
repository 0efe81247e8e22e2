"""Baked shots: time-sampled skin points, normals and extent, rigid-part transforms.

A shot's root layer sublayers the animation layer(s) over the head asset and carries the
baked values, so any USD application plays it without langwidere:

- one chunk: the time samples live in the root layer;
- several chunks (long or distributed bakes): each chunk is its own crate file with the time
  samples of its frames, and the root layer stitches them with value clips (``Usd.ClipsAPI``)
  anchored on the head prim, plus a clip manifest. A chunk can be recomputed alone.

Authoring goes through the Sdf API (``Sdf.Layer.SetTimeSample`` on attribute specs), the fastest
path pxr offers; every file is written to a temporary name and renamed into place.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, Vt

import lw_usd
from lw_usd.errors import OutputError
from lw_usd.face.colors import SKIN_COLOR
from lw_usd.usd.arrays import to_vt
from lw_usd.usd.head_write import skin_color_primvar
from lw_usd.usd.schema import SCHEMA_VERSION
from lw_usd.usd.stage_io import save_layer

__all__ = ["animation_range", "ChunkData", "write_chunk", "read_chunk_key", "write_shot",
           "CHUNK_KEY", "write_floor_layer", "compose_layers", "ShotGeometry",
           "read_shot_geometry", "ClipProblem", "clip_problems", "head_defined_elsewhere",
           "layers_missing_the_head"]

CHUNK_KEY = "langwidere:chunk"
_VARYING = Sdf.VariabilityVarying
_UNIFORM = Sdf.VariabilityUniform


class ChunkData:
    """The baked arrays of consecutive frames (plain container, numpy only).

    Attributes
    ----------
    frames : (F,) float64 time codes
    points : (F, n, 3) float32, cm
    normals : (F, n, 3) float32 or None (cage form: none)
    extent : (F, 2, 3) float32
    transforms : dict prim name -> (F, 4, 4) float64 (rigid parts, row-vector USD convention)
    """

    def __init__(self, frames, points, normals, extent, transforms: Mapping[str, np.ndarray]):
        self.frames = np.asarray(frames, dtype=np.float64)
        self.points = points
        self.normals = normals
        self.extent = extent
        self.transforms = dict(transforms)


def _over(layer: Sdf.Layer, path: Sdf.Path) -> Sdf.PrimSpec:
    spec = layer.GetPrimAtPath(path)
    if spec is None:
        spec = Sdf.CreatePrimInLayer(layer, path)
        spec.specifier = Sdf.SpecifierOver
    return spec


def _attr(prim: Sdf.PrimSpec, name: str, type_name, variability=_VARYING) -> Sdf.Path:
    spec = prim.attributes.get(name)
    if spec is None:
        spec = Sdf.AttributeSpec(prim, name, type_name, variability)
    return spec.path


def _author_chunk(layer: Sdf.Layer, head: Sdf.Path, skin: str, data: ChunkData,
                  interpolation_normals: str = UsdGeom.Tokens.vertex) -> None:
    skin_spec = _over(layer, head.AppendChild(skin))
    p_path = _attr(skin_spec, UsdGeom.Tokens.points, Sdf.ValueTypeNames.Point3fArray)
    e_path = _attr(skin_spec, UsdGeom.Tokens.extent, Sdf.ValueTypeNames.Float3Array)
    n_path = None
    if data.normals is not None:
        n_path = _attr(skin_spec, UsdGeom.Tokens.normals, Sdf.ValueTypeNames.Normal3fArray)
    xf_paths = {}
    for name in sorted(data.transforms):
        spec = _over(layer, head.AppendChild(name))
        order = _attr(spec, UsdGeom.Tokens.xformOpOrder, Sdf.ValueTypeNames.TokenArray, _UNIFORM)
        layer.GetAttributeAtPath(order).default = Vt.TokenArray(["xformOp:transform"])
        xf_paths[name] = _attr(spec, "xformOp:transform", Sdf.ValueTypeNames.Matrix4d)
    v3f = Vt.Vec3fArray
    for f, t in enumerate(data.frames.tolist()):
        layer.SetTimeSample(p_path, t, to_vt(v3f, data.points[f]))
        if n_path is not None:
            layer.SetTimeSample(n_path, t, to_vt(v3f, data.normals[f]))
        layer.SetTimeSample(e_path, t, to_vt(v3f, data.extent[f]))
        for name, path in xf_paths.items():
            layer.SetTimeSample(path, t, Gf.Matrix4d(data.transforms[name][f].tolist()))


def _author_blocks(layer: Sdf.Layer, head: Sdf.Path, skin: str,
                   blocks: ChunkData | Iterable[ChunkData]) -> np.ndarray:
    """Author one block or a stream of blocks (bounded memory); returns all frame codes."""
    if isinstance(blocks, ChunkData):
        blocks = (blocks,)
    frames = []
    for block in blocks:
        _author_chunk(layer, head, skin, block)
        frames.append(block.frames)
    return np.concatenate(frames)


def write_chunk(path: str | os.PathLike, blocks: ChunkData | Iterable[ChunkData], *,
                head_prim: str = "/Head", skin: str = "Skin", key: str = "") -> Path:
    """Write one chunk's time samples to a crate file (atomically); ``key`` identifies the
    inputs it was computed from, so a resumed bake can tell a valid chunk from a stale one.
    ``blocks`` may be a generator of consecutive blocks, so memory stays bounded."""
    target = Path(os.fspath(path)).absolute()
    layer = Sdf.Layer.CreateAnonymous(".usdc")
    frames = _author_blocks(layer, Sdf.Path(head_prim), skin, blocks)
    layer.customLayerData = {CHUNK_KEY: {"key": key, "start": float(frames[0]),
                                         "end": float(frames[-1]),
                                         "frames": int(len(frames))},
                             "langwidere:schemaVersion": SCHEMA_VERSION}
    save_layer(layer, target)
    return target


def read_chunk_key(path: str | os.PathLike, *, head_prim: str = "/Head", skin: str = "Skin"
                   ) -> str | None:
    """The key of a complete, readable chunk file, or None (missing, damaged, incomplete)."""
    p = Path(os.fspath(path))
    if not p.is_file():
        return None
    try:
        layer = Sdf.Layer.OpenAsAnonymous(os.fspath(p))
    except Exception:  # noqa: BLE001 - any failure to open means "recompute this chunk"
        return None
    if layer is None:
        return None
    info = dict(layer.customLayerData).get(CHUNK_KEY)
    if not info:
        return None
    pts = Sdf.Path(head_prim).AppendChild(skin).AppendProperty(UsdGeom.Tokens.points)
    if layer.GetNumTimeSamplesForPath(pts) != int(info.get("frames", -1)):
        return None
    return str(info.get("key", ""))


def _author_topology(layer: Sdf.Layer, skin_spec: Sdf.PrimSpec,
                     topology: Mapping[str, np.ndarray]) -> None:
    """The skin's faces, st, display colours, subdivision scheme and neutral points as
    defaults in ``layer`` (normals blocked: a mesh's samples carry their own, a cage has
    none)."""
    for name, tname, value in (
        ("faceVertexCounts", Sdf.ValueTypeNames.IntArray, Vt.IntArray),
        ("faceVertexIndices", Sdf.ValueTypeNames.IntArray, Vt.IntArray),
    ):
        a = layer.GetAttributeAtPath(_attr(skin_spec, name, tname))
        a.default = value.FromNumpy(np.asarray(topology[name], dtype=np.int32))
    a = layer.GetAttributeAtPath(_attr(skin_spec, "subdivisionScheme",
                                       Sdf.ValueTypeNames.Token, _UNIFORM))
    a.default = str(topology.get("subdivisionScheme", UsdGeom.Tokens.catmullClark))
    st = layer.GetAttributeAtPath(_attr(skin_spec, "primvars:st",
                                        Sdf.ValueTypeNames.TexCoord2fArray))
    st.default = Vt.Vec2fArray.FromNumpy(np.asarray(topology["st"], dtype=np.float32))
    st.SetInfo("interpolation", UsdGeom.Tokens.vertex)
    col = layer.GetAttributeAtPath(_attr(skin_spec, "primvars:displayColor",
                                         Sdf.ValueTypeNames.Color3fArray))
    col.default, interpolation = skin_color_primvar(topology.get("displayColor"))
    col.SetInfo("interpolation", interpolation)
    nrm = layer.GetAttributeAtPath(_attr(skin_spec, UsdGeom.Tokens.normals,
                                         Sdf.ValueTypeNames.Normal3fArray))
    nrm.default = Sdf.ValueBlock()
    pts = np.asarray(topology["points"], dtype=np.float32)
    layer.GetAttributeAtPath(_attr(skin_spec, UsdGeom.Tokens.points,
                                   Sdf.ValueTypeNames.Point3fArray)).default = \
        Vt.Vec3fArray.FromNumpy(pts)
    layer.GetAttributeAtPath(_attr(skin_spec, UsdGeom.Tokens.extent,
                                   Sdf.ValueTypeNames.Float3Array)).default = \
        Vt.Vec3fArray.FromNumpy(np.stack([pts.min(0), pts.max(0)]))


def write_shot(path: str | os.PathLike, *, sublayers: Sequence[str | os.PathLike],
               frames: np.ndarray, fps: float, chunks: Sequence[str | os.PathLike] = (),
               chunk_starts: Sequence[float] | None = None,
               inline: ChunkData | Iterable[ChunkData] | None = None,
               head_prim: str = "/Head", skin: str = "Skin",
               topology: Mapping[str, np.ndarray] | None = None,
               provenance: Mapping[str, str] | None = None,
               xform_prims: Sequence[str] = ()) -> Path:
    """Write the shot's root layer.

    Parameters
    ----------
    sublayers : strongest first (the animation layers, then the head asset); stored relative
        to the shot's folder where possible
    frames : (F,) the frame range's time codes (start and end become the stage's range)
    chunks : chunk files in frame order, stitched with value clips (when ``inline`` is None)
    chunk_starts : the first frame of each chunk, when the caller knows them (else each chunk
        file is opened to read it)
    inline : the time samples, authored in the root layer itself (single-chunk bakes)
    topology : optional default-value overrides of the skin, for the cage form or a mesh of
        another density than the head asset's (``faceVertexCounts``, ``faceVertexIndices``,
        ``st``, neutral ``points``, ``subdivisionScheme``, default ``catmullClark``); the
        default normals are then blocked (a mesh's time samples carry its own)
    xform_prims : children of the head whose ``xformOp:transform`` is baked (their
        ``xformOpOrder`` is uniform, so it is authored here: clips carry only time samples)
    """
    target = Path(os.fspath(path)).absolute()
    folder = target.parent
    if not folder.is_dir():
        raise OutputError(f"@{target}@: the folder {folder} does not exist")
    layer = Sdf.Layer.CreateAnonymous(target.suffix or ".usd")

    def rel(p) -> str:
        p = Path(os.fspath(p)).absolute()
        try:
            return os.path.relpath(p, folder).replace(os.sep, "/")
        except ValueError:
            return os.fspath(p)

    layer.subLayerPaths = [rel(p) for p in sublayers]
    frames = np.asarray(frames, dtype=np.float64)
    layer.startTimeCode = float(frames[0])
    layer.endTimeCode = float(frames[-1])
    layer.timeCodesPerSecond = float(fps)
    layer.framesPerSecond = float(fps)
    layer.defaultPrim = Sdf.Path(head_prim).name
    layer.pseudoRoot.SetInfo(UsdGeom.Tokens.upAxis, UsdGeom.Tokens.y)
    layer.pseudoRoot.SetInfo(UsdGeom.Tokens.metersPerUnit, 0.01)
    data = {"langwidere:schemaVersion": SCHEMA_VERSION,
            "langwidere:toolVersion": lw_usd.__version__,
            "langwidere:generator": "lw bake"}
    if provenance:
        data.update({f"langwidere:{k}": v for k, v in sorted(provenance.items())})
    layer.customLayerData = data
    head = Sdf.Path(head_prim)
    skin_spec = _over(layer, head.AppendChild(skin))
    chunk_dir = Path(os.fspath(chunks[0])).absolute().parent if chunks else None
    if topology is not None and inline is not None:
        _author_topology(layer, skin_spec, topology)       # the samples beside them win
    elif topology is not None:
        # with value clips the defaults go to a sublayer of their own: clips are weaker than
        # the opinions of the layer that holds them, so defaults there would hide every frame
        if not chunks:
            raise OutputError(f"@{target}@: a shot needs its samples inline or in chunk files")
        topo = Sdf.Layer.CreateAnonymous(".usdc")
        _author_topology(topo, _over(topo, head.AppendChild(skin)), topology)
        topo_path = chunk_dir / "skin.usdc"
        save_layer(topo, topo_path)
        layer.subLayerPaths.insert(0, rel(topo_path))
    elif chunks:                        # an earlier bake's, at another density or form
        (chunk_dir / "skin.usdc").unlink(missing_ok=True)
    for name in sorted(xform_prims):
        spec = _over(layer, head.AppendChild(name))
        order = _attr(spec, UsdGeom.Tokens.xformOpOrder, Sdf.ValueTypeNames.TokenArray, _UNIFORM)
        layer.GetAttributeAtPath(order).default = Vt.TokenArray(["xformOp:transform"])
        _attr(spec, "xformOp:transform", Sdf.ValueTypeNames.Matrix4d)   # declared; clips fill it
    for name, tname in ((UsdGeom.Tokens.points, Sdf.ValueTypeNames.Point3fArray),
                        (UsdGeom.Tokens.extent, Sdf.ValueTypeNames.Float3Array)):
        _attr(skin_spec, name, tname)
    if inline is not None:
        _author_blocks(layer, head, skin, inline)
        save_layer(layer, target)
        return target
    if not chunks:
        raise OutputError(f"@{target}@: a shot needs its samples inline or in chunk files")
    chunk_rel = [rel(c) for c in chunks]
    if chunk_starts is not None:
        if len(chunk_starts) != len(chunks):
            raise OutputError(f"@{target}@: {len(chunks)} chunks but {len(chunk_starts)} "
                              "chunk starts")
        starts = [float(a) for a in chunk_starts]
    else:
        starts = []
        for c in chunks:
            info = dict(Sdf.Layer.OpenAsAnonymous(os.fspath(c)).customLayerData).get(CHUNK_KEY)
            starts.append(float(info["start"]))
    manifest_path = chunk_dir / "manifest.usda"
    clip_layers = [Sdf.Layer.OpenAsAnonymous(os.fspath(c)) for c in chunks[:1]]
    manifest = Usd.ClipsAPI.GenerateClipManifestFromLayers(clip_layers, Sdf.Path(head_prim))
    save_layer(manifest, manifest_path)
    # the clips dictionary of Usd.ClipsAPI, authored on the prim spec (no stage needed)
    _over(layer, head).SetInfo("clips", {"default": {
        "assetPaths": Sdf.AssetPathArray(chunk_rel),
        "primPath": head_prim,
        "active": Vt.Vec2dArray([Gf.Vec2d(st, i) for i, st in enumerate(starts)]),
        "times": Vt.Vec2dArray([Gf.Vec2d(float(frames[0]), float(frames[0])),
                                Gf.Vec2d(float(frames[-1]), float(frames[-1]))]),
        "manifestAssetPath": Sdf.AssetPath(rel(manifest_path)),
        "interpolateMissingClipValues": False,
    }})
    save_layer(layer, target)
    return target


def write_floor_layer(path: str | os.PathLike, data: ChunkData, *, head_prim: str = "/Head",
                      skin: str = "Skin") -> Path:
    """The I/O floor of a bake: the same arrays authored as time samples and saved, nothing
    else (used by ``bench/bake.py`` to measure what pxr alone costs)."""
    target = Path(os.fspath(path)).absolute()
    layer = Sdf.Layer.CreateAnonymous(".usdc")
    _author_chunk(layer, Sdf.Path(head_prim), skin, data)
    save_layer(layer, target)
    return target


def _layers_rate(layers: Sequence[Sdf.Layer]) -> float:
    """The rate of animation layers: that of the first one that says it
    (``timeCodesPerSecond``, or only ``framesPerSecond``, which USD then takes for it and
    ``layer.timeCodesPerSecond`` falls back to), else 24."""
    return next((float(layer.timeCodesPerSecond) for layer in layers
                 if layer.HasTimeCodesPerSecond() or layer.HasFramesPerSecond()), 24.0)


def _refuse_twice(paths: Sequence[str | os.PathLike]) -> None:
    """One file given twice (the same path, or another name of it) cannot be sublayered twice
    in one layer stack: say so, naming it (USD's own error was a traceback)."""
    from lw_usd.errors import CompositionError

    seen: set[str] = set()
    for i, p in enumerate(paths):
        key = os.path.normcase(os.path.realpath(os.fspath(p)))
        if key in seen:
            role = ("is the head and also one of the animation layers" if i == len(paths) - 1
                    else "is given twice as an animation layer")
            raise CompositionError(f"@{p}@: {role} (a file is sublayered once)")
        seen.add(key)


def _parse_together(paths: Sequence[str | os.PathLike]) -> list:
    """Parse the files of ``paths`` at the same time, one thread each but the first (pxr's
    parser lets go of the GIL: the default head's 2.8 MB ``head.usda`` and a 100 s take,
    87-134 ms one after the other, 75-93 ms together). The layers are returned to be held
    while :func:`~lw_usd.usd.stage_io.open_stage` opens each file (it finds them parsed); a
    file that fails to parse here is left to it, which says why in one line."""
    import threading

    layers: list = [None] * len(paths)

    def parse(i: int) -> None:
        try:
            if Path(os.fspath(paths[i])).is_file():
                layers[i] = Sdf.Layer.FindOrOpen(os.fspath(paths[i]))
        except Exception:  # noqa: BLE001 - open_stage raises the error, with its message
            pass

    threads = [threading.Thread(target=parse, args=(i,), name="lw-parse", daemon=True)
               for i in range(1, len(paths))]
    for t in threads:
        t.start()
    parse(0)
    for t in threads:
        t.join()
    return layers


def compose_layers(paths: Sequence[str | os.PathLike]) -> Usd.Stage:
    """An in-memory stage whose root sublayers ``paths`` (strongest first), as a shot does.

    The root plays at the rate of the animation layers, all paths but the last (the head),
    as :func:`animation_range` gives it and so the shot's root.
    USD scales a sublayer authored at another rate to the root's, so without this a 60 fps
    take read through a 24 fps root had its samples at 0.4 times their frame codes.

    Raises the adapter's errors for missing files, non-USD files and composition errors.
    """
    from lw_usd.errors import FileNotFound
    from lw_usd.usd.stage_io import open_stage

    _refuse_twice(paths)
    parsed = _parse_together(paths)     # noqa: F841 - held open for open_stage to find
    opened = []              # kept open until the stage is composed: each file is parsed once
    for p in paths:
        opened.append(open_stage(p))   # one clear error per bad input, naming the file
        if not Path(os.fspath(p)).exists():  # pragma: no cover - open_stage raised
            raise FileNotFound(f"@{p}@: no such file")
    layer = Sdf.Layer.CreateAnonymous(".usda")
    rate = _layers_rate([st.GetRootLayer() for st in opened[:-1]])
    layer.timeCodesPerSecond = rate
    layer.framesPerSecond = rate
    layer.subLayerPaths = [os.fspath(Path(os.fspath(p)).absolute()) for p in paths]
    stage = open_stage(Usd.Stage.Open(layer))
    del opened
    return stage


def head_defined_elsewhere(stage: Usd.Stage, head: Usd.Prim, head_file: str | os.PathLike
                           ) -> Sdf.Layer | None:
    """The layer defining ``head`` when it is one of the layers sublayered over ``head_file``
    (a stage of :func:`compose_layers`, ``head_file`` its last, weakest path) and nothing in
    ``head_file``'s own layer stack defines it: the head asset given as an animation layer,
    the animation layer as the head (the head's defaults would then hide the animation's
    samples). None otherwise, also when the definition comes through a reference."""
    stack = stage.GetLayerStack(includeSessionLayers=False)
    real = os.path.realpath(os.fspath(head_file))
    at = next((i for i, layer in enumerate(stack)
               if layer.realPath and os.path.realpath(layer.realPath) == real), None)
    if at is None:
        return None
    ours = {layer.identifier for layer in stack[at:]}
    over = {layer.identifier for layer in stack[1:at]}
    defs = [spec.layer for spec in head.GetPrimStack() if spec.specifier == Sdf.SpecifierDef]
    if any(layer.identifier in ours for layer in defs):
        return None
    return next((layer for layer in defs if layer.identifier in over), None)


def layers_missing_the_head(paths: Sequence[str | os.PathLike], head: Sdf.Path
                            ) -> list[tuple[str, list[str]]]:
    """The layers among ``paths`` (already open) with root prims none of which is ``head``
    or an ancestor of it: animation written for another head prim (``lw anim`` without
    ``--head-prim`` for a head that is not ``/Head``), whose opinions then move nothing.
    Each as ``(path, [its root prim paths])``."""
    out = []
    for p in paths:
        layer = Sdf.Layer.FindOrOpen(os.fspath(p))
        roots = [spec.path for spec in layer.rootPrims] if layer else []
        if roots and not any(head.HasPrefix(r) for r in roots):
            out.append((os.fspath(p), [str(r) for r in roots]))
    return out


class ClipProblem:
    """A value clip of a shot that is missing or cannot be read.

    prim : str          the prim carrying the clips; asset : str   the resolved file path
    frames : (first, last) stage frames it covers; reason : str   "missing" or pxr's message
    """

    def __init__(self, prim: str, asset: str, frames: tuple[float, float], reason: str):
        self.prim, self.asset, self.frames, self.reason = prim, asset, frames, reason

    def message(self) -> str:
        a, b = self.frames
        what = "is missing" if self.reason == "missing" else f"cannot be read ({self.reason})"
        return (f"@{self.asset}@: the value clip of frames {a:g}..{b:g} (of <{self.prim}>) "
                f"{what}; rerun lw bake to recompute it")


def clip_problems(stage: Usd.Stage, frames: Sequence[float] | None = None) -> list[ClipProblem]:
    """The value clips of ``stage`` (all, or those active at ``frames``) whose files are
    missing or do not open (a deleted or damaged chunk of a shot)."""
    from lw_usd.usd.stage_io import tf_message

    out = []
    end = stage.GetEndTimeCode() if stage.HasAuthoredTimeCodeRange() else float("inf")
    for prim in stage.Traverse():
        clips = Usd.ClipsAPI(prim)
        for name in sorted(clips.GetClips() or {}):
            assets = clips.GetClipAssetPaths(name) or []
            active = sorted((float(t), int(i)) for t, i in (clips.GetClipActive(name) or []))
            for j, (t0, i) in enumerate(active):
                t1 = active[j + 1][0] - 1 if j + 1 < len(active) else end
                if i >= len(assets):
                    continue
                if frames is not None and not any(t0 <= f <= t1 for f in frames):
                    continue
                asset = assets[i]
                path = asset.resolvedPath or os.fspath(
                    Path(stage.GetRootLayer().realPath or ".").parent / asset.path)
                if not Path(path).is_file():
                    out.append(ClipProblem(str(prim.GetPath()), path, (t0, t1), "missing"))
                    continue
                try:
                    reason = None if Sdf.Layer.OpenAsAnonymous(path) else "not a USD layer"
                except Exception as exc:  # noqa: BLE001 - pxr raises Tf.ErrorException
                    reason = tf_message(exc)
                if reason:
                    out.append(ClipProblem(str(prim.GetPath()), path, (t0, t1), reason))
    return out


class ShotGeometry:
    """What a preview needs of a shot at some frames (numpy arrays, no pxr objects).

    meshes : list of dict(name, points (F, n, 3) float32 in head space, counts, indices,
             colors (3,) or (n, 3) float32, normals (F, n, 3) or None, subdivision: the
             mesh's subdivisionScheme, e.g. "none" or "catmullClark")
    frames : (F,) float64
    """

    def __init__(self, frames, meshes):
        self.frames = frames
        self.meshes = meshes


def display_color(mesh: UsdGeom.Mesh, n: int) -> np.ndarray:
    """A mesh's ``displayColor``: per vertex ``(n, 3)``, else one ``(3,)`` (skin by default)."""
    pv = UsdGeom.PrimvarsAPI(mesh.GetPrim()).GetPrimvar("displayColor")
    if pv and pv.HasValue():
        c = np.asarray(pv.ComputeFlattened(), dtype=np.float32)
        if pv.GetInterpolation() == UsdGeom.Tokens.vertex and len(c) == n:
            return c
        if len(c) == 1:
            return c[0]
    return np.array(SKIN_COLOR, np.float32)    # per-vertex colours of another mesh: plain skin


def read_shot_geometry(path_or_stage, frames: Sequence[float], *, head_prim: str | None = None
                       ) -> ShotGeometry:
    """Skin, eyes and teeth of a baked shot (or a head asset) at ``frames``, in world space."""
    from lw_usd.usd.head_read import find_head
    from lw_usd.usd.stage_io import open_stage

    stage = open_stage(path_or_stage)
    head = find_head(stage, head_prim)
    bad = clip_problems(stage, list(frames))
    if bad:
        from lw_usd.errors import UsdError

        raise UsdError(bad[0].message())
    cache = UsdGeom.XformCache()
    meshes = []
    frames = np.asarray(frames, dtype=np.float64)
    for prim in Usd.PrimRange(head):
        if not prim.IsA(UsdGeom.Mesh):
            continue
        img = UsdGeom.Imageable(prim)
        if img.ComputeVisibility() == UsdGeom.Tokens.invisible or \
                img.ComputePurpose() not in (UsdGeom.Tokens.default_, UsdGeom.Tokens.render):
            continue
        mesh = UsdGeom.Mesh(prim)
        counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(), dtype=np.int32)
        idx = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(), dtype=np.int32)
        pts, nrms = [], []
        for t in frames.tolist():
            tc = Usd.TimeCode(t)
            cache.SetTime(tc)
            p = mesh.GetPointsAttr().Get(tc)
            if p is None or len(p) == 0:
                from lw_usd.errors import MissingAttribute
                from lw_usd.usd.stage_io import file_label, where

                raise MissingAttribute(f"{where(file_label(stage, prim), prim.GetPath(), 'points')}"
                                       f": expected points at frame {t:g}, got none")
            p = np.asarray(p, dtype=np.float64)
            m = np.asarray(cache.GetLocalToWorldTransform(prim), dtype=np.float64)
            pts.append((p @ m[:3, :3] + m[3, :3]).astype(np.float32))
            n = mesh.GetNormalsAttr().Get(tc)
            scheme = mesh.GetSubdivisionSchemeAttr().Get()
            if n is not None and len(n) == len(p) and scheme == UsdGeom.Tokens.none:
                nrms.append((np.asarray(n, dtype=np.float64) @ m[:3, :3]).astype(np.float32))
            else:
                nrms = None if not nrms else nrms
        meshes.append({"name": prim.GetName(), "points": np.stack(pts), "counts": counts,
                       "indices": idx, "colors": display_color(mesh, len(pts[0])),
                       "normals": np.stack(nrms) if nrms and len(nrms) == len(frames) else None,
                       "subdivision": str(mesh.GetSubdivisionSchemeAttr().Get())})
    return ShotGeometry(frames, meshes)


def animation_range(paths: Sequence[str | os.PathLike]) -> tuple[int, int, float] | None:
    """The frame range and frames per second the animation layers author.

    The union of their ``startTimeCode .. endTimeCode`` (or of their time samples when a layer
    has no range), in the time codes of the first layer that authors ``timeCodesPerSecond``
    (or only ``framesPerSecond``; a layer at another rate is scaled to it, as USD composes it
    under a root at that rate), and that rate (24 when none authors one); None without any.
    """
    layers = [layer for layer in (Sdf.Layer.FindOrOpen(os.fspath(p)) for p in paths)
              if layer is not None]
    fps = _layers_rate(layers)
    lo, hi = None, None
    for layer in layers:
        if layer.HasStartTimeCode() and layer.HasEndTimeCode():
            a, b = float(layer.startTimeCode), float(layer.endTimeCode)
        else:
            times = sorted(layer.ListAllTimeSamples())
            if not times:
                continue
            a, b = times[0], times[-1]
        scale = fps / float(layer.timeCodesPerSecond)    # 1 but for a layer at another rate
        lo = a * scale if lo is None else min(lo, a * scale)
        hi = b * scale if hi is None else max(hi, b * scale)
    if lo is None:
        return None
    return int(np.floor(lo + 1e-9)), int(np.ceil(hi - 1e-9)), fps
