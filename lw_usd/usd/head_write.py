"""Writing a :class:`~lw_usd.face.model.Head` as a USD head asset.

Layout (docs/usd.md)::

    /Head                Xform, kind component, LwFaceAPI + LwBonesAPI
      Skin               Mesh, LwHierarchicalSplineAPI + LwLandmarksAPI (neutral tessellation,
                         displayColor per vertex: lips and mouth tinted)
      Muscles            Scope
        <Name>           BasisCurves, purpose guide, LwMuscleAPI
      EyeL, EyeR, ...    Mesh, LwPartAPI, displayColor
"""

from __future__ import annotations

import os

import numpy as np
from pxr import Kind, Sdf, Usd, UsdGeom, Vt

from lw_usd.errors import FaceError
from lw_usd.face.colors import SKIN_COLOR, skin_colors
from lw_usd.face.model import PART_BINDINGS, Bones, Head, MeshPart
from lw_usd.hbspline import evaluate_net, make_operators, make_tessellation, push_down
from lw_usd.muscles.model import Muscle
from lw_usd.usd.naming import make_prim_name, make_prim_path
from lw_usd.usd.schema import (
    BONES_API,
    FACE_API,
    LANDMARKS_API,
    MUSCLE_API,
    PART_API,
    SPLINE_API,
    attribute_spec,
)
from lw_usd.usd.stage_io import make_stage, pin_stage, save_stage, tf_errors

__all__ = ["write_head", "define_head", "define_skin", "define_muscle", "define_part",
           "set_skin_colors", "skin_color_primvar",
           "SKIN_NAME", "MUSCLES_NAME", "SKIN_COLOR", "MUSCLE_COLOR",
           "MUSCLE_CURVE_SAMPLES", "MUSCLE_CURVE_WIDTH"]

SKIN_NAME = "Skin"
MUSCLES_NAME = "Muscles"
#: display colours (linear RGB) for applications that show the asset without our plugin (the
#: skin's: SKIN_COLOR and the lips' tint of lw_usd.face.colors)
MUSCLE_COLOR = (0.75, 0.12, 0.1)
#: vertices of a drawn muscle line (attachment to insertion) and of a sphincter's ellipse
MUSCLE_CURVE_SAMPLES = (17, 48)
#: width of the drawn muscle guides, cm
MUSCLE_CURVE_WIDTH = 0.05


def write_head(head: Head, path: str | os.PathLike) -> UsdGeom.Xform:
    """Write ``head`` as a head asset file (format from the extension: .usda, .usdc, .usd).

    Stage metadata: upAxis Y, metersPerUnit 0.01, defaultPrim ``Head``, timeCodesPerSecond
    24, layer customData with the schema and tool versions. The file is written to a
    temporary file in the target folder and renamed into place; identical heads give
    byte-identical files.

    Returns
    -------
    UsdGeom.Xform
        The head prim on the in-memory stage whose root layer was saved (the returned
        object keeps that stage alive).

    Raises
    ------
    FaceError
        The head's arrays have the wrong shapes or values, or names collide.
    OutputError
        The file cannot be written.
    """
    stage = make_stage(path, default_prim="Head", generator="lw_usd.usd.write_head")
    xform = define_head(stage, head, "/Head")
    save_stage(stage, path)
    return pin_stage(xform, stage)


