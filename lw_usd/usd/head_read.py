"""Reading a :class:`~lw_usd.face.model.Head` back from any stage that composes one.

:func:`check_head` is the single description of what a valid head is: a generator that
yields every problem (one of our errors, with file, prim, attribute, expected and got) and
returns the :class:`Head` when there is none. :func:`read_head` raises the first problem;
:func:`lw_usd.usd.validate_stage` reports them all.
"""

from __future__ import annotations

import numpy as np
from pxr import Sdf, Usd, UsdGeom

from lw_usd.errors import (
    InconsistentDimensions,
    IndexOutOfRange,
    LangwidereError,
    MissingPrim,
    UsdError,
    ValueOutOfRange,
    WrongType,
)
from lw_usd.face.model import Bones, Head, MeshPart
from lw_usd.hbspline import make_hierarchy
from lw_usd.muscles.model import coincide, make_muscle
from lw_usd.usd.attrs import (
    Checks,
    Context,
    Tally,
    check_indices,
    check_range,
    fail,
    read_attr,
    value_or_raise,
)
from lw_usd.usd.head_write import MUSCLES_NAME, SKIN_NAME
from lw_usd.usd.naming import make_prim_path
from lw_usd.usd.schema import FACE_API, MUSCLE_API, PART_API, SPLINE_API, applied_schemas
from lw_usd.usd.stage_io import PathOrStage, file_label, layer_label, open_stage, tf_errors

__all__ = ["read_head", "find_heads", "find_head", "check_head", "level_grid",
           "MAX_LEVELS", "MAX_SAMPLES_PER_PATCH"]

#: the most levels a hierarchy may have (as lw_usd.hbspline.make_hierarchy)
MAX_LEVELS = 8
#: the densest tessellation a head may ask for (18 x 4 base: 4608 x 1024 vertices)
MAX_SAMPLES_PER_PATCH = 256

_PREDICATE = Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)


def read_head(path_or_stage: PathOrStage, prim_path: str | Sdf.Path | None = None) -> Head:
    """Read the head at ``prim_path`` (default: the only prim with LwFaceAPI).

    Works on any stage that composes a head: the asset itself, a shot that sublayers or
    references it, a variant, a head placed under another prim.

    Raises
    ------
    FileNotFound, NotUsdFile, CompositionError, MissingPrim, MissingAttribute, WrongType,
    WrongLength, NonFiniteValue, IndexOutOfRange, UnknownToken, InconsistentDimensions,
    ValueOutOfRange
        Each names @file@, <prim>, "attribute" and says what was expected and got.
    """
    stage = open_stage(path_or_stage)
    with tf_errors(layer_label(stage.GetRootLayer())):
        prim = find_head(stage, prim_path)
        return value_or_raise(check_head(Context(stage), prim))


def find_heads(stage: Usd.Stage) -> list[Sdf.Path]:
    """Paths of every prim with LwFaceAPI applied (instance proxies included), in order."""
    return [p.GetPath() for p in Usd.PrimRange(stage.GetPseudoRoot(), _PREDICATE)
            if FACE_API in applied_schemas(p)]


def find_head(stage: Usd.Stage, prim_path: str | Sdf.Path | None = None) -> Usd.Prim:
    """The head prim at ``prim_path``, or the only head of the stage when it is None.

    Raises
    ------
    MissingPrim, WrongType, UsdError (several heads and no ``prim_path``)
    """
    label = file_label(stage)
    if prim_path is None:
        heads = find_heads(stage)
        if not heads:
            raise MissingPrim(f"@{label}@: expected a prim with {FACE_API} applied (a head), "
                              f"got none")
        if len(heads) > 1:
            shown = ", ".join(f"<{p}>" for p in heads)
            raise UsdError(f"@{label}@: expected one head, got {len(heads)}: {shown}; "
                           f"choose one with prim_path")
        return stage.GetPrimAtPath(heads[0])
    path = make_prim_path(prim_path)
    prim = stage.GetPrimAtPath(path)
    if not prim or not prim.IsActive():
        raise MissingPrim(f"@{label}@ <{path}>: expected a head prim, got no such prim")
    if FACE_API not in applied_schemas(prim):
        raise WrongType(f"@{label}@ <{path}>: expected a prim with {FACE_API} applied, got a "
                        f"{prim.GetTypeName() or 'typeless'} prim with "
                        f"{applied_schemas(prim)}")
    return prim


