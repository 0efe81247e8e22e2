"""The USD adapter: the only code in langwidere that imports ``pxr``.

Importing this package registers the langwidere codeless schemas (``LwFaceAPI``,
``LwBonesAPI``, ``LwHierarchicalSplineAPI``, ``LwLandmarksAPI``, ``LwMuscleAPI``,
``LwPartAPI``) with USD's plugin registry, so no environment variable is needed; see
docs/usd.md for the contract and for ``PXR_PLUGINPATH_NAME`` in other applications.
"""

from lw_usd.usd.schema import SCHEMA_VERSION, register_schemas

register_schemas()

from lw_usd.usd.anim_io import read_animation, write_animation  # noqa: E402
from lw_usd.usd.describe import describe_stage  # noqa: E402
from lw_usd.usd.head_read import find_heads, read_head  # noqa: E402
from lw_usd.usd.head_write import define_head, write_head  # noqa: E402
from lw_usd.usd.naming import make_prim_name  # noqa: E402
from lw_usd.usd.stage_io import open_stage  # noqa: E402
from lw_usd.usd.validate import Finding, validate_stage  # noqa: E402

__all__ = [
    "SCHEMA_VERSION",
    "register_schemas",
    "make_prim_name",
    "open_stage",
    "write_head",
    "define_head",
    "read_head",
    "find_heads",
    "write_animation",
    "read_animation",
    "Finding",
    "validate_stage",
    "describe_stage",
]
