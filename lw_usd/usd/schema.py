"""The langwidere codeless schemas: plugin registration, names, types and fallbacks.

The source is ``schemas/schema.usda``; ``python -m pxr.Usd.usdGenSchema schemas/schema.usda
lw_usd/usd/schema`` generates the plugin folder :data:`PLUGIN_DIR` (``generatedSchema.usda``
and ``plugInfo.json``), which :func:`register_schemas` hands to USD's plugin registry.

The attribute table (:func:`attribute_spec`) is read from the generated schema layer itself,
so readers know every type, fallback and allowed token even in a process whose USD schema
registry was initialized before this plugin could be registered.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from pxr import Plug, Sdf, Usd

__all__ = [
    "SCHEMA_VERSION",
    "PLUGIN_DIR",
    "SCHEMA_SOURCE",
    "FACE_API",
    "BONES_API",
    "SPLINE_API",
    "LANDMARKS_API",
    "MUSCLE_API",
    "PART_API",
    "API_SCHEMAS",
    "VERSION_KEY",
    "TOOL_VERSION_KEY",
    "GENERATOR_KEY",
    "AttributeSpec",
    "attribute_spec",
    "schema_attributes",
    "register_schemas",
    "is_registered",
    "applied_schemas",
]

#: version of the attribute contract; raised whenever an attribute is added or retired
SCHEMA_VERSION = 1

#: layer customData keys every layer langwidere writes carries
VERSION_KEY = "langwidere:schemaVersion"
TOOL_VERSION_KEY = "langwidere:toolVersion"
GENERATOR_KEY = "langwidere:generator"

#: the generated plugin folder (package data)
PLUGIN_DIR = Path(__file__).resolve().parent / "schema"
#: the schema source in a source checkout (absent from an installed wheel)
SCHEMA_SOURCE = Path(__file__).resolve().parents[2] / "schemas" / "schema.usda"

FACE_API = "LwFaceAPI"
BONES_API = "LwBonesAPI"
SPLINE_API = "LwHierarchicalSplineAPI"
LANDMARKS_API = "LwLandmarksAPI"
MUSCLE_API = "LwMuscleAPI"
PART_API = "LwPartAPI"
API_SCHEMAS = (FACE_API, BONES_API, SPLINE_API, LANDMARKS_API, MUSCLE_API, PART_API)


@dataclass(frozen=True)
class AttributeSpec:
    """One schema attribute as the generated schema defines it.

    Parameters
    ----------
    schema : str                 API schema name, e.g. ``LwMuscleAPI``
    name : str                   attribute name, e.g. ``lw:muscle:kind``
    type_name : Sdf.ValueTypeName
    fallback : object or None    fallback value (None: the attribute is required)
    allowed_tokens : tuple of str (empty: any value)
    uniform : bool               not animatable
    """

    schema: str
    name: str
    type_name: Sdf.ValueTypeName
    fallback: object
    allowed_tokens: tuple[str, ...]
    uniform: bool


@cache
def _schema_table() -> dict[str, AttributeSpec]:
    layer = Sdf.Layer.OpenAsAnonymous(str(PLUGIN_DIR / "generatedSchema.usda"))
    table: dict[str, AttributeSpec] = {}
    for schema in API_SCHEMAS:
        prim = layer.GetPrimAtPath(Sdf.Path.absoluteRootPath.AppendChild(schema))
        for attr in prim.attributes:
            tokens = attr.GetInfo("allowedTokens") if attr.HasInfo("allowedTokens") else ()
            table[attr.name] = AttributeSpec(
                schema=schema, name=attr.name, type_name=attr.typeName,
                fallback=attr.default if attr.HasDefaultValue() else None,
                allowed_tokens=tuple(str(t) for t in tokens),
                uniform=attr.variability == Sdf.VariabilityUniform)
    return table


def attribute_spec(name: str) -> AttributeSpec:
    """The :class:`AttributeSpec` of the schema attribute ``name`` (e.g. ``lw:hbs:levels``)."""
    try:
        return _schema_table()[name]
    except KeyError:
        raise KeyError(f"{name!r} is not a langwidere schema attribute") from None


def schema_attributes(schema: str) -> tuple[AttributeSpec, ...]:
    """Every attribute of one API schema, sorted by name."""
    return tuple(s for _, s in sorted(_schema_table().items()) if s.schema == schema)


def is_registered() -> bool:
    """Whether USD's schema registry knows the langwidere schemas in this process."""
    return Usd.SchemaRegistry().FindAppliedAPIPrimDefinition(FACE_API) is not None


@cache
def register_schemas() -> bool:
    """Register the plugin folder with USD (idempotent); return :func:`is_registered`.

    USD builds its schema registry once per process, at first use; when that happened
    before this call (some other code opened a stage first), the schemas stay unknown to
    USD and a ``RuntimeWarning`` says to set ``PXR_PLUGINPATH_NAME`` to :data:`PLUGIN_DIR`.
    Reading and writing still work (fallbacks come from :func:`attribute_spec`).
    """
    Plug.Registry().RegisterPlugins(os.fspath(PLUGIN_DIR))
    ok = is_registered()
    if not ok:
        warnings.warn(
            "the langwidere USD schemas could not be registered because USD's schema "
            "registry was initialized before lw_usd.usd was imported; import lw_usd.usd "
            f"first or set PXR_PLUGINPATH_NAME={PLUGIN_DIR}", RuntimeWarning, stacklevel=2)
    return ok


def applied_schemas(prim: Usd.Prim) -> list[str]:
    """The API schemas applied to ``prim``, known to USD's registry or not."""
    return [str(s) for s in prim.GetPrimTypeInfo().GetAppliedAPISchemas()]
