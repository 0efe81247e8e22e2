"""The adapter boundary: opening stages, writing layers atomically, wrapping USD errors.

Every ``Tf.ErrorException`` raised by USD inside :func:`tf_errors` becomes a
:class:`~lw_usd.errors.UsdError` subclass whose message names the file; every stage this
project writes gets the same metadata and provenance from :func:`make_stage`.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
from collections.abc import Iterator
from pathlib import Path

from pxr import Sdf, Tf, Usd, UsdGeom

import lw_usd
from lw_usd.errors import (
    CompositionError,
    FileNotFound,
    NotUsdFile,
    OutputError,
    UsdError,
    ValueOutOfRange,
)
from lw_usd.procs import temporary_path
from lw_usd.usd.schema import GENERATOR_KEY, SCHEMA_VERSION, TOOL_VERSION_KEY, VERSION_KEY

__all__ = [
    "PathOrStage",
    "where",
    "file_label",
    "layer_label",
    "tf_errors",
    "tf_message",
    "open_stage",
    "check_schema_version",
    "make_stage",
    "save_stage",
    "pin_stage",
]

PathOrStage = str | os.PathLike | Usd.Stage

_TF_ERROR = re.compile(
    r"Error in '[^']*' at line \d+ in file [^\n]+? : '(.*?)'\s*(?=Error in '|\Z)", re.DOTALL)
# pxr's versioned C++ namespace, which its parser names in its errors
# ("pxrInternal_v0_26_11__pxrReserved__::Sdf_TextFileFormatParser::ListValueClose")
_PXR_NAMESPACE = re.compile(r"\bpxrInternal_v\w*?__pxrReserved__::")


def where(file: str, prim: Sdf.Path | str | None = None, attr: str | None = None) -> str:
    """The message prefix ``@file@ <prim> "attr"`` (parts that are None are left out)."""
    parts = [f"@{file}@"]
    if prim is not None:
        parts.append(f"<{prim}>")
    if attr is not None:
        parts.append(f'"{attr}"')
    return " ".join(parts)


def layer_label(layer: Sdf.Layer) -> str:
    """A layer's file path, or its identifier when it has no file (anonymous layers)."""
    return layer.realPath or layer.identifier


def file_label(stage: Usd.Stage, obj: Usd.Object | None = None) -> str:
    """The file to name in a message about ``obj``: the layer of its strongest opinion.

    Falls back to the stage's root layer for objects without authored opinions; for an
    in-memory root that only sublayers files (:func:`~lw_usd.usd.shot_io.compose_layers`:
    animation layers over a head), to its weakest sublayer, the asset.
    """
    if obj is not None:
        stack = obj.GetPropertyStack() if isinstance(obj, Usd.Property) else obj.GetPrimStack()
        if stack:
            return layer_label(stack[0].layer)
    root = stage.GetRootLayer()
    if root.anonymous and root.subLayerPaths:
        return root.subLayerPaths[-1]
    return layer_label(root)


def tf_message(exc: Tf.ErrorException, most: int = 3) -> str:
    """The USD error text of a ``Tf.ErrorException`` without the C++ function and line, nor
    pxr's versioned C++ namespace: each distinct message once, the first ``most`` of them (a
    failing write repeats one message for every array it could not write)."""
    plain = _PXR_NAMESPACE.sub("", str(exc))
    found = [" ".join(m.group(1).split()) for m in _TF_ERROR.finditer(plain)]
    if not found:
        return " ".join(plain.split())
    distinct = list(dict.fromkeys(found))
    text = "; ".join(distinct[:most])
    if len(distinct) > most:
        text += f" (and {len(distinct) - most} more USD error(s))"
    return text


@contextlib.contextmanager
def tf_errors(label: str, error: type[UsdError] = UsdError) -> Iterator[None]:
    """Turn ``Tf.ErrorException`` into ``error`` with a message naming ``@label@``."""
    try:
        yield
    except Tf.ErrorException as exc:
        raise error(f"@{label}@: {tf_message(exc)}") from None


def open_stage(path_or_stage: PathOrStage, *, composition_errors: bool = False,
               check_version: bool = True) -> Usd.Stage:
    """Open a stage from a file (or pass a stage through), raising our errors.

    Parameters
    ----------
    path_or_stage : str, os.PathLike or Usd.Stage
    composition_errors : bool
        Accept a stage that composed with errors (unresolved sublayers, references, ...);
        by default they raise :class:`CompositionError` listing them.
    check_version : bool
        Raise when a layer was written with a newer schema version (default).

    Raises
    ------
    FileNotFound, NotUsdFile, CompositionError, UsdError (newer schema version)
    """
    if isinstance(path_or_stage, Usd.Stage):
        stage = path_or_stage
    else:
        path = Path(os.fspath(path_or_stage))
        if not path.exists():
            raise FileNotFound(f"@{path}@: no such file")
        if path.is_dir():
            raise NotUsdFile(f"@{path}@: expected a USD file, got a directory")
        with tf_errors(str(path), NotUsdFile):
            layer = Sdf.Layer.FindOrOpen(os.fspath(path))
            if layer is None:  # pragma: no cover - FindOrOpen raises on failure
                raise NotUsdFile(f"@{path}@: USD cannot open this file")
            stage = Usd.Stage.Open(layer, Usd.Stage.LoadAll)
    if not composition_errors:
        errs = stage.GetCompositionErrors()
        if errs:
            shown = "; ".join(str(e) for e in errs[:5])
            more = f" (and {len(errs) - 5} more)" if len(errs) > 5 else ""
            raise CompositionError(
                f"@{layer_label(stage.GetRootLayer())}@: the stage composed with "
                f"{len(errs)} error(s): {shown}{more}")
    if check_version:
        check_schema_version(stage)
    return stage


