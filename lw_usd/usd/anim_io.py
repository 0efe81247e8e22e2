"""Animation layers: time samples of muscle activations and pose over a head.

An animation layer holds only ``over`` prims with time samples (no defaults), so it composes
over any head built with the same anatomical muscle names::

    over "Head" {
        float lw:jaw:open.timeSamples = {0: 0, 1: 2.5, ...}
        float3 lw:neck:rotate.timeSamples = {...}
        float2 lw:gaze.timeSamples = {...}
        over "Muscles" { over "ZygomaticMajor_L" { float lw:muscle:activation.timeSamples = ... } }
        def SpatialAudio "Audio" { uniform asset filePath = @./line.wav@ ... }   # with audio
    }

A performance with audio also gets one UsdMedia ``SpatialAudio`` prim, ``<head>/Audio``
(a ``def`` inside the head's over, so it travels with the head when the layer is sublayered
or referenced through its defaultPrim): ``filePath`` relative to the layer,
``auralMode = "nonSpatial"``, ``playbackMode = "onceFromStartToEnd"``, ``startTime`` the
time code at which the file starts (``offset * fps``), ``endTime`` where it ends (its length
from the WAV header, clipped to the last frame; the last frame when the file cannot be read)
and ``mediaOffset`` seconds skipped when the sound starts before the first frame.
"""

from __future__ import annotations

import math
import os
import wave
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdMedia

from lw_usd.errors import AnimationError, FaceError, MissingAttribute, MissingPrim, NonFiniteValue
from lw_usd.usd.attrs import Context, read_attr, value_or_raise
from lw_usd.usd.head_read import find_heads
from lw_usd.usd.head_write import MUSCLES_NAME
from lw_usd.usd.naming import make_prim_name, make_prim_path
from lw_usd.usd.schema import MUSCLE_API, applied_schemas, attribute_spec
from lw_usd.usd.stage_io import (
    PathOrStage,
    layer_label,
    make_stage,
    open_stage,
    pin_stage,
    save_stage,
    tf_errors,
)

__all__ = ["write_animation", "read_animation", "unknown_muscles", "POSE_ATTRIBUTES",
           "ACTIVATION", "AUDIO_NAME"]

#: pose attribute of each performance key, and its per-frame shape
POSE_ATTRIBUTES = {"jaw": ("lw:jaw:open", ()), "neck": ("lw:neck:rotate", (3,)),
                   "gaze": ("lw:gaze", (2,))}
ACTIVATION = "lw:muscle:activation"
#: name of the SpatialAudio child of the head
AUDIO_NAME = "Audio"

_ALL = Usd.PrimAllPrimsPredicate


def _field(obj, key: str, default=None):
    if isinstance(obj, Mapping):
        return obj.get(key, default)
    return getattr(obj, key, default)


def _array(value, shape: tuple, what: str, *, lo=None, hi=None) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64) if value is not None else None
    if arr is None or arr.shape != shape:
        got = "nothing" if arr is None else f"shape {arr.shape}"
        raise AnimationError(f"performance {what}: expected shape {shape}, got {got}")
    if not np.all(np.isfinite(arr)):
        raise AnimationError(f"performance {what}: expected finite values, got NaN or infinity")
    if lo is not None and arr.size and (arr.min() < lo or arr.max() > hi):
        raise AnimationError(f"performance {what}: expected values in [{lo:g}, {hi:g}], got "
                             f"[{arr.min():g}, {arr.max():g}]")
    return arr


