"""``lw validate``: every usd-core validator plus the langwidere rules, as :class:`Finding` s.

Our rules (``rule`` of each finding):

- ``lw:schemaVersion``  no layer was written by a newer langwidere schema
- ``lw:stageMetadata``  stages with heads use upAxis Y and metersPerUnit 0.01
- ``lw:head``           every head reads back (offset arrays agree in length, indices inside
                        their level's grid, levels within ``lw:hbs:levels``, muscle
                        parameters in range, tokens allowed, weights in [0, 1], ...)
- ``lw:meshTopology``   face counts and indices agree with the points of every Mesh
- ``lw:activation``     authored activations (defaults and samples) are in [0, 1]
- ``lw:finiteSamples``  every floating-point time sample is finite
- ``lw:extent``         extent is sampled wherever points are (time-varying point-based prims)
- ``lw:frameRange``     (warning) time-varying points cover startTimeCode..endTimeCode
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass

import numpy as np
from pxr import Usd, UsdGeom, UsdValidation

from lw_usd.errors import LangwidereError, UsdError
from lw_usd.usd.attrs import NUMERIC_TYPES, Context
from lw_usd.usd.head_read import check_head, check_mesh_topology, find_heads
from lw_usd.usd.schema import VERSION_KEY
from lw_usd.usd.stage_io import check_schema_version, layer_label, open_stage, tf_errors

__all__ = ["Finding", "validate_stage", "usd_validator_names", "SEVERITIES"]

SEVERITIES = ("error", "warning", "info")

_ALL = Usd.TraverseInstanceProxies(Usd.PrimAllPrimsPredicate)
_DEFINED = Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)
_USD_SEVERITY = {
    UsdValidation.ValidationErrorType.Error: "error",
    UsdValidation.ValidationErrorType.Warn: "warning",
    UsdValidation.ValidationErrorType.Info: "info",
}


@dataclass(frozen=True)
class Finding:
    """One problem found in a stage.

    Parameters
    ----------
    severity : "error", "warning" or "info"
    rule : str     usd-core validator name (``usdValidation:CompositionErrorTest``) or ours
                   (``lw:head``)
    message : str  names @file@, <prim>, "attribute", expected and got
    path : str     prim or property path ("" for the stage or a layer)
    kind : str     the error class of our rules (``WrongLength``), the USD error name
                   (``MissingDefaultPrim``) of usd-core's
    """

    severity: str
    rule: str
    message: str
    path: str = ""
    kind: str = ""

    def to_dict(self) -> dict:
        """A JSON-ready dict of the fields."""
        return asdict(self)

    def __str__(self) -> str:
        return f"{self.severity}: [{self.rule}] {self.message}"


def usd_validator_names() -> list[str]:
    """Names of every validator usd-core's ``UsdValidation.ValidationRegistry`` knows."""
    reg = UsdValidation.ValidationRegistry()
    return sorted(m.name for m in reg.GetAllValidatorMetadata() if not m.isSuite)


def validate_stage(path: str | os.PathLike | Usd.Stage, strict: bool = False) -> list[Finding]:
    """Validate a stage file with every usd-core validator and the langwidere rules.

    Parameters
    ----------
    path : file path (or an open stage)
    strict : bool
        Also report warnings and infos (by default only errors are returned).

    Returns
    -------
    list of Finding, sorted by path, rule and message (empty: clean).

    Raises
    ------
    FileNotFound, NotUsdFile
        The file cannot be opened at all (``lw validate`` exits 2).
    """
    stage = open_stage(path, composition_errors=True, check_version=False)
    label = layer_label(stage.GetRootLayer())
    from lw_usd.usd.shot_io import clip_problems

    clips = clip_problems(stage)
    findings = [Finding("error", "lw:valueClips", c.message(), c.prim,
                        "MissingClip" if c.reason == "missing" else "DamagedClip")
                for c in clips]
    if not any(c.reason != "missing" for c in clips):   # a damaged clip fails any reading
        with tf_errors(label):
            findings += _usd_findings(stage)
            findings += _lw_findings(stage)
    keep = SEVERITIES if strict else ("error",)
    out = {(f.path, f.rule, f.message): f for f in findings if f.severity in keep}
    return [out[k] for k in sorted(out)]


def _usd_findings(stage: Usd.Stage) -> list[Finding]:
    reg = UsdValidation.ValidationRegistry()
    ctx = UsdValidation.ValidationContext(reg.GetOrLoadAllValidators())
    out = []
    for err in ctx.Validate(stage):
        if err.HasNoError():
            continue
        validator = err.GetValidator()
        rule = validator.GetMetadata().name if validator else err.GetIdentifier()
        paths = []
        for site in err.GetSites():
            if site.IsPrim():
                paths.append(str(site.GetPrim().GetPath()))
            elif site.IsProperty():
                paths.append(str(site.GetProperty().GetPath()))
        out.append(Finding(_USD_SEVERITY.get(err.GetType(), "error"), str(rule),
                           err.GetMessage(), ", ".join(paths), str(err.GetName())))
    return out


def _finding(err: UsdError, rule: str, path="", severity: str = "error") -> Finding:
    return Finding(severity, rule, str(err), str(path), type(err).__name__)


