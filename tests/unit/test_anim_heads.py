"""Animation on real heads: blinks close the lids, speech closes and opens the lips, one
script drives every variant alike, and aged heads keep working (no pxr).

Each head is built once per module; the rig is evaluated only at the frames a test needs.
"""

from __future__ import annotations

import numpy as np
import pytest

from lw_usd.anim import compile_script, make_performance, make_resolver, make_speech
from lw_usd.errors import FaceError
from lw_usd.face.aging import WRINKLE_OFFSET_ALLOWANCE, age_head
from lw_usd.face.build import build_default_head, list_variants
from lw_usd.face.evaluate import make_head_evaluator
from lw_usd.face.facs import au_table, emotion_table
from lw_usd.face.variants import make_variant
from lw_usd.hbspline import evaluate_net

FPS = 24.0
OTHER = "alien"


@pytest.fixture(scope="module")
def default_head():
    return build_default_head()


@pytest.fixture(scope="module")
def other_head(default_head):
    assert OTHER in list_variants()
    return make_variant(default_head, OTHER)


@pytest.fixture(scope="module")
def aged_heads(default_head):
    return {age: age_head(default_head, age) for age in (8.0, 80.0)}


@pytest.fixture(scope="module")
def rigs(default_head, other_head):
    return {h.name: make_head_evaluator(h, form="cage").rig for h in (default_head, other_head)}


@pytest.fixture(scope="module")
def resolver():
    return make_resolver(au_table(), emotion_table=emotion_table())


def _frame_values(rig, perf, idx):
    names = rig.muscle_names
    act = np.stack([perf.muscles[n][idx] for n in names], axis=1)
    return rig.evaluate(act, perf.jaw[idx], perf.neck[idx], perf.gaze[idx])


def _points(head, nets, names):
    """(F, len(names), 3) landmark positions on posed finest nets (F, nu, nv, 3)."""
    uv = np.array([head.landmarks[n] for n in names])
    level = head.surface.levels - 1
    return np.stack([evaluate_net(net, uv, level=level) for net in nets])


def _lip_gaps(head, nets):
    """(F,) vertical gap (cm) between the lips on the midline, at the contact line: the lowest
    upper-lip point minus the highest lower-lip point within |v| <= 0.15 of it, on the
    columns of the UpperLipMid / LowerLipMid landmarks."""
    band = np.mod(np.linspace(-0.15, 0.15, 13), 4.0)
    level = head.surface.levels - 1
    out = []
    for net in nets:
        y = []
        for name in ("UpperLipMid", "LowerLipMid"):
            u = head.landmarks[name][0]
            uv = np.stack([np.full_like(band, u), band], 1)
            y.append(evaluate_net(net, uv, level=level)[:, 1])
        out.append(y[0].min() - y[1].max())
    return np.array(out)


# --- blinks ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def blinks(default_head, rigs, resolver):
    """A 5-minute seeded rest performance, its blink onsets and the eyelid distances (cm)
    before (18 frames), at and after (relaxed again) the peaks of its first three full blinks."""
    perf = make_performance(300.0, fps=FPS, blink=True, seed=3, resolver=resolver)
    a = perf.muscles["OrbicularisOculiPalpebral_L"]
    onsets = np.flatnonzero((a[1:] >= 0.5) & (a[:-1] < 0.5))  # rising half closure
    peaks = []
    for i in onsets:
        j = i + int(np.argmax(a[i:i + 12]))
        if a[j] > 0.95 and j > 24 and np.all(a[j - 24:j - 12] < 0.02):
            peaks.append(j)
        if len(peaks) == 3:
            break
    assert len(peaks) == 3
    # after: the first frame the lid muscle has relaxed again (blinks last ~0.3 s)
    after = [p + int(np.argmax(a[p:p + 48] < 0.02)) for p in peaks]
    assert all(q > p for p, q in zip(peaks, after))
    idx = np.array([[p - 18, p, q] for p, q in zip(peaks, after)]).ravel()
    nets = _frame_values(rigs["default"], perf, idx)
    pts = _points(default_head, nets, ["UpperEyelid_L", "LowerEyelid_L"])
    # the lid opening across the fissure: the landmarks' distance in the sagittal (y, z)
    # plane (they sit ~0.1 cm apart sideways, which is no opening)
    d = np.linalg.norm((pts[:, 0] - pts[:, 1])[:, 1:], axis=1).reshape(-1, 3)
    return perf, onsets, d


def test_blinks_at_human_rates(blinks):
    perf, onsets, _ = blinks
    rate = len(onsets) / (perf.times[-1] / 60.0)
    assert 8.0 <= rate <= 21.0, rate


def test_blinks_move_the_lids_and_open_again(blinks):
    _, _, d = blinks
    assert np.all(d[:, 1] < 0.8 * d[:, 0]), d    # the lids move towards each other
    assert np.all(d[:, 2] >= 0.9 * d[:, 0]), d   # and open again after the blink


def test_full_blinks_close_the_lids(blinks):
    _, _, d = blinks
    ratio = d[:, 1] / d[:, 0]
    assert np.all(ratio <= 0.1), ratio           # shut at the peak of a full blink


# --- speech ------------------------------------------------------------------------------

