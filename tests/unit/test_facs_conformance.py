"""FACS conformance of the default head: every action unit moves its landmarks as FACS says.

The head is built once per module; the rig is used directly and the skin is read with
``evaluate_net`` at landmark parameters. Units: cm; +X is the character's left, +Y up, +Z
forward. Magnitudes are checked against a human range (millimetres to about 1.5 cm).
"""

from __future__ import annotations

import numpy as np
import pytest

from lw_usd.anim.resolve import make_resolver
from lw_usd.face.build import build_default_head, list_variants
from lw_usd.face.facs import REQUIRED_AUS, au_table, emotion_table
from lw_usd.face.variants import make_variant
from lw_usd.hbspline import evaluate_net
from lw_usd.muscles import make_muscle_rig

#: extra probe points (u, v): the upper lip above the canine, its lateral part (under the
#: nasolabial fold) and the top of the cheek
_PROBES = {
    "UpperLipSide_L": (1.0, 0.35),
    "UpperLipLateral_L": (1.6, 0.3),
    "CheekTop_L": (0.8, 1.1),
}


class _Face:
    """A head, its rig and helpers to read landmark motion under an AU."""

    def __init__(self, head):
        self.head = head
        self.rig = make_muscle_rig(head.surface, head.muscles, head.bones)
        self.resolver = make_resolver(au_table(), emotion_table=emotion_table())
        uv = dict(head.landmarks)
        uv.update({k: np.asarray(v, float) for k, v in _PROBES.items()})
        self.names = list(uv)
        self.uv = np.array([uv[n] for n in self.names])
        self.neutral = self.points({})

    def activations(self, channels: dict[str, float]) -> tuple[np.ndarray, float]:
        if not channels:
            return np.zeros(len(self.rig.muscle_names)), 0.0
        muscles, jaw = self.resolver({k: np.array([v]) for k, v in channels.items()})
        return self.rig.activation_matrix({m: v for m, v in muscles.items()})[0], float(jaw[0])

    def points(self, channels: dict[str, float]) -> dict[str, np.ndarray]:
        act, jaw = self.activations(channels)
        net = self.rig.evaluate(act, jaw)
        top = self.head.surface.levels - 1
        return dict(zip(self.names, evaluate_net(net, self.uv, level=top)))

    def delta(self, au: str, amount: float = 1.0) -> dict[str, np.ndarray]:
        p = self.points({f"au:{au}": amount})
        return {n: p[n] - self.neutral[n] for n in self.names} | {"_points": p}


def _aperture(p: dict, side: str = "L") -> float:
    return float(np.linalg.norm(p[f"UpperEyelid_{side}"] - p[f"LowerEyelid_{side}"]))


def _lip_gap(p: dict) -> float:
    return float(np.linalg.norm(p["UpperLipMid"] - p["LowerLipMid"]))


def _width(p: dict) -> float:
    return float(np.linalg.norm(p["MouthCorner_L"] - p["MouthCorner_R"]))


@pytest.fixture(scope="module")
def face() -> _Face:
    return _Face(build_default_head(samples_per_patch=8))


# (AU, check(delta, neutral, scale)) with scale 1 on the default head, looser on variants
def _check_au(face: _Face, au: str, loose: float = 1.0) -> None:
    d = face.delta(au)
    n = face.neutral
    p = d["_points"]
    k = loose

    def up(name, lo):
        assert d[name][1] > lo * k, f"AU{au}: {name} dy = {d[name][1]:.3f} cm"

    def down(name, lo):
        assert d[name][1] < -lo * k, f"AU{au}: {name} dy = {d[name][1]:.3f} cm"

    if au == "1":
        up("InnerBrow_L", 0.3)
        assert d["InnerBrow_L"][1] > d["OuterBrow_L"][1]
    elif au == "2":
        up("OuterBrow_L", 0.3)
        assert d["OuterBrow_L"][1] > d["InnerBrow_L"][1]
    elif au == "4":
        down("InnerBrow_L", 0.2)
        assert d["InnerBrow_L"][0] < -0.05 * k and d["InnerBrow_R"][0] > 0.05 * k
    elif au == "5":
        assert _aperture(p) > (1.0 + 0.1 * k) * _aperture(n)
        up("UpperEyelid_L", 0.15)
    elif au == "6":
        up("CheekTop_L", 0.1)
    elif au == "7":
        assert _aperture(p) < (1.0 - 0.05 * k) * _aperture(n)
    elif au == "9":
        up("Nostril_L", 0.3)
    elif au == "10":
        up("UpperLipSide_L", 0.15)
    elif au == "11":
        up("UpperLipLateral_L", 0.1)
        assert d["UpperLipLateral_L"][0] > 0.05 * k, "pulled laterally"
    elif au == "12":
        up("MouthCorner_L", 0.4)
        assert d["MouthCorner_L"][2] < -0.05 * k, "corner moves back"
        assert d["MouthCorner_L"][0] > 0.1 * k and d["MouthCorner_R"][0] < -0.1 * k
    elif au == "15":
        down("MouthCorner_L", 0.2)
    elif au == "16":
        down("LowerLipMid", 0.1)
    elif au == "17":
        up("Chin", 0.1)
    elif au == "20":
        assert d["MouthCorner_L"][0] > 0.3 * k and d["MouthCorner_R"][0] < -0.3 * k
    elif au in ("23", "24"):
        assert _lip_gap(p) <= _lip_gap(n) + 0.05
        assert 0.1 * k < _width(n) - _width(p) < 1.5
    elif au in ("18", "22"):
        assert d["MouthCorner_L"][0] < -0.2 * k and d["MouthCorner_R"][0] > 0.2 * k
        assert d["MouthCorner_L"][2] > 0.05 * k and d["MouthCorner_R"][2] > 0.05 * k, \
            "the corners move forward"
    elif au == "26":
        assert _lip_gap(p) - _lip_gap(n) >= 1.0 * k
    elif au in ("43", "45"):   # narrowed, not closed: see the xfail below
        assert _aperture(p, "L") < (1.0 - 0.15 * k) * _aperture(n, "L")
        assert _aperture(p, "R") < (1.0 - 0.15 * k) * _aperture(n, "R")
    elif au == "46":
        assert _aperture(p, "L") < (1.0 - 0.15 * k) * _aperture(n, "L")
        assert abs(_aperture(p, "R") - _aperture(n, "R")) < 0.05 * _aperture(n, "R")
    # every AU moves something, within a human range
    moved = max(float(np.linalg.norm(v)) for key, v in d.items() if key != "_points")
    assert moved > 0.05, f"AU{au} moves nothing"
    if au not in ("26", "27"):   # the skin muscles: millimetres to about 1.5 cm
        top = 1.5 if loose == 1.0 else 2.0
        assert moved < top, f"AU{au} moves a landmark {moved:.2f} cm"


