"""The muscle vocabulary every langwidere head shares (one list, used by the face and the
animation layers): anatomical base names, each present as ``<Base>_L`` and ``<Base>_R``
(``_L`` is the character's left, +X)."""

from __future__ import annotations

__all__ = ["MUSCLE_BASES", "MUSCLE_NAMES"]

#: the anatomical muscles every head has, without side suffix, in order
MUSCLE_BASES: tuple[str, ...] = (
    "FrontalisMedial", "FrontalisLateral", "CorrugatorSupercilii", "Procerus",
    "LevatorPalpebrae", "OrbicularisOculiOrbital", "OrbicularisOculiPalpebral",
    "LevatorLabiiSuperiorisAlaequeNasi", "LevatorLabiiSuperioris", "ZygomaticMinor",
    "ZygomaticMajor", "LevatorAnguliOris", "Buccinator", "DepressorAnguliOris",
    "DepressorLabiiInferioris", "Mentalis", "Risorius", "Platysma", "Incisivus",
    "OrbicularisOrisUpper", "OrbicularisOrisLower", "CompressorNaris", "DilatorNaris",
)

#: every muscle name, ``<Base>_L`` then ``<Base>_R`` per base (46 names)
MUSCLE_NAMES: tuple[str, ...] = tuple(f"{b}_{s}" for b in MUSCLE_BASES for s in ("L", "R"))
