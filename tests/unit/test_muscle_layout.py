"""The default muscle layout: names, kinds, levels, anatomy of the placement, every variant."""

from __future__ import annotations

import numpy as np
import pytest

from lw_usd.anim.channels import MUSCLE_NAMES
from lw_usd.face.build import build_default_head, list_variants
from lw_usd.face.landmarks import landmark_points, mirror_uv
from lw_usd.face.muscle_layout import MUSCLE_BASES, default_muscles, muscle_specs
from lw_usd.face.variants import make_variant
from lw_usd.hbspline import evaluate_net, make_operators, push_down
from lw_usd.muscles import make_muscle_rig

_JAW_MUSCLES = ("Mentalis", "DepressorAnguliOris", "DepressorLabiiInferioris", "Platysma")


@pytest.fixture(scope="module")
def head():
    return build_default_head(samples_per_patch=8)


@pytest.fixture(scope="module")
def by_name(head):
    return {m.name: m for m in head.muscles}


def _points(hs, uv: np.ndarray, level: int) -> np.ndarray:
    nets = push_down(make_operators(hs))
    return evaluate_net(nets[level], np.atleast_2d(uv), periodic=hs.periodic, level=level)


def _jaw_weight(head, uv: np.ndarray) -> float:
    """The jaw weight of the level-0 surface at ``uv`` (the B-spline blend of the weights)."""
    w = np.repeat(np.asarray(head.bones.jaw_weights, float)[..., None], 3, axis=2)
    return float(evaluate_net(w, np.atleast_2d(uv), periodic=head.surface.periodic,
                              level=0)[0, 0])


def test_the_default_head_has_the_46_named_muscles(head):
    names = [m.name for m in head.muscles]
    assert len(names) == 46 and len(set(names)) == 46
    assert set(names) == set(MUSCLE_NAMES)
    assert names == [f"{b}_{s}" for b in MUSCLE_BASES for s in ("L", "R")]
    assert [s.base for s in muscle_specs()] == list(MUSCLE_BASES)


def test_kinds_contractions_and_levels_follow_the_paper(by_name, head):
    top = head.surface.levels - 1
    for side in ("L", "R"):
        m = {b: by_name[f"{b}_{side}"] for b in MUSCLE_BASES}
        assert m["OrbicularisOculiOrbital"].kind == "sphincter"
        assert m["OrbicularisOculiPalpebral"].kind == "sphincter"
        assert m["OrbicularisOrisUpper"].kind == "floating"
        assert m["OrbicularisOrisLower"].kind == "floating"
        assert m["DepressorAnguliOris"].kind == "triangular"
        assert m["CompressorNaris"].kind == "pinned"
        assert m["ZygomaticMajor"].kind == "fan"
        for b in ("FrontalisMedial", "FrontalisLateral"):
            assert m[b].kind == "sheet" and m[b].contraction == "typeIII"
        # the lids slide over the globe: the Type III (curvature-following) sphincter
        assert m["OrbicularisOculiPalpebral"].contraction == "typeIII"
        others = [x for b, x in m.items()
                  if not b.startswith("Frontalis") and b != "OrbicularisOculiPalpebral"]
        assert all(x.contraction == "typeI" for x in others)
        for b, x in m.items():
            assert 2 <= x.level <= top, b
            if x.kind in ("sphincter", "floating"):
                assert x.attachment_level == x.level, b   # no bony origin
            else:
                assert x.attachment_level <= 1 < x.level, b    # bone -> skin


def test_the_right_side_mirrors_the_left(by_name):
    for b in MUSCLE_BASES:
        left, right = by_name[f"{b}_L"], by_name[f"{b}_R"]
        for a in ("attachment", "insertion"):
            assert np.allclose(mirror_uv(getattr(left, a)), getattr(right, a)), (b, a)
        if left.kind == "sphincter":
            assert np.allclose([mirror_uv(f) for f in left.foci], right.foci), b
        assert (left.kind, left.level, left.width, left.length) == \
            (right.kind, right.level, right.width, right.length)


