"""``lw head new -o FILE [--variant NAME] [--age YEARS]``: aged heads from the command line."""

from __future__ import annotations

import json

import pytest

from pipeline.cli import main


@pytest.mark.parametrize("age", ["4", "96", "nan", "-3"])
def test_age_outside_range_is_a_usage_error(age, tmp_path, capsys):
    out = tmp_path / "h.usda"
    assert main(["head", "new", "-o", str(out), "--age", age]) == 2
    err = capsys.readouterr().err
    assert "--age: expected years in 5..95" in err and "Traceback" not in err
    assert not out.exists()


def test_age_writes_an_aged_head(tmp_path, capsys):
    from lw_usd.usd import read_head

    out = tmp_path / "old.usda"
    assert main(["head", "new", "-o", str(out), "--age", "80", "--samples", "4",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["age"] == 80.0 and summary["variant"] == "default"
    assert 1818 < summary["offsets"] <= 1818 + 600      # the default head's, plus wrinkles
    head = read_head(out)
    assert head.name == "default_age80" and len(head.muscles) == summary["muscles"]
