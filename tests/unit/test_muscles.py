"""Muscle kinds, contraction types, normalization and interaction on synthetic surfaces."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from geometry_fixtures import random_offsets, torus_base
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lw_usd.errors import LangwidereError, MuscleError
from lw_usd.hbspline import (
    evaluate_net,
    make_basis,
    make_hierarchy,
    make_operators,
    push_down,
    surface_frames,
)
from lw_usd.muscles import (
    KINDS,
    MuscleWarning,
    combine_displacements,
    make_muscle,
    make_muscle_rig,
    thickening,
)
from lw_usd.muscles.fields import fade, node_parameters, rise

SCALE = 2.0          # cm per level-0 patch of the flat patch
A, I = (2.0, 4.0), (5.0, 4.0)
FOCI = ((3.0, 4.0), (5.0, 4.0))


def flat_surface(n: int = 8, scale: float = SCALE, levels: int = 3):
    """An open flat patch z = 0 whose parameterization is uniform: S(u, v) = scale (u, v, 0)."""
    g = make_basis(n, periodic=False).nodes()
    u, v = np.meshgrid(g, g, indexing="ij")
    return make_hierarchy(np.stack([u * scale, v * scale, np.zeros_like(u)], -1),
                          levels=levels, periodic=(False, False))


def torus_surface(scale: float = 1.0, offsets: bool = True):
    hs = make_hierarchy(torus_base() * scale, levels=4)
    if not offsets:
        return hs
    lv, ij, vals = random_offsets(hs, (30, 80, 150), seed=3, scale=0.3 * scale)
    return make_hierarchy(torus_base() * scale, levels=4, offset_levels=lv, offset_indices=ij,
                          offset_values=vals)


def muscle(kind: str, name: str = "M", **kw):
    opts = dict(contraction="typeIII", level=2, attachment_level=0, attachment=A, insertion=I,
                foci=FOCI, length=1.4, width=0.3, angle=50.0)
    opts.update(kw)
    return make_muscle(name, kind, **opts)


def level_motion(rig, a, level):
    """Displacement ``(n_k, 3)`` of the level-k net at activations ``a`` vs rest."""
    rest = rig.evaluate(np.zeros(len(rig.muscles)), all_levels=True)[level]
    moved = rig.evaluate(np.asarray(a, dtype=float), all_levels=True)[level]
    return (moved - rest).reshape(-1, 3), rest.reshape(-1, 3)


def surface_point(hs, net, level, uv):
    return evaluate_net(net, np.asarray(uv, float)[None], periodic=hs.periodic, level=level)[0]


# ------------------------------------------------------------------ rest and areas
def test_zero_activation_is_the_rest_surface_exactly():
    hs = torus_surface()
    ms = [muscle(k, f"M{i}", insertion=(3.5, 1.0), attachment=(2.0, 0.5),
                 foci=((2.0, 0.5), (3.0, 0.5)), level=1 + i % 3)
          for i, k in enumerate(KINDS)]
    rig = make_muscle_rig(hs, ms)
    ref = push_down(make_operators(hs))
    got = rig.evaluate(np.zeros(len(ms)), all_levels=True)
    for k in range(hs.levels):
        np.testing.assert_allclose(got[k], ref[k], rtol=0, atol=1e-12)
    batch = rig.evaluate(np.zeros((3, len(ms))))
    assert batch.shape == (3, *hs.grid_shape(hs.levels - 1), 3)
    assert np.array_equal(batch[0], batch[2])


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("contraction", ["typeI", "typeII", "typeIII"])
def test_each_kind_moves_only_inside_its_area(kind, contraction):
    hs = flat_surface()
    rig = make_muscle_rig(hs, [muscle(kind, contraction=contraction)])
    d, _ = level_motion(rig, [1.0], 2)
    level, verts, w = rig.influence("M")
    assert level == 2 and len(verts) > 10 and np.all((w > 0) & (w <= 1))
    moved = np.flatnonzero(np.linalg.norm(d, axis=1) > 0)
    assert len(moved) > 10
    assert set(moved) <= set(verts)


def test_profiles_are_c1_and_vanish_at_the_edge():
    t = np.linspace(0, 1, 2001)
    for f in (rise(t), fade(t, 0.0, 1.0), fade(t, 0.5, 1.0)):
        slope = np.diff(f) / np.diff(t)
        assert np.max(np.abs(np.diff(slope))) < 0.02        # no jump in slope anywhere
    assert fade(np.array([1.0]), 0.5, 1.0)[0] == 0.0 and abs(rise(np.array([0.0]))[0]) == 0.0


def _nodes_xy(hs, k, verts):
    return node_parameters(hs, k)[verts] * SCALE


@pytest.mark.parametrize("kind", ["fan", "sheet", "triangular"])
def test_fan_sheet_triangular_move_most_near_the_insertion(kind):
    hs = flat_surface()
    rig = make_muscle_rig(hs, [muscle(kind)])
    d, rest = level_motion(rig, [1.0], 2)
    best = np.argmax(np.linalg.norm(d, axis=1))
    assert np.linalg.norm(rest[best, :2] - np.array(I) * SCALE) <= 0.75 * SCALE
    assert np.allclose(d[:, 2], 0.0, atol=1e-12)         # Type III on a flat patch: no bulge


def test_fan_converges_towards_the_attachment():
    hs = flat_surface()
    rig = make_muscle_rig(hs, [muscle("fan")])
    d, rest = level_motion(rig, [1.0], 2)
    moved = np.linalg.norm(d, axis=1) > 1e-6
    to_a = np.array([*A, 0.0]) * SCALE - rest[moved]
    cos = np.sum(d[moved] * to_a, 1) / np.linalg.norm(d[moved], axis=1) / np.linalg.norm(to_a,
                                                                                          axis=1)
    np.testing.assert_allclose(cos, 1.0, atol=1e-9)


def test_sheet_pulls_in_parallel():
    hs = flat_surface()
    rig = make_muscle_rig(hs, [muscle("sheet")])
    d, _ = level_motion(rig, [1.0], 2)
    moved = np.linalg.norm(d, axis=1) > 1e-9
    assert np.all(d[moved, 0] < 0) and np.allclose(d[moved, 1], 0.0, atol=1e-12)


def test_sphincter_contracts_towards_the_midpoint_of_its_foci():
    hs = flat_surface()
    rig = make_muscle_rig(hs, [muscle("sphincter")])
    d, rest = level_motion(rig, [1.0], 2)
    c = np.array([4.0, 4.0, 0.0]) * SCALE
    moved = np.linalg.norm(d, axis=1) > 1e-6
    to_c = c - rest[moved]
    cross = d[moved, 0] * to_c[:, 1] - d[moved, 1] * to_c[:, 0]
    assert np.all(np.sum(d[moved] * to_c, 1) > 0)
    np.testing.assert_allclose(cross, 0.0, atol=1e-9)
    # inside the plateau the contraction is linear: 25% of the distance to the centre
    inner = np.linalg.norm(to_c, axis=1) < 0.45 * SCALE   # inside r = 1/2 of the ellipse
    np.testing.assert_allclose(np.linalg.norm(d[moved][inner], axis=1),
                               rig.gains[0] / rig.rest_lengths[0]
                               * np.linalg.norm(to_c[inner], axis=1), rtol=1e-9)
    assert 0.2 < rig.gains[0] / rig.rest_lengths[0] < 0.3


def test_triangular_converges_towards_the_insertion():
    hs = flat_surface()
    m = muscle("triangular")
    rig = make_muscle_rig(hs, [m])
    d, rest = level_motion(rig, [1.0], 2)
    apex = (np.array(A) + m.length * (np.array(I) - np.array(A))) * SCALE   # beyond insertion
    moved = np.linalg.norm(d, axis=1) > 1e-6
    from_apex = rest[moved, :2] - apex
    cross = d[moved, 0] * from_apex[:, 1] - d[moved, 1] * from_apex[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-9)    # lines through the apex
    assert np.all(np.sum(d[moved, :2] * from_apex, 1) > 0)
    # the fibres spread towards the attachment: the farther off axis, the more lateral
    lateral = d[moved, 1] * np.sign(rest[moved, 1] - I[1] * SCALE)
    assert np.all(lateral >= -1e-12) and lateral.max() > 0


def test_pinned_pulls_towards_both_ends():
    hs = flat_surface()
    rig = make_muscle_rig(hs, [muscle("pinned")])
    d, rest = level_motion(rig, [1.0], 2)
    x = (rest[:, 0] / SCALE - A[0]) / (I[0] - A[0])
    moved = np.linalg.norm(d, axis=1) > 1e-9
    assert np.all(d[moved & (x < 0.5), 0] < 0) and np.all(d[moved & (x > 0.5), 0] > 0)
    assert not np.any(moved & ((x <= 0) | (x >= 1)))     # ends on bone: nothing beyond them


def test_pinned_flattens_with_type_one():
    hs = flat_surface()
    rig = make_muscle_rig(hs, [muscle("pinned", contraction="typeI", skin_thickness=0.2)])
    d, _ = level_motion(rig, [1.0], 2)
    assert d[:, 2].min() < 0 and d[:, 2].max() <= 1e-12


def test_floating_contracts_about_its_midpoint():
    hs = flat_surface()
    rig = make_muscle_rig(hs, [muscle("floating")])
    d, rest = level_motion(rig, [1.0], 2)
    mid = 0.5 * (A[0] + I[0]) * SCALE
    moved = np.linalg.norm(d, axis=1) > 1e-9
    assert np.all(d[moved, 0] * (mid - rest[moved, 0]) > 0)
    np.testing.assert_allclose(d[:, 1:], 0.0, atol=1e-12)
    # both ends travel towards each other by 0.125 L: the muscle shortens by 0.25 L
    net = rig.evaluate(np.ones(1), all_levels=True)[2]
    rest_net = rig.evaluate(np.zeros(1), all_levels=True)[2]
    ends = [surface_point(hs, net, 2, p) - surface_point(hs, rest_net, 2, p) for p in (A, I)]
    np.testing.assert_allclose(ends[1][0] - ends[0][0], -0.25 * rig.rest_lengths[0], rtol=1e-9)


# ------------------------------------------------------------------ contraction types
def test_type_one_bulges_along_the_normal_most_at_the_insertion():
    hs = flat_surface()
    tau = 0.3
    rig = make_muscle_rig(hs, [muscle("fan", contraction="typeI", skin_thickness=tau)])
    d, rest = level_motion(rig, [1.0], 2)
    best = np.argmax(d[:, 2])
    assert d[:, 2].min() >= -1e-12
    assert np.linalg.norm(rest[best, :2] - np.array(I) * SCALE) <= 0.75 * SCALE
    nets = [rig.evaluate(np.array([a]), all_levels=True)[2] for a in (0.0, 0.6)]
    lift = surface_point(hs, nets[1], 2, I)[2] - surface_point(hs, nets[0], 2, I)[2]
    np.testing.assert_allclose(lift, tau * rig.rest_lengths[0] * thickening(0.6), rtol=1e-9)


def test_type_two_lifts_as_far_as_it_pulls():
    hs = flat_surface()
    rig = make_muscle_rig(hs, [muscle("sheet", contraction="typeII")])
    d, _ = level_motion(rig, [0.7], 2)
    np.testing.assert_allclose(d[:, 2], np.linalg.norm(d[:, :2], axis=1), atol=1e-12)


def test_type_three_is_tangent_to_a_curved_surface():
    hs = torus_surface(offsets=False)
    m = make_muscle("T", "fan", contraction="typeIII", level=2, attachment_level=1,
                    attachment=(3.0, 0.2), insertion=(4.5, 1.2), angle=70.0, length=1.5)
    rig = make_muscle_rig(hs, [m])
    ops = make_operators(hs)
    d, _ = level_motion(rig, [1.0], 2)
    rest_nets = push_down(ops, grid=False)
    _, frames = surface_frames(ops, 2, rest_nets[2])
    normals = frames[..., 2]
    moved = np.linalg.norm(d, axis=1) > 1e-9
    assert moved.sum() > 20
    np.testing.assert_allclose(np.sum(d[moved] * normals[moved], 1), 0.0, atol=1e-12)
    # Type I on the same curved surface does leave the tangent plane
    rig1 = make_muscle_rig(hs, [make_muscle("T", "fan", contraction="typeI", level=2,
                                            attachment_level=1, attachment=(3.0, 0.2),
                                            insertion=(4.5, 1.2), angle=70.0, length=1.5)])
    d1, _ = level_motion(rig1, [1.0], 2)
    assert np.abs(np.sum(d1 * normals, 1)).max() > 1e-3


# ------------------------------------------------------------------ normalization
@pytest.mark.parametrize("kind", ["fan", "sheet", "triangular"])
@pytest.mark.parametrize("contraction", ["typeI", "typeIII"])
def test_insertion_travel_is_a_quarter_of_the_rest_length(kind, contraction):
    hs = flat_surface()
    rig = make_muscle_rig(hs, [muscle(kind, contraction=contraction, skin_thickness=0.0)])
    np.testing.assert_allclose(rig.rest_lengths[0], 3.0 * SCALE)
    rest = rig.evaluate(np.zeros(1), all_levels=True)[2]
    for a in (0.3, 1.0):
        net = rig.evaluate(np.array([a]), all_levels=True)[2]
        move = surface_point(hs, net, 2, I) - surface_point(hs, rest, 2, I)
        np.testing.assert_allclose(np.linalg.norm(move), 0.25 * rig.rest_lengths[0] * a,
                                   rtol=1e-9)
        assert move[0] < 0 and abs(move[1]) < 1e-9 * SCALE   # towards the attachment


def test_scale_invariance():
    ms = [make_muscle("F", "fan", contraction="typeI", level=2, attachment_level=1,
                      attachment=(3.0, 0.2), insertion=(4.5, 1.2), angle=70.0),
          make_muscle("S", "sphincter", contraction="typeII", level=3, attachment_level=0,
                      foci=((8.0, 2.0), (9.0, 2.2)), length=1.5),
          make_muscle("P", "pinned", contraction="typeIII", level=1, attachment_level=0,
                      attachment=(12.0, 0.5), insertion=(14.0, 0.9), width=0.4)]
    out = []
    for s in (1.0, 2.0):
        rig = make_muscle_rig(torus_surface(scale=s), ms)
        a = np.array([0.8, 0.6, 1.0])
        out.append(rig.evaluate(a) - rig.evaluate(np.zeros(3)))
    assert np.abs(out[0]).max() > 0.05
    np.testing.assert_allclose(out[1], 2.0 * out[0], atol=1e-9)


# ------------------------------------------------------------------ interaction
def test_combine_rule():
    d = np.array([[[1.0, 0, 0]], [[1.0, 0, 0]], [[0, 2.0, 0]]])
    np.testing.assert_allclose(combine_displacements(d[:2]), [[1.0, 0, 0]])
    np.testing.assert_allclose(combine_displacements(np.array([[[1.0, 0, 0]], [[-1.0, 0, 0]]])),
                               [[0.0, 0, 0]])
    got = combine_displacements(d)
    np.testing.assert_allclose(np.linalg.norm(got), 2.0)
    np.testing.assert_allclose(got / 2.0, [[2.0, 2.0, 0]] / np.sqrt(8))


def test_two_identical_muscles_move_as_far_as_one():
    hs = flat_surface()
    one = make_muscle_rig(hs, [muscle("fan", contraction="typeI")])
    two = make_muscle_rig(hs, [muscle("fan", contraction="typeI"),
                               muscle("fan", "M2", contraction="typeI")])
    np.testing.assert_allclose(two.evaluate(np.array([0.7, 0.7])),
                               one.evaluate(np.array([0.7])), atol=1e-12)


def test_two_equal_opposite_muscles_cancel():
    hs = flat_surface()
    rig = make_muscle_rig(hs, [muscle("sheet"), muscle("sheet", "Mirror", attachment=(8.0, 4.0))])
    d, rest = level_motion(rig, [1.0, 1.0], 2)
    on_line = np.isclose(rest[:, 0], I[0] * SCALE)
    assert on_line.any()
    single, _ = level_motion(rig, [1.0, 0.0], 2)
    assert np.linalg.norm(single[on_line], axis=1).max() > 0.1
    np.testing.assert_allclose(d[on_line], 0.0, atol=1e-12)


_POOL = [("fan", dict(attachment=(2.0, 3.0), insertion=(4.5, 4.0))),
         ("sheet", dict(attachment=(6.0, 4.0), insertion=(4.0, 4.5))),
         ("sphincter", dict(foci=((3.5, 3.5), (4.5, 4.0)))),
         ("triangular", dict(attachment=(4.0, 6.5), insertion=(4.0, 4.0), contraction="typeI")),
         ("floating", dict(attachment=(3.0, 5.0), insertion=(5.0, 3.5), contraction="typeII"))]


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(perm=st.permutations(range(len(_POOL))),
       acts=st.lists(st.floats(0.0, 1.0), min_size=len(_POOL), max_size=len(_POOL)))
def test_order_never_matters(perm, acts):
    hs = flat_surface(levels=3)
    ms = [muscle(k, f"M{i}", **kw) for i, (k, kw) in enumerate(_POOL)]
    ref = make_muscle_rig(hs, ms).evaluate(np.array(acts))
    shuffled = make_muscle_rig(hs, [ms[i] for i in perm])
    got = shuffled.evaluate(shuffled.activation_matrix(
        {f"M{i}": acts[i] for i in range(len(_POOL))})[0])
    np.testing.assert_array_equal(got, ref)          # bitwise: sums in a fixed order


def test_muscles_on_different_levels_compose_through_the_hierarchy():
    hs = flat_surface()
    coarse = muscle("sheet", "C", level=1)
    fine = muscle("fan", "F", level=2, attachment=(6.0, 2.0), insertion=(4.0, 4.0))
    rig = make_muscle_rig(hs, [coarse, fine])
    both = rig.evaluate(np.array([1.0, 1.0]), all_levels=True)
    only_c = rig.evaluate(np.array([1.0, 0.0]), all_levels=True)
    # the coarse muscle moves level 1 alone; level 2 differs from it only by the fine muscle
    np.testing.assert_allclose(both[1], only_c[1], atol=1e-12)
    assert np.abs(both[2] - only_c[2]).max() > 0.05


# ------------------------------------------------------------------ bad input
def test_clamping_warns_once_naming_the_muscles():
    hs = flat_surface()
    rig = make_muscle_rig(hs, [muscle("fan", "Zyg_L"), muscle("sheet", "Front_L"),
                               muscle("floating", "Oris")])
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        got = rig.evaluate(np.array([[1.5, 0.2, -0.3], [0.1, 0.2, 2.0]]))
    ours = [w for w in rec if issubclass(w.category, MuscleWarning)]
    assert len(ours) == 1
    msg = str(ours[0].message)
    assert "Zyg_L" in msg and "Oris" in msg and "Front_L" not in msg
    assert issubclass(MuscleWarning, UserWarning)
    np.testing.assert_allclose(got, rig.evaluate(np.array([[1.0, 0.2, 0.0], [0.1, 0.2, 1.0]])))


def test_nan_activation_raises():
    rig = make_muscle_rig(flat_surface(), [muscle("fan", "Zyg_L")])
    with pytest.raises(MuscleError, match="Zyg_L.*NaN"):
        rig.evaluate(np.array([np.nan]))
    with pytest.raises(MuscleError, match=r"\(M,\) or \(F, M\)"):
        rig.evaluate(np.zeros(2))
    with pytest.raises(MuscleError, match="unknown muscle"):
        rig.activation_matrix({"Nope": 1.0})
    with pytest.raises(MuscleError, match="no bones"):
        rig.evaluate(np.zeros(1), jaw=10.0)


BAD = [
    ("unknown kind", dict(kind="spiral"), r'"kind".*valid'),
    ("NaN width", dict(width=float("nan")), r'"width" must be finite'),
    ("zero width", dict(width=0.0), r'"width" must be > 0'),
    ("negative width", dict(width=-1.0), r'"width" must be > 0'),
    ("zero angle", dict(angle=0.0), r'"angle" must be in \(0, 180\)'),
    ("NaN attachment", dict(attachment=(np.nan, 1.0)), r'"attachment" must be finite'),
    ("coincident foci", dict(kind="sphincter", foci=((1.0, 1.0), (1.0, 1.0))), r'"foci" coincide'),
    ("length <= 1", dict(length=1.0), r'"length" must be > 1'),
    ("unknown contraction", dict(contraction="typeIV"), r'"contraction".*valid'),
]


@pytest.mark.parametrize("reason,change,match", BAD, ids=[b[0] for b in BAD])
def test_bad_muscle_values(reason, change, match):
    opts = dict(name="Bad_L", kind="fan")
    opts.update(change)
    with pytest.raises(MuscleError, match="'Bad_L'.*" + match):
        muscle(opts.pop("kind"), opts.pop("name"), **opts)


RIG_BAD = [
    ("attachment above level", dict(attachment_level=2, level=1), r'"attachment_level"'),
    ("level too high", dict(level=3), r'"level" must be in 0\.\.2'),
    ("area too small", dict(level=0, insertion=(2.3, 4.0)), r"area of influence"),
    ("ends outside", dict(insertion=(9.5, 4.0)), r"ends outside"),
]


@pytest.mark.parametrize("reason,change,match", RIG_BAD, ids=[b[0] for b in RIG_BAD])
def test_bad_rig_input(reason, change, match):
    with pytest.raises(MuscleError, match="'Bad_L'.*" + match) as info:
        make_muscle_rig(flat_surface(), [muscle("fan", "Bad_L", **change)])
    assert isinstance(info.value, LangwidereError)


def test_duplicate_names_raise():
    with pytest.raises(MuscleError, match="'Zyg_L' is defined twice"):
        make_muscle_rig(flat_surface(), [muscle("fan", "Zyg_L"), muscle("sheet", "Zyg_L")])


def test_a_muscle_across_the_periodic_seam_is_the_same_muscle():
    hs = torus_surface(offsets=False)
    kw = dict(contraction="typeI", level=2, attachment_level=1, angle=70.0, length=1.5)
    across = make_muscle_rig(hs, [make_muscle("X", "fan", attachment=(17.5, 1.0),
                                              insertion=(0.8, 1.2), **kw)])
    inside = make_muscle_rig(hs, [make_muscle("X", "fan", attachment=(16.5, 1.0),
                                              insertion=(17.8, 1.2), **kw)])
    d_across = across.evaluate(np.ones(1)) - across.evaluate(np.zeros(1))
    d_inside = inside.evaluate(np.ones(1)) - inside.evaluate(np.zeros(1))
    step = 2 ** (hs.levels - 1)                       # one level-0 patch on the finest grid
    turn = 2 * np.pi / 18                             # the torus turns by one patch
    rot = np.array([[np.cos(turn), -np.sin(turn), 0], [np.sin(turn), np.cos(turn), 0],
                    [0, 0, 1]])
    np.testing.assert_allclose(d_across, np.roll(d_inside, step, axis=0) @ rot.T, atol=1e-9)
    assert np.abs(d_across).max() > 0.1


def test_coincide_is_allclose_with_the_muscles_tolerance():
    """`model.coincide` (used by every muscle read) decides as np.allclose(a, b, atol=1e-9)."""
    from lw_usd.muscles.model import coincide

    rng = np.random.default_rng(5)
    cases = [(np.zeros(2), np.zeros(2)), (np.array([1.0, 2.0]), np.array([1.0, 2.0 + 1e-6])),
             (np.array([0.0, 1e-9]), np.zeros(2)), (np.array([0.0, 2e-9]), np.zeros(2)),
             (np.array([-0.0, 0.0]), np.array([0.0, -0.0]))]
    for _ in range(300):
        a = rng.normal(size=2) * 10.0 ** rng.integers(-9, 3)
        b = a + rng.normal(size=2) * 10.0 ** rng.integers(-12, 0)
        cases.append((a, b))
    for a, b in cases:
        assert coincide(a, b) == np.allclose(a, b, atol=1e-9), (a, b)
