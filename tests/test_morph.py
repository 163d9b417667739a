"""The guess at the tones halfway between two keys where their paintings differ (``fit._morph``)."""

from __future__ import annotations

import numpy as np

from shadingrig.fit.internal import halfway_guess, signed_distance
from shadingrig.rigs import LIT, SHADOW

H = W = 96


def disc(cy: float, cx: float, r: float) -> np.ndarray:
    y, x = np.mgrid[:H, :W]
    return (y - cy) ** 2 + (x - cx) ** 2 <= r * r


def lit() -> np.ndarray:
    return np.full((H, W), LIT, np.int8)


def test_signed_distance_is_negative_inside_positive_outside_in_pixels():
    d = signed_distance(disc(48, 48, 10))
    assert d[48, 48] < -9 and abs(d[48, 60] - 2) < 0.6 and d[48, 57] < 0
    assert np.all(signed_distance(np.zeros((4, 4), bool)) > 1e5) and np.all(signed_distance(np.ones((4, 4), bool)) < -1e5)


def test_a_shadow_shape_that_moves_less_than_its_width_is_guessed_halfway_moved_and_resized():
    a, b = disc(48, 40, 12), disc(48, 56, 16)
    la, lb = np.where(a, SHADOW, LIT).astype(np.int8), np.where(b, SHADOW, LIT).astype(np.int8)
    g = halfway_guess(la, lb, lit(), lit(), lit())
    shadow = g == SHADOW
    assert shadow[48, 48] and not shadow[48, 30] and not shadow[48, 70]  # the left of the first, the right of the second
    ys, xs = np.nonzero(shadow)
    assert abs(xs.mean() - 48) < 1 and abs(ys.mean() - 48) < 1
    assert np.all(shadow[48, 35:62]) and not shadow[48, 33] and not shadow[48, 63]  # from 34 to 62: 28 px across, as a disc of 14


def test_a_shape_painted_at_one_key_only_is_gone_halfway_and_the_plain_toon_there_is_kept():
    la = np.where(disc(48, 48, 12), SHADOW, LIT).astype(np.int8)
    plain_mid = lit()
    plain_mid[:, :20] = SHADOW  # the plain terminator at the halfway light
    g = halfway_guess(la, lit(), lit(), lit(), plain_mid)
    assert not np.any(g[:, 20:] == SHADOW) and np.all(g[:, :20] == SHADOW)


def test_a_light_shape_over_the_plain_shadow_moves_too_and_unpainted_pixels_stay_unpainted():
    dark = np.full((H, W), SHADOW, np.int8)
    la, lb = np.where(disc(40, 48, 12), LIT, SHADOW).astype(np.int8), np.where(disc(56, 48, 12), LIT, SHADOW).astype(np.int8)
    lb[:, :8] = -1  # not painted at key b
    g = halfway_guess(la, lb, dark, dark, dark)
    assert g[48, 48] == LIT and g[30, 48] == SHADOW and g[66, 48] == SHADOW and g[37, 48] == LIT and g[59, 48] == LIT
    assert np.all(g[:, :8] == -1) and np.all(g[:, 8:] >= 0)


def test_a_shape_hidden_in_the_plain_shadow_at_one_key_is_not_a_region_there():
    # the painting shows shadow where the plain toon is shadow anyway: nothing to move
    plain_a = lit()
    plain_a[:, :48] = SHADOW
    la = np.where(plain_a == SHADOW, SHADOW, LIT).astype(np.int8)
    g = halfway_guess(la, la, plain_a, plain_a, lit())
    assert np.all(g == LIT)
