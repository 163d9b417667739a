"""The rig solve's pieces: its Jacobian, the locator shell, one gain sign per edit, the coupling of
neighbouring keys, and the matching of painted regions across keys."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from shadingrig.examples import example_path
from shadingrig.fit.internal import model_case
from shadingrig.fit.internal import (COUPLING_UNITS, FADE_GAIN, GAIN_MAX, SHELL_MAX, SHELL_MIN, Anneal, EditValues, Region, RigSolver, Scale,
                                     anchor_frames, bucket, build_rig, coupling_features, from_rig, group_regions, make_pushes_sum, make_shell,
                                     neighbours, outer_radius_np, position_to_raw, residual, seed_group, to_raw, unpack,
                                     unwrap_rotations)
from shadingrig.render import EditParams, load_mesh
from shadingrig.rigs import KEY_PARAMS

pytestmark = pytest.mark.xdist_group("rigsolve")  # module fixtures: one worker runs this file


@pytest.fixture(scope="module")
def mesh():
    return load_mesh(example_path("meshes/suzanne.obj"))


def _params(arrays) -> EditParams:
    return EditParams(**{f: jnp.asarray(arrays[f], jnp.result_type(float)) for f in EditParams._fields})


def _scale(mesh, dtype=jnp.float32):
    shell = make_shell(mesh, mesh.centre)
    return Scale(jnp.asarray(mesh.centre, dtype), jnp.asarray(mesh.diagonal, dtype),
                 shell._replace(table=jnp.asarray(shell.table, dtype)))


def test_the_shell_lies_outside_the_mesh_seen_from_the_pivot(mesh):
    shell = make_shell(mesh, mesh.centre)
    rel = mesh.vertices - mesh.centre
    r = np.linalg.norm(rel, axis=1)
    u = rel / r[:, None]
    # R(u) is the outer radius: almost no vertex is farther out than it along its own direction
    assert np.mean(r > outer_radius_np(shell, u) + 0.02 * mesh.diagonal) < 0.01
    # and it is not far out either: on average within a tenth of a diagonal of the farthest vertex nearby
    assert np.mean(outer_radius_np(shell, u) - r) < 0.25 * mesh.diagonal


def test_positions_round_trip_inside_the_shell_and_are_clipped_into_it(mesh):
    scale = _scale(mesh, jnp.float64) if jax.config.jax_enable_x64 else _scale(mesh)
    rng = np.random.default_rng(3)
    u = rng.normal(size=(6, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    shell = make_shell(mesh, mesh.centre)
    h = np.asarray([SHELL_MIN + 0.01, 0.1, 0.2, 0.3, SHELL_MAX + 0.5, SHELL_MIN - 0.015])
    pos = mesh.centre + (outer_radius_np(shell, u) + h * mesh.diagonal)[:, None] * u
    anchors = anchor_frames(u + 0.2 * rng.normal(size=u.shape))
    raw = position_to_raw(pos, anchors, scale)
    fixed = _params({**{k: np.zeros(6) for k in ("gain", "size", "rotation", "bend", "bulge", "anisotropy",
                                                  "sharpness", "radius", "normal_smoothing", "projection")},
                     "position": pos, "pivot": np.tile(mesh.centre, (6, 1))})
    back = np.asarray(unpack(jnp.asarray(raw, jnp.float32), fixed, jnp.asarray(anchors, jnp.float32), ("position",), scale).position)
    assert np.allclose(back[:4], pos[:4], atol=2e-4 * mesh.diagonal)
    rel = back - mesh.centre
    hb = (np.linalg.norm(rel, axis=1) - outer_radius_np(shell, rel / np.linalg.norm(rel, axis=1, keepdims=True))) / mesh.diagonal
    assert np.all(hb >= SHELL_MIN - 1e-4) and np.all(hb <= SHELL_MAX + 1e-4)
    assert np.allclose(rel[4:] / np.linalg.norm(rel[4:], axis=1, keepdims=True), u[4:], atol=1e-4)  # direction kept


def test_an_edit_keeps_its_gain_sign_whatever_its_raw_numbers(mesh):
    scale = _scale(mesh)
    gains = np.asarray([-1.5, 0.7, -0.02, 0.0])
    fixed = _params({**{k: np.zeros(4) for k in ("size", "rotation", "bend", "bulge", "anisotropy", "sharpness",
                                                  "radius", "normal_smoothing", "projection")},
                     "gain": gains, "position": np.tile(mesh.centre + [0, 0, 2.0], (4, 1)),
                     "pivot": np.tile(mesh.centre, (4, 1))})
    anchors = jnp.asarray(anchor_frames(np.tile([0.0, 0.0, 1.0], (4, 1))), jnp.float32)
    for r in (-30.0, -2.0, 0.0, 2.0, 30.0):
        g = np.asarray(unpack(jnp.full((4, 1), r, jnp.float32), fixed, anchors, ("gain",), scale).gain)
        assert np.all(np.sign(g[:3]) == np.sign(gains[:3])) and g[3] >= 0
        assert np.all(np.abs(g) <= GAIN_MAX)


@pytest.fixture(scope="module")
def two_key_solver():
    case = model_case(1, size=64, edits=2, keys=2)
    rs = RigSolver(case.mesh, case.keys, case.toon)
    fixed, raw, _ = rs.start(rs.seeds(rs.no_edits(), 2))
    return rs, fixed, raw


def frozen_starts(rs, values) -> list[tuple[str, float, float]]:
    """The free bounded values whose packing slope (d value / d raw) is under 2 % of the parameter's range."""
    from shadingrig.fit._params import from_raw, to_raw
    from shadingrig.rigs import PARAMETERS

    ranges = {p.name: p.high - p.low for p in PARAMETERS}
    out = []
    for name in ("gain", "size", "anisotropy", "sharpness", "bend", "bulge", "normal_smoothing"):
        if name not in rs.free:
            continue
        for value in np.asarray(getattr(values, name), np.float64).ravel():
            raw = jnp.asarray(to_raw(name, np.asarray([value]), rs.scale), jnp.result_type(float))
            slope = float(jax.grad(lambda r: jnp.sum(from_raw(name, r, rs.scale)))(raw)[0])
            if abs(slope) < 0.02 * ranges[name]:
                out.append((name, float(value), slope))
    return out


