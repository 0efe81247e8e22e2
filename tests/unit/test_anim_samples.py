"""Every reader on the real sample files in ../shared/data/samples (skipped when absent)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from lw_usd.anim.arkit import retarget_take
from lw_usd.anim.capture import read_arkit_csv
from lw_usd.anim.speech import make_speech
from lw_usd.anim.timing import (
    AnimationWarning,
    read_papagayo,
    read_rhubarb_json,
    read_rhubarb_tsv,
    read_textgrid,
    read_textgrid_tiers,
)

SAMPLES = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "samples"
pytestmark = pytest.mark.skipif(not SAMPLES.is_dir(), reason="../shared/data/samples absent")


def test_rhubarb_samples():
    t = read_rhubarb_tsv(SAMPLES / "rhubarb" / "animesuro_A.tsv")
    assert len(t) == 94 and t.duration == pytest.approx(16.95)
    hi_tsv = read_rhubarb_tsv(SAMPLES / "rhubarb" / "rhubarb_readme_hi_example.tsv")
    hi_json = read_rhubarb_json(SAMPLES / "rhubarb" / "rhubarb_readme_hi_example.json")
    assert hi_tsv.labels == hi_json.labels == ("X", "D", "C", "B", "X")
    np.testing.assert_allclose(hi_tsv.ends, hi_json.ends)
    assert make_speech(t).visemes.labels[:3] == ("sil", "kk", "E")


def test_textgrid_samples():
    mfa = SAMPLES / "textgrid" / "mfa_acoustic_corpus.TextGrid"
    tiers = read_textgrid_tiers(mfa)
    assert list(tiers) == ["words", "phones"]
    assert len(tiers["words"]) == 71  # intervals, silences included
    phones = read_textgrid(mfa)
    assert len(phones) == 216 and phones.duration == pytest.approx(26.72325)
    assert not any(lab[-1].isdigit() for lab in phones.labels)
    with pytest.warns(AnimationWarning, match="PT"):
        bobby = read_textgrid(SAMPLES / "textgrid" / "praatio_bobby_phones.TextGrid")
    assert len(bobby) == 15 and bobby.starts[0] == pytest.approx(0.0124716553288)
    assert bobby.labels[1:3] == ("B", "AA")
    words = read_textgrid_tiers(SAMPLES / "audio" / "praatio_bobby_words.TextGrid")
    assert words["word"].labels[1:5] == ("BOBBY", "RIPPED", "THE", "LEDGER")
    # its word tier made into phones (it has no phone tier) against the aligned phones: the
    # same phones (the aligner's unknown 'PT' is our P T), each starting within 0.06 s
    made = read_textgrid(SAMPLES / "audio" / "praatio_bobby_words.TextGrid")
    aligned = [lab for lab in bobby.labels if lab != "PT"]
    assert [lab for lab in made.labels if lab not in ("P", "T")] == aligned
    ours = [i for i, lab in enumerate(made.labels) if lab not in ("P", "T")]
    theirs = [i for i, lab in enumerate(bobby.labels) if lab != "PT"]
    assert np.abs(made.starts[ours] - bobby.starts[theirs]).max() < 0.06


def test_papagayo_sample():
    t = read_papagayo(SAMPLES / "papagayo" / "lostmoho_lame.pgo")
    assert t.labels[:3] == ("rest", "O", "rest")
    assert t.duration == pytest.approx(96 / 24)
    assert "MBP" in t.labels


def test_arkit_sample_and_retarget():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AnimationWarning)
        take = read_arkit_csv(SAMPLES / "arkit_csv"
                              / "jmtechart_MySlate_3_Jason_Millers_iPhone.csv")
    assert take.fps == 60.0 and take.weights.shape == (328, 52)
    assert take.weights[:, take.names.index("jawOpen")].max() == pytest.approx(0.82, abs=0.01)
    perf = retarget_take(take, fps=24)
    assert perf.n_frames == int(take.times[-1] * 24) + 1
    assert perf.jaw.max() > 20.0
    assert perf.activation_matrix().max() <= 1.0
