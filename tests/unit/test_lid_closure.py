"""Fissure closure (lw_usd.muscles.closure): the palpebral orbicularis shuts the default eye.

The lids turn round the eye centre, so they keep their distance from it; the closure follows
the head; the margin fibres shorten far less than a fully contracted muscle may (25%).
"""

from __future__ import annotations

import numpy as np
import pytest

from lw_usd.face.build import build_default_head
from lw_usd.hbspline import evaluate_net
from lw_usd.muscles import make_muscle_rig
from lw_usd.muscles.pose import head_transform

LIDS = ("UpperEyelid_L", "LowerEyelid_L", "UpperEyelid_R", "LowerEyelid_R")


@pytest.fixture(scope="module")
def face():
    head = build_default_head()
    rig = make_muscle_rig(head.surface, head.muscles, head.bones)
    return head, rig


def _lids(face, amount: float, neck=None):
    head, rig = face
    names = list(rig.muscle_names)
    act = np.zeros(len(names))
    for side in "LR":
        act[names.index(f"OrbicularisOculiPalpebral_{side}")] = amount
    net = rig.evaluate(act, 0.0, neck)
    uv = np.array([head.landmarks[n] for n in LIDS])
    return evaluate_net(net, uv, level=head.surface.levels - 1)


def test_the_palpebral_sphincter_closes_by_turning_round_the_eye(face):
    head, _ = face
    rest, shut = _lids(face, 0.0), _lids(face, 1.0)
    centres = head.bones.eye_centers[[0, 0, 1, 1]]
    moved = np.linalg.norm(shut - rest, axis=1)
    assert np.all(moved[[0, 2]] > 0.5)               # the upper lids come down
    assert np.all(moved[[1, 3]] > 0.2)               # the lower lids come up
    d0 = np.linalg.norm(rest - centres, axis=1)
    d1 = np.linalg.norm(shut - centres, axis=1)
    # round the eye, not into it: the upper-lid landmark sits on the margin's inner lip,
    # which rounds out onto the lid surface as the lid shuts (measured +0.13 cm)
    assert np.all(np.abs(d1 - d0) < 0.15), (d0, d1)
    assert np.all(d1 > 1.2 + 0.1)                    # clear of the eyeball (radius 1.2 cm)


def test_closure_is_linear_in_the_activation(face):
    rest = _lids(face, 0.0)
    gaps = []
    for a in (0.25, 0.5, 0.75):
        p = _lids(face, a)
        gaps.append(np.linalg.norm(p[0] - p[1]))
    g0 = np.linalg.norm(rest[0] - rest[1])
    steps = -np.diff([g0, *gaps])
    assert np.all(steps > 0.2) and np.ptp(steps) < 0.1, steps


def test_closure_follows_the_head(face):
    """The lids' motion under a turned head is the same motion, turned (the skin round the
    eyes is not exactly rigid under the neck blend, so compare the motion, not the points)."""
    neck = np.array([10.0, 25.0, -5.0])
    head, _ = face
    t = head_transform(head.bones, neck)[:3, :3]
    turned = (_lids(face, 1.0, neck) - _lids(face, 0.0, neck)) @ t   # back to the head frame
    np.testing.assert_allclose(turned, _lids(face, 1.0) - _lids(face, 0.0), atol=0.04)


def test_margin_fibres_shorten_less_than_a_full_contraction(face):
    """The lid margins from canthus to canthus, arcs over the globe that the closure turns
    down onto it, change length by far less than the 25% a muscle may shorten (paper
    section 2.3.4). Measured on the default head: upper 4.03 -> 4.11 cm (+2.0%; the medial
    upper margin lies under the brow, so only 9 of 19 positions are sampled), lower 3.97 ->
    3.81 cm (-4.1%)."""
    head, rig = face
    hs = head.surface
    top = hs.levels - 1
    m = next(x for x in head.muscles if x.name == "OrbicularisOculiPalpebral_L")
    names = list(rig.muscle_names)
    act = np.zeros(len(names))
    act[names.index(m.name)] = 1.0
    net0, net1 = rig.evaluate(np.zeros(len(names)), 0.0), rig.evaluate(act, 0.0)
    c = head.bones.eye_centers[0]
    uu, vv = np.meshgrid(np.linspace(0.2, 1.7, 301), np.linspace(1.0, 1.8, 161), indexing="ij")
    uv = np.stack([uu.ravel(), vv.ravel()], -1)
    p = evaluate_net(net0, uv, level=top)
    n = np.cross(evaluate_net(net0, uv, level=top, deriv=(1, 0)),
                 evaluate_net(net0, uv, level=top, deriv=(0, 1)))
    foci = evaluate_net(net0, m.foci, level=top)
    k = (foci[1] - foci[0]) / np.linalg.norm(foci[1] - foci[0])
    mid = foci.mean(0)
    e0 = (mid - c) - ((mid - c) @ k) * k
    e0 /= np.linalg.norm(e0)
    rel = p - c
    dist = np.linalg.norm(rel, axis=1)
    beta = np.arctan2(rel @ np.cross(k, e0), rel @ e0)
    x = (rel @ k - (mid - c) @ k) / (0.5 * np.linalg.norm(foci[1] - foci[0]))
    # the margin: per position along the canthal line, the outward-facing skin near the eye
    # that comes nearest the canthal plane (the lip where the lid meets the eyeball)
    shell = (np.einsum("ij,ij->i", n, rel) > 0.0) & (rel @ (mid - c) > 0) & (dist < 1.75)
    for sign in (-1.0, 1.0):                          # upper, lower
        pick = []
        for b in np.linspace(-0.9, 0.9, 19):
            sel = np.flatnonzero(shell & (np.abs(x - b) < 0.05) & (np.sign(beta) == sign))
            if len(sel):
                pick.append(sel[np.argmin(np.abs(beta[sel]))])
        assert len(pick) >= 8
        q = np.vstack([m.foci[:1], uv[pick], m.foci[1:]])
        lengths = [np.linalg.norm(np.diff(evaluate_net(net, q, level=top), axis=0),
                                  axis=1).sum() for net in (net0, net1)]
        assert abs(1.0 - lengths[1] / lengths[0]) < 0.25, lengths


def test_closure_field_is_stable_under_rounding(face):
    """Nodes on the line of the foci (the back of the socket) belong to both lids: a
    perturbation at the rounding level must not flip their turn from one lid to the other."""
    from lw_usd.muscles.fields import make_field

    head, rig = face
    m = next(x for x in head.muscles if x.name == "OrbicularisOculiPalpebral_L")
    neutral = rig.evaluate(np.zeros(len(rig.muscle_names)), all_levels=True)[m.level]
    f0 = make_field(head.surface, neutral, m, head.bones.eye_centers)
    rng = np.random.default_rng(0)
    for _ in range(3):
        noisy = neutral * (1.0 + rng.normal(scale=1e-15, size=neutral.shape))
        f1 = make_field(head.surface, noisy, m, head.bones.eye_centers)
        np.testing.assert_array_equal(f0.vertices, f1.vertices)
        assert np.abs(f0.closure.phi - f1.closure.phi).max() < 1e-9