def test_every_free_parameter_of_a_seed_starts_where_the_solver_can_move_it(two_key_solver):
    """A seed at a range's end is frozen: the packing's slope d value / d raw vanishes there (sharpness once
    sat at 0 in every fitted rig). Every seeded value's slope is at least 2 % of its range per raw unit."""
    rs = two_key_solver[0]
    assert frozen_starts(rs, rs.seeds(rs.no_edits(), 2).values) == []


def test_an_init_rig_s_free_edits_at_their_ranges_ends_start_where_the_solver_can_move_them():
    """An artist's rig keeps the table's defaults (sharpness 0, anisotropy 0) or a range's end (bend 1): refitted
    from it, those values start just inside their ranges (``fit._params.movable``), or no solve could move them;
    values inside the ranges start as given."""
    from shadingrig.fit import FitSettings
    from shadingrig.fit._fit import _first_edits
    from shadingrig.fit._params import movable

    case = model_case(1, size=64, edits=2, keys=2)
    free = ("position", "gain", "size", "anisotropy", "sharpness", "bend", "bulge", "normal_smoothing")
    rs = RigSolver(case.mesh, case.keys, case.toon, settings=FitSettings(free=free))
    at_ends = {"sharpness": 0.0, "anisotropy": 0.0, "bend": 1.0, "bulge": -1.0, "normal_smoothing": 1.0}
    ends = case.truth.replace(edits=tuple(e.replace(keys=tuple(k.replace(**at_ends) for k in e.keys))
                                          for e in case.truth.edits))
    given = from_rig(ends, rs.lights)
    assert len(frozen_starts(rs, given)) == len(at_ends) * given.gain.size  # the check sees the trap
    start = _first_edits(rs, ends, 8, ()).values
    assert frozen_starts(rs, start) == []
    for name, end in at_ends.items():  # moved in, by little
        assert np.all(np.abs(getattr(start, name) - end) <= 0.042 + 1e-12), (name, getattr(start, name))
    inside = from_rig(case.truth, rs.lights)
    kept = movable(inside, rs.free)
    for name in KEY_PARAMS:
        assert np.array_equal(getattr(kept, name), getattr(inside, name)), name