def define_head(stage: Usd.Stage, head: Head, prim_path: str | Sdf.Path = "/Head"
                ) -> UsdGeom.Xform:
    """Author ``head`` at ``prim_path`` on ``stage`` (any parent prims are defined as Xforms
    only if missing); see the module doc for the layout.

    Returns
    -------
    UsdGeom.Xform   the head prim
    """
    _check_head(head)
    path = make_prim_path(prim_path)
    label = stage.GetRootLayer().identifier
    with tf_errors(label):
        xform = UsdGeom.Xform.Define(stage, path)
        prim = xform.GetPrim()
        Usd.ModelAPI(prim).SetKind(Kind.Tokens.component)
        prim.AddAppliedSchema(FACE_API)
        prim.AddAppliedSchema(BONES_API)
        _set(prim, "lw:face:name", head.name)
        _set(prim, "lw:jaw:open", 0.0)
        _set(prim, "lw:neck:rotate", (0.0, 0.0, 0.0))
        _set(prim, "lw:gaze", (0.0, 0.0))
        _set_bones(prim, head.bones)
        ops = make_operators(head.surface)
        net = push_down(ops)[-1]
        define_skin(stage, path.AppendChild(SKIN_NAME), head, net=net)
        muscles_path = path.AppendChild(MUSCLES_NAME)
        UsdGeom.Scope.Define(stage, muscles_path)
        for muscle in head.muscles:
            define_muscle(stage, muscles_path.AppendChild(make_prim_name(muscle.name)), muscle,
                          head=head, net=net)
        for part in head.parts:
            define_part(stage, path.AppendChild(make_prim_name(part.name)), part)
    return xform


def define_skin(stage: Usd.Stage, path: Sdf.Path, head: Head, *,
                net: np.ndarray | None = None) -> UsdGeom.Mesh:
    """The Skin Mesh: neutral tessellation plus the hierarchy and landmark attributes.

    Parameters
    ----------
    net : (nu, nv, 3) float64, optional   the neutral finest net (computed when None)
    """
    hs = head.surface
    if net is None:
        net = push_down(make_operators(hs))[-1]
    tess = make_tessellation(hs, head.samples_per_patch)
    points, normals = tess.points_and_normals(net)
    points = np.ascontiguousarray(points, np.float32)
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(
        np.ascontiguousarray(tess.face_vertex_counts, np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(
        np.ascontiguousarray(tess.face_vertex_indices, np.int32)))
    mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(normals, np.float32)))
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateExtentAttr(UsdGeom.PointBased.ComputeExtent(Vt.Vec3fArray.FromNumpy(points)))
    st = tess.st
    set_skin_colors(mesh, st, hs.patch_dims)
    UsdGeom.PrimvarsAPI(mesh).CreatePrimvar(
        "st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex
    ).Set(Vt.Vec2fArray.FromNumpy(np.ascontiguousarray(st, np.float32)))
    prim = mesh.GetPrim()
    prim.AddAppliedSchema(SPLINE_API)
    prim.AddAppliedSchema(LANDMARKS_API)
    nu0, nv0 = hs.base_points.shape[:2]
    _set(prim, "lw:hbs:baseDims", (int(nu0), int(nv0)))
    _set(prim, "lw:hbs:levels", int(hs.levels))
    _set(prim, "lw:hbs:periodicU", bool(hs.periodic[0]))
    _set(prim, "lw:hbs:periodicV", bool(hs.periodic[1]))
    _set(prim, "lw:hbs:basePoints", Vt.Vec3dArray.FromNumpy(
        np.ascontiguousarray(hs.base_points.reshape(-1, 3), np.float64)))
    _set(prim, "lw:hbs:offsetLevels", Vt.IntArray.FromNumpy(
        np.ascontiguousarray(hs.offset_levels, np.int32)))
    _set(prim, "lw:hbs:offsetIndices", Vt.Vec2iArray.FromNumpy(
        np.ascontiguousarray(np.reshape(hs.offset_indices, (-1, 2)), np.int32)))
    _set(prim, "lw:hbs:offsets", Vt.Vec3dArray.FromNumpy(
        np.ascontiguousarray(np.reshape(hs.offset_values, (-1, 3)), np.float64)))
    _set(prim, "lw:hbs:samplesPerPatch", int(head.samples_per_patch))
    names = sorted(head.landmarks)
    uv = np.array([head.landmarks[n] for n in names], np.float64).reshape(-1, 2)
    _set(prim, "lw:landmark:names", Vt.TokenArray(names))
    _set(prim, "lw:landmark:uv", Vt.Vec2dArray.FromNumpy(np.ascontiguousarray(uv)))
    return mesh


