"""``lw info``: a JSON-ready summary of what a stage holds (heads, muscles, animation)."""

from __future__ import annotations

import os
from collections import Counter

import numpy as np
from pxr import Usd, UsdGeom

from lw_usd.usd.anim_io import ACTIVATION, POSE_ATTRIBUTES
from lw_usd.usd.head_read import find_heads
from lw_usd.usd.head_write import MUSCLES_NAME, SKIN_NAME
from lw_usd.usd.schema import (
    GENERATOR_KEY,
    MUSCLE_API,
    PART_API,
    TOOL_VERSION_KEY,
    VERSION_KEY,
    applied_schemas,
)
from lw_usd.usd.stage_io import layer_label, open_stage, tf_errors

__all__ = ["describe_stage"]

_ALL = Usd.TraverseInstanceProxies(Usd.PrimAllPrimsPredicate)


def _get(prim: Usd.Prim, name: str):
    attr = prim.GetAttribute(name)
    return attr.Get() if attr else None


def describe_stage(path: str | os.PathLike | Usd.Stage) -> dict:
    """Summarize a stage for ``lw info``; works on partial or invalid heads too.

    Returns
    -------
    dict with ``file``, ``schemaVersion`` (None when unrecorded), ``upAxis``,
    ``metersPerUnit``, ``timeCodesPerSecond``, ``framesPerSecond``, ``frameRange``
    ([start, end] or None), ``heads`` (one dict per head: ``prim``, ``name``,
    ``baseDims``, ``levels``, ``periodic``, ``offsetsPerLevel`` (list, level 0 first),
    ``offsetCount``, ``samplesPerPatch``, ``meshPoints``, ``meshFaces``, ``muscles``
    {kind: [names]}, ``muscleCount``, ``landmarks``, ``parts``) and ``animation``
    (``muscles``: names with activation samples, ``pose``: animated pose attributes,
    ``timeSampledAttributes``, ``sampleRange``), ``generator`` (the ``lw`` stage that wrote
    the root layer, or None), ``rig`` (a rig ``lw blendshapes`` wrote, else None: ``set``,
    ``shapes``, ``correctives``, ``inbetweens``, ``tolerance`` cm, the ``head``, ``anims`` or
    ``cache`` it was made from) and ``bake`` (a shot ``lw bake`` wrote, else None: ``form``,
    ``toolVersion``, ``key``, ``frames`` baked, ``chunks``: the chunk files its value clips
    stitch, 0 when the samples are in the root layer).

    Raises
    ------
    FileNotFound, NotUsdFile, CompositionError, ValueOutOfRange (newer schema version)
    """
    stage = open_stage(path)
    with tf_errors(layer_label(stage.GetRootLayer())):
        versions = [layer.customLayerData.get(VERSION_KEY) for layer in stage.GetUsedLayers()]
        versions = [v for v in versions if isinstance(v, int)]
        ranged = stage.HasAuthoredTimeCodeRange()
        root = dict(stage.GetRootLayer().customLayerData or {})
        return {
            "file": layer_label(stage.GetRootLayer()),
            "schemaVersion": max(versions) if versions else None,
            "upAxis": str(UsdGeom.GetStageUpAxis(stage)),
            "metersPerUnit": float(UsdGeom.GetStageMetersPerUnit(stage)),
            "timeCodesPerSecond": float(stage.GetTimeCodesPerSecond()),
            "framesPerSecond": float(stage.GetFramesPerSecond()),
            "frameRange": [stage.GetStartTimeCode(), stage.GetEndTimeCode()] if ranged else None,
            "heads": [_describe_head(stage.GetPrimAtPath(p)) for p in find_heads(stage)],
            "animation": _describe_animation(stage),
            "generator": root.get(GENERATOR_KEY),
            "bake": _describe_bake(stage, root),
            "rig": _describe_rig(stage, root),
        }


def _describe_bake(stage: Usd.Stage, data: dict) -> dict | None:
    """``data``: the root layer's custom data."""
    if data.get(GENERATOR_KEY) != "lw bake":
        return None
    head = stage.GetDefaultPrim()
    skin = head.GetChild(SKIN_NAME) if head else None
    points = skin.GetAttribute(UsdGeom.Tokens.points) if skin else None
    clips = Usd.ClipsAPI(head).GetClipAssetPaths() if head else None
    from lw_usd.usd.shot_io import clip_problems

    return {
        "form": data.get("langwidere:form"),
        "toolVersion": data.get(TOOL_VERSION_KEY),
        "key": data.get("langwidere:bakeKey"),
        "frames": points.GetNumTimeSamples() if points else 0,
        "chunks": len(clips) if clips else 0,
        # chunk files missing or damaged (their frames are not in the shot): lw bake again
        "chunksUnreadable": len(clip_problems(stage)) if clips else 0,
    }