def test_counts_are_padded_to_a_few_buckets_at_most_half_again_above_the_floor():
    assert [bucket(n, floor=1) for n in range(1, 10)] == [1, 2, 3, 4, 6, 6, 8, 8, 12]
    assert bucket(1) == bucket(512) == 512 and bucket(513) == 768 and bucket(2485) == 3072
    for n in range(513, 20_000, 37):
        b = bucket(n)
        assert n <= b <= 1.5 * n and bucket(b) == b


def test_a_key_block_holds_its_own_pixels_and_one_group_per_neighbour_padded_with_weightless_groups():
    case = model_case(2, size=48, edits=1, keys=3)
    rs = RigSolver(case.mesh, case.keys, case.toon)
    assert [len(m) for m in rs.mids] == [2, 2, 2]  # three keys: each has the other two as neighbours
    for level in rs.blocks:
        for k, block in enumerate(level):
            real = 1 + len(rs.mids[k])
            w = np.asarray(block.weight)
            # 3 groups stay 3 (a power of two would have solved a fourth, weightless one)
            assert w.shape[0] == bucket(real, floor=1) == 3
            assert np.all(w[:real].max(axis=1) > 0) and not np.any(w[real:])


def test_the_halfway_group_holds_both_keys_pixels_alike_ones_as_painted_the_rest_guessed_at_a_tenth_of_the_weight(two_key_solver):
    from shadingrig.fit.internal import GUESS_WEIGHT, MID_WEIGHT, halfway_guess
    from shadingrig.rigs import band_tones

    rs, _, _ = two_key_solver
    mid = rs.mids[0][0]
    pa, pb = rs.keys[0].paintings[0], rs.keys[1].paintings[0]
    lv = mid.levels[-1]
    _, flat, _ = lv.index[0]
    la, lb = pa.labels.ravel()[flat], pb.labels.ravel()[flat]
    gb = lv.gbufs[0]
    both = (pa.labels >= 0) & (pb.labels >= 0) & gb.mask
    assert len(flat) == both.sum()  # every pixel both keys paint, not only those painted alike
    alike = la == lb
    assert 0 < np.sum(~alike) < len(flat)
    care = mid.care[-1]
    assert np.all(care[alike] == MID_WEIGHT) and np.allclose(care[~alike], MID_WEIGHT * GUESS_WEIGHT)
    assert np.array_equal(lv.label[alike], la[alike])

    def plain(L):
        return np.where(gb.mask, band_tones(gb.normal @ (L / np.linalg.norm(L)), rs.tau_s, rs.tau_h), -1)

    guess = halfway_guess(pa.labels, pb.labels, plain(rs.lights[0]), plain(rs.lights[1]), plain(mid.light))
    assert np.array_equal(lv.label[~alike], guess.ravel()[flat][~alike])
    # the coarse levels weigh their pixels alike (the guesses downsampled with the labels)
    for lvl, c in zip(mid.levels, mid.care):
        assert c.shape == lvl.label.shape and set(np.unique(c)) <= {MID_WEIGHT, MID_WEIGHT * GUESS_WEIGHT}
    # and the block's halfway group carries those weights
    w = np.asarray(rs.blocks[-1][0].weight)[1, : len(care)]
    assert np.allclose(w, care)


def test_the_halfway_guess_plays_locked_edits_as_the_rig_does():
    """Paintings made by a rig whose edits are all locked: each key's painting is the locked edits' toon, so
    nothing is left to morph, and the halfway rows' guessed pixels must be that rig's tones at the halfway light
    (measured before the guess knew of locked edits: 85 % of them)."""
    from shadingrig.fit.internal import MID_WEIGHT, LockedEdits
    from shadingrig.render import render_tones

    case = model_case(1, size=64, edits=2, keys=2)
    init = case.truth.replace(edits=tuple(e.replace(locked=True) for e in case.truth.edits))
    rs = RigSolver(case.mesh, case.keys, case.toon, locked=LockedEdits.of(init))
    mid = rs.mids[0][0]
    lv = mid.levels[-1]
    _, flat, _ = lv.index[0]
    played = render_tones(case.truth, lv.gbufs[0], mid.light, case.keys[0].paintings[0].camera).ravel()[flat]
    guessed = np.asarray(mid.care[-1]) < MID_WEIGHT
    assert guessed.sum() >= 20  # the locked edits move between the keys: the keys paint those pixels differently
    assert np.array_equal(lv.label[guessed], played[guessed])


