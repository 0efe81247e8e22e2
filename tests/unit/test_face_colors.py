"""Display colours of the skin (lw_usd.face.colors)."""

from __future__ import annotations

import numpy as np

from lw_usd.face.colors import LIP_COLOR, MOUTH_COLOR, SKIN_COLOR, skin_colors


def colors_at(uv):
    uv = np.asarray(uv, np.float64)
    return skin_colors(uv / np.array([18.0, 4.0]), (18, 4))


def test_lips_are_tinted_and_the_face_is_skin():
    c = colors_at([[0.0, 0.05], [9.0, 0.05], [2.0, 0.1], [16.0, 0.1]])
    np.testing.assert_allclose(c, np.broadcast_to(LIP_COLOR, c.shape), atol=1e-6)
    c = colors_at([[0.0, 0.7], [9.0, 0.6], [4.5, 0.2], [0.9, 1.3], [3.0, 2.5]])
    np.testing.assert_allclose(c, np.broadcast_to(SKIN_COLOR, c.shape), atol=1e-6)


def test_the_vermilion_narrows_to_the_corners():
    u = np.linspace(0.0, 4.5, 50)
    lip = colors_at(np.stack([u, np.full_like(u, 0.3)], 1))[:, 1]   # green falls on the lip
    assert lip[0] < SKIN_COLOR[1] - 0.1 and abs(lip[-1] - SKIN_COLOR[1]) < 1e-6
    assert np.all(np.diff(lip) >= -1e-7)                 # monotone towards the corner


def test_the_mouth_inside_and_the_inner_lips():
    c = colors_at([[0.0, 3.6], [9.0, 3.7], [0.0, 3.99], [0.0, 3.1]])
    np.testing.assert_allclose(c[:2], np.broadcast_to(MOUTH_COLOR, (2, 3)), atol=1e-6)
    np.testing.assert_allclose(c[2], LIP_COLOR, atol=1e-6)       # meets the outer lip at v = 0
    np.testing.assert_allclose(c[3], SKIN_COLOR, atol=1e-6)      # the neck base's cut


def test_colours_are_continuous_across_the_contact_line():
    v = np.array([3.999, 0.0, 0.001])
    c = colors_at(np.stack([np.full(3, 1.0), v], 1))
    assert np.abs(np.diff(c, axis=0)).max() < 1e-3


def test_no_tint_off_the_langwidere_torus():
    assert skin_colors(np.zeros((4, 2)), (6, 4)) is None
