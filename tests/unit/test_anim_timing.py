"""Timing-file and capture readers/writers on small fixtures (lw_usd.anim.timing)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lw_usd.anim.arkit import ARKIT_NAMES
from lw_usd.anim.capture import read_arkit_csv
from lw_usd.anim.timing import (
    AnimationWarning,
    PhoneTimeline,
    read_moho_dat,
    read_papagayo,
    read_rhubarb_json,
    read_rhubarb_tsv,
    read_textgrid,
    read_textgrid_tiers,
    read_timeline,
    write_rhubarb_json,
    write_rhubarb_tsv,
    write_textgrid,
)
from lw_usd.errors import AnimationError

SHORT_TG = """File type = "ooTextFile"
Object class = "TextGrid"

0
1.0
<exists>
2
"IntervalTier"
"words"
0
1.0
2
0
0.5
"hi"
0.5
1.0
""
"IntervalTier"
"phones"
0
1.0
4
0
0.2
""
0.2
0.35
"HH"
0.35
0.5
"AY1"
0.5
1.0
""
"""

LONG_TG = """File type = "ooTextFile"
Object class = "TextGrid"

xmin = 0.0
xmax = 0.9
tiers? <exists>
size = 1
item []:
\titem [1]:
\t\tclass = "IntervalTier"
\t\tname = "phone"
\t\txmin = 0.0
\t\txmax = 0.9
\t\tintervals: size = 4
\t\tintervals [1]:
\t\t\txmin = 0.0
\t\t\txmax = 0.1
\t\t\ttext = ""
\t\tintervals [2]:
\t\t\txmin = 0.1
\t\t\txmax = 0.3
\t\t\ttext = "B"
\t\tintervals [3]:
\t\t\txmin = 0.3
\t\t\txmax = 0.6
\t\t\ttext = "AA1"
\t\tintervals [4]:
\t\t\txmin = 0.6
\t\t\txmax = 0.9
\t\t\ttext = "PT"
"""

PGO = """lipsync version 1
caf\xe9.wav
24
30
1
\tVoix
\tAllez caf\xe9
\t1
\t\tAllez caf\xe9
\t\t2
\t\t20
\t\t2
\t\t\tallez 2 8 2
\t\t\t\t2 AI
\t\t\t\t6 L
\t\t\t\tcaf\xe9 12 20 3
\t\t\t\t12 etc
\t\t\t\t15 FV
\t\t\t\t18 E
"""


def tl(starts, ends, labels):
    return PhoneTimeline(np.array(starts, float), np.array(ends, float), tuple(labels))


def test_rhubarb_tsv_round_trip(tmp_path):
    f = tmp_path / "cues.tsv"
    f.write_text("0.00\tX\n0.05\tD\n0.27\tC\n0.31\tB\n0.43\tX\n0.47\tX\n")
    t = read_rhubarb_tsv(f)
    assert t.labels == ("X", "D", "C", "B", "X")
    np.testing.assert_allclose(t.ends, [0.05, 0.27, 0.31, 0.43, 0.47])
    g = tmp_path / "out.tsv"
    write_rhubarb_tsv(t, g)
    u = read_rhubarb_tsv(g)
    assert u.labels == t.labels
    np.testing.assert_allclose(u.starts, t.starts)
    np.testing.assert_allclose(u.ends, t.ends)


def test_rhubarb_json_numbers_as_strings_and_round_trip(tmp_path):
    f = tmp_path / "cues.json"
    f.write_text(json.dumps({"metadata": {"duration": "0.4"}, "mouthCues": [
        {"start": "0.00", "end": "0.10", "value": "X"}, {"start": 0.1, "end": 0.4, "value": "F"}]}))
    t = read_rhubarb_json(f)
    assert t.labels == ("X", "F") and t.duration == pytest.approx(0.4)
    g = tmp_path / "out.json"
    write_rhubarb_json(t, g, sound_file="a.wav")
    u = read_rhubarb_json(g)
    np.testing.assert_allclose(u.ends, t.ends)
    assert json.loads(g.read_text())["metadata"]["soundFile"] == "a.wav"


def test_textgrid_short_format(tmp_path):
    f = tmp_path / "a.TextGrid"
    f.write_text(SHORT_TG)
    tiers = read_textgrid_tiers(f)
    assert list(tiers) == ["words", "phones"]
    ph = read_textgrid(f)
    assert ph.labels == ("sil", "HH", "AY", "sil")  # stress stripped, empty = sil
    assert read_textgrid_tiers(f)["words"].labels == ("hi", "sil")
    assert read_textgrid(f, tier="words").labels == ("HH", "AY", "sil")  # a word tier: phones


def test_textgrid_long_format_with_tabs_and_unknown_label(tmp_path):
    f = tmp_path / "b.TextGrid"
    f.write_text(LONG_TG)
    with pytest.warns(AnimationWarning, match="PT"):
        t = read_textgrid(f)
    assert t.labels == ("sil", "B", "AA", "PT")
    np.testing.assert_allclose(t.starts, [0.0, 0.1, 0.3, 0.6])


def test_textgrid_ipa_labels(tmp_path):
    f = tmp_path / "ipa.TextGrid"
    f.write_text(SHORT_TG.replace('"HH"', '"ð"').replace('"AY1"', '"tʃ"'), encoding="utf-8")
    assert read_textgrid(f).labels == ("sil", "DH", "CH", "sil")


def test_textgrid_utf16(tmp_path):
    f = tmp_path / "c.TextGrid"
    f.write_bytes(SHORT_TG.encode("utf-16"))
    assert read_textgrid(f).labels == ("sil", "HH", "AY", "sil")


@pytest.mark.parametrize("short", [False, True])
def test_textgrid_round_trip(tmp_path, short):
    t = tl([0.1, 0.3, 0.5], [0.3, 0.5, 0.8], ["M", "AA", "sil"])
    f = tmp_path / "rt.TextGrid"
    write_textgrid({"phones": t, "words": tl([0.1], [0.5], ["ma"])}, f, short=short, xmax=1.0)
    u = read_textgrid(f)
    assert u.labels == ("sil", "M", "AA", "sil", "sil")  # gaps filled with silence
    np.testing.assert_allclose(u.starts, [0.0, 0.1, 0.3, 0.5, 0.8])
    assert read_textgrid_tiers(f)["words"].labels == ("sil", "ma", "sil")
    assert read_textgrid(f, tier="words").labels == ("sil", "M", "AA", "sil")


def test_textgrid_word_tier_becomes_phones_within_each_word(tmp_path):
    """A TextGrid with words and no phones (an aligner's word level, or typed by hand): each
    word's phones (cmudict) share its interval; gaps and silences stay silence."""
    f = tmp_path / "w.TextGrid"
    write_textgrid({"Word": tl([0.1, 0.6, 0.9], [0.5, 0.9, 1.4], ["Hello", "sp", "world!"])}, f,
                   xmax=1.5)
    t = read_textgrid(f)
    assert t.labels == ("sil", "HH", "AH", "L", "OW", "sil", "sil", "W", "ER", "L", "D", "sil")
    np.testing.assert_allclose(t.starts[1:], t.ends[:-1])          # contiguous
    np.testing.assert_allclose([t.starts[1], t.ends[4], t.starts[7], t.ends[10]],
                               [0.1, 0.5, 0.9, 1.4])               # words keep their intervals
    d = t.ends - t.starts
    assert d[4] > d[2]                     # the phrase-final vowel is longer than the schwa
    assert read_textgrid_tiers(f)["Word"].labels[1] == "Hello"   # raw tiers stay as written
    # a phone tier of another name, last (as aligners write it), is still the one taken
    write_textgrid({"words": tl([0.1], [0.5], ["ma"]),
                    "segments": tl([0.1, 0.3], [0.3, 0.5], ["M", "AA1"])}, f)
    assert read_textgrid(f).labels == ("sil", "M", "AA")


def test_papagayo_latin1(tmp_path):
    f = tmp_path / "p.pgo"
    f.write_bytes(PGO.encode("latin-1"))
    t = read_papagayo(f)
    assert t.labels == ("rest", "AI", "L", "rest", "etc", "FV", "E")
    assert t.starts[1] == pytest.approx(2 / 24)
    assert t.ends[2] == pytest.approx(9 / 24)
    assert t.ends[-1] == pytest.approx(21 / 24)


def test_moho_dat(tmp_path):
    f = tmp_path / "m.dat"
    f.write_text("MohoSwitch1\n1 rest\n5 AI\n9 MBP\n12 rest\n")
    t = read_moho_dat(f, fps=24)
    assert t.labels == ("rest", "AI", "MBP", "rest")
    np.testing.assert_allclose(t.starts, np.array([0, 4, 8, 11]) / 24)
    assert read_timeline(f, fps=24).labels == t.labels


def write_csv(path, rows, names=ARKIT_NAMES, extra=("HeadYaw", "HeadPitch", "HeadRoll")):
    pascal = [n[0].upper() + n[1:] for n in names]
    lines = [",".join(["Timecode", "BlendShapeCount", *pascal, *extra])]
    lines += rows
    path.write_text("\n".join(lines) + "\n")


def arkit_row(tc, weights, extra=(0.0, 0.1, 0.0)):
    return ",".join([tc, "61", *(f"{w:.4f}" for w in weights), *(str(e) for e in extra)])


def test_arkit_csv_lost_rows_and_fps(tmp_path):
    w = np.zeros(52)
    w[ARKIT_NAMES.index("jawOpen")] = 0.5
    rows = [arkit_row(f"01:00:00:{f:02d}.250", w * (1 + f / 10)) for f in range(3)]
    rows.insert(2, "01:00:00:02.000,0")
    rows += [arkit_row("01:00:00:58.000", w), arkit_row("01:00:01:00.000", w)]
    f = tmp_path / "take.csv"
    write_csv(f, rows)
    with pytest.warns(AnimationWarning, match="1 tracking-lost"):
        take = read_arkit_csv(f)
    assert take.fps == 60.0 and take.weights.shape == (5, 52)
    np.testing.assert_allclose(take.times[:3], [0.0, 1 / 60, 2 / 60])
    assert take.times[-1] == pytest.approx(1.0 - 0.25 / 60)
    assert take.weights[1, ARKIT_NAMES.index("jawOpen")] == pytest.approx(0.55)
    np.testing.assert_allclose(take.extras["HeadPitch"], 0.1)
    with pytest.warns(AnimationWarning, match="held"):
        held = read_arkit_csv(f, lost="hold")
    assert held.weights.shape == (6, 52)
    np.testing.assert_array_equal(held.weights[2], held.weights[1])


def test_arkit_csv_quoted_numbers(tmp_path):
    f = tmp_path / "quoted.csv"
    row = ",".join(['"00:00:01:12.500"', '"61"', *['"0.25"'] * 52])
    write_csv(f, [row], extra=())
    take = read_arkit_csv(f, fps=24)
    np.testing.assert_allclose(take.weights, 0.25)
    assert take.times[0] == 0.0 and take.fps == 24.0


def test_arkit_csv_alias_headers(tmp_path):
    names = [n.replace("Left", "_L").replace("Right", "_R") for n in ARKIT_NAMES]
    f = tmp_path / "alias.csv"
    lines = [",".join(["Timecode", *names]), ",".join(["00:00:00:00", *["0.1"] * 52])]
    f.write_text("\n".join(lines))
    take = read_arkit_csv(f, fps=30)
    assert take.names == ARKIT_NAMES and take.fps == 30.0


@pytest.mark.parametrize(
    ("name", "text", "reader", "match", "reason"),
    [
        ("a.tsv", "0.0\tX\n0.1\tQ\n", read_rhubarb_tsv, r"a\.tsv@:2: expected a shape",
         "bad shape"),
        ("b.tsv", "0.2\tX\n0.1\tA\n", read_rhubarb_tsv, r"b\.tsv@:2: expected times", "order"),
        ("c.tsv", "zero\tX\n", read_rhubarb_tsv, r"c\.tsv@:1: expected a time", "not a number"),
        ("d.json", '{"mouthCues": [{"start": 0}]}', read_rhubarb_json, r"mouthCues\[0\]",
         "missing keys"),
        ("e.json", "{oops", read_rhubarb_json, r"e\.json@:1: expected JSON", "syntax"),
        ("f.TextGrid", SHORT_TG.replace("0.35\n0.5", "0.35\nhalf"), read_textgrid,
         r"f\.TextGrid@:\d+: expected interval", "bad number"),
        ("g.TextGrid", SHORT_TG[:200], read_textgrid, "end of file", "truncated"),
        ("h.pgo", "lipsync version 1\na.wav\nfast\n", read_papagayo, r"h\.pgo@:3", "bad fps"),
        ("i.dat", "Switch\n1 AI\n", read_moho_dat, r"i\.dat@:1: expected 'MohoSwitch1'",
         "header"),
        ("j.csv", "Frame,EyeBlinkLeft\n", read_arkit_csv, r"j\.csv@:1: expected first column",
         "header"),
    ],
)
def test_malformed_input(tmp_path, name, text, reader, match, reason):
    f = tmp_path / name
    f.write_text(text)
    with pytest.raises(AnimationError, match=match):
        reader(f)


def test_csv_bad_timecode_names_the_line(tmp_path):
    f = tmp_path / "k.csv"
    write_csv(f, [arkit_row("00:00:00:00.000", np.zeros(52)), arkit_row("nonsense", np.zeros(52))])
    with pytest.raises(AnimationError, match=r"k\.csv@:3: expected a timecode"):
        read_arkit_csv(f)


@pytest.mark.parametrize(("rows", "match"), [
    (["00:00:00:00.000", "00:99:00:00.000"], r"k\.csv@:3: expected a timecode HH:MM:SS:FF\.mmm "
                                             r"\(minutes and seconds 0\.\.59\)"),
    (["00:00:01:00.000", "00:00:00:05.000"], r"k\.csv@:3: expected timecodes in increasing "
                                             r"order, got '00:00:00:05\.000' after"),
])
def test_csv_timecodes_out_of_range_or_order_name_the_line(tmp_path, rows, match):
    """A corrupt timecode (it used to change the take's frame rate estimate, 48 -> 120 fps),
    or one going back (np.interp of the take would be garbage), names its line."""
    f = tmp_path / "k.csv"
    write_csv(f, [arkit_row(tc, np.zeros(52)) for tc in rows])
    with pytest.raises(AnimationError, match=match):
        read_arkit_csv(f)


def test_csv_take_across_midnight(tmp_path):
    f = tmp_path / "night.csv"
    write_csv(f, [arkit_row(tc, np.zeros(52)) for tc in
                  ("23:59:59:28.000", "23:59:59:29.000", "00:00:00:00.000", "00:00:00:01.000")])
    take = read_arkit_csv(f, fps=30)
    np.testing.assert_allclose(take.times, np.arange(4) / 30)


def test_csv_weights_outside_0_1_are_clamped_with_one_warning(tmp_path):
    w = np.zeros(52)
    w[ARKIT_NAMES.index("jawOpen")] = 7.5
    w[ARKIT_NAMES.index("eyeBlinkLeft")] = 1.004          # tracker noise: not reported
    f = tmp_path / "k.csv"
    write_csv(f, [arkit_row("00:00:00:00.000", np.zeros(52)), arkit_row("00:00:00:01.000", w)])
    with pytest.warns(AnimationWarning, match=r"k\.csv@: 1 weight\(s\) outside 0\.\.1 clamped "
                      r"\(the farthest: 7\.5 in 'JawOpen', line 3\)"):
        take = read_arkit_csv(f, fps=30)
    assert take.weights.max() == 1.0