def test_held_between_holds_the_rig_s_own_halfway_tones_where_the_keys_paint_differently(two_key_solver):
    from shadingrig.fit.internal import MID_WEIGHT

    rs, fixed, raw = two_key_solver
    edits = rs.seeds(rs.no_edits(), 2)
    before = [np.array(mid.levels[-1].label) for mid in rs.mids[0]]
    held = rs.held_between(edits)
    assert held is not rs
    mid, kept = held.mids[0][0], rs.mids[0][0]
    guessed = np.asarray(kept.care[-1]) < MID_WEIGHT
    assert 0 < guessed.sum() < len(guessed)
    played = rs.mid_tones(raw, fixed)[0][0]
    # guessed pixels: the seeds' own tones halfway, at the full weight; pixels painted alike: as painted
    assert np.array_equal(mid.levels[-1].label[guessed], played[guessed])
    assert np.array_equal(mid.levels[-1].label[~guessed], kept.levels[-1].label[~guessed])
    assert np.all(mid.care[-1] == MID_WEIGHT)
    assert np.array_equal(np.asarray(held.blocks[-1][0].weight)[1, : len(guessed)], mid.care[-1])
    # the seeds get none of the guessed pixels wrong there, and the solver it came from is left as it was
    wrong_alike = np.mean(played[~guessed] != kept.levels[-1].label[~guessed]) * np.mean(~guessed)
    assert np.isclose(held.mid_wrong(raw, fixed)[0], wrong_alike)
    assert all(np.array_equal(m.levels[-1].label, b) for m, b in zip(rs.mids[0], before))
    assert np.allclose(np.asarray(rs.blocks[-1][0].weight)[1, : len(guessed)], kept.care[-1])
    # the coarse levels are the solver's own
    assert all(a is b for a, b in zip(mid.levels[:-1], kept.levels[:-1]))
    assert all(a is b for a, b in zip(held.blocks[:-1], rs.blocks[:-1])) and held.blocks[-1] is not rs.blocks[-1]


@pytest.mark.slow  # ~2 min of a worker: in CI (CI=true), out of the default run kept under 15 min
def test_a_key_block_s_jacobian_formed_edit_by_edit_is_autodiff_s(two_key_solver):
    rs, fixed, raw = two_key_solver
    dt = jnp.float32
    anneal = Anneal(*(jnp.asarray(x, dt) for x in (0.05, 0.1, 1e-6, rs.tau_s, 0.0, 1e-3)))
    coupling = rs.coupling(raw, 1)
    fixed1, raw1, data1 = rs.block(fixed, 1), jnp.asarray(raw[1:2], dt), rs.block_data(raw, fixed, 1, 0)
    assert data1.w_self.shape[0] >= 2 and float(data1.w_self[1]) == 0.5  # its own pixels, and halfway to key 0
    ps = make_pushes_sum(rs.free)
    fast = jax.jacfwd(lambda r: residual(r, fixed1, data1, anneal, coupling, ps, False, rs.free))(raw1)
    plain = jax.jacfwd(lambda r: residual(r, fixed1, data1, anneal, coupling, ps.fun, False, rs.free))(raw1)
    assert fast.shape == plain.shape and fast.shape[-3:] == raw1.shape
    assert np.linalg.norm(np.asarray(fast - plain)) <= 1e-4 * np.linalg.norm(np.asarray(plain))
    # the coupling rows move with the key's own numbers
    e, p = raw.shape[1:]
    assert np.abs(np.asarray(fast)[-e * p:]).max() > 0.0