def check_schema_version(stage: Usd.Stage) -> int | None:
    """The highest ``langwidere:schemaVersion`` of the stage's layers (None: unrecorded).

    Raises
    ------
    ValueOutOfRange
        A layer was written with a newer schema version than this langwidere knows.
    """
    found = None
    for layer in stage.GetUsedLayers():
        value = layer.customLayerData.get(VERSION_KEY)
        if value is None:
            continue
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueOutOfRange(f'@{layer_label(layer)}@ "{VERSION_KEY}": expected a '
                                  f"positive integer, got {value!r}")
        if value > SCHEMA_VERSION:
            raise ValueOutOfRange(
                f'@{layer_label(layer)}@ "{VERSION_KEY}": expected <= {SCHEMA_VERSION} '
                f"(this langwidere {lw_usd.__version__}), got {value}; upgrade langwidere")
        found = value if found is None else max(found, value)
    return found


def make_stage(path: str | os.PathLike, *, default_prim: str, generator: str,
               time_codes_per_second: float = 24.0) -> Usd.Stage:
    """An in-memory stage for ``path`` with our metadata and provenance.

    ``upAxis = Y``, ``metersPerUnit = 0.01``, ``defaultPrim``, ``timeCodesPerSecond`` and
    layer customData ``langwidere:schemaVersion``, ``langwidere:toolVersion`` and
    ``langwidere:generator`` (no timestamps: output is deterministic). The layer's file
    format follows the extension of ``path``; nothing is written until :func:`save_stage`.
    """
    suffix = Path(os.fspath(path)).suffix
    with tf_errors(os.fspath(path), OutputError):
        fmt = Sdf.FileFormat.FindByExtension(suffix.lstrip(".")) if suffix else None
        if fmt is None:
            raise OutputError(f"@{os.fspath(path)}@: expected a USD file extension "
                              f"(.usda, .usdc, .usd), got {suffix or 'none'!r}")
        layer = Sdf.Layer.CreateAnonymous(suffix)
        stage = Usd.Stage.Open(layer)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    stage.SetTimeCodesPerSecond(float(time_codes_per_second))
    layer.defaultPrim = default_prim
    layer.customLayerData = {
        GENERATOR_KEY: generator,
        VERSION_KEY: SCHEMA_VERSION,
        TOOL_VERSION_KEY: lw_usd.__version__,
    }
    return stage


def save_stage(stage: Usd.Stage, path: str | os.PathLike) -> Path:
    """Write the stage's root layer to ``path`` atomically (see :func:`save_layer`)."""
    return save_layer(stage.GetRootLayer(), path)


def save_layer(layer: Sdf.Layer, path: str | os.PathLike) -> Path:
    """Write a layer to ``path`` atomically.

    The layer is exported to a temporary file in the target folder and renamed into place,
    so readers never see a half-written file and nothing is left behind on error. A layer
    of that file already open in this process is reloaded.

    Raises
    ------
    OutputError
        The folder does not exist, the target is a directory, or USD cannot write it.
    """
    target = Path(os.fspath(path)).absolute()
    if not target.parent.is_dir():
        raise OutputError(f"@{target}@: the folder {target.parent} does not exist")
    if target.is_dir():
        raise OutputError(f"@{target}@: expected a file path, got a directory")
    # the writer's pid in the name: a killed writer's leftover is told from a file being
    # written (``lw_usd.procs.stale_temporaries``)
    tmp = temporary_path(target)
    try:
        try:
            with tf_errors(str(target), OutputError):
                if not layer.Export(os.fspath(tmp)):
                    raise OutputError(f"@{target}@: USD could not write the layer")
        except OutputError as exc:
            if "No space left on device" in str(exc):  # say so, not pxr's error per array
                with contextlib.suppress(FileNotFoundError):
                    tmp.unlink()
                raise OutputError(f"@{target}@: no space left on device "
                                  f"({_free_space(target.parent)})") from None
            raise
        os.replace(tmp, target)
    except OSError as exc:
        raise OutputError(f"@{target}@: {exc.strerror or exc}") from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    existing = Sdf.Layer.Find(os.fspath(target))
    if existing is not None:
        with tf_errors(str(target), OutputError):
            existing.Reload(True)
    return target


def _free_space(folder: Path) -> str:
    try:
        return f"{shutil.disk_usage(folder).free / 2**20:.0f} MB free in {folder}"
    except OSError:
        return f"in {folder}"


def pin_stage(obj, stage: Usd.Stage):
    """Return ``obj`` (a prim or schema object) holding a reference to ``stage``.

    USD prims do not keep their stage alive; a writer that creates its own in-memory stage
    returns its prim pinned to it, so the prim stays valid as long as the returned object
    is referenced (a prim taken from it with ``GetPrim()`` is not pinned).
    """
    obj.__dict__["_lw_stage"] = stage
    return obj