def level_grid(dims: tuple[int, int], periodic: tuple[bool, bool], k: int) -> np.ndarray:
    """Control-vertex grid ``(nu_k, nv_k)`` of level ``k`` from the level-0 grid."""
    out = []
    for n0, per in zip(dims, periodic):
        out.append(n0 * 2 ** k if per else (n0 - 3) * 2 ** k + 3)
    return np.array(out, np.int64)


def check_head(ctx: Context, prim: Usd.Prim) -> Checks:
    """Yield every problem of the head at ``prim``; return the :class:`Head` if none."""
    tally = Tally()
    name = yield from tally(read_attr(ctx, prim, "lw:face:name"))
    skin_prim = prim.GetChild(SKIN_NAME)
    if not skin_prim:
        yield MissingPrim(f"{ctx.at(prim)}: expected a child Mesh <{prim.GetPath()}/{SKIN_NAME}> "
                          f"with {SPLINE_API}, got none")
        return None
    skin = yield from tally(_check_skin(ctx, skin_prim))
    grid = None if skin is None else skin["dims"]
    levels = None if skin is None else skin["levels"]
    bones = yield from tally(_check_bones(ctx, prim, grid))
    muscles = yield from tally(_check_muscles(ctx, prim.GetChild(MUSCLES_NAME), levels))
    parts = yield from tally(_check_parts(ctx, prim))
    if tally.count:
        return None
    try:
        return Head(name=name, surface=skin["surface"], muscles=muscles,
                    landmarks=skin["landmarks"], bones=bones, parts=parts,
                    samples_per_patch=skin["samples_per_patch"])
    except LangwidereError as exc:  # pragma: no cover - every field is checked above
        yield ValueOutOfRange(f"{ctx.at(prim)}: {exc}")
        return None