def skin_color_primvar(colors: np.ndarray | None) -> tuple[Vt.Vec3fArray, str]:
    """The skin's ``displayColor`` value and interpolation for per-vertex ``colors``
    (:func:`lw_usd.face.colors.skin_colors`), or one skin colour when they are ``None``."""
    if colors is None:
        return Vt.Vec3fArray([SKIN_COLOR]), UsdGeom.Tokens.constant
    return (Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(colors, dtype=np.float32)),
            UsdGeom.Tokens.vertex)


def set_skin_colors(mesh: UsdGeom.Mesh, st: np.ndarray, patch_dims) -> None:
    """The skin's ``displayColor``: per vertex from its texture coordinates ``st`` (lips and
    mouth tinted), or one skin colour on a surface that is not the Langwidere torus."""
    value, interpolation = skin_color_primvar(skin_colors(st, patch_dims))
    mesh.CreateDisplayColorPrimvar(interpolation).Set(value)


def define_muscle(stage: Usd.Stage, path: Sdf.Path, muscle: Muscle, *, head: Head,
                  net: np.ndarray) -> UsdGeom.BasisCurves:
    """A muscle as a guide BasisCurves drawn on the neutral surface, with LwMuscleAPI.

    The curve is the (u, v) segment attachment -> insertion mapped onto the surface; a
    sphincter is the closed ellipse ``|p - F1| + |p - F2| = length * |F1 - F2|`` in (u, v).
    """
    hs = head.surface
    uv = _muscle_uv(muscle)
    dims = np.asarray(hs.patch_dims, np.float64)
    for axis in range(2):
        if not hs.periodic[axis]:
            uv[:, axis] = np.clip(uv[:, axis], 0.0, dims[axis])
    pts = evaluate_net(net, uv, periodic=hs.periodic, level=hs.levels - 1)
    points = Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(pts, np.float32))
    curves = UsdGeom.BasisCurves.Define(stage, path)
    curves.CreateTypeAttr(UsdGeom.Tokens.linear)
    curves.CreateWrapAttr(UsdGeom.Tokens.periodic if muscle.kind == "sphincter"
                          else UsdGeom.Tokens.nonperiodic)
    curves.CreateCurveVertexCountsAttr(Vt.IntArray([len(uv)]))
    curves.CreatePointsAttr(points)
    widths = Vt.FloatArray([MUSCLE_CURVE_WIDTH])
    curves.CreateWidthsAttr(widths)
    curves.SetWidthsInterpolation(UsdGeom.Tokens.constant)
    curves.CreateExtentAttr(UsdGeom.BasisCurves.ComputeExtent(points, widths))
    curves.CreatePurposeAttr(UsdGeom.Tokens.guide)
    curves.CreateDisplayColorAttr(Vt.Vec3fArray([MUSCLE_COLOR]))
    prim = curves.GetPrim()
    prim.AddAppliedSchema(MUSCLE_API)
    if make_prim_name(muscle.name) != muscle.name:
        _set(prim, "lw:muscle:name", muscle.name)
    _set(prim, "lw:muscle:kind", muscle.kind)
    _set(prim, "lw:muscle:contraction", muscle.contraction)
    _set(prim, "lw:muscle:level", int(muscle.level))
    _set(prim, "lw:muscle:attachmentLevel", int(muscle.attachment_level))
    _set(prim, "lw:muscle:attachment", tuple(float(x) for x in muscle.attachment))
    _set(prim, "lw:muscle:insertion", tuple(float(x) for x in muscle.insertion))
    _set(prim, "lw:muscle:angle", float(muscle.angle))
    _set(prim, "lw:muscle:width", float(muscle.width))
    _set(prim, "lw:muscle:length", float(muscle.length))
    _set(prim, "lw:muscle:skinThickness", float(muscle.skin_thickness))
    _set(prim, "lw:muscle:foci", Vt.Vec2dArray.FromNumpy(
        np.ascontiguousarray(muscle.foci, np.float64)))
    _set(prim, "lw:muscle:activation", 0.0)
    return curves