def _lw_findings(stage: Usd.Stage) -> list[Finding]:
    ctx = Context(stage)
    out: list[Finding] = []
    try:
        check_schema_version(stage)
    except LangwidereError as exc:
        out.append(Finding("error", "lw:schemaVersion", str(exc), "", type(exc).__name__))
    heads = find_heads(stage)
    ours = bool(heads) or VERSION_KEY in stage.GetRootLayer().customLayerData
    if ours:
        out += _metadata_findings(stage)
    for path in heads:
        out += [_finding(e, "lw:head", path) for e in check_head(ctx, stage.GetPrimAtPath(path))]
    start, end = (stage.GetStartTimeCode(), stage.GetEndTimeCode()) \
        if stage.HasAuthoredTimeCodeRange() else (None, None)
    for prim in Usd.PrimRange(stage.GetPseudoRoot(), _ALL):
        if prim.IsA(UsdGeom.Mesh) and prim.IsDefined():
            out += _topology_findings(stage, prim)
        for attr in prim.GetAuthoredAttributes():
            out += _sample_findings(ctx, attr)
        if prim.IsA(UsdGeom.PointBased):
            out += _extent_findings(ctx, prim, start, end)
    return out


def _metadata_findings(stage: Usd.Stage) -> list[Finding]:
    label = layer_label(stage.GetRootLayer())
    out = []
    up = UsdGeom.GetStageUpAxis(stage)
    if up != UsdGeom.Tokens.y:
        out.append(Finding("error", "lw:stageMetadata",
                           f'@{label}@ "upAxis": expected "Y", got "{up}"', "", "ValueOutOfRange"))
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    if not UsdGeom.LinearUnitsAre(mpu, UsdGeom.LinearUnits.centimeters):
        out.append(Finding("error", "lw:stageMetadata",
                           f'@{label}@ "metersPerUnit": expected 0.01 (centimetres), got {mpu:g}',
                           "", "ValueOutOfRange"))
    return out


def _topology_findings(stage: Usd.Stage, prim: Usd.Prim) -> list[Finding]:
    """The topology against the default points and the first and last sampled points (a
    shot's samples may come from another layer than the topology: a bake at another density
    than its head asset must author its own)."""
    points = prim.GetAttribute("points")
    if not points:
        return []
    times = [Usd.TimeCode.Default()]
    if points.GetNumTimeSamples():
        samples = points.GetTimeSamples()
        times += [Usd.TimeCode(t) for t in dict.fromkeys((samples[0], samples[-1]))]
    out = []
    for time in times:
        if points.Get(time) is None:
            continue
        out += [_finding(e, "lw:meshTopology", prim.GetPath())
                for e in check_mesh_topology(Context(stage, time), prim)]
    return out


def _float_attr(attr: Usd.Attribute) -> bool:
    scalar = attr.GetTypeName().scalarType.type.typeName
    return scalar in NUMERIC_TYPES and NUMERIC_TYPES[scalar][0] is not np.int64


def _sample_findings(ctx: Context, attr: Usd.Attribute) -> list[Finding]:
    name = attr.GetName()
    activation = name == "lw:muscle:activation"
    times = attr.GetTimeSamples() if attr.GetNumTimeSamples() else []
    if not times and not activation:
        return []
    if not _float_attr(attr):
        return []
    out = []
    samples = [(None, attr.Get())] if activation and attr.Get() is not None else []
    samples += [(t, attr.Get(t)) for t in times]
    for t, value in samples:
        if value is None:
            continue
        arr = np.asarray(value, np.float64)
        at = "the default time" if t is None else f"time {t:g}"
        if not np.all(np.isfinite(arr)):
            out.append(Finding("error", "lw:finiteSamples",
                               f'{ctx.at(attr, name)}: expected finite values at {at}, got '
                               f"NaN or infinity", str(attr.GetPath()), "NonFiniteValue"))
            break
        if activation and ((arr < 0.0).any() or (arr > 1.0).any()):
            out.append(Finding("error", "lw:activation",
                               f"{ctx.at(attr, name)}: expected an activation in [0, 1] at {at}, "
                               f"got {float(arr):g}", str(attr.GetPath()), "ValueOutOfRange"))
    return out


def _extent_findings(ctx: Context, prim: Usd.Prim, start, end) -> list[Finding]:
    points = prim.GetAttribute("points")
    if not points or points.GetNumTimeSamples() == 0:
        return []
    times = points.GetTimeSamples()
    out = []
    extent = prim.GetAttribute("extent")
    have = set(extent.GetTimeSamples()) if extent else set()
    missing = [t for t in times if t not in have]
    if missing:
        shown = ", ".join(f"{t:g}" for t in missing[:5]) + (" ..." if len(missing) > 5 else "")
        out.append(Finding("error", "lw:extent",
                           f'{ctx.at(prim, "extent")}: expected a time sample wherever "points" '
                           f"has one, got none at {len(missing)} time(s): {shown}",
                           str(prim.GetPath()), "MissingAttribute"))
    if start is not None and (times[0] > start or times[-1] < end):
        out.append(Finding("warning", "lw:frameRange",
                           f'{ctx.at(points, "points")}: expected time samples covering '
                           f"{start:g}..{end:g}, got {times[0]:g}..{times[-1]:g}",
                           str(points.GetPath()), "ValueOutOfRange"))
    return out