def write_animation(performance_like, path: str | os.PathLike,
                    head_prim: str | Sdf.Path = "/Head") -> Usd.Prim:
    """Write an animation layer: time samples of activations and pose over ``head_prim``.

    Parameters
    ----------
    performance_like : mapping or object with
        ``fps`` (float > 0), ``frames (F,)`` time codes (strictly increasing),
        ``muscles {name: (F,)}`` activations in [0, 1], ``jaw (F,)`` degrees,
        ``neck (F, 3)`` degrees, ``gaze (F, 2)`` degrees (``jaw``, ``neck``, ``gaze`` may be
        None or absent: not animated), optionally ``audio``: an ``AudioRef`` or mapping with
        ``path`` (absolute, or relative to the layer's folder) and ``offset`` (seconds on
        the performance clock where the file starts), written as ``<head>/Audio``.
    path : str or os.PathLike   .usda, .usdc or .usd
    head_prim : the head's prim path in the stages this layer will compose into

    Layer metadata: timeCodesPerSecond = framesPerSecond = fps, startTimeCode = first
    frame, endTimeCode = last frame, upAxis Y, metersPerUnit 0.01, defaultPrim = the head's
    root prim, the langwidere version customData. Values are stored as float.

    Returns
    -------
    Usd.Prim   the head ``over`` on the in-memory stage whose root layer was saved (the
               returned object keeps that stage alive).

    Raises
    ------
    AnimationError (bad performance), FaceError (muscle names collide), OutputError
    """
    fps = _field(performance_like, "fps")
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise AnimationError(f"performance fps: expected a number, got {fps!r}") from None
    if not math.isfinite(fps) or fps <= 0:
        raise AnimationError(f"performance fps: expected a finite number > 0, got {fps}")
    frames_in = _field(performance_like, "frames")
    if frames_in is None or np.ndim(frames_in) != 1:
        got = "nothing" if frames_in is None else f"shape {np.shape(frames_in)}"
        raise AnimationError(f"performance frames: expected shape (F,), got {got}")
    frames = _array(frames_in, (np.size(frames_in),), "frames")
    if frames.size == 0:
        raise AnimationError("performance frames: expected at least one frame, got none")
    if frames.size > 1 and not np.all(np.diff(frames) > 0):
        raise AnimationError("performance frames: expected strictly increasing time codes")
    n = frames.size
    muscles = _field(performance_like, "muscles") or {}
    if not isinstance(muscles, Mapping):
        raise AnimationError(f"performance muscles: expected a mapping name -> (F,), got "
                             f"{type(muscles).__name__}")
    by_prim: dict[str, tuple[str, np.ndarray]] = {}
    for name in sorted(muscles):
        values = _array(muscles[name], (n,), f"muscle {name!r}", lo=0.0, hi=1.0)
        prim_name = make_prim_name(name)
        if prim_name in by_prim:
            raise FaceError(f"performance muscles {by_prim[prim_name][0]!r} and {name!r}: "
                            f"expected distinct prim names, got {prim_name!r} for both")
        by_prim[prim_name] = (name, values)
    audio = _audio_fields(_field(performance_like, "audio"))
    pose = {}
    for key, (attr_name, shape) in POSE_ATTRIBUTES.items():
        value = _field(performance_like, key)
        if value is not None:
            pose[attr_name] = _array(value, (n, *shape), key)
    head = make_prim_path(head_prim)
    root = head.GetPrefixes()[0]
    stage = make_stage(path, default_prim=root.name, generator="lw_usd.usd.write_animation",
                       time_codes_per_second=fps)
    layer = stage.GetRootLayer()
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(float(frames[0]))
    stage.SetEndTimeCode(float(frames[-1]))
    times = [float(t) for t in frames]
    with tf_errors(os.fspath(path)):
        head_spec = Sdf.CreatePrimInLayer(layer, head)
        for attr_name, values in pose.items():
            _samples(head_spec, attr_name, times, values)
        if by_prim:
            scope = Sdf.CreatePrimInLayer(layer, head.AppendChild(MUSCLES_NAME))
            for prim_name, (_, values) in by_prim.items():
                spec = Sdf.CreatePrimInLayer(layer, scope.path.AppendChild(prim_name))
                _samples(spec, ACTIVATION, times, values)
        if audio is not None:
            _write_audio(head_spec, audio, path, fps, times)
    save_stage(stage, path)
    return pin_stage(stage.GetPrimAtPath(head), stage)


_GF = {(): float, (2,): Gf.Vec2f, (3,): Gf.Vec3f}