CHECKED = ("1", "2", "4", "5", "6", "7", "9", "10", "11", "12", "15", "16", "17", "18", "20",
           "22", "23", "24", "26", "43", "45", "46")


@pytest.mark.parametrize("au", CHECKED)
def test_au_moves_landmarks_as_facs_describes(face, au):
    _check_au(face, au)


@pytest.mark.parametrize("au", [a for a in REQUIRED_AUS if a not in CHECKED])
def test_other_aus_move_the_face_in_range(face, au):
    d = face.delta(au)
    moved = max(float(np.linalg.norm(v)) for k, v in d.items() if k != "_points")
    assert moved > 0.05, f"AU{au} moves nothing"
    assert moved < (5.0 if au == "27" else 1.5), f"AU{au}: largest motion {moved:.2f} cm"


def test_unilateral_au_moves_one_side(face):
    d = face.delta("12", 1.0)
    p = face.points({"au:12:L": 1.0})
    dl = p["MouthCorner_L"] - face.neutral["MouthCorner_L"]
    dr = p["MouthCorner_R"] - face.neutral["MouthCorner_R"]
    assert np.allclose(dl, d["MouthCorner_L"], atol=1e-6)
    assert np.linalg.norm(dr) < 0.05


def test_left_right_symmetry(face):
    d = face.delta("12")
    left, right = d["MouthCorner_L"], d["MouthCorner_R"]
    assert np.allclose(left, right * np.array([-1.0, 1.0, 1.0]), atol=0.03)


def _opening(p: dict, side: str = "L") -> float:
    """The lid opening across the fissure: the lid landmarks' distance in the sagittal (y, z)
    plane (the two landmarks sit ~0.1 cm apart sideways on the sampled surface, which is no
    opening)."""
    d = p[f"UpperEyelid_{side}"] - p[f"LowerEyelid_{side}"]
    return float(np.hypot(d[1], d[2]))


@pytest.mark.parametrize("au", ["43", "45"])
def test_blink_closes_the_aperture_to_a_tenth(face, au):
    p = face.delta(au)["_points"]
    for side in "LR":
        assert _opening(p, side) <= 0.1 * _opening(face.neutral, side)
        # closed, not crossed: the upper lid ends at most a little below the lower one
        assert p[f"UpperEyelid_{side}"][1] - p[f"LowerEyelid_{side}"][1] > -0.1


def test_wink_closes_one_eye(face):
    p = face.delta("46")["_points"]
    assert _opening(p, "L") <= 0.1 * _opening(face.neutral, "L")
    assert _opening(p, "R") > 0.9 * _opening(face.neutral, "R")


def test_half_blink_half_closes(face):
    """Closure is gradual: half the activation leaves roughly half the opening."""
    p = face.points({"au:45": 0.5})
    ratio = _opening(p) / _opening(face.neutral)
    assert 0.35 < ratio < 0.7


def test_everything_at_full_activation_stays_finite(face):
    rig = face.rig
    act = np.ones((2, len(rig.muscle_names)))
    nets = rig.evaluate(act, np.array([0.0, 30.0]))
    neutral = rig.evaluate(np.zeros(len(rig.muscle_names)))
    assert np.all(np.isfinite(nets))
    assert np.abs(nets - neutral[None]).max() < 6.0


def test_emotions_resolve_and_stay_in_range(face):
    for emotion in emotion_table():
        act, jaw = face.activations({f"emotion:{emotion}": 1.0})
        assert act.max() <= 1.0 and act.max() > 0.0
        net = face.rig.evaluate(act, jaw)
        assert np.all(np.isfinite(net))


@pytest.fixture(scope="module", params=[v for v in list_variants() if v != "default"])
def variant(request, face) -> _Face:
    # what build_head(name) does, from the module's default head (saves rebuilding it)
    return _Face(make_variant(face.head, request.param))


@pytest.mark.parametrize("au", CHECKED)
def test_variants_conform_loosely(variant, au):
    _check_au(variant, au, loose=0.5)
