"""FACS tables: action units -> muscle activations, emotions -> action units.

The tables are editable data (``lw_usd/face/data/facs.json``); they are the same for every head,
because every head built with langwidere uses the same anatomical muscle names and the
activations are normalized to the muscle as a biological unit (paper §2.3.4).
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources

from lw_usd.errors import FaceError

__all__ = ["load_facs", "au_table", "emotion_table", "au_names", "REQUIRED_AUS",
           "intensity_from_letter"]

#: the action units the default tables cover (issue "default head"; 26/27 through the jaw)
REQUIRED_AUS = ("1", "2", "4", "5", "6", "7", "9", "10", "11", "12", "13", "14", "15", "16",
                "17", "18", "20", "22", "23", "24", "25", "26", "27", "28", "43", "45", "46")


@lru_cache(maxsize=1)
def load_facs() -> dict:
    """The parsed ``facs.json`` (cached; treat as read-only)."""
    text = resources.files("lw_usd.face").joinpath("data/facs.json").read_text("utf-8")
    data = json.loads(text)
    missing = [au for au in REQUIRED_AUS if au not in data["action_units"]]
    if missing:
        raise FaceError(f"facs.json: expected action units {', '.join(missing)}, got none")
    return data


def au_table() -> dict[str, dict[str, float]]:
    """AU number (str) -> {muscle name, base name or "jaw": weight at full intensity}."""
    return {au: dict(entry["muscles"]) for au, entry in load_facs()["action_units"].items()}


def au_names() -> dict[str, str]:
    """AU number -> FACS name (``"12"`` -> ``"lip corner puller"``)."""
    return {au: entry["name"] for au, entry in load_facs()["action_units"].items()}


def emotion_table() -> dict[str, dict[str, float]]:
    """Emotion -> {AU (``"12"`` or side-restricted ``"12:R"``): intensity}."""
    return {name: dict(aus) for name, aus in load_facs()["emotions"].items()}


def intensity_from_letter(letter: str) -> float:
    """FACS intensity letter A..E -> activation scale 0.2..1.0."""
    table = load_facs()["intensity_letters"]
    if letter.upper() not in table:
        raise FaceError(f"FACS intensity: expected one of {', '.join(table)}, got {letter!r}")
    return float(table[letter.upper()])
