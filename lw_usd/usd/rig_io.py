"""UsdSkel blend-shape rigs: write a :class:`~lw_usd.blend.BlendRig`, read it, evaluate it.

Layout (docs/blendshapes.md)::

    def SkelRoot "Head"                      extent, kind = component
        def Skeleton "Skel"                  joints root, root/neck, root/neck/jaw, eyes;
                                             bind/rest transforms; skel:animationSource
        def SkelAnimation "Anim"             blendShapes, blendShapeWeights (time samples),
                                             joints + translations/rotations/scales
        def Mesh "Skin"                      neutral points/normals/st, SkelBindingAPI:
                                             skel:skeleton, skel:blendShapes,
                                             skel:blendShapeTargets, jointIndices/Weights
            def BlendShape "<name>"          pointIndices, offsets, normalOffsets,
                                             inbetweens:<w...> (weight metadata)
        def Mesh "EyeL" / "EyeR" / "TeethUpper" / "TeethLower"   rigid to one joint

:func:`compute_skin_points` evaluates a written rig through pxr's own UsdSkel (``UsdSkel.Cache``,
``SkinningQuery``, ``BlendShapeQuery``), independently of :mod:`lw_usd.blend`.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

from lw_usd.errors import MissingPrim, UsdError, WrongLength
from lw_usd.usd.arrays import to_vt
from lw_usd.usd.head_write import set_skin_colors
from lw_usd.usd.naming import make_prim_name
from lw_usd.usd.stage_io import (
    PathOrStage,
    layer_label,
    make_stage,
    open_stage,
    save_stage,
    tf_errors,
)

__all__ = ["write_rig", "read_rig", "compute_skin_points", "compute_part_transforms",
           "read_point_cache", "PointCache", "is_rig", "rig_layers", "read_rig_geometry",
           "SKEL_NAME", "ANIM_NAME", "SKIN_NAME", "RIG_KEY"]

SKEL_NAME = "Skel"
ANIM_NAME = "Anim"
SKIN_NAME = "Skin"
RIG_KEY = "langwidere:rig"


def _usd_matrix(m: np.ndarray) -> Gf.Matrix4d:
    """A column-vector 4x4 as USD's row-vector ``Gf.Matrix4d``."""
    return Gf.Matrix4d(np.asarray(m, np.float64).T.tolist())


def _inbetween_name(w: float) -> str:
    return f"w{int(round(w * 10000)):04d}"


def _vec3f(a: np.ndarray) -> Vt.Vec3fArray:
    return to_vt(Vt.Vec3fArray, a)


