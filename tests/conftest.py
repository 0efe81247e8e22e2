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