def test_coupling_rows_vanish_at_the_neighbour_s_values_and_weigh_closer_keys_more(two_key_solver):
    rs, fixed, raw = two_key_solver
    dt = jnp.float32
    anneal = Anneal(*(jnp.asarray(x, dt) for x in (0.05, 0.1, 0.0, rs.tau_s, 0.0, 1e-2)))
    ps = make_pushes_sum(rs.free)
    assert [j for j, _ in rs.neighbours[0]] == [1] and [j for j, _ in rs.neighbours[1]] == [0]
    e, p = raw.shape[1:]
    same = np.stack([raw[0], raw[0]])
    coupling = rs.coupling(same, 1)
    fixed1, data1 = rs.block(fixed, 1), rs.block_data(same, fixed, 1, 0)
    r = np.asarray(residual(jnp.asarray(same[1:2], dt), fixed1, data1, anneal, coupling, ps, False, rs.free))
    assert np.abs(r[-e * p:]).max() < 1e-6
    moved = same[1:2].copy()
    moved[0, 0, 5] += 0.35  # edit 0's rotation (after position 3, gain, size) by 20°: one coupling unit
    r = np.asarray(residual(jnp.asarray(moved, dt), fixed1, data1, anneal, coupling, ps, False, rs.free))
    c = r[-e * p:]
    omega = math.acos(float(np.clip(rs.lights[0] @ rs.lights[1], -1, 1)))
    assert np.count_nonzero(np.abs(c) > 1e-6) == 1
    assert abs(float(np.abs(c).max()) - math.sqrt(1e-2 / omega)) < 1e-3 * math.sqrt(1e-2 / omega)
    closer = neighbours([rs.lights[0], rs.lights[0] * 0.9 + rs.lights[1] * 0.1])
    assert closer[0][0][1] > rs.neighbours[0][0][1]


def test_a_coupling_unit_is_the_same_change_of_each_parameter_whatever_the_artist_s_ranges(mesh):
    default = _scale(mesh)
    narrow = default._replace(gain_min=0.2, gain_max=1.0, size_min=0.05, size_max=0.3, shell_min=0.01, shell_max=0.1)
    free = ("position", "gain", "size", "sharpness")
    a = {"gain": 0.3, "size": 0.1, "sharpness": 0.4, "height": 0.02}
    b = {"gain": 0.8, "size": 0.2, "sharpness": 0.6, "height": 0.07}
    units = [COUPLING_UNITS["position"][2], COUPLING_UNITS["gain"][0], COUPLING_UNITS["size"][0], COUPLING_UNITS["sharpness"][0]]
    want = np.asarray([(b[n] - a[n]) / u for n, u in zip(("height", "gain", "size", "sharpness"), units)])

    def raw(v, sc):
        h = (v["height"] - sc.shell_min) / (sc.shell_max - sc.shell_min)
        return jnp.asarray([0.01, -0.02, math.log(h / (1 - h))] + [float(to_raw(n, np.asarray([v[n]]), sc)[0])
                                                                   for n in ("gain", "size", "sharpness")], jnp.float32)

    for sc in (default, narrow):
        d = np.asarray(coupling_features(raw(b, sc), free, sc) - coupling_features(raw(a, sc), free, sc))
        assert np.allclose(d[:2], 0.0, atol=1e-6)  # the locator's direction did not move
        assert np.allclose(d[2:], want, rtol=1e-4), (sc.gain_min, d[2:], want)


def _region(points, sign=-1):
    points = np.asarray(points, np.float64)
    return Region(sign, points, np.tile([0.0, 0.0, 1.0], (len(points), 1)), np.zeros(len(points)), 0.0)