def _check_skin(ctx: Context, prim: Usd.Prim) -> Checks:
    tally = Tally()
    if not prim.IsA(UsdGeom.Mesh) or SPLINE_API not in applied_schemas(prim):
        yield WrongType(f"{ctx.at(prim)}: expected a Mesh with {SPLINE_API} applied, got a "
                        f"{prim.GetTypeName() or 'typeless'} prim with "
                        f"{applied_schemas(prim)}")
        return None
    periodic = []
    for axis in "UV":
        per = yield from tally(read_attr(ctx, prim, f"lw:hbs:periodic{axis}"))
        periodic.append(per)
    dims = yield from tally(read_attr(ctx, prim, "lw:hbs:baseDims"))
    if dims is not None and None not in periodic:
        for axis in range(2):
            least = 3 if periodic[axis] else 4
            yield from tally(check_range(ctx, prim, "lw:hbs:baseDims", dims[axis], lo=least,
                                         what=f"{'uv'[axis]} control vertices"))
    levels = yield from tally(read_attr(ctx, prim, "lw:hbs:levels"))
    yield from tally(check_range(ctx, prim, "lw:hbs:levels", levels, lo=1, hi=MAX_LEVELS,
                                 what="a level count"))
    ok_dims = dims is not None and None not in periodic and tally.count == 0
    n0 = int(dims[0] * dims[1]) if ok_dims else None
    base = yield from tally(read_attr(
        ctx, prim, "lw:hbs:basePoints", length=n0,
        length_reason=None if n0 is None else f"nu0 * nv0 = {dims[0]} * {dims[1]}"))
    olv = yield from tally(read_attr(ctx, prim, "lw:hbs:offsetLevels"))
    oij = yield from tally(read_attr(ctx, prim, "lw:hbs:offsetIndices"))
    oval = yield from tally(read_attr(ctx, prim, "lw:hbs:offsets"))
    if olv is not None and oij is not None and oval is not None:
        if not len(olv) == len(oij) == len(oval):
            yield from tally(fail(InconsistentDimensions(
                f'{ctx.at(prim, "lw:hbs:offsetLevels")}, "lw:hbs:offsetIndices", '
                f'"lw:hbs:offsets": expected equal lengths, got {len(olv)}, {len(oij)}, '
                f'{len(oval)}')))
        elif ok_dims and levels is not None and 1 <= levels <= MAX_LEVELS and len(olv):
            bad_level = yield from tally(_check_offset_levels(ctx, prim, olv, levels))
            if not bad_level:
                limits = np.stack([level_grid(tuple(dims), tuple(periodic), int(k))
                                   for k in range(levels)])[olv]
                yield from tally(check_indices(ctx, prim, "lw:hbs:offsetIndices", oij, limits,
                                               "(i, j) on the level's grid"))
                key = np.concatenate([olv[:, None], oij], axis=1)
                uniq, counts = np.unique(key, axis=0, return_counts=True)
                if (counts > 1).any():
                    dup, times = uniq[counts > 1][0].tolist(), int(counts[counts > 1][0])
                    yield from tally(fail(InconsistentDimensions(
                        f'{ctx.at(prim, "lw:hbs:offsetIndices")}: expected each (level, i, j) '
                        f"once, got {dup} {times} times")))
    spp = yield from tally(read_attr(ctx, prim, "lw:hbs:samplesPerPatch"))
    yield from tally(check_range(ctx, prim, "lw:hbs:samplesPerPatch", spp, lo=1,
                                 hi=MAX_SAMPLES_PER_PATCH, what="samples per patch"))
    landmarks = yield from tally(_check_landmarks(ctx, prim))
    if tally.count:
        return None
    try:
        surface = make_hierarchy(base.reshape(int(dims[0]), int(dims[1]), 3), levels=levels,
                                 periodic=(periodic[0], periodic[1]), offset_levels=olv,
                                 offset_indices=oij, offset_values=oval)
    except LangwidereError as exc:
        yield ValueOutOfRange(f"{ctx.at(prim)}: {exc}")
        return None
    return {"surface": surface, "dims": (int(dims[0]), int(dims[1]), tuple(periodic)),
            "levels": levels, "samples_per_patch": spp, "landmarks": landmarks}


def _check_offset_levels(ctx: Context, prim: Usd.Prim, olv: np.ndarray, levels: int) -> Checks:
    bad = (olv < 1) | (olv >= levels)
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        yield IndexOutOfRange(f'{ctx.at(prim.GetAttribute("lw:hbs:offsetLevels"))} '
                              f'"lw:hbs:offsetLevels": expected levels in 1..{levels - 1} '
                              f'(lw:hbs:levels = {levels}), got {int(olv[r])} at index {r}')
        return True
    return False


def _check_landmarks(ctx: Context, prim: Usd.Prim) -> Checks:
    tally = Tally()
    names = yield from tally(read_attr(ctx, prim, "lw:landmark:names"))
    uv = yield from tally(read_attr(
        ctx, prim, "lw:landmark:uv", length=None if names is None else len(names),
        length_reason="one per lw:landmark:names"))
    if names is not None and len(set(names)) != len(names):
        dup = sorted(n for n in set(names) if names.count(n) > 1)
        yield from tally(fail(InconsistentDimensions(
            f'{ctx.at(prim, "lw:landmark:names")}: expected unique names, got {dup} twice')))
    if tally.count:
        return None
    return {n: uv[i].copy() for i, n in sorted(enumerate(names), key=lambda t: t[1])}


