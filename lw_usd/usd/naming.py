"""Prim names from artist names, and prim paths built with ``Sdf.Path`` (never by hand)."""

from __future__ import annotations

import re

from pxr import Sdf, Tf

from lw_usd.errors import UsdError

__all__ = ["make_prim_name", "make_child_path", "make_prim_path"]

_SEPARATORS = re.compile(r"[\s\-.:/\\]+")
_UNDERSCORES = re.compile(r"_+")


def make_prim_name(artist_name: str) -> str:
    """A valid USD prim name for an artist's name, deterministically.

    Valid identifiers are kept as they are (``ZygomaticMajor_L``); otherwise every run of
    characters USD does not allow (spaces, dashes, dots, brackets, ...) becomes one ``_``,
    leading and trailing ``_`` are dropped and a leading digit gets a ``_`` prefix
    (``"3 Eye-L"`` -> ``_3_Eye_L``, ``"Levator labii-sup. (L)"`` -> ``Levator_labii_sup_L``).

    Raises
    ------
    UsdError
        ``artist_name`` is not a string or has no character to keep.
    """
    if not isinstance(artist_name, str):
        raise UsdError(f"prim name: expected a string, got {type(artist_name).__name__} "
                       f"{artist_name!r}")
    if Sdf.Path.IsValidIdentifier(artist_name):
        return artist_name
    text = _SEPARATORS.sub("_", artist_name.strip())
    text = Tf.MakeValidIdentifier(f"_{text}" if text[:1].isdigit() else text)
    text = _UNDERSCORES.sub("_", text).strip("_")
    if not any(c.isalnum() for c in artist_name) or not text:
        raise UsdError(f"prim name: expected a name with letters or digits, got {artist_name!r}")
    name = f"_{text}" if text[0].isdigit() else text
    if not Sdf.Path.IsValidIdentifier(name):  # pragma: no cover - MakeValidIdentifier contract
        raise UsdError(f"prim name: cannot make a valid identifier from {artist_name!r}")
    return name


def make_child_path(parent: Sdf.Path | str, artist_name: str) -> Sdf.Path:
    """``parent`` / ``make_prim_name(artist_name)`` as an ``Sdf.Path``."""
    return make_prim_path(parent).AppendChild(make_prim_name(artist_name))


def make_prim_path(path: Sdf.Path | str) -> Sdf.Path:
    """An absolute prim path from a string or ``Sdf.Path`` (``"/Head"``).

    Raises
    ------
    UsdError
        Not an absolute prim path.
    """
    if isinstance(path, Sdf.Path):
        p = path
    elif isinstance(path, str) and _is_valid_path_string(path):
        p = Sdf.Path(path)
    else:
        p = Sdf.Path()
    if p.isEmpty or not p.IsAbsolutePath() or not (p.IsPrimPath() or p.IsAbsoluteRootPath()):
        raise UsdError(f"prim path: expected an absolute prim path such as '/Head', got {path!r}")
    return p


def _is_valid_path_string(text: str) -> bool:
    ok = Sdf.Path.IsValidPathString(text)
    return bool(ok[0] if isinstance(ok, tuple) else ok)