def write_rig(rig, path: str | os.PathLike, *, head_prim: str = "Head") -> Path:
    """Write a blend-shape rig to ``path`` (atomically; the same rig gives the same bytes).

    Parameters
    ----------
    rig : lw_usd.blend.BlendRig
    path : .usd / .usdc / .usda

    Raises
    ------
    OutputError   the folder does not exist or USD cannot write
    """
    from lw_usd.blend.skel import (
        JOINTS,
        PART_JOINT,
        bind_transforms,
        joint_local_transforms,
        matrices_to_quaternions,
        rest_transforms,
        skinning_transforms,
    )

    fps = float(rig.fps)
    stage = make_stage(path, default_prim=head_prim, generator="lw blendshapes",
                       time_codes_per_second=fps)
    frames = np.asarray(rig.frames, np.float64)
    times = [float(t) for t in frames]
    layer = stage.GetRootLayer()
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(times[0])
    stage.SetEndTimeCode(times[-1])
    data = dict(layer.customLayerData)
    data[RIG_KEY] = {k: v for k, v in sorted(rig.info.items())}
    data[RIG_KEY]["jawDegrees"] = float(rig.jaw_degrees)
    layer.customLayerData = data
    bones = rig.head.bones
    root_path = Sdf.Path("/" + head_prim)
    with tf_errors(os.fspath(path)):
        root = UsdSkel.Root.Define(stage, root_path)
        Usd.ModelAPI(root.GetPrim()).SetKind("component")
        skel = UsdSkel.Skeleton.Define(stage, root_path.AppendChild(SKEL_NAME))
        skel.CreateJointsAttr(Vt.TokenArray(list(JOINTS)))
        skel.CreateJointNamesAttr(Vt.TokenArray([j.split("/")[-1] for j in JOINTS]))
        skel.CreateBindTransformsAttr(Vt.Matrix4dArray([_usd_matrix(m)
                                                        for m in bind_transforms(bones)]))
        skel.CreateRestTransformsAttr(Vt.Matrix4dArray([_usd_matrix(m)
                                                        for m in rest_transforms(bones)]))
        anim = UsdSkel.Animation.Define(stage, root_path.AppendChild(ANIM_NAME))
        UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets(
            [anim.GetPath()])
        names = [make_prim_name(s.name) for s in rig.shapes]
        anim.CreateJointsAttr(Vt.TokenArray(list(JOINTS)))
        anim.CreateBlendShapesAttr(Vt.TokenArray(names))
        pose = joint_local_transforms(bones, rig.jaw, rig.neck, rig.gaze)
        tr_attr = anim.CreateTranslationsAttr()
        rot_attr = anim.CreateRotationsAttr()
        anim.CreateScalesAttr(Vt.Vec3hArray([Gf.Vec3h(1, 1, 1)] * len(JOINTS)))
        w_attr = anim.CreateBlendShapeWeightsAttr()
        quats = matrices_to_quaternions(pose.local[:, :, :3, :3])
        trans = pose.local[:, :, :3, 3]
        weights = np.asarray(rig.weights, np.float32) + np.float32(0.0)
        for f, t in enumerate(times):
            tr_attr.Set(_vec3f(trans[f]), t)
            rot_attr.Set(Vt.QuatfArray([Gf.Quatf(*map(float, q)) for q in quats[f]]), t)
            w_attr.Set(Vt.FloatArray.FromNumpy(np.ascontiguousarray(weights[f])), t)
        # skin
        skin = UsdGeom.Mesh.Define(stage, root_path.AppendChild(SKIN_NAME))
        skin.CreatePointsAttr(_vec3f(rig.neutral))
        skin.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(rig.face_vertex_counts))
        skin.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(rig.face_vertex_indices))
        skin.CreateNormalsAttr(_vec3f(rig.normals))
        skin.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
        skin.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        skin.CreateExtentAttr(UsdGeom.PointBased.ComputeExtent(_vec3f(rig.neutral)))
        set_skin_colors(skin, rig.st, rig.head.surface.patch_dims)
        UsdGeom.PrimvarsAPI(skin).CreatePrimvar(
            "st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex
        ).Set(Vt.Vec2fArray.FromNumpy(np.ascontiguousarray(rig.st, np.float32)))
        binding = UsdSkel.BindingAPI.Apply(skin.GetPrim())
        binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
        n = len(rig.neutral)
        idx = np.tile(np.array([0, 1], np.int32), n)
        nw = np.asarray(rig.neck_weights, np.float32)
        wts = np.stack([1.0 - nw, nw], 1).reshape(-1)
        binding.CreateJointIndicesPrimvar(False, 2).Set(Vt.IntArray.FromNumpy(idx))
        binding.CreateJointWeightsPrimvar(False, 2).Set(
            Vt.FloatArray.FromNumpy(np.ascontiguousarray(wts, np.float32)))
        binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
        binding.CreateBlendShapesAttr(Vt.TokenArray(names))
        targets = []
        for s, name in zip(rig.shapes, names):
            bs = UsdSkel.BlendShape.Define(stage, skin.GetPath().AppendChild(name))
            bs.CreatePointIndicesAttr(Vt.IntArray.FromNumpy(
                np.ascontiguousarray(s.point_indices, np.int32)))
            bs.CreateOffsetsAttr(_vec3f(s.offsets[-1]))
            bs.CreateNormalOffsetsAttr(_vec3f(s.normal_offsets[-1]))
            for k, wk in enumerate(s.weights):
                ib = bs.CreateInbetween(_inbetween_name(float(wk)))
                ib.SetWeight(float(wk))
                ib.SetOffsets(_vec3f(s.offsets[k]))
                ib.SetNormalOffsets(_vec3f(s.normal_offsets[k]))
            if s.drivers:
                bs.GetPrim().SetCustomDataByKey("langwidere:drivers", Vt.TokenArray(
                    [make_prim_name(d) for d in s.drivers]))
                bs.GetPrim().SetCustomDataByKey("langwidere:driverRule", "product")
            targets.append(bs.GetPath())
        binding.CreateBlendShapeTargetsRel().SetTargets(targets)
        # rigid parts
        for part in rig.head.parts:
            mesh = UsdGeom.Mesh.Define(stage, root_path.AppendChild(make_prim_name(part.name)))
            pts = _vec3f(part.points)
            mesh.CreatePointsAttr(pts)
            mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(
                np.ascontiguousarray(part.face_vertex_counts, np.int32)))
            mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(
                np.ascontiguousarray(part.face_vertex_indices, np.int32)))
            mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
            mesh.CreateExtentAttr(UsdGeom.PointBased.ComputeExtent(pts))
            mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex).Set(
                _vec3f(part.colors))
            pb = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
            pb.CreateSkeletonRel().SetTargets([skel.GetPath()])
            pb.CreateJointIndicesPrimvar(True, 1).Set(Vt.IntArray([PART_JOINT[part.binding]]))
            pb.CreateJointWeightsPrimvar(True, 1).Set(Vt.FloatArray([1.0]))
            pb.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
        # extent over the animation: the neutral box grown by the largest offset, and its
        # corners moved by every frame's neck transform (skinned points lie between the two)
        xf = skinning_transforms(bones, pose)[:, 1]
        wmax = np.maximum(np.abs(np.asarray(rig.weights)).max(axis=0, initial=0.0), 1.0) \
            if len(rig.weights) else np.ones(len(rig.shapes))
        bound = np.zeros(len(rig.neutral))
        for j, s in enumerate(rig.shapes):
            if not s.null:
                mag = np.sqrt(np.einsum("kpi,kpi->kp", s.offsets, s.offsets)).max(axis=0)
                np.add.at(bound, s.point_indices, mag * wmax[j])
        pts = rig.neutral.astype(np.float64)
        lo = (pts - bound[:, None]).min(axis=0)
        hi = (pts + bound[:, None]).max(axis=0)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                            for z in (lo[2], hi[2])])
        moved = np.einsum("fab,cb->fca", xf[:, :3, :3], corners) + xf[:, None, :3, 3]
        lo = np.minimum(lo, moved.min(axis=(0, 1)))
        hi = np.maximum(hi, moved.max(axis=(0, 1)))
        for part in rig.head.parts:
            lo = np.minimum(lo, part.points.min(axis=0) - 2.0)
            hi = np.maximum(hi, part.points.max(axis=0) + 2.0)
        root.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)),
                                             Gf.Vec3f(*map(float, hi))]))
    return save_stage(stage, path)


