"""Shared fixtures: small synthetic hierarchical surfaces, seeded."""

from __future__ import annotations

import os

import pytest

# no test writes into the user's cache folder (tests of the cache set their own); `lw`
# subprocesses inherit this
os.environ["LW_CACHE_DIR"] = "off"
from geometry_fixtures import random_offsets, torus_base


@pytest.fixture
def torus_hs():
    from lw_usd.hbspline import make_hierarchy

    hs = make_hierarchy(torus_base(), levels=5)
    lv, ij, vals = random_offsets(hs, (40, 120, 300, 500))
    return make_hierarchy(torus_base(), levels=5, offset_levels=lv, offset_indices=ij,
                          offset_values=vals)


@pytest.fixture
def package_env() -> dict:
    """The environment of a ``python -c`` subprocess that imports the lw_usd this process
    imports (run it with ``cwd`` outside the checkout: there ``python -c`` would import the
    source tree, which a non-editable install leaves without the compiled kernels)."""
    from pathlib import Path

    import lw_usd

    root = str(Path(lw_usd.__file__).resolve().parents[1])
    return dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in (root, os.environ.get("PYTHONPATH")) if p))