def test_jaw_muscles_attach_to_the_jaw_and_skull_muscles_to_the_skull(by_name, head):
    for b in _JAW_MUSCLES:
        m = by_name[f"{b}_L"]
        assert m.attachment_level == 0
        assert _jaw_weight(head, m.attachment) > 0.5, b
    for b in ("FrontalisMedial", "CorrugatorSupercilii", "ZygomaticMajor", "LevatorAnguliOris",
              "LevatorLabiiSuperioris", "Procerus"):
        assert _jaw_weight(head, by_name[f"{b}_L"].attachment) < 0.05, b


def test_placement_is_anatomical(by_name, head):
    hs = head.surface
    top = hs.levels - 1
    lm = landmark_points(hs, head.landmarks)

    def ends(name):
        m = by_name[name]
        return (_points(hs, m.attachment, m.attachment_level)[0],
                _points(hs, m.insertion, m.level if m.kind != "pinned" else m.attachment_level)[0])

    # the zygomaticus major runs from the cheekbone (above, lateral) to the mouth corner
    a, b = ends("ZygomaticMajor_L")
    assert np.linalg.norm(b - lm["MouthCorner_L"]) < 0.5
    assert a[1] > b[1] + 2.0 and a[0] > b[0] + 1.0
    # the frontalis pulls the brows up from the forehead
    for name, brow in (("FrontalisMedial_L", "InnerBrow_L"), ("FrontalisLateral_L", "OuterBrow_L")):
        a, b = ends(name)
        assert a[1] > lm[brow][1] + 1.5 and abs(b[1] - lm[brow][1]) < 0.8
    # corrugator: from the medial brow ridge to the mid brow
    a, b = ends("CorrugatorSupercilii_L")
    assert a[0] < b[0] and abs(b[1] - lm["InnerBrow_L"][1]) < 1.0
    # depressors pull from below, mentalis lies on the chin
    for name in ("DepressorAnguliOris_L", "DepressorLabiiInferioris_L"):
        a, b = ends(name)
        assert a[1] < b[1] - 1.0
    a, b = ends("Mentalis_L")
    assert np.linalg.norm(b - lm["Chin"]) < 1.5
    # the eye sphincters are centred on the eye
    eye = head.bones.eye_centers[0]
    for name in ("OrbicularisOculiOrbital_L", "OrbicularisOculiPalpebral_L"):
        f = _points(hs, by_name[name].foci, top)
        assert np.linalg.norm(f.mean(axis=0)[:2] - eye[:2]) < 2.0
    # left muscles lie on the left (+X) half
    for b in MUSCLE_BASES:
        a, i = ends(f"{b}_L")
        assert a[0] + i[0] > 0.0, b


def test_rest_lengths_are_human(head):
    rig = make_muscle_rig(head.surface, head.muscles, head.bones)
    assert np.all(rig.rest_lengths > 0.5) and np.all(rig.rest_lengths < 10.0)
    assert np.allclose(rig.rest_lengths[0::2], rig.rest_lengths[1::2], rtol=0.02)


@pytest.mark.parametrize("variant", [v for v in list_variants() if v != "default"])
def test_layout_places_on_every_variant(head, variant):
    """Re-placing on a variant finds nearly the same parameters and a working rig."""
    other = make_variant(head, variant)
    placed = default_muscles(other)
    assert [m.name for m in placed] == [m.name for m in head.muscles]
    rig = make_muscle_rig(other.surface, placed, other.bones)
    ref = make_muscle_rig(head.surface, head.muscles, head.bones)
    ratio = rig.rest_lengths / ref.rest_lengths
    # the variants reshape the face (the cartoon's nose is twice as large), so lengths change
    assert np.all(ratio > 0.4) and np.all(ratio < 3.0)
    net = rig.evaluate(np.full(len(placed), 0.6))
    assert np.all(np.isfinite(net))