def define_part(stage: Usd.Stage, path: Sdf.Path, part: MeshPart) -> UsdGeom.Mesh:
    """A rigid part (eye, teeth) as a Mesh with vertex displayColor and LwPartAPI."""
    points = Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(part.points, np.float32))
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreatePointsAttr(points)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(
        np.ascontiguousarray(part.face_vertex_counts, np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(
        np.ascontiguousarray(part.face_vertex_indices, np.int32)))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateExtentAttr(UsdGeom.PointBased.ComputeExtent(points))
    color = mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex)
    color.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(part.colors, np.float32)))
    prim = mesh.GetPrim()
    prim.AddAppliedSchema(PART_API)
    if make_prim_name(part.name) != part.name:
        _set(prim, "lw:part:name", part.name)
    _set(prim, "lw:part:binding", part.binding)
    return mesh


def _muscle_uv(m: Muscle) -> np.ndarray:
    n_line, n_loop = MUSCLE_CURVE_SAMPLES
    if m.kind != "sphincter":
        t = np.linspace(0.0, 1.0, n_line)[:, None]
        return (1.0 - t) * m.attachment[None, :] + t * m.insertion[None, :]
    f1, f2 = m.foci
    centre = 0.5 * (f1 + f2)
    c = 0.5 * float(np.linalg.norm(f2 - f1))
    e = (f2 - f1) / (2.0 * c)
    perp = np.array([-e[1], e[0]])
    a = m.length * c
    b = c * np.sqrt(m.length ** 2 - 1.0)
    t = np.arange(n_loop) * (2.0 * np.pi / n_loop)
    return centre + np.cos(t)[:, None] * (a * e) + np.sin(t)[:, None] * (b * perp)


def _set(prim: Usd.Prim, name: str, value) -> Usd.Attribute:
    spec = attribute_spec(name)
    attr = prim.CreateAttribute(name, spec.type_name, False,
                                Sdf.VariabilityUniform if spec.uniform else Sdf.VariabilityVarying)
    if isinstance(value, (tuple, list)) and not spec.type_name.isArray:
        value = spec.type_name.type.pythonClass(*value)
    attr.Set(value)
    return attr


def _set_bones(prim: Usd.Prim, bones: Bones) -> None:
    _set(prim, "lw:bones:jawWeights", Vt.DoubleArray.FromNumpy(
        np.ascontiguousarray(np.ravel(bones.jaw_weights), np.float64)))
    _set(prim, "lw:bones:neckWeights", Vt.DoubleArray.FromNumpy(
        np.ascontiguousarray(np.ravel(bones.neck_weights), np.float64)))
    _set(prim, "lw:bones:jawPivot", tuple(float(x) for x in bones.jaw_pivot))
    _set(prim, "lw:bones:jawAxis", tuple(float(x) for x in bones.jaw_axis))
    _set(prim, "lw:bones:jawForward", float(bones.jaw_forward))
    _set(prim, "lw:bones:neckPivot", tuple(float(x) for x in bones.neck_pivot))
    _set(prim, "lw:bones:eyeCenters", Vt.Vec3dArray.FromNumpy(
        np.ascontiguousarray(np.reshape(bones.eye_centers, (-1, 3)), np.float64)))


def _shape_error(head: Head, what: str, expected, got) -> FaceError:
    return FaceError(f"head {head.name!r}: {what} expected {expected}, got {got}")


def _check_array(head: Head, what: str, value, shape: tuple, *, lo=None, hi=None) -> None:
    arr = np.asarray(value)
    if arr.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, arr.shape)):
        dims = ", ".join("n" if s is None else str(s) for s in shape)
        want = f"({dims},)" if len(shape) == 1 else f"({dims})"
        raise _shape_error(head, f'"{what}"', f"shape {want}", str(arr.shape))
    if arr.dtype.kind not in "biuf":
        raise _shape_error(head, f'"{what}"', "numbers", f"dtype {arr.dtype}")
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise _shape_error(head, f'"{what}"', "finite values", "NaN or infinity")
    if lo is not None and arr.size and (arr.min() < lo or arr.max() > hi):
        raise _shape_error(head, f'"{what}"', f"values in [{lo}, {hi}]",
                           f"[{arr.min():g}, {arr.max():g}]")