def _audio_fields(audio) -> tuple[str, float] | None:
    if audio is None:
        return None
    path, offset = _field(audio, "path"), _field(audio, "offset", 0.0)
    if not isinstance(path, str | os.PathLike) or not os.fspath(path):
        raise AnimationError(f"performance audio path: expected a file path, got {path!r}")
    try:
        offset = float(offset)
    except (TypeError, ValueError):
        raise AnimationError(f"performance audio offset: expected seconds, got {offset!r}"
                             ) from None
    if not math.isfinite(offset):
        raise AnimationError(f"performance audio offset: expected a finite number, got {offset}")
    return os.fspath(path), offset


def _asset_path(path: str, layer_path: str | os.PathLike) -> str:
    """``path`` (absolute, or relative to the layer's folder) as a layer-relative asset."""
    if os.path.isabs(path):
        try:
            path = os.path.relpath(path, Path(os.fspath(layer_path)).absolute().parent)
        except ValueError:  # another drive
            return Path(path).as_posix()
    rel = Path(os.path.normpath(path)).as_posix()
    return rel if rel.startswith("../") else f"./{rel}"


def _wav_seconds(path: Path) -> float | None:
    try:
        with wave.open(str(path), "rb") as w:
            return w.getnframes() / float(w.getframerate())
    except (OSError, EOFError, wave.Error, ZeroDivisionError):
        return None


def _write_audio(head_spec: Sdf.PrimSpec, audio: tuple[str, float], layer_path,
                 fps: float, times: list[float]) -> None:
    """``def SpatialAudio "Audio"`` under the head, its sound starting at ``offset`` s."""
    path, offset = audio
    asset = _asset_path(path, layer_path)
    start = round(offset * fps, 6)
    media = 0.0
    if start < times[0]:  # starts before the first frame: skip into the file
        start, media = times[0], round(times[0] / fps - offset, 9)
    file = Path(Path(os.fspath(layer_path)).absolute().parent, asset)
    seconds = _wav_seconds(file)
    end = times[-1] if seconds is None else min(times[-1], round(
        (offset + seconds) * fps, 6))
    end = max(end, start)
    spec = Sdf.PrimSpec(head_spec, AUDIO_NAME, Sdf.SpecifierDef, "SpatialAudio")
    names = Sdf.ValueTypeNames
    values = [("filePath", names.Asset, Sdf.AssetPath(asset)),
              ("auralMode", names.Token, UsdMedia.Tokens.nonSpatial),
              ("playbackMode", names.Token, UsdMedia.Tokens.onceFromStartToEnd),
              ("startTime", names.TimeCode, Sdf.TimeCode(start)),
              ("endTime", names.TimeCode, Sdf.TimeCode(end))]
    if media:
        values.append(("mediaOffset", names.Double, media))
    for name, type_name, value in values:
        attr = Sdf.AttributeSpec(spec, name, type_name, Sdf.VariabilityUniform)
        attr.default = value


def _samples(prim_spec: Sdf.PrimSpec, name: str, times: list[float], values: np.ndarray) -> None:
    spec = attribute_spec(name)
    attr = Sdf.AttributeSpec(prim_spec, name, spec.type_name)
    layer, path = prim_spec.layer, attr.path
    vals = np.asarray(values, np.float32) + np.float32(0.0)  # no -0 in the layer
    make = _GF[vals.shape[1:]]
    if vals.ndim == 1:
        for t, v in zip(times, vals.tolist()):
            layer.SetTimeSample(path, t, v)
    else:
        for t, row in zip(times, vals.tolist()):
            layer.SetTimeSample(path, t, make(*row))