def _describe_rig(stage: Usd.Stage, data: dict) -> dict | None:
    """A blend-shape rig ``lw blendshapes`` wrote (``data``: the root layer's custom data):
    its options and what it has, else None."""
    from pxr import UsdSkel

    from lw_usd.usd.rig_io import RIG_KEY

    info = data.get(RIG_KEY)
    if not isinstance(info, dict):
        return None
    shapes = correctives = inbetweens = 0
    root = stage.GetDefaultPrim()
    skin = root.GetChild(SKIN_NAME) if root else None
    for prim in skin.GetChildren() if skin else ():
        if not prim.IsA(UsdSkel.BlendShape):
            continue
        if prim.GetCustomDataByKey("langwidere:drivers"):
            correctives += 1
        else:
            shapes += 1
        inbetweens += len(UsdSkel.BlendShape(prim).GetInbetweens())
    return {"set": info.get("set"), "shapes": shapes, "correctives": correctives,
            "inbetweens": inbetweens, "tolerance": info.get("tolerance"),
            "head": info.get("head"), "anims": info.get("anims") or None,
            "cache": info.get("cache") or None}


def _safe(fn, default=None):
    """``fn()``, or ``default`` when the authored data has an unexpected type or shape."""
    try:
        return fn()
    except (TypeError, ValueError, OverflowError, IndexError, AttributeError):
        return default


def _describe_head(prim: Usd.Prim) -> dict:
    skin = prim.GetChild(SKIN_NAME)
    get = (lambda name: _get(skin, name)) if skin else (lambda name: None)
    levels = _safe(lambda: int(get("lw:hbs:levels")))
    olv = _safe(lambda: [int(k) for k in get("lw:hbs:offsetLevels")])
    per_level = None
    if olv is not None and levels is not None and 0 < levels <= 16:
        counts = Counter(olv)
        per_level = [counts.get(k, 0) for k in range(levels)]
    muscles: dict[str, list[str]] = {}
    scope = prim.GetChild(MUSCLES_NAME)
    for m in scope.GetFilteredChildren(_ALL) if scope else []:
        if MUSCLE_API in applied_schemas(m):
            kind = str(_get(m, "lw:muscle:kind") or "unknown")
            muscles.setdefault(kind, []).append(str(_get(m, "lw:muscle:name") or m.GetName()))
    parts = [p.GetName() for p in prim.GetFilteredChildren(_ALL)
             if PART_API in applied_schemas(p)]
    return {
        "prim": str(prim.GetPath()),
        "name": str(_get(prim, "lw:face:name") or ""),
        "baseDims": _safe(lambda: [int(d) for d in get("lw:hbs:baseDims")][:2]),
        "levels": levels,
        "periodic": None if not skin else [get("lw:hbs:periodicU") is not False,
                                           get("lw:hbs:periodicV") is not False],
        "offsetsPerLevel": per_level,
        "offsetCount": None if olv is None else len(olv),
        "samplesPerPatch": _safe(lambda: int(get("lw:hbs:samplesPerPatch"))),
        "meshPoints": _safe(lambda: len(get("points"))),
        "meshFaces": _safe(lambda: len(get("faceVertexCounts"))),
        "muscles": {k: sorted(v) for k, v in sorted(muscles.items())},
        "muscleCount": sum(len(v) for v in muscles.values()),
        "landmarks": _safe(lambda: sorted(str(n) for n in get("lw:landmark:names")), []),
        "parts": parts,
    }


def _describe_animation(stage: Usd.Stage) -> dict:
    pose_names = {a for a, _ in POSE_ATTRIBUTES.values()}
    muscles, pose, count, lo, hi = set(), set(), 0, np.inf, -np.inf
    for prim in Usd.PrimRange(stage.GetPseudoRoot(), _ALL):
        for attr in prim.GetAuthoredAttributes():
            n = attr.GetNumTimeSamples()
            if not n:
                continue
            count += 1
            times = attr.GetTimeSamples()
            lo, hi = min(lo, times[0]), max(hi, times[-1])
            name = attr.GetName()
            if name == ACTIVATION:
                muscles.add(_get(prim, "lw:muscle:name") or prim.GetName())
            elif name in pose_names:
                pose.add(name)
    return {"muscles": sorted(muscles), "pose": sorted(pose), "timeSampledAttributes": count,
            "sampleRange": [float(lo), float(hi)] if count else None}
