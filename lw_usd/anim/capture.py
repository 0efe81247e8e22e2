"""Face-capture takes: ARKit / Live Link Face CSV -> :class:`CaptureTake`."""

from __future__ import annotations

import csv
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lw_usd.anim.arkit import ARKIT_NAMES, canonical_arkit_name
from lw_usd.anim.timing import AnimationWarning, _num, _read_text
from lw_usd.errors import AnimationError

__all__ = ["CaptureTake", "read_arkit_csv"]


@dataclass(frozen=True)
class CaptureTake:
    """A face-capture take: per-frame ARKit blendshape weights.

    Parameters
    ----------
    times : (f,) float64, seconds from the first kept row
    names : tuple of 52 str       canonical ARKit names (Apple spelling), column order
    weights : (f, 52) float64     in [0, 1]
    fps : float                   frames per second of the timecode
    extras : dict str -> (f,) float64   other numeric columns (HeadYaw, LeftEyePitch, ...)
    source : str
    """

    times: np.ndarray = field(repr=False)
    names: tuple[str, ...]
    weights: np.ndarray = field(repr=False)
    fps: float
    extras: dict = field(default_factory=dict, repr=False)
    source: str = ""


_STD_FPS = (24.0, 25.0, 30.0, 48.0, 50.0, 60.0, 120.0)
#: how far outside 0..1 a capture's weight may stray (tracker noise) before it is reported
_WEIGHT_SLACK = 0.01


def _timecode(text: str, where: str) -> tuple[float, float]:
    """``HH:MM:SS:FF[.fff]`` -> (seconds without frames, frames incl. fraction)."""
    parts = re.split(r"[:;]", text.strip())  # ';' = drop-frame timecode
    if len(parts) != 4:
        raise AnimationError(f"{where}: expected a timecode HH:MM:SS:FF.mmm, got {text!r}")
    h, m, s = (_num(p, where, "a timecode field") for p in parts[:3])
    fr = _num(parts[3], where, "a timecode frame")
    if not (h >= 0 and 0 <= m < 60 and 0 <= s < 60 and fr >= 0):
        raise AnimationError(f"{where}: expected a timecode HH:MM:SS:FF.mmm (minutes and "
                             f"seconds 0..59), got {text!r}")
    return h * 3600 + m * 60 + s, fr


def read_arkit_csv(path: str | Path, *, fps: float | None = None, lost: str = "skip"
                   ) -> CaptureTake:
    """Read an ARKit / Live Link Face CSV take.

    Parameters
    ----------
    path : CSV with a ``Timecode`` column (``HH:MM:SS:FF.mmm``), optionally
        ``BlendShapeCount``, the 52 ARKit columns (any alias spelling) and extra numeric
        columns (``HeadYaw``, ``LeftEyePitch``, ...), kept in ``extras``.
    fps : float, optional
        Timecode frame rate; default: the smallest standard rate above the largest frame field.
    lost : {"skip", "hold"}
        Rows that stop after ``BlendShapeCount`` (tracking lost) are dropped, or repeat the
        previous row's weights.
    """
    path = Path(path)
    if lost not in ("skip", "hold"):
        raise AnimationError(f"expected lost='skip' or 'hold', got {lost!r}")
    rows = list(csv.reader(_read_text(path).splitlines()))
    if not rows:
        raise AnimationError(f"@{path}@:1: expected a header row, got an empty file")
    header = [h.strip() for h in rows[0]]
    if not header or header[0].lower() != "timecode":
        raise AnimationError(f"@{path}@:1: expected first column 'Timecode', got {header[:1]!r}")
    col_of: dict[str, int] = {}
    extra_cols: dict[str, int] = {}
    for j, name in enumerate(header[1:], 1):
        canon = canonical_arkit_name(name, strict=False)
        if canon is not None:
            col_of[canon] = j
        elif name.lower() != "blendshapecount":
            extra_cols[name] = j
    missing = [n for n in ARKIT_NAMES if n not in col_of]
    if missing:
        raise AnimationError(f"@{path}@:1: expected the 52 ARKit columns, missing {missing[:5]}"
                             f"{' ...' if len(missing) > 5 else ''}")
    need = max(list(col_of.values()) + [0]) + 1
    order = [col_of[n] for n in ARKIT_NAMES]
    secs, frs, weights, extras, lines = [], [], [], {k: [] for k in extra_cols}, []
    n_lost = 0
    for no, row in enumerate(rows[1:], 2):
        if not row or not "".join(row).strip():
            continue
        where = f"@{path}@:{no}"
        sec, fr = _timecode(row[0], where)
        if len(row) < need:
            n_lost += 1
            if lost == "skip" or not weights:
                continue
            w = weights[-1]
            ex = {k: v[-1] for k, v in extras.items()}
        else:
            w = [_num(row[j], f"{where}: column {header[j]!r}") for j in order]
            ex = {k: _num(row[j], f"{where}: column {k!r}") if j < len(row) else 0.0
                  for k, j in extra_cols.items()}
        secs.append(sec)
        frs.append(fr)
        weights.append(w)
        lines.append(no)
        for k, v in ex.items():
            extras[k].append(v)
    if not weights:
        raise AnimationError(f"@{path}@: expected at least one tracked row, got none")
    if n_lost:
        warnings.warn(f"@{path}@: {n_lost} tracking-lost rows "
                      f"{'skipped' if lost == 'skip' else 'held'}", AnimationWarning,
                      stacklevel=2)
    fr_arr = np.asarray(frs)
    if fps is None:
        top = float(np.floor(fr_arr.max())) + 1.0
        fps = next((r for r in _STD_FPS if r >= top), top)
    t = np.asarray(secs) + fr_arr / fps
    # a take running past midnight: its timecode starts again at 00:00:00
    t = t + 86400.0 * np.concatenate([[0], np.cumsum(np.diff(t) < -43200.0)])
    back = np.flatnonzero(np.diff(t) < 0)
    if len(back):                 # a take's frames are read in time order; this is no take
        i = int(back[0]) + 1
        raise AnimationError(f"@{path}@:{lines[i]}: expected timecodes in increasing order, "
                             f"got {rows[lines[i] - 1][0].strip()!r} after "
                             f"{rows[lines[i - 1] - 1][0].strip()!r}")
    t = t - t[0]
    w = np.asarray(weights, np.float64)
    out = (w < -_WEIGHT_SLACK) | (w > 1.0 + _WEIGHT_SLACK)
    if out.any():
        r, c = np.unravel_index(int(np.argmax(np.abs(w - 0.5) * out)), w.shape)
        warnings.warn(f"@{path}@: {int(out.sum())} weight(s) outside 0..1 clamped (the "
                      f"farthest: {w[r, c]:g} in {header[order[c]]!r}, line {lines[r]})",
                      AnimationWarning, stacklevel=2)
    return CaptureTake(t, ARKIT_NAMES, np.clip(w, 0.0, 1.0),
                       float(fps), {k: np.asarray(v, np.float64) for k, v in extras.items()},
                       str(path))
