"""Readers and writers for lip-sync timing files and face-capture takes.

Phone / mouth-shape timings become a :class:`PhoneTimeline` (``starts``, ``ends``, ``labels``):

* Rhubarb Lip Sync TSV (``time<TAB>shape``) and JSON (``mouthCues``), shapes A-H and X;
* Praat TextGrid, short and long text formats (UTF-8 or UTF-16), one interval tier;
* Papagayo ``.pgo`` projects and MOHO switch ``.dat`` files (Preston Blair mouth names).

Face-capture takes (ARKit / Live Link Face CSV) become a :class:`CaptureTake`
(:mod:`.capture`, re-exported here).

Labels are kept as written, except that TextGrid ARPAbet stress digits are stripped and
empty labels become ``"sil"``. Malformed input raises :class:`AnimationError` naming
``@file@:line``; unknown TextGrid labels are tolerated with an :class:`AnimationWarning`.
"""

from __future__ import annotations

import json
import math
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lw_usd.errors import AnimationError
from lw_usd.procs import write_text_atomically

__all__ = [
    "AnimationWarning",
    "PhoneTimeline",
    "ARPABET",
    "RHUBARB_SHAPES",
    "read_timeline",
    "read_rhubarb_tsv",
    "read_rhubarb_json",
    "read_textgrid",
    "read_textgrid_tiers",
    "read_papagayo",
    "read_moho_dat",
    "write_rhubarb_tsv",
    "write_rhubarb_json",
    "write_textgrid",
]

#: the 39 ARPAbet phones of the CMU dictionary (no stress digits)
ARPABET: frozenset[str] = frozenset(
    "AA AE AH AO AW AY B CH D DH EH ER EY F G HH IH IY JH K L M N NG OW OY P R S SH T TH UH UW "
    "V W Y Z ZH".split()
)
#: Rhubarb Lip Sync mouth shapes (A-F basic, G H X extended)
RHUBARB_SHAPES: tuple[str, ...] = ("A", "B", "C", "D", "E", "F", "G", "H", "X")
_SILENCE = {"", "sil", "sp", "spn", "<sil>", "pau", "#", "_"}
#: a small IPA -> ARPAbet table so IPA-labelled alignments map to visemes
_IPA = {
    "ɑ": "AA", "ɑː": "AA", "a": "AA", "æ": "AE", "ʌ": "AH", "ə": "AH", "ɔ": "AO", "ɔː": "AO",
    "aʊ": "AW", "aɪ": "AY", "b": "B", "tʃ": "CH", "d": "D", "ð": "DH", "ɛ": "EH", "e": "EH",
    "ɝ": "ER", "ɚ": "ER", "eɪ": "EY", "f": "F", "ɡ": "G", "g": "G", "h": "HH", "ɪ": "IH",
    "i": "IY", "iː": "IY", "dʒ": "JH", "k": "K", "l": "L", "m": "M", "n": "N", "ŋ": "NG",
    "oʊ": "OW", "o": "OW", "ɔɪ": "OY", "p": "P", "ɹ": "R", "r": "R", "s": "S", "ʃ": "SH",
    "t": "T", "θ": "TH", "ʊ": "UH", "u": "UW", "uː": "UW", "v": "V", "w": "W", "j": "Y",
    "z": "Z", "ʒ": "ZH", "ɾ": "D", "ʔ": "T",
}


class AnimationWarning(UserWarning):
    """A tolerated oddity in an animation input (unknown label, skipped capture row)."""


@dataclass(frozen=True)
class PhoneTimeline:
    """Labelled intervals on a time axis.

    Parameters
    ----------
    starts : (n,) float64, seconds
    ends : (n,) float64, seconds, ``ends >= starts``
    labels : tuple of n str      phones (ARPAbet), visemes, Rhubarb or Preston Blair shapes
    source : str                 file it came from, or ""
    """

    starts: np.ndarray = field(repr=False)
    ends: np.ndarray = field(repr=False)
    labels: tuple[str, ...]
    source: str = ""

    def __len__(self) -> int:
        return len(self.labels)

    @property
    def duration(self) -> float:
        """End of the last interval in seconds (0 if empty)."""
        return float(self.ends[-1]) if len(self.labels) else 0.0