def _find_root(stage: Usd.Stage) -> Usd.Prim:
    label = layer_label(stage.GetRootLayer())
    prim = stage.GetDefaultPrim()
    if not (prim and prim.IsA(UsdSkel.Root)):
        roots = [p for p in stage.Traverse() if p.IsA(UsdSkel.Root)]
        if len(roots) != 1:
            raise MissingPrim(f"@{label}@: expected one SkelRoot, got {len(roots)}")
        prim = roots[0]
    return prim


def _child(root: Usd.Prim, name: str, label: str) -> Usd.Prim:
    prim = root.GetChild(name)
    if not prim:
        raise MissingPrim(f"@{label}@ <{root.GetPath().AppendChild(name)}>: expected a prim, "
                          "got none")
    return prim


def read_rig(path_or_stage: PathOrStage) -> dict:
    """The arrays of a written rig.

    Returns
    -------
    dict with ``fps``, ``frames (F,)``, ``names`` (skel:blendShapes order), ``weights (F, S)``
    (in that order), ``shapes {name: dict(point_indices, offsets, normal_offsets,
    inbetweens [(weight, offsets, normal_offsets)], drivers)}``, ``neutral (n, 3)``, ``info``.

    Raises
    ------
    MissingPrim, WrongLength (skel:blendShapes and targets disagree)
    """
    stage = open_stage(path_or_stage)
    label = layer_label(stage.GetRootLayer())
    root = _find_root(stage)
    skin = _child(root, SKIN_NAME, label)
    anim = UsdSkel.Animation(_child(root, ANIM_NAME, label))
    binding = UsdSkel.BindingAPI(skin)
    names = list(binding.GetBlendShapesAttr().Get() or [])
    targets = binding.GetBlendShapeTargetsRel().GetTargets()
    if len(names) != len(targets):
        raise WrongLength(f'@{label}@ <{skin.GetPath()}> "skel:blendShapes": expected '
                          f"{len(targets)} names (one per target), got {len(names)}")
    anim_names = list(anim.GetBlendShapesAttr().Get() or [])
    order = [anim_names.index(n) for n in names]
    frames = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 0.5)
    wa = anim.GetBlendShapeWeightsAttr()
    weights = np.array([np.asarray(wa.Get(float(t)), np.float64) for t in frames])
    weights = weights[:, order] if len(order) else weights.reshape(len(frames), 0)
    shapes = {}
    for name, tgt in zip(names, targets):
        bs = UsdSkel.BlendShape(stage.GetPrimAtPath(tgt))
        ibs = []
        for ib in bs.GetInbetweens():
            ibs.append((float(ib.GetWeight()), np.asarray(ib.GetOffsets(), np.float64),
                        np.asarray(ib.GetNormalOffsets(), np.float64)))
        drivers = bs.GetPrim().GetCustomDataByKey("langwidere:drivers")
        shapes[name] = {"point_indices": np.asarray(bs.GetPointIndicesAttr().Get(), np.int64),
                        "offsets": np.asarray(bs.GetOffsetsAttr().Get(), np.float64),
                        "normal_offsets": np.asarray(bs.GetNormalOffsetsAttr().Get(),
                                                     np.float64),
                        "inbetweens": sorted(ibs, key=lambda x: x[0]),
                        "drivers": tuple(drivers) if drivers else ()}
    info = dict(stage.GetRootLayer().customLayerData).get(RIG_KEY, {})
    return {"fps": float(stage.GetTimeCodesPerSecond()), "frames": frames, "names": names,
            "weights": weights, "shapes": shapes, "info": dict(info),
            "neutral": np.asarray(UsdGeom.Mesh(skin).GetPointsAttr().Get(), np.float64)}


