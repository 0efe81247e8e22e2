"""Fixtures for the CLI end-to-end tests: a small head and animation written to tmp."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "usd"))

from usd_fixtures import make_small_head, make_small_performance  # noqa: E402


@pytest.fixture
def small_shot_inputs(tmp_path):
    """(head.usda, anim.usda) of the tiny head and a 7-frame performance."""
    from lw_usd.usd import write_animation, write_head

    head, anim = tmp_path / "head.usda", tmp_path / "anim.usda"
    write_head(make_small_head(samples_per_patch=3), head)
    write_animation(make_small_performance(7), anim)
    return head, anim