def _check_bones(ctx: Context, prim: Usd.Prim, grid) -> Checks:
    tally = Tally()
    n0 = None if grid is None else grid[0] * grid[1]
    reason = None if grid is None else f"one per level-0 control vertex, {grid[0]} * {grid[1]}"
    weights = []
    for name in ("lw:bones:jawWeights", "lw:bones:neckWeights"):
        w = yield from tally(read_attr(ctx, prim, name, length=n0, length_reason=reason))
        yield from tally(check_range(ctx, prim, name, w, lo=0.0, hi=1.0, what="weights"))
        weights.append(w)
    jaw_pivot = yield from tally(read_attr(ctx, prim, "lw:bones:jawPivot"))
    jaw_axis = yield from tally(read_attr(ctx, prim, "lw:bones:jawAxis"))
    if jaw_axis is not None and not np.linalg.norm(jaw_axis) > 0.0:
        yield from tally(fail(ValueOutOfRange(
            f'{ctx.at(prim, "lw:bones:jawAxis")}: expected a non-zero axis, '
            f"got {jaw_axis.tolist()}")))
    jaw_forward = yield from tally(read_attr(ctx, prim, "lw:bones:jawForward"))
    neck_pivot = yield from tally(read_attr(ctx, prim, "lw:bones:neckPivot"))
    eyes = yield from tally(read_attr(ctx, prim, "lw:bones:eyeCenters", length=2,
                                      length_reason="left and right"))
    if tally.count or grid is None:
        return None
    nu0, nv0 = grid[0], grid[1]
    return Bones(jaw_weights=weights[0].reshape(nu0, nv0),
                 neck_weights=weights[1].reshape(nu0, nv0),
                 jaw_pivot=jaw_pivot, jaw_axis=jaw_axis, jaw_forward=jaw_forward,
                 neck_pivot=neck_pivot, eye_centers=eyes)


def _check_muscles(ctx: Context, scope: Usd.Prim, levels: int | None) -> Checks:
    tally = Tally()
    muscles, seen = [], {}
    if not scope:
        return ()
    for prim in scope.GetFilteredChildren(_PREDICATE):
        if MUSCLE_API not in applied_schemas(prim):
            continue
        m = yield from tally(_check_muscle(ctx, prim, levels))
        if m is None:
            continue
        if m.name in seen:
            yield from tally(fail(InconsistentDimensions(
                f'{ctx.at(prim, "lw:muscle:name")}: expected unique muscle names, got '
                f"{m.name!r} also at <{seen[m.name]}>")))
        seen[m.name] = prim.GetPath()
        muscles.append(m)
    return None if tally.count else tuple(muscles)


def _check_muscle(ctx: Context, prim: Usd.Prim, levels: int | None) -> Checks:
    tally = Tally()
    r = {}
    for key in ("name", "kind", "contraction", "level", "attachmentLevel", "attachment",
                "insertion", "angle", "width", "length", "skinThickness"):
        r[key] = yield from tally(read_attr(ctx, prim, f"lw:muscle:{key}"))
    r["foci"] = yield from tally(read_attr(ctx, prim, "lw:muscle:foci", length=2,
                                           length_reason="two foci"))
    kind = r["kind"]
    for key in ("level", "attachmentLevel"):
        if levels is not None and r[key] is not None:
            yield from tally(check_range(ctx, prim, f"lw:muscle:{key}", r[key], lo=0,
                                         hi=levels - 1, what="a level",
                                         error=IndexOutOfRange))
    if kind in ("fan", "triangular"):
        yield from tally(check_range(ctx, prim, "lw:muscle:angle", r["angle"], lo=0.0,
                                     hi=180.0, lo_open=True, hi_open=True, what="degrees"))
    yield from tally(check_range(ctx, prim, "lw:muscle:width", r["width"], lo=0.0,
                                 hi=1.0 if kind == "sphincter" else None, lo_open=True,
                                 what="a width"))
    yield from tally(check_range(ctx, prim, "lw:muscle:length", r["length"], lo=1.0,
                                 lo_open=True, what="a length ratio"))
    yield from tally(check_range(ctx, prim, "lw:muscle:skinThickness", r["skinThickness"],
                                 lo=0.0, what="a thickness ratio"))
    pair = ("foci", r["foci"][0], r["foci"][1]) if kind == "sphincter" and r["foci"] is not None \
        else ("attachment", r["attachment"], r["insertion"]) if kind is not None else None
    if pair is not None and pair[1] is not None and pair[2] is not None and \
            coincide(pair[1], pair[2]):
        first, rest = ("lw:muscle:foci", "") if pair[0] == "foci" else \
            ("lw:muscle:attachment", ', "lw:muscle:insertion"')
        yield from tally(fail(InconsistentDimensions(
            f"{ctx.at(prim, first)}{rest}: expected two distinct points, got "
            f"{np.asarray(pair[1]).tolist()} twice")))
    if tally.count:
        return None
    try:
        return make_muscle(
            r["name"] or prim.GetName(), kind, contraction=r["contraction"], level=r["level"],
            attachment_level=r["attachmentLevel"], attachment=r["attachment"],
            insertion=r["insertion"], angle=r["angle"], width=r["width"], length=r["length"],
            skin_thickness=r["skinThickness"], foci=r["foci"])
    except LangwidereError as exc:
        yield ValueOutOfRange(f"{ctx.at(prim)}: {exc}")
        return None


