"""``fit._sweep``: great-circle sweeps between keys, the keys the blend joins, and the figures over a sweep.

Stability and kept fractions are checked on hand-made tone stacks and on the plain toon
(``n · L(t)`` flips at most once along a sweep shorter than π, so its stability is 0); on a unit
sphere, a rig whose edit's gain flips sign between two keys (the light swinging across it) and a
kept shadow that the light passes over are seen to blink, and a single change is not counted.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from shadingrig.fit._sweep import (
    angle_deg,
    flicker,
    kept_fraction,
    neighbour_pairs,
    pairs_text,
    region_kept,
    slerp,
    stability,
    sweep_ts,
    tone_changes,
)


def unit(v) -> np.ndarray:
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


def on_circle(az_deg: float, el_deg: float = 20.0) -> np.ndarray:
    a, e = math.radians(az_deg), math.radians(el_deg)
    return np.array([math.cos(e) * math.sin(a), math.sin(e), math.cos(e) * math.cos(a)])


# ------------------------------------------------------------------ slerp
def test_slerp_ends_angles_and_unit_length():
    a, b = unit((1.0, 0.2, 0.1)), unit((-0.3, 1.0, 0.5))
    omega = math.acos(float(a @ b))
    ts = np.linspace(0.0, 1.0, 9)
    L = slerp(a, b, ts)
    assert L.shape == (9, 3)
    np.testing.assert_allclose(L[0], a, atol=1e-12)
    np.testing.assert_allclose(L[-1], b, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(L, axis=1), 1.0, atol=1e-12)
    # equal angles: t Ω from a, (1 − t) Ω from b
    np.testing.assert_allclose(np.arccos(np.clip(L @ a, -1, 1)), ts * omega, atol=1e-7)
    np.testing.assert_allclose(np.arccos(np.clip(L @ b, -1, 1)), (1 - ts) * omega, atol=1e-7)
    # on the great circle: in the plane of a and b
    n = np.cross(a, b)
    np.testing.assert_allclose(L @ n, 0.0, atol=1e-12)
    # unnormalised inputs are normalised, a scalar t gives one light
    np.testing.assert_allclose(slerp(3 * a, 0.5 * b, 0.5), L[4], atol=1e-12)
    assert slerp(a, b, 0.25).shape == (3,)
    assert angle_deg(a, b) == pytest.approx(math.degrees(omega))


def test_slerp_of_one_light_stays_there():
    a = unit((0.2, 0.9, 0.1))
    L = slerp(a, a, np.array([0.0, 0.3, 1.0]))
    np.testing.assert_allclose(L, np.broadcast_to(a, (3, 3)), atol=1e-12)


def test_sweep_ts():
    np.testing.assert_allclose(sweep_ts(5), [1 / 6, 2 / 6, 3 / 6, 4 / 6, 5 / 6])
    ends = sweep_ts(17, include_ends=True)
    assert len(ends) == 17 and ends[0] == 0.0 and ends[-1] == 1.0
    np.testing.assert_allclose(np.diff(ends), 1 / 16)


# ------------------------------------------------------------ neighbour pairs
def test_three_keys_on_one_great_circle_are_two_consecutive_pairs():
    # a tilted great circle, the keys given out of order along it: the middle one joins the other two,
    # which are not neighbours
    a, b = unit((-0.8, 0.7, 0.4)), unit((0.7, 0.3, 0.6))
    lights = slerp(a, b, np.array([0.0, 1.0, 0.45]))
    assert neighbour_pairs(lights) == [(0, 2), (1, 2)]
    assert pairs_text(["left", "right", "mid"], neighbour_pairs(lights)) == ["left → mid", "right → mid"]
    # four on the equator: three consecutive pairs
    eq = np.array([on_circle(az, 0.0) for az in (30, -50, 70, -10)])
    assert neighbour_pairs(eq) == [(0, 2), (0, 3), (1, 3)]
    # off a great circle (a circle of latitude), three keys make a triangle: all three pairs
    assert neighbour_pairs(np.array([on_circle(-40), on_circle(40), on_circle(0)])) == [(0, 1), (0, 2), (1, 2)]


def test_neighbour_pairs_of_a_triangle_and_of_a_square():
    tri = np.array([unit((0.0, 1.0, 0.2)), unit((0.8, 0.4, 0.6)), unit((-0.8, 0.4, 0.6))])
    assert neighbour_pairs(tri) == [(0, 1), (0, 2), (1, 2)]
    # four keys at the corners of a square around the zenith, and one in the middle: 8 edges,
    # the corners joined to their neighbours and the middle to every corner, no diagonal across it
    c = [unit((s * 0.5, 1.0, t * 0.5)) for s, t in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
    sq = np.array(c + [unit((0.0, 1.0, 0.0))])
    pairs = neighbour_pairs(sq)
    assert len(pairs) == 8
    assert {(0, 2), (1, 3)}.isdisjoint(pairs)
    assert {(i, 4) for i in range(4)} <= set(pairs)


def test_neighbour_pairs_of_too_few_keys():
    assert neighbour_pairs(np.zeros((0, 3))) == []
    assert neighbour_pairs(np.array([[0.0, 1.0, 0.0]])) == []
    assert neighbour_pairs(np.array([on_circle(0), on_circle(30)])) == [(0, 1)]


# ------------------------------------------------------------------ stability
def test_tone_changes_flicker_and_stability_of_hand_made_stacks():
    # 4 pixels over 5 lights: steady; one change; two changes (a blink); off the mesh once
    tones = np.array([
        [[1, 0, 1, 1]],
        [[1, 0, 0, -1]],
        [[1, 1, 1, 1]],
        [[1, 1, 1, 1]],
        [[1, 1, 1, 1]],
    ], np.int8)
    np.testing.assert_array_equal(tone_changes(tones), [[0, 1, 2, 2]])
    np.testing.assert_array_equal(flicker(tones), [[False, False, True, False]])  # the last is off the mesh once
    assert stability(tones) == pytest.approx(1 / 3)
    assert stability(np.full((3, 2, 2), -1, np.int8)) == 0.0  # no pixel on the mesh throughout


def _sphere(n: int = 48):
    """Points and normals of a unit sphere seen head-on: ``(n, n)`` pixels, NaN-free mask."""
    y, x = (np.mgrid[:n, :n] + 0.5) / n * 2 - 1
    r2 = x * x + y * y
    mask = r2 < 0.98
    z = np.sqrt(np.clip(1 - r2, 0, None))
    nrm = np.stack([x, -y, z], axis=-1)
    return nrm, mask


def _plain_tones(nrm, mask, light):
    return np.where(mask, (nrm @ light > 0).astype(np.int8), -1).astype(np.int8)


def test_the_plain_toon_is_stable_along_any_sweep():
    nrm, mask = _sphere()
    lights = slerp(unit((-1.0, 0.3, 0.4)), unit((1.0, 0.5, 0.2)), sweep_ts(17, include_ends=True))
    tones = np.array([_plain_tones(nrm, mask, L) for L in lights])
    assert np.any(tone_changes(tones) == 1)  # the terminator does move across the sphere
    assert stability(tones) == 0.0
    assert not flicker(tones).any()


def _sweep_tones(gain_a: float, gain_b: float, th_a: float, th_b: float, size: float = 0.2, n: int = 40):
    """Tone stacks of a one-edit rig on the unit sphere and of its plain toon, over 17 lights from key A to
    key B (lights in the x–z plane, ``th`` degrees from the view axis); the edit's locator in front of
    the sphere, the same at both keys, its gain ``gain_a`` at A and ``gain_b`` at B."""
    from shadingrig.render import shading_field
    from shadingrig.rigs import Edit, Key, Rig

    nrm, mask = _sphere(n)

    def light(th):
        return np.array([math.sin(math.radians(th)), 0.0, math.cos(math.radians(th))])

    a, b = light(th_a), light(th_b)
    pe = (0.0, 0.0, 1.6)
    keys = (Key(light=tuple(a), position=pe, gain=gain_a, size=size, radius=10.0),
            Key(light=tuple(b), position=pe, gain=gain_b, size=size, radius=10.0))
    rig = Rig(edits=(Edit("e", keys),), pivot=(0.0, 0.0, 0.0))
    lights = slerp(a, b, sweep_ts(17, include_ends=True))

    def tones(r):
        out = []
        for L in lights:
            s = shading_field(r, nrm[mask], nrm[mask], L)  # unit sphere: each point is its normal
            t = np.full(mask.shape, -1, np.int8)
            t[mask] = np.where(s <= 0.0, 0, 1)
            out.append(t)
        return np.array(out)

    return tones(rig), tones(rig.replace(edits=()))


def test_a_gain_that_flips_sign_between_two_keys_blinks():
    """At key A the edit darkens the front of the sphere (gain −2), at key B it lightens it (+2), and the
    light swings 140° across it: pixels near the patch's rim go shadow (the edit's) → lit (the gain
    passing 0 while the light is still on them) → shadow (past the terminator, the edit too weak there)."""
    rig_t, plain_t = _sweep_tones(-2.0, 2.0, 10.0, 150.0, size=0.25)
    assert stability(plain_t) == 0.0
    assert stability(rig_t) > 0.0
    f = flicker(rig_t)
    assert f.any()
    assert np.all(np.sum(rig_t[1:, f] != rig_t[:-1, f], axis=0) >= 2)


def test_a_kept_shadow_that_the_light_passes_over_blinks():
    """A shadow edit at the same gain at both keys, the light passing over it from left to right: lit
    by the plain toon at the middle light, strong enough there to win: shadow → lit → shadow."""
    rig_t, plain_t = _sweep_tones(-0.8, -0.8, -60.0, 60.0, size=0.15)
    assert stability(plain_t) == 0.0
    f = flicker(rig_t)
    assert stability(rig_t) == pytest.approx(f.sum() / np.all(rig_t >= 0, axis=0).sum()) and f.sum() > 10
    assert np.all(rig_t[0][f] == 0) and np.all(rig_t[-1][f] == 0) and np.all(rig_t[8][f] == 1)


def test_a_tone_that_changes_once_is_stable():
    """The same gain flip over a short sweep in the light: the patch goes from shadow to lit once."""
    rig_t, plain_t = _sweep_tones(-2.0, 2.0, -20.0, 20.0)
    assert (tone_changes(rig_t) == 1).sum() > 20
    assert stability(rig_t) == 0.0 and stability(plain_t) == 0.0


# ------------------------------------------------------------------ kept shapes
def test_kept_fraction_and_region_kept():
    pa = np.array([[0, 0, 1, -1]], np.int8)
    pb = np.array([[0, 1, 0, 0]], np.int8)  # painted shadow at both keys: pixel 0 only
    tones = np.array([[[0, 1, 1, 1]], [[1, 0, 0, 0]], [[0, 0, 0, 0]]], np.int8)
    np.testing.assert_allclose(kept_fraction(tones, pa, pb), [1.0, 0.0, 1.0])
    # lit at both keys: nothing (pixel 2 is lit at A only) -> all ones
    np.testing.assert_allclose(kept_fraction(tones, pa, pb, tone=1), [1.0, 1.0, 1.0])
    region = np.array([[True, True, False, False]])
    np.testing.assert_allclose(region_kept(tones, region), [0.5, 0.5, 1.0])
    np.testing.assert_allclose(region_kept(tones, region, tone=1), [0.5, 0.5, 0.0])
    np.testing.assert_allclose(region_kept(tones, np.zeros((1, 4), bool)), [1.0, 1.0, 1.0])
