"""docs/usd.md shows real output: its snippets match what the writers produce today."""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import pytest
from usd_fixtures import make_small_head, make_small_performance

from lw_usd.usd import write_animation, write_head

DOC = Path(__file__).resolve().parents[2] / "docs" / "usd.md"
FIX = ("update the snippet in docs/usd.md from the output of write_head(make_small_head("
       "samples_per_patch=1) with one part) / write_animation(make_small_performance(3))")


def _snippet(name: str) -> list[str]:
    text = DOC.read_text()
    m = re.search(rf"<!-- snippet: {name} -->\n```\n(.*?)\n```", text, re.S)
    assert m, f"docs/usd.md has no '{name}' snippet"
    return m.group(1).splitlines()


#: derived float geometry: only the declaration is compared (values follow the evaluator's
#: round-off, which may change in the last bits)
_GEOMETRY = re.compile(r"\b(points|normals|extent|primvars:st) = ")


def _same(doc_line: str, real_line: str) -> bool:
    if "langwidere:toolVersion" in doc_line:
        return "langwidere:toolVersion" in real_line
    if _GEOMETRY.search(doc_line):
        return real_line.split(" = ")[0] == doc_line.split(" = ")[0]
    if "..." in doc_line:
        return real_line.startswith(doc_line.split("...")[0].rstrip())
    return doc_line == real_line


@pytest.mark.skipif(not DOC.exists(), reason="needs the source checkout")
@pytest.mark.parametrize("name", ["head", "anim"])
def test_snippets_are_real_output(tmp_path, name):
    if name == "head":
        head = make_small_head(samples_per_patch=1)
        path = tmp_path / "head.usda"
        write_head(replace(head, parts=head.parts[:1]), path)
    else:
        path = tmp_path / "anim.usda"
        write_animation(make_small_performance(frames=3), path)
    real = path.read_text().rstrip("\n").splitlines()
    doc = _snippet(name)
    assert len(doc) == len(real), FIX
    for d, r in zip(doc, real):
        assert _same(d, r), f"{FIX}\n  docs: {d[:120]}\n  real: {r[:120]}"