def read_animation(stage: PathOrStage, head_prim: str | Sdf.Path | None = None,
                   frames=None) -> dict:
    """Activations and pose of a head over a frame range, at once.

    Parameters
    ----------
    stage : Usd.Stage or a file path (an animation layer alone, or a shot composing one)
    head_prim : the head prim; default the only prim with LwFaceAPI, else ``/Head``
    frames : (F,) time codes; default every integer frame from startTimeCode to endTimeCode
        (or the union of the authored sample times when the stage has no time range)

    Returns
    -------
    dict with ``fps`` (timeCodesPerSecond), ``frames (F,) float64``,
    ``muscles {name: (F,) float64}`` for every muscle prim under ``<head>/Muscles``,
    ``jaw (F,)``, ``neck (F, 3)``, ``gaze (F, 2)`` (float64 of the stored float values;
    schema defaults where unauthored), and ``audio``: None, or for the first SpatialAudio
    child of the head with a ``filePath`` ``{"path": absolute file path, "asset": the
    authored asset path, "offset": seconds where the file starts (startTime / fps -
    mediaOffset), "prim": path}``.

    An attribute whose value comes from plain time samples in one layer, at identity offset
    and without value clips, is read from that layer in one call (frames between samples
    still ask the stage); anything else asks the composed stage at every frame. Both give
    the same bits.

    Raises
    ------
    FileNotFound, NotUsdFile, CompositionError, MissingPrim, WrongType, NonFiniteValue
    """
    stage = open_stage(stage)
    label = layer_label(stage.GetRootLayer())
    with tf_errors(label):
        head = _find_anim_head(stage, head_prim)
        muscles = _muscle_prims(head)
        attrs = [head.GetAttribute(a) for a, _ in POSE_ATTRIBUTES.values()]
        attrs += [m.GetAttribute(ACTIVATION) for m in muscles.values()]
        times = _frames(stage, frames, [a for a in attrs if a])
        out = {"fps": float(stage.GetTimeCodesPerSecond()), "frames": times}
        fast = not _has_clips([head, *muscles.values()])
        for key, (attr_name, shape) in POSE_ATTRIBUTES.items():
            out[key] = _read_series(stage, head, attr_name, times, shape, fast)
        out["muscles"] = {name: _read_series(stage, prim, ACTIVATION, times, (), fast)
                          for name, prim in muscles.items()}
        out["audio"] = _read_audio(stage, head)
    return out


def _read_audio(stage: Usd.Stage, head: Usd.Prim) -> dict | None:
    for prim in head.GetFilteredChildren(_ALL):
        if not prim.IsA(UsdMedia.SpatialAudio):
            continue
        sound = UsdMedia.SpatialAudio(prim)
        attr = sound.GetFilePathAttr()
        value = attr.Get()
        asset = value.path if value else ""
        if not asset:  # a sound prim without a sound is no audio reference
            continue
        resolved = value.resolvedPath
        if not resolved:  # missing file: anchor to the layer that authored it
            layer = next((s.layer for s in attr.GetPropertyStack() if s.HasDefaultValue()),
                         None)
            resolved = layer.ComputeAbsolutePath(asset) if layer else asset
        start = float(sound.GetStartTimeAttr().Get().GetValue())
        media = float(sound.GetMediaOffsetAttr().Get() or 0.0)
        return {"path": os.path.normpath(resolved), "asset": asset,
                "offset": start / float(stage.GetTimeCodesPerSecond()) - media,
                "prim": str(prim.GetPath())}
    return None


def _find_anim_head(stage: Usd.Stage, head_prim) -> Usd.Prim:
    label = layer_label(stage.GetRootLayer())
    if head_prim is not None:
        path = make_prim_path(head_prim)
        prim = stage.GetPrimAtPath(path)
        if not prim:
            raise MissingPrim(f"@{label}@ <{path}>: expected a head prim, got no such prim")
        return prim
    heads = find_heads(stage)
    if len(heads) == 1:
        return stage.GetPrimAtPath(heads[0])
    prim = stage.GetPrimAtPath("/Head")
    if len(heads) > 1 or not prim:
        got = ", ".join(f"<{p}>" for p in heads) if heads else "none"
        raise MissingPrim(f"@{label}@: expected one head prim (LwFaceAPI, or </Head>), "
                          f"got {got}; choose one with head_prim")
    return prim