def _timeline(starts, ends, labels, source: str) -> PhoneTimeline:
    return PhoneTimeline(np.asarray(starts, np.float64), np.asarray(ends, np.float64),
                         tuple(labels), source)


def _read_text(path: Path) -> str:
    try:
        raw = path.read_bytes()
    except FileNotFoundError as exc:
        raise AnimationError(f"@{path}@: expected an existing file, got none") from exc
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        return raw.decode("utf-16")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def _num(text, where: str, what: str = "a number") -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise AnimationError(f"{where}: expected {what}, got {text!r}") from None
    if not math.isfinite(value):
        raise AnimationError(f"{where}: expected a finite {what.removeprefix('a ')}, "
                             f"got {text!r}")
    return value


# ---------------------------------------------------------------- Rhubarb

def _check_shape(shape: str, where: str) -> str:
    if shape not in RHUBARB_SHAPES:
        raise AnimationError(f"{where}: expected a shape in {'/'.join(RHUBARB_SHAPES)}, "
                             f"got {shape!r}")
    return shape


def read_rhubarb_tsv(path: str | Path) -> PhoneTimeline:
    """Read Rhubarb TSV: one ``time<TAB>shape`` cue per line; each lasts until the next.

    The last line only marks the end (Rhubarb writes the final ``X`` at the duration).
    """
    path = Path(path)
    cues: list[tuple[float, str]] = []
    for no, line in enumerate(_read_text(path).splitlines(), 1):
        if not line.strip():
            continue
        parts = line.split()
        where = f"@{path}@:{no}"
        if len(parts) != 2:
            raise AnimationError(f"{where}: expected 'time<TAB>shape', got {line!r}")
        t = _num(parts[0], where, "a time in seconds")
        if cues and t < cues[-1][0]:
            raise AnimationError(f"{where}: expected times not decreasing, got {t} after "
                                 f"{cues[-1][0]}")
        cues.append((t, _check_shape(parts[1], where)))
    if not cues:
        raise AnimationError(f"@{path}@: expected at least one cue, got an empty file")
    if len(cues) == 1:
        return _timeline([cues[0][0]], [cues[0][0]], [cues[0][1]], str(path))
    starts = [c[0] for c in cues[:-1]]
    ends = [c[0] for c in cues[1:]]
    return _timeline(starts, ends, [c[1] for c in cues[:-1]], str(path))


def read_rhubarb_json(path: str | Path) -> PhoneTimeline:
    """Read Rhubarb JSON (``{"metadata": ..., "mouthCues": [{start, end, value}]}``).

    Numbers stored as strings are accepted.
    """
    path = Path(path)
    try:
        doc = json.loads(_read_text(path))
    except json.JSONDecodeError as exc:
        raise AnimationError(f"@{path}@:{exc.lineno}: expected JSON, got {exc.msg}") from None
    cues = doc.get("mouthCues") if isinstance(doc, dict) else None
    if not isinstance(cues, list):
        raise AnimationError(f"@{path}@: mouthCues: expected a list of cues, got "
                             f"{type(cues).__name__}")
    starts, ends, labels = [], [], []
    for i, cue in enumerate(cues):
        where = f"@{path}@: mouthCues[{i}]"
        if not isinstance(cue, dict) or not {"start", "end", "value"} <= cue.keys():
            raise AnimationError(f"{where}: expected {{start, end, value}}, got {cue!r}")
        s, e = _num(cue["start"], where + ".start"), _num(cue["end"], where + ".end")
        if e < s:
            raise AnimationError(f"{where}: expected end >= start, got {e} < {s}")
        starts.append(s)
        ends.append(e)
        labels.append(_check_shape(str(cue["value"]), where + ".value"))
    return _timeline(starts, ends, labels, str(path))