def _check_parts(ctx: Context, head: Usd.Prim) -> Checks:
    tally = Tally()
    parts = []
    for prim in head.GetFilteredChildren(_PREDICATE):
        if PART_API not in applied_schemas(prim):
            continue
        if not prim.IsA(UsdGeom.Mesh):
            yield from tally(fail(WrongType(
                f"{ctx.at(prim)}: expected a Mesh with {PART_API}, got a "
                f"{prim.GetTypeName() or 'typeless'} prim")))
            continue
        part = yield from tally(_check_part(ctx, prim))
        if part is not None:
            parts.append(part)
    return None if tally.count else tuple(parts)


def _check_part(ctx: Context, prim: Usd.Prim) -> Checks:
    tally = Tally()
    tn = Sdf.ValueTypeNames
    name = yield from tally(read_attr(ctx, prim, "lw:part:name"))
    binding = yield from tally(read_attr(ctx, prim, "lw:part:binding"))
    topo = yield from tally(check_mesh_topology(ctx, prim))
    color_name = "primvars:displayColor"
    n = None if topo is None else len(topo[0])
    interp = UsdGeom.Primvar(prim.GetAttribute(color_name)).GetInterpolation() \
        if prim.HasAttribute(color_name) else UsdGeom.Tokens.vertex
    colors = yield from tally(read_attr(
        ctx, prim, color_name, type_name=tn.Color3fArray,
        length=1 if interp == UsdGeom.Tokens.constant else n,
        length_reason="constant" if interp == UsdGeom.Tokens.constant else "one per point"))
    yield from tally(check_range(ctx, prim, color_name, colors, lo=0.0, hi=1.0,
                                 what="colours"))
    if tally.count:
        return None
    if len(colors) != n:
        colors = np.repeat(colors, n, axis=0)
    points, counts, indices = topo
    return MeshPart(name=name or prim.GetName(), points=points.astype(np.float64),
                    face_vertex_counts=counts.astype(np.int32),
                    face_vertex_indices=indices.astype(np.int32),
                    colors=colors.astype(np.float32), binding=binding)


def check_mesh_topology(ctx: Context, prim: Usd.Prim) -> Checks:
    """Yield problems of a Mesh's points and faces; return (points, counts, indices)."""
    tally = Tally()
    tn = Sdf.ValueTypeNames
    points = yield from tally(read_attr(ctx, prim, "points", type_name=tn.Point3fArray,
                                        required=True))
    counts = yield from tally(read_attr(ctx, prim, "faceVertexCounts", type_name=tn.IntArray,
                                        required=True))
    yield from tally(check_range(ctx, prim, "faceVertexCounts", counts, lo=3,
                                 what="vertices per face"))
    total = None if counts is None else int(counts.sum())
    indices = yield from tally(read_attr(ctx, prim, "faceVertexIndices", type_name=tn.IntArray,
                                         required=True, length=total,
                                         length_reason="the sum of faceVertexCounts"))
    if points is not None and indices is not None and len(indices):
        yield from tally(check_indices(ctx, prim, "faceVertexIndices", indices[:, None],
                                       np.array([len(points)]), "point indices"))
    if tally.count:
        return None
    return points, counts, indices
