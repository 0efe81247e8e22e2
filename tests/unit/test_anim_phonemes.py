"""Text to phones: CMU dictionary, letter-to-sound fallback, durations (lw_usd.anim.phonemes)."""

from __future__ import annotations

import numpy as np
import pytest

from lw_usd.anim import phonemes
from lw_usd.anim.phonemes import letters_to_sounds, spell_number, text_to_timeline, text_to_words
from lw_usd.anim.timing import ARPABET

PARAGRAPH = (
    "The quick brown fox jumps over the lazy dog. Then it runs away, far into the forest, "
    "where nobody can find it. People say it still lives there, happy and free, and that "
    "on quiet evenings you can hear it laughing at the moon."
)


@pytest.mark.parametrize(
    ("word", "phones"),
    [("hello", ("HH", "AH", "L", "OW")), ("map", ("M", "AE", "P")),
     ("father", ("F", "AA", "DH", "ER")), ("judge", ("JH", "AH", "JH"))],
)
def test_known_words_come_from_cmudict(word, phones):
    (w,) = text_to_words(word)
    assert w.source == "cmudict"
    assert tuple(phonemes.strip_stress(p) for p in w.phones) == phones


def test_unknown_words_use_the_rules():
    (w,) = text_to_words("blorptastic")
    assert w.source == "rules"
    assert all(phonemes.strip_stress(p) in ARPABET for p in w.phones)
    assert w.phones[:3] == ("B", "L", "AO1")


@pytest.mark.parametrize(
    ("word", "expected"),
    [("make", ("M", "EY1", "K")), ("night", ("N", "AY1", "T")), ("phone", ("F", "OW1", "N")),
     ("city", ("S", "IH1", "T", "IY0")), ("ship", ("SH", "IH1", "P")),
     ("happy", ("HH", "AE1", "P", "IY0"))],
)
def test_letter_to_sound_rules(word, expected):
    assert letters_to_sounds(word) == expected


def test_rules_are_used_without_cmudict(monkeypatch):
    monkeypatch.setattr(phonemes, "load_cmudict", lambda: {})
    words = text_to_words("make a ship")
    assert [w.source for w in words] == ["rules"] * 3
    assert words[0].phones == ("M", "EY1", "K")


def test_numbers_are_spelled():
    assert spell_number(0) == "zero"
    assert spell_number(42) == "forty two"
    assert spell_number(1905) == "one thousand nine hundred five"
    assert [w.text for w in text_to_words("I have 23")] == ["i", "have", "twenty", "three"]


def test_timeline_strips_stress_and_pauses_at_punctuation():
    tl = text_to_timeline("Hello, world.", start=0.5)
    assert tl.starts[0] == pytest.approx(0.5)
    assert all(lab in ARPABET or lab == "sil" for lab in tl.labels)
    i = tl.labels.index("sil")
    assert tl.labels[:i] == ("HH", "AH", "L", "OW")
    assert tl.ends[i] - tl.starts[i] == pytest.approx(0.22)
    np.testing.assert_allclose(tl.starts[1:], tl.ends[:-1])  # contiguous


@pytest.mark.parametrize("wpm", [None, 190.0, 240.0])
def test_speaking_rate(wpm):
    tl = text_to_timeline(PARAGRAPH, words_per_minute=wpm)
    n_words = len(text_to_words(PARAGRAPH))
    rate = n_words / ((tl.ends[-1] - tl.starts[0]) / 60.0)
    assert 185.0 <= rate <= 245.0
    d = tl.ends - tl.starts
    speech = np.array([lab != "sil" for lab in tl.labels])
    assert 0.02 < d[speech].min() and d[speech].max() < 0.35


def test_empty_text_gives_an_empty_timeline():
    assert len(text_to_timeline("... !")) == 0