def write_rhubarb_tsv(timeline: PhoneTimeline, path: str | Path) -> None:
    """Write Rhubarb TSV: a cue per interval plus a final ``X`` at the end time."""
    lines = [f"{s:.3f}\t{lab}" for s, lab in zip(timeline.starts, timeline.labels)]
    if len(timeline):
        lines.append(f"{timeline.ends[-1]:.3f}\tX")
    write_text_atomically(path, "\n".join(lines) + "\n")


def write_rhubarb_json(timeline: PhoneTimeline, path: str | Path, *, sound_file: str = ""
                       ) -> None:
    """Write Rhubarb JSON with ``metadata`` (soundFile, duration) and ``mouthCues``."""
    doc = {
        "metadata": {"soundFile": sound_file, "duration": round(timeline.duration, 3)},
        "mouthCues": [
            {"start": round(float(s), 3), "end": round(float(e), 3), "value": lab}
            for s, e, lab in zip(timeline.starts, timeline.ends, timeline.labels)
        ],
    }
    write_text_atomically(path, json.dumps(doc, indent=2) + "\n")


# ---------------------------------------------------------------- TextGrid

_TG_TOKEN = re.compile(r'"(?:[^"]|"")*"|\[\d*\]|<exists>|<absent>|'
                       r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|!.*$", re.M)


def _tg_tokens(text: str) -> list[tuple[str, int]]:
    toks, line_starts = [], [0] + [m.end() for m in re.finditer("\n", text)]
    for m in _TG_TOKEN.finditer(text):
        tok = m.group(0)
        if tok.startswith(("[", "!")):
            continue
        line = int(np.searchsorted(line_starts, m.start(), side="right"))
        toks.append((tok, line))
    return toks


def _clean_label(raw: str) -> str:
    lab = raw.strip()
    if lab.lower() in _SILENCE:
        return "sil"
    up = re.sub(r"[0-2]$", "", lab.upper())
    if up in ARPABET:
        return up
    return _IPA.get(lab, lab)


def read_textgrid_tiers(path: str | Path, *, clean: bool = True) -> dict[str, PhoneTimeline]:
    """Read every interval tier of a Praat TextGrid (short or long text format).

    Parameters
    ----------
    path : TextGrid file (UTF-8, UTF-16 or Latin-1)
    clean : bool
        Strip stress digits, map silence / empty labels to ``"sil"`` and IPA to ARPAbet;
        other labels (words, unknown phones) are kept as written.

    Returns
    -------
    dict tier name -> PhoneTimeline, in file order (point tiers are skipped)
    """
    path = Path(path)
    toks = _tg_tokens(_read_text(path))
    pos = 0

    def take(what: str) -> tuple[str, int]:
        nonlocal pos
        if pos >= len(toks):
            last = toks[-1][1] if toks else 1
            raise AnimationError(f"@{path}@:{last}: expected {what}, got end of file")
        pos += 1
        return toks[pos - 1]

    def string(what: str) -> tuple[str, int]:
        tok, line = take(what)
        if not tok.startswith('"'):
            raise AnimationError(f"@{path}@:{line}: expected {what} (a quoted string), "
                                 f"got {tok!r}")
        return tok[1:-1].replace('""', '"'), line

    def number(what: str) -> float:
        tok, line = take(what)
        return _num(tok, f"@{path}@:{line}", what)

    kind, line = string("'File type = \"ooTextFile\"'")
    if kind not in ("ooTextFile", "ooTextFile short"):
        raise AnimationError(f"@{path}@:{line}: expected File type \"ooTextFile\", got {kind!r}")
    cls, line = string("Object class")
    if not cls.startswith("TextGrid"):
        raise AnimationError(f"@{path}@:{line}: expected Object class \"TextGrid\", got {cls!r}")
    number("xmin")
    number("xmax")
    flag, line = take("<exists>")
    if flag != "<exists>":
        return {}
    n_tiers = int(number("tier count"))
    tiers: dict[str, PhoneTimeline] = {}
    for _ in range(n_tiers):
        tclass, _line = string("tier class")
        name, _line = string("tier name")
        number("tier xmin")
        number("tier xmax")
        n = int(number("interval count"))
        if tclass == "TextTier":
            for _ in range(n):
                number("point time")
                string("point mark")
            continue
        if tclass != "IntervalTier":
            raise AnimationError(f"@{path}@:{_line}: expected IntervalTier or TextTier, "
                                 f"got {tclass!r}")
        starts, ends, labels = [], [], []
        for _ in range(n):
            s, e = number("interval xmin"), number("interval xmax")
            lab, lline = string("interval text")
            if e < s:
                raise AnimationError(f"@{path}@:{lline}: expected xmax >= xmin, got {e} < {s}")
            starts.append(s)
            ends.append(e)
            labels.append(_clean_label(lab) if clean else lab)
        tiers[name] = _timeline(starts, ends, labels, str(path))
    return tiers


def _is_word_tier(name: str) -> bool:
    return name.strip().lower() in ("word", "words")


def _looks_like_phones(tl: PhoneTimeline) -> bool:
    """Whether most (80%) of a tier's labels, silences aside, are phones (ARPAbet)."""
    said = [lab for lab in tl.labels if lab != "sil"]
    return bool(said) and sum(lab in ARPABET for lab in said) >= 0.8 * len(said)


def read_textgrid(path: str | Path, *, tier: str | None = None) -> PhoneTimeline:
    """Read the phone tier of a TextGrid, or make one from its word tier.

    Parameters
    ----------
    tier : str, optional
        Tier name; default: the first tier named ``phones``/``phone``/``phonemes``
        (any case), else the last interval tier if most of its labels are phones, else the
        first named ``words``/``word`` (any case), else the last. A word tier's text is
        turned into phones that share each word's interval
        (:func:`lw_usd.anim.phonemes.words_to_timeline`). Labels of a phone tier that are not
        ARPAbet raise an :class:`AnimationWarning` (they are kept; visemes
        treat them as silence).
    """
    path = Path(path)
    tiers = read_textgrid_tiers(path)
    if not tiers:
        raise AnimationError(f"@{path}@: expected at least one interval tier, got none")
    if tier is not None and tier not in tiers:
        raise AnimationError(f"@{path}@: expected a tier named one of {list(tiers)}, "
                             f"got {tier!r}")
    if tier is not None:
        tiers = {tier: tiers[tier]}
    name = next((n for n in tiers if n.lower() in ("phones", "phone", "phonemes")), None)
    if name is None:            # the last tier when it holds phones, else a word tier
        last = list(tiers)[-1]
        words = next((n for n in tiers if _is_word_tier(n)), None)
        name = last if words is None or _looks_like_phones(tiers[last]) else words
    if _is_word_tier(name):
        from lw_usd.anim.phonemes import words_to_timeline

        return words_to_timeline(read_textgrid_tiers(path, clean=False)[name])
    tl = tiers[name]
    unknown = sorted({lab for lab in tl.labels if lab != "sil" and lab not in ARPABET})
    if unknown and (tier is None or "phon" in name.lower()):
        n = sum(lab in unknown for lab in tl.labels)
        what, it = (("interval has an unknown phone label", "it maps") if n == 1 else
                    ("intervals have unknown phone labels", "they map"))
        warnings.warn(f"@{path}@: tier {name!r}: {n} {what} "
                      f"{unknown[:6]}{' ...' if len(unknown) > 6 else ''}, kept as written "
                      f"({it} to 'sil')", AnimationWarning, stacklevel=2)
    return tl


def write_textgrid(tiers: dict[str, PhoneTimeline] | PhoneTimeline, path: str | Path, *,
                   short: bool = False, xmin: float = 0.0, xmax: float | None = None) -> None:
    """Write interval tiers as a Praat TextGrid (long format, or short with ``short=True``).

    ``sil`` labels are written as empty intervals; gaps between intervals are filled with
    empty intervals, as Praat requires contiguous tiers.
    """
    if isinstance(tiers, PhoneTimeline):
        tiers = {"phones": tiers}
    end = xmax if xmax is not None else max([t.duration for t in tiers.values()] + [xmin])
    filled = {}
    for name, tl in tiers.items():
        rows, t = [], xmin
        for s, e, lab in zip(tl.starts, tl.ends, tl.labels):
            if s > t + 1e-9:
                rows.append((t, float(s), ""))
            rows.append((float(s), float(e), "" if lab == "sil" else lab))
            t = float(e)
        if t < end - 1e-9 or not rows:
            rows.append((t, end, ""))
        filled[name] = rows

    def q(s: str) -> str:
        return '"' + s.replace('"', '""') + '"'

    out = ['File type = "ooTextFile"', 'Object class = "TextGrid"', ""]
    if short:
        out += [repr(xmin), repr(end), "<exists>", str(len(filled))]
        for name, rows in filled.items():
            out += [q("IntervalTier"), q(name), repr(xmin), repr(end), str(len(rows))]
            for s, e, lab in rows:
                out += [repr(s), repr(e), q(lab)]
    else:
        out += [f"xmin = {xmin!r} ", f"xmax = {end!r} ", "tiers? <exists> ",
                f"size = {len(filled)} ", "item []: "]
        for k, (name, rows) in enumerate(filled.items(), 1):
            out += [f"    item [{k}]:", '        class = "IntervalTier" ',
                    f"        name = {q(name)} ", f"        xmin = {xmin!r} ",
                    f"        xmax = {end!r} ", f"        intervals: size = {len(rows)} "]
            for j, (s, e, lab) in enumerate(rows, 1):
                out += [f"        intervals [{j}]:", f"            xmin = {s!r} ",
                        f"            xmax = {e!r} ", f"            text = {q(lab)} "]
    write_text_atomically(path, "\n".join(out) + "\n")


# ---------------------------------------------------------------- Papagayo / MOHO

def read_papagayo(path: str | Path, *, voice: int | None = None) -> PhoneTimeline:
    """Read a Papagayo ``.pgo`` project (``lipsync version 1``; Preston Blair phonemes).

    Each phoneme lasts until the next phoneme of its word, the last one until the word's end
    frame + 1; gaps between words are ``rest``. Frame ``f`` is at time ``f / fps``.

    Parameters
    ----------
    voice : int, optional
        Voice index; default: all voices merged in time order.
    """
    path = Path(path)
    lines = _read_text(path).splitlines()
    pos = 0

    def nxt(what: str) -> tuple[str, str]:
        nonlocal pos
        while pos < len(lines) and not lines[pos].strip():
            pos += 1
        if pos >= len(lines):
            raise AnimationError(f"@{path}@:{len(lines)}: expected {what}, got end of file")
        pos += 1
        return lines[pos - 1].strip(), f"@{path}@:{pos}"

    head, where = nxt("'lipsync version 1'")
    if not head.lower().startswith("lipsync version"):
        raise AnimationError(f"{where}: expected 'lipsync version 1', got {head!r}")
    nxt("sound file path")

    def integer(what: str) -> int:
        text, where = nxt(what)
        return int(_num(text, where, what))

    text, where = nxt("frames per second")
    fps = _num(text, where, "frames per second")
    integer("frame count")
    intervals: list[tuple[float, float, str, int]] = []
    for v in range(integer("voice count")):
        nxt("voice name")
        nxt("voice text")
        for _ in range(integer("phrase count")):
            nxt("phrase text")
            integer("phrase start frame")
            integer("phrase end frame")
            for _ in range(integer("word count")):
                text, where = nxt("'word start end count'")
                parts = text.split()
                if len(parts) < 4:
                    raise AnimationError(f"{where}: expected 'word start end count', got {text!r}")
                w_start, w_end, n_ph = (int(_num(p, where, "an integer")) for p in parts[-3:])
                phones = []
                for _ in range(n_ph):
                    text, where = nxt("'frame phoneme'")
                    parts = text.split()
                    if len(parts) != 2:
                        raise AnimationError(f"{where}: expected 'frame phoneme', got {text!r}")
                    phones.append((int(_num(parts[0], where, "a frame")), parts[1]))
                for j, (f, lab) in enumerate(phones):
                    f_end = phones[j + 1][0] if j + 1 < len(phones) else w_end + 1
                    if f_end > f:
                        intervals.append((f / fps, f_end / fps, lab, v))
    if voice is not None:
        intervals = [iv for iv in intervals if iv[3] == voice]
    intervals.sort()
    starts, ends, labels, t = [], [], [], 0.0
    for s, e, lab, _v in intervals:
        s = max(s, t)
        if s > t + 1e-9:
            starts.append(t)
            ends.append(s)
            labels.append("rest")
        if e > s:
            starts.append(s)
            ends.append(e)
            labels.append(lab)
            t = e
    return _timeline(starts, ends, labels, str(path))


def read_moho_dat(path: str | Path, *, fps: float = 24.0) -> PhoneTimeline:
    """Read a MOHO switch ``.dat`` (``MohoSwitch1`` then ``frame phoneme`` lines, 1-based).

    Each phoneme lasts until the next; the last one lasts one frame.
    """
    path = Path(path)
    rows: list[tuple[int, str]] = []
    lines = _read_text(path).splitlines()
    if not lines or lines[0].strip() != "MohoSwitch1":
        got = lines[0].strip() if lines else "an empty file"
        raise AnimationError(f"@{path}@:1: expected 'MohoSwitch1', got {got!r}")
    for no, line in enumerate(lines[1:], 2):
        if not line.strip():
            continue
        parts = line.split()
        where = f"@{path}@:{no}"
        if len(parts) != 2:
            raise AnimationError(f"{where}: expected 'frame phoneme', got {line!r}")
        f = int(_num(parts[0], where, "a frame number"))
        if rows and f <= rows[-1][0]:
            raise AnimationError(f"{where}: expected increasing frames, got {f} after "
                                 f"{rows[-1][0]}")
        rows.append((f, parts[1]))
    frames = [f - 1 for f, _ in rows]
    starts = [f / fps for f in frames]
    ends = starts[1:] + [(frames[-1] + 1) / fps] if rows else []
    return _timeline(starts, ends, [lab for _, lab in rows], str(path))


def read_timeline(path: str | Path, *, fps: float = 24.0) -> PhoneTimeline:
    """Read any supported timing file, choosing the reader by extension
    (``.tsv``/``.txt`` Rhubarb, ``.json`` Rhubarb, ``.textgrid``, ``.pgo``, ``.dat``)."""
    path = Path(path)
    ext = path.suffix.lower()
    readers = {".tsv": read_rhubarb_tsv, ".txt": read_rhubarb_tsv, ".json": read_rhubarb_json,
               ".textgrid": read_textgrid, ".pgo": read_papagayo}
    if ext == ".dat":
        return read_moho_dat(path, fps=fps)
    if ext not in readers:
        raise AnimationError(f"@{path}@: expected a timing file (.tsv .json .TextGrid .pgo "
                             f".dat), got extension {ext!r}")
    return readers[ext](path)


def __getattr__(name: str):
    """Lazy re-export of the capture reader (PEP 562; avoids an import cycle)."""
    if name in ("CaptureTake", "read_arkit_csv"):
        from lw_usd.anim import capture

        return getattr(capture, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