def test_regions_painted_at_several_keys_are_one_shape_and_seed_one_edit():
    rng = np.random.default_rng(0)
    pivot = np.zeros(3)
    front = rng.normal(scale=0.05, size=(40, 3)) + [0.0, 0.3, 1.0]
    moved = rng.normal(scale=0.05, size=(30, 3)) + [0.25, 0.3, 1.0]  # ~14° round the head
    side = rng.normal(scale=0.05, size=(50, 3)) + [1.0, 0.0, 0.0]
    lights = [np.array([0.0, 0.0, 1.0]), np.array([0.6, 0.0, 0.8]), np.array([0.0, 0.6, 0.8])]
    per_key = [[_region(front), _region(side, +1)], [_region(moved), _region(side)], []]
    groups = group_regions(per_key, lights, pivot)
    shapes = sorted((sorted(g), g[min(g)].sign) for g in groups)
    # the stroke at keys 0 and 1 is one shape; the side regions of opposite sign are two
    assert shapes == sorted([([0, 1], -1), ([0], +1), ([1], -1)])
    stroke = next(g for g in groups if sorted(g) == [0, 1])
    rows, anchor = seed_group(stroke, lights, pivot, 2.0, "Y")
    assert len(rows) == 3
    assert rows[0]["gain"] < 0 and rows[1]["gain"] < 0
    assert rows[2]["gain"] == -FADE_GAIN  # not painted at key 2: it starts faint, of its own sign
    assert abs(np.linalg.norm(anchor) - 1.0) < 1e-9 and anchor @ np.array([0.1, 0.3, 1.0]) > 0.9


def test_halfway_between_two_keys_the_rows_play_the_blend_of_both(two_key_solver):
    """The in-between group's field is the rig's as MODEL.md plays it at the halfway light."""
    from shadingrig.fit.internal import block_hard_field
    from shadingrig.render import render_field

    rs, fixed, raw = two_key_solver
    assert rs.mids[0] and rs.mids[1]
    values = rs.values(raw, fixed, rs.seeds(rs.no_edits(), 2).count)
    names = [f"e{i}" for i in range(values.count)]
    rig = build_rig(rs.mesh, rs.keys, rs.toon, "Y", names, values)
    l, lvls, L = rs.mids[0][0].neighbour, rs.mids[0][0].levels, rs.mids[0][0].light
    d = rs.block_data(raw, fixed, 0, rs.n_levels - 1)
    s = block_hard_field(raw[0:1], rs.block(fixed, 0), d, rs.free, False)[1, : len(lvls[-1].p)]
    gb = lvls[-1].gbufs[0]
    full = render_field(rig, gb, L)
    _, flat, _ = lvls[-1].index[0]
    assert np.allclose(s, full.reshape(-1)[flat], atol=2e-3)


def test_edit_values_are_the_table_s_parameters_and_the_rig_stores_them_as_they_are(two_key_solver):
    """What the fitter holds is one array per parameter of the table, and the rig it writes plays those
    numbers back at every key (MODEL.md's linear blend is exact at the keys)."""
    import dataclasses

    assert tuple(f.name for f in dataclasses.fields(EditValues)) == KEY_PARAMS
    rs, fixed, raw = two_key_solver
    edits = rs.seeds(rs.no_edits(), 2)
    values = rs.values(raw, fixed, edits.count)
    assert values.gain.shape == (rs.n_keys, edits.count) and values.position.shape == (rs.n_keys, edits.count, 3)
    rig = build_rig(rs.mesh, rs.keys, rs.toon, "Y", edits.names, values)
    back = from_rig(rig, rs.lights)
    for name in KEY_PARAMS:
        assert np.allclose(getattr(back, name), getattr(values, name), rtol=1e-12, atol=1e-12), name
    # selecting and joining keep each edit's numbers together, at every key
    e = values.count
    two = values.joined(values.replace(gain=-values.gain))
    assert two.count == 2 * e and np.array_equal(two.select([e]).gain, -values.select([0]).gain)
    assert np.array_equal(two.select(range(e)).position, values.position)


def test_rotations_are_unwrapped_from_key_to_key(two_key_solver):
    rs, fixed, raw = two_key_solver
    values = rs.values(raw, fixed, rs.seeds(rs.no_edits(), 2).count)
    turns = np.zeros_like(values.rotation)
    turns[1] = 360.0 * (1 + np.arange(values.count)) * (-1.0) ** np.arange(values.count)  # +360°, −720°, …
    turned = values.replace(rotation=values.rotation + turns)
    back = unwrap_rotations(turned, rs.lights)
    assert np.allclose(back.rotation, values.rotation)  # the same orientation, the short way between keys