def _speech_frames(text, labels, resolver):
    """Performance of ``text`` and, per label, the frames of the middle of its phones
    (visual time = audio time - lead)."""
    start, lead = 0.3, 0.04
    perf = make_performance(2.0 + 0.1 * len(text), fps=FPS, blink=False, say=text,
                            resolver=resolver, speech_start=start, lead=lead,
                            saccades=False, breathing=False, swallow=False)
    phones = make_speech(text, start=start, lead=lead).phones
    out = {}
    for lab in labels:
        sel = [i for i, p in enumerate(phones.labels) if p.rstrip("012") == lab]
        mids = 0.5 * (phones.starts[sel] + phones.ends[sel]) - lead
        out[lab] = np.rint(mids * FPS).astype(int)
    return perf, out


def test_lips_close_on_bilabials_and_open_on_open_vowels(default_head, rigs, resolver):
    perf, frames = _speech_frames("Bob made a map", ("B", "M", "P"), resolver)
    idx = np.concatenate([frames["B"], frames["M"], frames["P"]])
    assert len(frames["B"]) == 2 and len(frames["M"]) == 2 and len(frames["P"]) == 1
    gaps = _lip_gaps(default_head, _frame_values(rigs["default"], perf, idx))
    assert np.all(gaps < 0.1), dict(zip(idx, gaps.round(3)))
    perf, frames = _speech_frames("father", ("AA",), resolver)
    gaps = _lip_gaps(default_head, _frame_values(rigs["default"], perf, frames["AA"]))
    assert np.all(gaps >= 0.3), gaps


# --- one script, two variants -----------------------------------------------------------

def _head_size(head):
    pts = _points(head, _neutral(head)[None], ["Chin", "Crown"])
    return float(np.linalg.norm(pts[0, 0] - pts[0, 1]))


def _neutral(head):
    return make_head_evaluator(head, form="cage").rig.evaluate(np.zeros(len(head.muscles)))


def test_one_script_drives_two_variants_alike(default_head, other_head, rigs, resolver):
    doc = {"version": 1, "fps": FPS, "duration": 1.0,
           "track": [{"channel": "au:12", "keys": [[0.0, 0.0], [0.5, 1.0], [1.0, 1.0]]}]}
    perf = compile_script(doc, resolver)
    evs = {h.name: make_head_evaluator(h, form="cage") for h in (default_head, other_head)}
    mats = {k: ev.activation_matrix(perf.muscles, perf.n_frames) for k, ev in evs.items()}
    assert evs["default"].muscle_names == evs[OTHER].muscle_names
    np.testing.assert_array_equal(mats["default"], mats[OTHER])
    names = sorted(default_head.landmarks)
    disp = {}
    for head in (default_head, other_head):
        nets = _frame_values(rigs[head.name], perf, np.array([0, perf.n_frames - 1]))
        pts = _points(head, nets, names)
        disp[head.name] = (pts[1] - pts[0]) / _head_size(head)
    a, b = disp["default"].ravel(), disp[OTHER].ravel()
    corr = float(np.corrcoef(a, b)[0, 1])
    mag = np.linalg.norm(b) / np.linalg.norm(a)
    assert corr > 0.9, corr
    assert 0.6 < mag < 1.6, mag


# --- aging -------------------------------------------------------------------------------

def test_aged_heads_keep_rig_and_landmarks(default_head, aged_heads, resolver):
    muscles, _ = resolver({"au:12": np.array([1.0])})
    for age, head in aged_heads.items():
        assert [m.name for m in head.muscles] == [m.name for m in default_head.muscles]
        assert head.landmarks.keys() == default_head.landmarks.keys()
        for k, uv in head.landmarks.items():
            np.testing.assert_array_equal(uv, default_head.landmarks[k])
        assert head.surface.offset_total <= 2500 + WRINKLE_OFFSET_ALLOWANCE
        gained = head.surface.offset_total - default_head.surface.offset_total
        assert 0 <= gained <= WRINKLE_OFFSET_ALLOWANCE
        ev = make_head_evaluator(head, form="cage")
        act = ev.activation_matrix({k: np.asarray(v) for k, v in muscles.items()}, 1)
        nets = np.stack([ev.rig.evaluate(np.zeros(len(ev.muscle_names))),
                         ev.rig.evaluate(act[0])])
        pts = _points(head, nets, ["MouthCorner_L", "MouthCorner_R"])
        rise = pts[1, :, 1] - pts[0, :, 1]
        assert np.all(rise > 0.2), (age, rise)


def test_age_range_and_reference(default_head):
    assert age_head(default_head, 35.0) is default_head
    for bad in (4.0, 96.0, float("nan")):
        with pytest.raises(FaceError, match="age: expected an age in 5..95 years"):
            age_head(default_head, bad)


def test_aging_changes_proportions(default_head, aged_heads):
    names = ["Chin", "Crown", "NoseTip", "Jaw_L", "Glabella"]
    p0 = _points(default_head, _neutral(default_head)[None], names)[0]
    child = _points(aged_heads[8.0], _neutral(aged_heads[8.0])[None], names)[0]
    old = _points(aged_heads[80.0], _neutral(aged_heads[80.0])[None], names)[0]

    def face_over_cranium(p):
        return (p[4, 1] - p[0, 1]) / (p[1, 1] - p[4, 1])   # glabella-chin / crown-glabella

    assert face_over_cranium(child) < face_over_cranium(p0)
    assert old[0, 1] < p0[0, 1]                # sagging chin
    assert child[2, 2] < p0[2, 2]              # smaller nose
    assert old[2, 1] < p0[2, 1]                # drooping nose tip
    assert old[3, 1] < p0[3, 1]                # jowls
    assert aged_heads[80.0].surface.offset_total > default_head.surface.offset_total
    assert aged_heads[8.0].surface.offset_total == default_head.surface.offset_total