def compute_skin_points(path_or_stage: PathOrStage, frames=None, mesh: str = SKIN_NAME
                        ) -> np.ndarray:
    """Posed points ``(F, n, 3)`` float64 of a rig's mesh, evaluated by pxr's UsdSkel.

    Blend shapes through ``UsdSkel.BlendShapeQuery`` (``ComputeSubShapeWeights``,
    ``ComputeBlendShapePointIndices``, ``ComputeSubShapePointOffsets``,
    ``ComputeDeformedPoints``) with the weights of the SkelAnimation, then linear-blend
    skinning through ``UsdSkel.SkinningQuery.ComputeSkinnedPoints``.
    """
    stage = open_stage(path_or_stage)
    label = layer_label(stage.GetRootLayer())
    root = _find_root(stage)
    prim = _child(root, mesh, label)
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(root), Usd.TraverseInstanceProxies())
    skel = UsdSkel.BindingAPI(prim).GetInheritedSkeleton()
    skel_q = cache.GetSkelQuery(skel)
    skin_q = cache.GetSkinningQuery(prim)
    anim_q = skel_q.GetAnimQuery()
    points0 = UsdGeom.Mesh(prim).GetPointsAttr().Get()
    if frames is None:
        frames = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 0.5)
    out = []
    bsq = UsdSkel.BlendShapeQuery(UsdSkel.BindingAPI(prim)) if skin_q.HasBlendShapes() \
        else None
    if bsq is not None:
        point_idx = bsq.ComputeBlendShapePointIndices()
        sub_offsets = bsq.ComputeSubShapePointOffsets()
        mapper = skin_q.GetBlendShapeMapper()
    for t in np.asarray(frames, np.float64).tolist():
        pts = Vt.Vec3fArray(points0)
        if bsq is not None:
            w = anim_q.ComputeBlendShapeWeights(t)
            if mapper is not None and not mapper.IsNull():
                w = mapper.Remap(w)
            sub_w, bs_idx, sub_idx = bsq.ComputeSubShapeWeights(w)
            bsq.ComputeDeformedPoints(sub_w, bs_idx, sub_idx, point_idx, sub_offsets, pts)
        xforms = skel_q.ComputeSkinningTransforms(t)
        skin_q.ComputeSkinnedPoints(xforms, pts, t)
        out.append(np.asarray(pts, np.float64))
    return np.stack(out)


