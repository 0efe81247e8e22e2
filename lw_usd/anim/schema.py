"""A small JSON Schema checker for the script format (no ``jsonschema`` dependency).

Supports the subset ``data/script.schema.json`` uses: ``type`` (incl. ``integer``),
``properties``, ``required``, ``additionalProperties: false``, ``enum``, ``const``,
``minimum`` / ``maximum`` / ``exclusiveMinimum``, ``minItems`` / ``maxItems``, ``items``,
``prefixItems``, ``pattern``, ``anyOf`` and local ``$ref``. Errors name the file, the key
path (``track[2].keys[0]``, indices from 0) and what was expected and got.
"""

from __future__ import annotations

import json
import re
from functools import lru_cache
from importlib import resources

from lw_usd.errors import AnimationError

__all__ = ["load_script_schema", "check_schema"]

_TYPES = {
    "object": dict, "array": list, "string": str, "boolean": bool,
}


@lru_cache(maxsize=1)
def load_script_schema() -> dict:
    """The parsed ``lw_usd/anim/data/script.schema.json``."""
    return json.loads(resources.files("lw_usd.anim").joinpath("data/script.schema.json")
                      .read_text("utf-8"))


def _is(value, typ: str) -> bool:
    if typ == "number":
        return isinstance(value, int | float) and not isinstance(value, bool)
    if typ == "integer":
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, _TYPES[typ])


def _show(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _describe(schema: dict, root: dict) -> str:
    schema = _deref(schema, root)
    if "description" in schema:
        return schema["description"]
    if "enum" in schema:
        return "one of " + ", ".join(repr(e) for e in schema["enum"])
    if "const" in schema:
        return repr(schema["const"])
    if "anyOf" in schema:
        return " or ".join(_describe(s, root) for s in schema["anyOf"])
    typ = schema.get("type", "value")
    return f"{'an' if typ[0] in 'aeiou' else 'a'} {typ}"


def _deref(schema: dict, root: dict) -> dict:
    while "$ref" in schema:
        ref = schema["$ref"]
        if not ref.startswith("#/"):
            raise AnimationError(f"schema: expected a local $ref, got {ref!r}")
        node = root
        for part in ref[2:].split("/"):
            node = node[part]
        schema = node
    return schema


def _path(path: str, key) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else str(key)


def check_schema(value, schema: dict | None = None, *, where: str = "@<dict>@",
                 path: str = "", root: dict | None = None) -> None:
    """Raise :class:`AnimationError` if ``value`` does not satisfy ``schema``.

    Parameters
    ----------
    value : parsed TOML / JSON
    schema : dict, optional   default: the script schema
    where : str               file part of messages, ``@file@``
    path : str                key path of ``value``
    """
    root = root or schema or load_script_schema()
    schema = _deref(schema or root, root)
    at = f"{where}: {path or '(top level)'}"

    def fail(expected: str) -> None:
        raise AnimationError(f"{at}: expected {expected}, got {_show(value)}")

    if "anyOf" in schema:
        errors = []
        for alt in schema["anyOf"]:
            try:
                check_schema(value, alt, where=where, path=path, root=root)
                return
            except AnimationError as exc:
                alt_d = _deref(alt, root)
                errors.append((("type" in alt_d and _is(value, alt_d["type"])), exc))
        typed = [e for ok, e in errors if ok]
        if len(typed) == 1:
            raise typed[0]
        fail(_describe(schema, root))
    if "const" in schema and value != schema["const"]:
        fail(repr(schema["const"]))
    if "enum" in schema and value not in schema["enum"]:
        fail("one of " + ", ".join(repr(e) for e in schema["enum"]))
    typ = schema.get("type")
    if typ is not None:
        types = typ if isinstance(typ, list) else [typ]
        if not any(_is(value, t) for t in types):
            fail(_describe(schema, root) if "description" in schema else " or ".join(
                f"{'an' if t[0] in 'aeiou' else 'a'} {t}" for t in types))
    if _is(value, "number"):
        if "minimum" in schema and value < schema["minimum"]:
            fail(f"a number >= {schema['minimum']}")
        if "exclusiveMinimum" in schema and value <= schema["exclusiveMinimum"]:
            fail(f"a number > {schema['exclusiveMinimum']}")
        if "maximum" in schema and value > schema["maximum"]:
            fail(f"a number <= {schema['maximum']}")
    if isinstance(value, str) and "pattern" in schema and not re.search(schema["pattern"], value):
        fail(_describe(schema, root))
    if isinstance(value, list):
        if len(value) < schema.get("minItems", 0):
            fail(f"at least {schema['minItems']} items")
        if "maxItems" in schema and len(value) > schema["maxItems"]:
            fail(f"at most {schema['maxItems']} items")
        prefix = schema.get("prefixItems", [])
        for i, item in enumerate(value):
            sub = prefix[i] if i < len(prefix) else schema.get("items")
            if sub is not None:
                check_schema(item, sub, where=where, path=_path(path, i), root=root)
    if isinstance(value, dict):
        props = schema.get("properties", {})
        for name in schema.get("required", []):
            if name not in value:
                raise AnimationError(f"{at}: expected key {name!r}, got none")
        if schema.get("additionalProperties", True) is False:
            extra = [k for k in value if k not in props]
            if extra:
                raise AnimationError(f"{where}: {_path(path, extra[0])}: expected one of the "
                                     f"keys {', '.join(props)}, got unknown key {extra[0]!r}")
        for name, sub in props.items():
            if name in value:
                check_schema(value[name], sub, where=where, path=_path(path, name), root=root)