def _check_head(head: Head) -> None:
    """What USD cannot represent or what our readers would reject, as :class:`FaceError`."""
    if not isinstance(head, Head):
        raise FaceError(f"expected a lw_usd.face.Head, got {type(head).__name__}")
    grid = tuple(head.surface.base_points.shape[:2])
    b = head.bones
    _check_array(head, "bones.jaw_weights", b.jaw_weights, grid, lo=0.0, hi=1.0)
    _check_array(head, "bones.neck_weights", b.neck_weights, grid, lo=0.0, hi=1.0)
    for what in ("jaw_pivot", "jaw_axis", "neck_pivot"):
        _check_array(head, f"bones.{what}", getattr(b, what), (3,))
    _check_array(head, "bones.jaw_forward", b.jaw_forward, ())
    _check_array(head, "bones.eye_centers", b.eye_centers, (2, 3))
    spp = head.samples_per_patch
    if isinstance(spp, bool) or not isinstance(spp, (int, np.integer)) or not 1 <= spp <= 256:
        raise _shape_error(head, '"samples_per_patch"', "an integer in 1..256", repr(spp))
    for name, uv in head.landmarks.items():
        if not isinstance(name, str) or not name:
            raise _shape_error(head, "landmark name", "a non-empty string", repr(name))
        _check_array(head, f"landmarks[{name!r}]", uv, (2,))
    taken: dict[str, str] = {SKIN_NAME: "the skin", MUSCLES_NAME: "the muscles scope"}
    muscle_names: dict[str, str] = {}
    for m in head.muscles:
        if not isinstance(m, Muscle):
            raise _shape_error(head, "muscles", "Muscle objects", type(m).__name__)
        if not m.level < head.surface.levels or not m.attachment_level < head.surface.levels:
            raise _shape_error(head, f"muscle {m.name!r} level/attachment_level",
                               f"< {head.surface.levels} (levels)",
                               f"{m.level}/{m.attachment_level}")
        _claim(head, muscle_names, make_prim_name(m.name), f"muscle {m.name!r}")
    for p in head.parts:
        if not isinstance(p, MeshPart):
            raise _shape_error(head, "parts", "MeshPart objects", type(p).__name__)
        _claim(head, taken, make_prim_name(p.name), f"part {p.name!r}")
        if p.binding not in PART_BINDINGS:
            raise _shape_error(head, f'part {p.name!r} "binding"',
                               f"one of {', '.join(PART_BINDINGS)}", repr(p.binding))
        _check_array(head, f"part {p.name!r} points", p.points, (None, 3))
        n = len(np.asarray(p.points))
        _check_array(head, f"part {p.name!r} colors", p.colors, (n, 3), lo=0.0, hi=1.0)
        counts = np.asarray(p.face_vertex_counts)
        idx = np.asarray(p.face_vertex_indices)
        _check_array(head, f"part {p.name!r} face_vertex_counts", counts, (None,))
        _check_array(head, f"part {p.name!r} face_vertex_indices", idx, (int(counts.sum()),))
        if idx.size and (idx.min() < 0 or idx.max() >= n):
            raise _shape_error(head, f"part {p.name!r} face_vertex_indices",
                               f"indices in 0..{n - 1}", f"[{idx.min()}, {idx.max()}]")


def _claim(head: Head, taken: dict[str, str], prim_name: str, owner: str) -> None:
    if prim_name in taken:
        raise _shape_error(head, f"{owner} prim name {prim_name!r}", "a unique name",
                           f"the same name as {taken[prim_name]}")
    taken[prim_name] = owner