def compute_part_transforms(path_or_stage: PathOrStage, part: str, frames) -> np.ndarray:
    """(F, 4, 4) column-vector transforms of a rigid part's points (pxr's skinning)."""
    stage = open_stage(path_or_stage)
    root = _find_root(stage)
    prim = _child(root, part, layer_label(stage.GetRootLayer()))
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(root), Usd.TraverseInstanceProxies())
    skel_q = cache.GetSkelQuery(UsdSkel.BindingAPI(prim).GetInheritedSkeleton())
    skin_q = cache.GetSkinningQuery(prim)
    out = []
    for t in np.asarray(frames, np.float64).tolist():
        xf = skel_q.ComputeSkinningTransforms(t)
        m = skin_q.ComputeSkinnedTransform(xf, t)
        out.append(np.asarray(m, np.float64).T)
    return np.stack(out)


def _is_rig_layer(layer: Sdf.Layer | None) -> bool:
    return layer is not None and RIG_KEY in dict(layer.customLayerData)


def is_rig(stage: Usd.Stage) -> bool:
    """Whether ``stage`` is a rig written by :func:`write_rig` (its root layer says so)."""
    return _is_rig_layer(stage.GetRootLayer())


def rig_layers(paths) -> list[str]:
    """Those of the layer files ``paths`` that are rigs written by :func:`write_rig`."""
    return [os.fspath(p) for p in paths if _is_rig_layer(Sdf.Layer.FindOrOpen(os.fspath(p)))]


def read_rig_geometry(path_or_stage: PathOrStage, frames):
    """Skin, eyes and teeth of a rig at ``frames`` as pxr's UsdSkel poses them, for a preview:
    a :class:`~lw_usd.usd.shot_io.ShotGeometry` (normals None: the renderer makes them)."""
    from lw_usd.usd.shot_io import ShotGeometry, display_color

    stage = open_stage(path_or_stage)
    root = _find_root(stage)
    frames = np.asarray(frames, dtype=np.float64)
    world = np.asarray(UsdGeom.Xformable(root).ComputeLocalToWorldTransform(
        Usd.TimeCode.Default()), np.float64)
    meshes = []
    for prim in root.GetChildren():
        if not prim.IsA(UsdGeom.Mesh):
            continue
        mesh = UsdGeom.Mesh(prim)
        if prim.GetName() == SKIN_NAME:
            pts = compute_skin_points(stage, frames)
        else:
            p0 = np.asarray(mesh.GetPointsAttr().Get(), np.float64)
            xf = compute_part_transforms(stage, prim.GetName(), frames)      # column vectors
            pts = p0 @ xf[:, :3, :3].transpose(0, 2, 1) + xf[:, None, :3, 3]
        pts = pts @ world[:3, :3] + world[3, :3]
        meshes.append({"name": prim.GetName(), "points": pts.astype(np.float32),
                       "counts": np.asarray(mesh.GetFaceVertexCountsAttr().Get(), np.int32),
                       "indices": np.asarray(mesh.GetFaceVertexIndicesAttr().Get(), np.int32),
                       "colors": display_color(mesh, pts.shape[1]), "normals": None})
    return ShotGeometry(frames, meshes)


