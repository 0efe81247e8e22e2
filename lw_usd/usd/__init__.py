"""The USD adapter: the only code in langwidere that imports ``pxr``.

Importing this package registers the langwidere codeless schemas (``LwFaceAPI``,
``LwBonesAPI``, ``LwHierarchicalSplineAPI``, ``LwLandmarksAPI``, ``LwMuscleAPI``,
``LwPartAPI``) with USD's plugin registry, so no environment variable is needed; see
docs/usd.md for the contract and for ``PXR_PLUGINPATH_NAME`` in other applications.

The readers, writers and validators below load with their module on first use (a bake worker
that only writes chunk files does not pay for the head reader or the validator).
"""

from __future__ import annotations

import importlib

from lw_usd.usd.schema import SCHEMA_VERSION, register_schemas

register_schemas()

#: public name -> the submodule that defines it
_LAZY = {
    "read_animation": "anim_io",
    "write_animation": "anim_io",
    "describe_stage": "describe",
    "find_heads": "head_read",
    "read_head": "head_read",
    "define_head": "head_write",
    "write_head": "head_write",
    "make_prim_name": "naming",
    "open_stage": "stage_io",
    "Finding": "validate",
    "validate_stage": "validate",
}

__all__ = ["SCHEMA_VERSION", "register_schemas", *_LAZY]


def __getattr__(name: str):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{mod}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