def unknown_muscles(head: Usd.Prim) -> list[tuple[str, str]]:
    """``(name, layer path)`` of what an animation drives under ``<head>/Muscles`` that is not
    one of the head's muscles (no ``LwMuscleAPI``: a misspelt name, or another rig's), with
    the strongest layer that drives it; the bake and the rig ignore them."""
    out = []
    for name, prim in _muscle_prims(head).items():
        if MUSCLE_API in applied_schemas(prim):
            continue
        attr = prim.GetAttribute(ACTIVATION)
        stack = attr.GetPropertyStack(Usd.TimeCode.Default()) if attr else []
        out.append((name, stack[0].layer.realPath if stack else ""))
    return sorted(out)


def _muscle_prims(head: Usd.Prim) -> dict[str, Usd.Prim]:
    scope = head.GetChild(MUSCLES_NAME)
    out: dict[str, Usd.Prim] = {}
    if not scope:
        return out
    for prim in scope.GetFilteredChildren(_ALL):
        if MUSCLE_API not in applied_schemas(prim) and not prim.HasAttribute(ACTIVATION):
            continue
        name_attr = prim.GetAttribute("lw:muscle:name")
        name = (name_attr.Get() if name_attr else "") or prim.GetName()
        out[name] = prim
    return out


def _frames(stage: Usd.Stage, frames, attrs: list[Usd.Attribute]) -> np.ndarray:
    if frames is not None:
        arr = np.asarray(frames, np.float64).reshape(-1)
        if not np.all(np.isfinite(arr)):
            raise AnimationError("frames: expected finite time codes, got NaN or infinity")
        return arr
    if stage.HasAuthoredTimeCodeRange():
        a, b = stage.GetStartTimeCode(), stage.GetEndTimeCode()
        return np.arange(math.ceil(a), math.floor(b) + 1, dtype=np.float64)
    times = sorted({t for a in attrs for t in a.GetTimeSamples()})
    return np.array(times if times else [0.0], np.float64)


def _read_series(stage: Usd.Stage, prim: Usd.Prim, name: str, times: np.ndarray,
                 shape: tuple, fast: bool = True) -> np.ndarray:
    """``name`` of ``prim`` at ``times``, ``(F, *shape) float64``; ``fast``: the layer fast
    path may answer (see :func:`_layer_samples`), else every frame asks the stage."""
    attr = prim.GetAttribute(name)
    first = Usd.TimeCode(float(times[0])) if len(times) else Usd.TimeCode.Default()
    value = value_or_raise(read_attr(Context(stage, first), prim, name))
    if not (attr and attr.HasAuthoredValue()):
        return np.broadcast_to(np.asarray(value, np.float64), (len(times), *shape)).copy()
    out = _layer_samples(attr, times, shape) if fast else None
    if out is None or (len(times) and not np.array_equal(
            out[0], np.asarray(value, np.float64).reshape(shape))):
        out = _composed_samples(attr, times, shape)
    if out.dtype == object:                   # a value block: no value at some times
        i = next(j for j, x in enumerate(out) if x is None)
        raise MissingAttribute(f"{Context(stage).at(attr, name)}: has no value at time "
                               f"{times[i]:g} (blocked); block the whole attribute or "
                               "author a value there")
    finite = np.all(np.isfinite(out.reshape(len(times), -1)), axis=1)
    if not finite.all():
        i = int(np.flatnonzero(~finite)[0])
        ctx = Context(stage)
        raise NonFiniteValue(f"{ctx.at(attr, name)}: expected finite values, got "
                             f"{out[i].tolist()} at time {times[i]:g}")
    return out


def _composed_samples(attr: Usd.Attribute, times: np.ndarray, shape: tuple,
                      out: np.ndarray | None = None, which: np.ndarray | None = None
                      ) -> np.ndarray:
    """``attr``'s composed values at ``times`` (rows ``which`` of ``out`` only, when given):
    the exact path, one ``UsdAttributeQuery.Get`` per time."""
    query = Usd.AttributeQuery(attr)
    if out is None:
        values = [query.Get(t) for t in times.tolist()]
        if any(v is None for v in values):     # blocked at some times: the caller says where
            return np.array(values, dtype=object)
        return np.array(values, np.float64).reshape(len(times), *shape)
    for i in which.tolist():
        out[i] = query.Get(float(times[i]))
    return out