class PointCache:
    """The skin points of a point cache, read from its stage as they are asked for, so a long
    cache is never held in memory at once (a 10-minute 60 fps take of the default head is
    8 GB of points).

    ``cache[sel]`` is ``(b, n, 3)`` float32: the points at ``frames[sel]`` (a slice or
    indices); ``shape`` is ``(F, n, 3)``; ``np.asarray(cache)`` reads every frame.
    """

    def __init__(self, stage: Usd.Stage, attr: Usd.Attribute, frames: np.ndarray,
                 label: str) -> None:
        # the stage is kept: its objects do not keep it alive
        self._stage, self._attr, self.frames, self._label = stage, attr, frames, label
        self.dtype = np.dtype(np.float32)
        first = self._read(frames[0], None)
        self.shape = (len(frames), *first.shape)

    def _read(self, t: float, n: int | None) -> np.ndarray:
        with tf_errors(self._label):
            value = self._attr.Get(float(t))
        pts = np.asarray(value if value is not None else [], np.float32).reshape(-1, 3)
        if n is not None and len(pts) != n or n is None and len(pts) == 0:
            raise WrongLength(f"@{self._label}@ <{self._attr.GetPrimPath()}> "
                              f"\"{self._attr.GetName()}\": expected "
                              f"{n if n is not None else 'some'} points at time {float(t):g}, "
                              f"got {len(pts)}")
        return pts

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, sel) -> np.ndarray:
        times = np.atleast_1d(self.frames[sel])
        out = np.empty((len(times), *self.shape[1:]), np.float32)
        for k, t in enumerate(times.tolist()):
            out[k] = self._read(t, self.shape[1])
        return out

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        a = self[:]
        return a if dtype is None else a.astype(dtype)


def read_point_cache(path: str | os.PathLike, mesh_path: str | None = None) -> dict:
    """Time-sampled skin points of a point cache (e.g. a baked shot) for a weight solve.

    Parameters
    ----------
    mesh_path : the Mesh prim; default ``/<defaultPrim>/Skin``, else the only Mesh with
        time-sampled points

    Returns
    -------
    dict with ``fps``, ``frames (F,)`` (integer frames start..end, or the sample times) and
    ``points``, a :class:`PointCache` ``(F, n, 3)`` float32 (read as it is asked for)

    Raises
    ------
    MissingPrim (no such mesh), UsdError (a value clip, a chunk of a baked shot, missing or
    damaged: its frames would silently read as the rest pose), WrongLength (a frame with
    another number of points; raised when that frame is read)
    """
    from lw_usd.usd.shot_io import clip_problems

    stage = open_stage(path)
    label = layer_label(stage.GetRootLayer())
    bad = clip_problems(stage)
    if bad:
        raise UsdError(bad[0].message())
    with tf_errors(label):
        prim = None
        if mesh_path is not None:
            prim = stage.GetPrimAtPath(mesh_path)
        else:
            dp = stage.GetDefaultPrim()
            if dp and dp.GetChild(SKIN_NAME):
                prim = dp.GetChild(SKIN_NAME)
            else:
                found = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)
                         and UsdGeom.Mesh(p).GetPointsAttr().GetNumTimeSamples() > 1]
                prim = found[0] if len(found) == 1 else None
        if not prim or not prim.HasAttribute(UsdGeom.Tokens.points):
            raise MissingPrim(f"@{label}@ <{mesh_path or '/Head/Skin'}>: expected a Mesh with "
                              "time-sampled points, got none")
        attr = prim.GetAttribute(UsdGeom.Tokens.points)
        if stage.HasAuthoredTimeCodeRange():
            frames = np.arange(stage.GetStartTimeCode(), stage.GetEndTimeCode() + 0.5)
        else:
            frames = np.asarray(attr.GetTimeSamples() or [0.0], np.float64)
    return {"fps": float(stage.GetTimeCodesPerSecond()), "frames": frames,
            "points": PointCache(stage, attr, frames, label)}
