"""Helpers of the ``lw bake`` tests."""

from __future__ import annotations

from pipeline.cli import main


def bake_ok(head, anim, out, *extra):
    """``lw bake HEAD ANIM -o OUT --quiet EXTRA...``, which must succeed."""
    assert main(["bake", str(head), str(anim), "-o", str(out), "--quiet", *extra]) == 0


def tree_bytes(folder):
    """The bytes of every USD file of the shots under ``folder``, by relative path."""
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.suffix in (".usd", ".usdc",
                                                                              ".usda")
            and "shot" in p.as_posix()}