#: Python types of the stored values the layer fast path reads, per shape
_PLAIN = {(): float, (2,): Gf.Vec2f, (3,): Gf.Vec3f}
#: the fast path reads every stored sample (~0.3-1 us each) where the composed path queries
#: each frame (~2 us): it pays when the frames are at least this share of the samples
_FAST_MIN_SHARE = 0.25


def _has_clips(prims: list[Usd.Prim]) -> bool:
    """Whether value clips are authored on any of ``prims`` or their ancestors (clips can
    take over an attribute's value at some times: the fast path then stays off)."""
    seen: set = set()
    for prim in prims:
        while prim and not prim.IsPseudoRoot() and prim.GetPath() not in seen:
            seen.add(prim.GetPath())
            if prim.HasAuthoredMetadata("clips") or prim.HasAuthoredMetadata("clipSets"):
                return True
            prim = prim.GetParent()
    return False


def _value_spec(attr: Usd.Attribute) -> Sdf.AttributeSpec | None:
    """The one spec whose plain time samples are ``attr``'s value at every time, or None.

    Only when value resolution takes time samples (not a default, block, spline or value
    clip), from the strongest spec with a value opinion, with no time mapping to the stage
    (identity layer offset), of the attribute's composed type."""
    if attr.GetResolveInfo().GetSource() != Usd.ResolveInfoSourceTimeSamples:
        return None
    for spec, offset in attr.GetPropertyStackWithLayerOffsets():
        if not (spec.HasInfo("timeSamples") or spec.HasInfo("default")
                or spec.HasInfo("spline")):
            continue  # no value opinion here: a weaker spec decides
        ok = (spec.HasInfo("timeSamples") and offset.IsIdentity()
              and spec.layer.GetNumTimeSamplesForPath(spec.path) > 0
              and spec.typeName == attr.GetTypeName())
        return spec if ok else None
    return None


def _layer_samples(attr: Usd.Attribute, times: np.ndarray, shape: tuple) -> np.ndarray | None:
    """Fast path of :func:`_composed_samples`, bitwise equal to it, or None when it does not
    apply (see :func:`_value_spec`).

    At a time that has a sample the composed value is that stored sample; before the first
    and after the last sample it is held at the first and the last. Only times between two
    samples (interpolated under the stage's interpolation type) go through the composed
    stage."""
    spec = _value_spec(attr)
    kind = _PLAIN.get(shape)
    if spec is None or kind is None:
        return None
    layer, path = spec.layer, spec.path
    if _FAST_MIN_SHARE * layer.GetNumTimeSamplesForPath(path) > len(times):
        return None  # a few frames of a long animation: the per-frame queries are cheaper
    if shape == ():
        samples = spec.GetInfo("timeSamples")             # {time: float}, in one call
        stored, values = list(samples), list(samples.values())
    else:
        stored = layer.ListTimeSamplesForPath(path)
        query = layer.QueryTimeSample
        values = [query(path, t) for t in stored]
    if set(map(type, values)) != {kind}:   # blocks, other types: the exact path
        return None
    keys = np.array(stored, np.float64)
    if not np.all(keys[1:] > keys[:-1]):  # pragma: no cover - Sdf keeps samples sorted
        return None
    n = len(times)
    idx = np.minimum(np.searchsorted(keys, times), len(keys) - 1)
    hit = keys[idx] == times
    row = np.where(hit, idx, np.where(times < keys[0], 0, len(keys) - 1))
    use = hit | (times < keys[0]) | (times > keys[-1])   # a sample, or held at an end
    table = np.array(values, np.float64).reshape(len(keys), *shape)
    out = np.empty((n, *shape), np.float64)
    out[use] = table[row[use]]
    if not use.all():
        _composed_samples(attr, times, shape, out, np.flatnonzero(~use))
    return out
