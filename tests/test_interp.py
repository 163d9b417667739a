"""MODEL.md version 2's key blends at rig level: version 1 files keep their spherical-Gaussian blend, the
"linear" blend's weights (exact at keys, in [0, 1], summing to 1, linear between neighbours, continuous),
the locators blended about the pivot, and the files the linear blend refuses."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from shadingrig.rigs import KEY_PARAMS, Edit, Key, Rig, RigError, edit_at_light, key_weights, rig_params
from shadingrig.rigs._blend import MAX_SPREAD_DEG, blend_plan, blend_positions, plan_point, plan_weights
from shadingrig.rigs._interp import edit_weights


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def around(axis, deg: float, az: float) -> np.ndarray:
    """The direction ``deg`` degrees from ``axis``, at azimuth ``az`` degrees about it."""
    a = unit(axis)
    t = np.cross(a, [0.0, 0.0, 1.0] if abs(a[2]) < 0.9 else [1.0, 0.0, 0.0])
    t = t / np.linalg.norm(t)
    b = np.cross(a, t)
    th, ph = math.radians(deg), math.radians(az)
    return unit(math.cos(th) * a + math.sin(th) * (math.cos(ph) * t + math.sin(ph) * b))


UP = np.array([0.2, 1.0, 0.3])
KEY_SETS = {
    "two": np.stack([around(UP, 30, 0), around(UP, 30, 180)]),
    "three": np.stack([around(UP, 35, a) for a in (0, 120, 250)]),
    "four": np.stack([around(UP, 40, a) for a in (10, 95, 190, 280)]),
    "five": np.stack([around(UP, 25 + 8 * i, a) for i, a in enumerate((0, 60, 150, 220, 300))]),
    "square_cocircular": np.stack([around(UP, 30, a) for a in (0, 90, 180, 270)]),
    "collinear_three": np.stack([around(UP, d, 0) for d in (-40, 5, 35)]),
    "wide_75deg": np.stack([around(UP, 75, a) for a in (0, 120, 240)]),
}


def key(light, position, **kw) -> Key:
    kw.setdefault("radius", 3.0)
    return Key(light=tuple(float(x) for x in unit(light)), position=tuple(float(x) for x in position), **kw)


def random_edit(lights, rng, pivot=(0.0, 0.0, 0.0)) -> Edit:
    keys = []
    for L in lights:
        d = unit(rng.normal(size=3))
        keys.append(key(L, np.asarray(pivot) + rng.uniform(1.0, 2.0) * d, gain=float(rng.uniform(-2, 2)),
                        size=float(rng.uniform(0.05, 0.4)), rotation=float(rng.uniform(-90, 90)),
                        bend=float(rng.uniform(-0.5, 0.5)), bulge=float(rng.uniform(-0.5, 0.5)),
                        anisotropy=float(rng.uniform(0, 0.9)), sharpness=float(rng.uniform(0, 1)),
                        normal_smoothing=float(rng.uniform(0, 1))))
    return Edit("e", tuple(keys))


def linear_rig(edits, pivot=(0.0, 0.0, 0.0)) -> Rig:
    return Rig(edits=tuple(edits), pivot=pivot, interpolation="linear")


def rig_file(version: int, interpolation: dict | None, lights, **top) -> dict:
    d = {"format": "shadingrig.rig", "version": version, "pivot": [0, 0, 0],
         "edits": [{"name": "e", "keys": [{"light": list(map(float, L)), "position": [1.0 + 0.3 * i, 0.5, 1.0 - 0.2 * i],
                                           "gain": 0.5 + 0.25 * i, "radius": 3.0} for i, L in enumerate(lights)]}]}
    if interpolation is not None:
        d["interpolation"] = interpolation
    d.update(top)
    return d


def light_of(plan, x) -> np.ndarray:
    """The direction whose plane point is ``x`` (the inverse of MODEL.md's map about the plan's centre)."""
    c = np.asarray(plan["centre"])
    t = np.asarray(x, dtype=np.float64) - c
    th = float(np.linalg.norm(t))
    return c if th == 0.0 else unit(math.cos(th) * c + math.sin(th) * t / th)


def lights_near(keys, n, rng, spread=70.0) -> np.ndarray:
    c = unit(keys.sum(axis=0))
    return np.stack([around(c, rng.uniform(0, spread), rng.uniform(0, 360)) for _ in range(n)])


# ------------------------------------------------------------ version 1 files
def test_version_1_file_loads_as_spherical_gaussian_and_plays_as_before(tmp_path):
    lights = [unit([0.3, 0.8, 0.5]), unit([-0.7, 0.4, 0.4]), unit([0.5, -0.2, 0.8])]
    for interp in (None, {"sharpness": 6.0}, {"kind": "spherical-gaussian", "sharpness": 6.0}):
        rig = Rig.from_dict(rig_file(1, interp, lights))
        assert rig.interpolation == "spherical-gaussian"
        kappa = 10.0 if interp is None else 6.0
        assert rig.kappa == kappa
        e = rig.edits[0]
        for L in unit(np.random.default_rng(0).normal(size=(20, 3))):
            w = key_weights(np.asarray(lights), L, kappa)  # version 1's rule, by hand
            p = rig_params(rig, L)
            pos = sum(wk * np.asarray(k.position) for wk, k in zip(w, e.keys))
            np.testing.assert_allclose(p["position"][0], pos, rtol=1e-13, atol=1e-15)  # Cartesian, not about the pivot
            for name in set(KEY_PARAMS) - {"position"}:
                assert p[name][0] == pytest.approx(sum(wk * getattr(k, name) for wk, k in zip(w, e.keys)), rel=1e-13, abs=1e-15)


def test_version_1_far_apart_keys_still_load():
    """The spherical-Gaussian blend has no spread limit: a version 1 rig with opposite keys loads."""
    rig = Rig.from_dict(rig_file(1, None, [unit(UP), -unit(UP)]))
    assert rig.interpolation == "spherical-gaussian"


def test_saved_version_1_rig_is_version_2_spherical_gaussian_and_reloads_equal(tmp_path):
    lights = [unit([0.3, 0.8, 0.5]), unit([-0.7, 0.4, 0.4])]
    src = tmp_path / "v1.json"
    src.write_text(json.dumps(rig_file(1, {"sharpness": 7.5}, lights)))
    rig = Rig.load(src)
    out = rig.save(tmp_path / "again.json")
    d = json.loads(out.read_text())
    assert d["version"] == 2
    assert d["interpolation"] == {"kind": "spherical-gaussian", "sharpness": 7.5}
    back = Rig.load(out)
    assert back == rig and back.interpolation == "spherical-gaussian"
    L = unit([0.1, 0.9, 0.2])
    a, b = rig_params(rig, L), rig_params(back, L)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert back.save(tmp_path / "third.json").read_bytes() == out.read_bytes()


def test_version_2_file_defaults_to_linear_and_round_trips(tmp_path):
    lights = KEY_SETS["three"]
    rig = Rig.from_dict(rig_file(2, None, lights))
    assert rig.interpolation == "linear"
    d = rig.to_dict()
    assert d["version"] == 2 and d["interpolation"] == {"kind": "linear"}
    assert Rig.from_dict(d) == rig
    assert Rig.from_dict(rig_file(2, {"kind": "linear"}, lights)) == rig
    sg = Rig.from_dict(rig_file(2, {"kind": "spherical-gaussian", "sharpness": 3.0}, lights))
    assert sg.interpolation == "spherical-gaussian" and sg.kappa == 3.0


def test_version_1_file_with_kind_linear_is_refused():
    with pytest.raises(RigError) as info:
        Rig.from_dict(rig_file(1, {"kind": "linear"}, KEY_SETS["two"]), source="old.json")
    assert info.value.problems == [
        'interpolation.kind "linear" is a version 2 rule: set "version": 2, or use "spherical-gaussian"'
    ]


def spread_cases() -> dict[str, list]:
    """Key sets one of whose keys lies further than ``MAX_SPREAD_DEG`` from their mean direction."""
    m = MAX_SPREAD_DEG
    return {
        "one_far_from_two": [around(UP, 0.5, 0), around(UP, 1.0, 90), around(UP, min(m + 25.0, 179.0), 0)],
        "one_far_from_four": [around(UP, 5, a) for a in (0, 90, 180, 270)] + [around(UP, min(m + 20.0, 179.0), 45)],
        "opposite_pair": [unit(UP), -unit(UP)],  # no mean direction at all
        "great_circle_triangle": [around(UP, 90, a) for a in (0, 120, 240)],  # they sum to zero
    }


@pytest.mark.parametrize("case", sorted(spread_cases()))
def test_linear_rig_with_keys_spread_too_far_is_refused(tmp_path, case):
    lights = spread_cases()[case]
    with pytest.raises(RigError) as info:
        Rig.from_dict(rig_file(2, {"kind": "linear"}, lights))
    (msg,) = info.value.problems
    assert re.match(r"edits\[0\]\.keys: key lights spread \d+° from their mean direction: the linear blend needs every "
                    rf"key within {MAX_SPREAD_DEG:.0f}° of it", msg), msg
    # the same keys under the spherical-Gaussian rule are fine
    Rig.from_dict(rig_file(2, {"kind": "spherical-gaussian"}, lights))
    # and saving such a rig built in memory is refused too
    rig = Rig.from_dict(rig_file(2, {"kind": "spherical-gaussian"}, lights)).replace(interpolation="linear")
    with pytest.raises(RigError, match="spread"):
        rig.save(tmp_path / "never.json")
    assert not (tmp_path / "never.json").exists()


def test_keys_within_the_spread_are_allowed():
    Rig.from_dict(rig_file(2, None, [around(UP, 79, a) for a in (0, 120, 240)]))
    Rig.from_dict(rig_file(2, None, [around(UP, 5, 0), around(UP, 5, 180), around(UP, MAX_SPREAD_DEG - 15, 90)]))


# ------------------------------------------------------------ linear weights
@pytest.mark.parametrize("name", sorted(KEY_SETS))
def test_weights_exact_at_keys(name):
    lk = KEY_SETS[name]
    w = plan_weights(blend_plan(lk), lk)
    np.testing.assert_array_equal(np.argmax(w, axis=1), np.arange(len(lk)))
    np.testing.assert_allclose(w, np.eye(len(lk)), atol=1e-12)
    # and through the rig: what is stored at a key is what plays there
    rng = np.random.default_rng(3)
    edit = random_edit(lk, rng)
    rig = linear_rig([edit])
    for k, L in zip(edit.keys, lk):
        p = edit_at_light(edit, L, rig)
        for n in KEY_PARAMS:
            np.testing.assert_allclose(p[n], np.asarray(getattr(k, n)), rtol=1e-11, atol=1e-11)


@pytest.mark.parametrize("name", sorted(KEY_SETS))
def test_weights_in_unit_interval_and_sum_to_one(name):
    lk = KEY_SETS[name]
    rng = np.random.default_rng(7)
    lights = np.concatenate([lights_near(lk, 300, rng, 70.0), unit(rng.normal(size=(300, 3)))])  # near, and anywhere
    w = plan_weights(blend_plan(lk), lights)
    assert w.shape == (600, len(lk))
    assert np.all(w >= 0.0) and np.all(w <= 1.0)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-12)
    # at most three keys take part anywhere; outside every triangle at most two
    assert np.all((w > 0).sum(axis=1) <= 3)


@pytest.mark.parametrize("name", ["two", "three", "four", "five", "collinear_three"])
def test_linear_along_the_segment_between_two_keys(name):
    lk = KEY_SETS[name]
    plan = blend_plan(lk)
    X = np.asarray(plan["points"])
    for a, b in plan["segments"]:
        for s in np.linspace(0.0, 1.0, 11):
            L = light_of(plan, (1 - s) * X[a] + s * X[b])  # the straight line between the two keys' points
            np.testing.assert_allclose(plan_point(plan, L), (1 - s) * X[a] + s * X[b], atol=1e-12)
            w = plan_weights(plan, L)
            want = np.zeros(len(lk))
            want[a], want[b] = 1 - s, s
            np.testing.assert_allclose(w, want, atol=1e-9)
    # and linear in the parameters (every scalar, and the locator's distance from the pivot)
    edit = random_edit(lk, np.random.default_rng(1))
    rig = linear_rig([edit])
    a, b = plan["segments"][0]
    ka, kb = edit.keys[a], edit.keys[b]
    for s in (0.25, 0.5, 0.8):
        p = edit_at_light(edit, light_of(plan, (1 - s) * X[a] + s * X[b]), rig)
        for n in set(KEY_PARAMS) - {"position"}:
            assert float(p[n]) == pytest.approx((1 - s) * getattr(ka, n) + s * getattr(kb, n), abs=1e-9), n
        r = (1 - s) * np.linalg.norm(ka.position) + s * np.linalg.norm(kb.position)
        assert np.linalg.norm(p["position"]) == pytest.approx(r, rel=1e-12)


@pytest.mark.parametrize("deg", [10.0, 60.0, 120.0, 159.0])
def test_two_keys_blend_exactly_linear_in_angle(deg):
    a, b = around(UP, deg / 2, 0), around(UP, deg / 2, 180)
    plan = blend_plan(np.stack([a, b]))
    ang = math.acos(float(a @ b))
    for s in np.linspace(0, 1, 21):
        # slerp at fraction s of the angle
        L = (math.sin((1 - s) * ang) * a + math.sin(s * ang) * b) / math.sin(ang)
        np.testing.assert_allclose(plan_weights(plan, L), [1 - s, s], atol=1e-12)


@pytest.mark.parametrize("name", sorted(KEY_SETS))
def test_weights_continuous_across_triangle_edges_and_the_hull(name):
    """Small steps in L give small changes in the weights: along random great-circle paths (steps of 0.05°) that cross
    triangle edges, leave the hull and go behind the keys, no jump larger than a bound linear in the step."""
    lk = KEY_SETS[name]
    plan = blend_plan(lk)
    rng = np.random.default_rng(11)
    c = np.asarray(plan["centre"])
    step = math.radians(0.05)
    worst = 0.0
    for i in range(8):
        start = around(c, rng.uniform(0, 20), rng.uniform(0, 360))
        axis = unit(np.cross(start, unit(rng.normal(size=3))))
        # a path of 0.05 degree steps from near the centre outwards: 60 degrees, or 130 (behind the keys)
        angles = np.arange(1200 if i % 2 else 2600) * step
        path = (np.cos(angles)[:, None] * start + np.sin(angles)[:, None] * np.cross(axis, start)
                + (1 - np.cos(angles))[:, None] * (axis @ start) * axis)
        w = plan_weights(plan, path)
        jump = np.abs(np.diff(w, axis=0)).max()
        worst = max(worst, jump)
    # |dx/dL| ≤ θ / sin θ ≤ 5.3 for θ ≤ 150° in the plane; weights change by at most |dx| / (smallest edge)
    X = np.asarray(plan["points"])
    edge = min(np.linalg.norm(X[i] - X[j]) for i in range(len(X)) for j in range(i))
    assert worst < 8 * step / edge, worst
    assert worst < 0.05


def test_continuous_behind_the_keys():
    """Lights behind the keys (L·c < 0) land far outside, on the nearest segment, continuously."""
    lk = KEY_SETS["four"]
    plan = blend_plan(lk)
    c = np.asarray(plan["centre"])
    ring = np.stack([around(c, 95, a) for a in np.linspace(0, 360, 3601)])
    w = plan_weights(plan, ring)
    assert np.abs(np.diff(w, axis=0)).max() < 0.05
    assert np.all((w > 1e-12).sum(axis=1) <= 2)  # outside the hull: one segment
    # across L·c = 0 and on towards the antipode: no jump
    for az in (33.0, 170.0, 290.0):
        deg = np.linspace(80, 170, 3001)
        w = plan_weights(plan, np.stack([around(c, d, az) for d in deg]))
        assert np.abs(np.diff(w, axis=0)).max() < 1e-2


def test_locators_blend_about_the_pivot():
    """A locator swinging round the pivot between two keys stays on its shell (Cartesian would cut the chord)."""
    pivot = np.array([0.5, -0.2, 0.1])
    r = 1.7
    la, lb = around(UP, 30, 0), around(UP, 30, 180)
    pa, pb = pivot + r * unit([1.0, 0.0, 0.0]), pivot + r * unit([0.0, 0.0, 1.0])
    edit = Edit("swing", (key(la, pa), key(lb, pb)))
    rig = linear_rig([edit], pivot=tuple(pivot))
    plan = blend_plan(np.stack([la, lb]))
    X = np.asarray(plan["points"])
    for s in np.linspace(0, 1, 9):
        p = edit_at_light(edit, light_of(plan, (1 - s) * X[0] + s * X[1]), rig)["position"]
        assert np.linalg.norm(p - pivot) == pytest.approx(r, rel=1e-12)
        u = unit((1 - s) * unit(pa - pivot) + s * unit(pb - pivot))
        np.testing.assert_allclose(p, pivot + r * u, atol=1e-12)
    # with the edit's own pivot, the edit's pivot is the centre
    own = edit.replace(pivot=tuple(pivot))
    rig0 = linear_rig([own], pivot=(9.0, 9.0, 9.0))
    p = edit_at_light(own, light_of(plan, 0.5 * (X[0] + X[1])), rig0)["position"]
    assert np.linalg.norm(p - pivot) == pytest.approx(r, rel=1e-12)
    # opposite locators: the Cartesian mean where the mean direction vanishes
    w = np.array([0.5, 0.5])
    got = blend_positions([pivot + [1, 0, 0], pivot - [1, 0, 0]], pivot, w)
    np.testing.assert_allclose(got, pivot, atol=1e-15)


def test_edit_weights_names_the_rule():
    lk = KEY_SETS["three"]
    edit = random_edit(lk, np.random.default_rng(0))
    L = unit([0.3, 0.9, 0.1])
    np.testing.assert_allclose(edit_weights(edit, L, "linear"), plan_weights(blend_plan(lk), L))
    np.testing.assert_allclose(edit_weights(edit, L, "spherical-gaussian", 4.0), key_weights(lk, L, 4.0))
    from shadingrig.rigs import ShadingRigError

    with pytest.raises(ShadingRigError, match="unknown interpolation"):
        edit_weights(edit, L, "cubic")
