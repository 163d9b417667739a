"""The rig between its keys (issue 9): the cases with a known in-between truth, and the floors.

Each case is scored by the worst of the held-out lights ``t = 0.25, 0.5, 0.75``
between its two fitted keys; eight cases of each kind (moving model-made edits,
moving drawn shapes) have floors on their median and on every case
(``SWEEP_MEDIAN``, ``CASE_FLOOR``). The Suzanne forehead stroke painted at azimuth ±60° keeps
≥ 60 % of its pixels in shadow at every light of a 17-light sweep between the
keys. These are regression floors below issue 9's goals, which
``benchmarks/between.py`` reports. The default run fits the stroke once at
64²; the cases at 128² are marked slow. The generator tests fit nothing.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from shadingrig.fit import FitSettings, fit_rig
from shadingrig.fit.internal import slerp
from shadingrig.fit._synthetic import (
    held_out_iou,
    kept_along,
    key_between,
    moving_drawn_case,
    moving_keys_case,
    moving_model_case,
    spoiled,
    suzanne_stroke_case,
)
from shadingrig.render import gbuffer, render_tones
from shadingrig.rigs import Rig

HELD_OUT = (0.25, 0.5, 0.75)
FLOOR_STROKE = 0.60
SWEEP_MEDIAN = {"model": 0.80, "drawn": 0.85}
CASE_FLOOR = 0.75
"""Floors of the held-out sweep (per case the worst of ``HELD_OUT``), over ``SWEEP_SEEDS`` of each kind: the
median at ``SWEEP_MEDIAN``, every case at ``CASE_FLOOR``. Drawn: issue 9's suite floor (median ≥ 0.85);
model-made: a regression floor, not the issue's 0.93, which the fitter does not reach (docs/fitter.md, "What
limits the look between keys today"). benchmarks/between.py, 2026-12-24 at 0b09ebf, 128², seeds 0..7:
model-made 0.852 0.875 0.875 0.913 0.906 0.837 0.868 0.834 (median 0.871), drawn 0.844 0.860 0.967 0.810 0.925
0.976 0.926 0.918 (median 0.921); the stroke keeps ≥ 0.81 of its pixels. One case moves by ±0.03–0.1 with any
change of the fitter or the CPU, so a floor on one case is either loose or flaky; the median of eight is
neither."""
SWEEP_SEEDS, SWEEP_SIZE = range(8), 128


def angle(a, b) -> float:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return math.degrees(math.acos(np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)), -1, 1)))


def paintings(bc):
    return [k.paintings[0].labels for k in bc.case.keys]


def plain(bc, t):
    gb = gbuffer(bc.case.mesh, bc.camera)
    rig = Rig(edits=(), pivot=tuple(float(x) for x in bc.case.mesh.centre), toon=bc.case.toon)
    return render_tones(rig, gb, bc.light(t), bc.camera)


def centroid(mask) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    return np.asarray([xs.mean(), ys.mean()])


# ------------------------------------------------------------------ generators
@pytest.mark.parametrize("seed", [0, 1])
def test_moving_model_truth_is_the_paintings_at_the_keys_and_moves_between(seed):
    bc = moving_model_case(seed, size=64)
    a, b = paintings(bc)
    assert len(bc.case.keys) == 2 and bc.key_t == (0.0, 1.0)
    assert np.array_equal(bc.truth_at(0.0), a) and np.array_equal(bc.truth_at(1.0), b)
    assert np.allclose(bc.light(0.0), bc.case.keys[0].light) and np.allclose(bc.light(1.0), bc.case.keys[1].light)
    assert 40 - 1e-6 <= angle(*bc.ends) <= 80 + 1e-6
    po = np.asarray(bc.case.truth.pivot)
    for e in bc.case.truth.edits:
        k0, k1 = e.keys
        swing = angle(np.asarray(k0.position) - po, np.asarray(k1.position) - po)
        assert 8 - 1e-6 <= swing <= 20 + 1e-6, (e.name, swing)
        assert np.sign(k0.gain) == np.sign(k1.gain) != 0
        mid = key_between(k0, k1, 0.5, po)
        assert math.isclose(angle(np.asarray(mid.position) - po, np.asarray(k0.position) - po), swing / 2, rel_tol=1e-6)
        assert math.isclose(mid.size, (k0.size + k1.size) / 2) and math.isclose(mid.rotation, (k0.rotation + k1.rotation) / 2)
    # the truth in between is neither key's painting (the edits move) nor the plain toon
    mid = bc.truth_at(0.5)
    assert np.mean(mid != a) > 0 and np.mean(mid != b) > 0 and np.mean(mid != plain(bc, 0.5)) > 0.005


def test_key_between_gives_the_keys_at_the_ends():
    bc = moving_model_case(0, size=64)
    po = bc.case.truth.pivot
    for e in bc.case.truth.edits:
        k0, k1 = e.keys
        for t, k in ((0.0, k0), (1.0, k1)):
            kb = key_between(k0, k1, t, po, k.light)
            assert np.allclose(kb.position, k.position, atol=1e-9)
            for n in ("gain", "size", "rotation", "bend", "bulge", "anisotropy", "sharpness"):
                assert math.isclose(getattr(kb, n), getattr(k, n), abs_tol=1e-12), n


def test_spoiled_moves_every_edit_alike_at_its_keys_and_keeps_the_rest():
    truth = moving_model_case(0, size=64).case.truth
    rig = spoiled(truth, 4.0, 1.1, 5.0)
    po = np.asarray(truth.pivot)
    assert [e.name for e in rig.edits] == [e.name for e in truth.edits] and rig.toon == truth.toon
    for e, f in zip(truth.edits, rig.edits):
        turned = [angle(np.asarray(k.position) - po, np.asarray(q.position) - po) for k, q in zip(e.keys, f.keys)]
        assert math.isclose(turned[0], 4.0, abs_tol=1e-6) and all(0.5 < a <= 4.0 + 1e-6 for a in turned), turned
        for k, q in zip(e.keys, f.keys):
            assert math.isclose(np.linalg.norm(np.asarray(q.position) - po), np.linalg.norm(np.asarray(k.position) - po),
                                rel_tol=1e-9)
            assert math.isclose(q.size, k.size * 1.1, rel_tol=1e-12) and math.isclose(q.rotation, k.rotation + 5.0)
            assert (q.gain, q.bend, q.anisotropy, q.sharpness, q.light) == (k.gain, k.bend, k.anisotropy, k.sharpness, k.light)
    same = spoiled(truth, 0.0, 1.0, 0.0)
    assert all(np.allclose(q.position, k.position, atol=1e-12) for e, f in zip(truth.edits, same.edits) for k, q in zip(e.keys, f.keys))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_moving_drawn_truth_is_the_paintings_at_the_keys_and_the_shapes_move(seed):
    bc = moving_drawn_case(seed, size=64)
    a, b = paintings(bc)
    assert np.array_equal(bc.truth_at(0.0), a) and np.array_equal(bc.truth_at(1.0), b)
    assert 40 - 1e-6 <= angle(*bc.ends) <= 80 + 1e-6
    # the painted shapes: where the truth differs from the plain toon
    shape = {t: bc.truth_at(t) != plain(bc, t) for t in (0.0, 0.5, 1.0)}
    assert all(s.sum() >= 5 for s in shape.values())
    c0, c5, c1 = (centroid(shape[t]) for t in (0.0, 0.5, 1.0))
    moved = np.linalg.norm(c1 - c0)
    resized = shape[1.0].sum() / shape[0.0].sum()
    assert moved >= 1.0 or not 0.8 < resized < 1.25, (moved, resized)
    assert not np.array_equal(shape[0.0], shape[1.0])
    assert not np.array_equal(shape[0.5], shape[0.0]) and not np.array_equal(shape[0.5], shape[1.0])


def test_moving_keys_case_keys_move_along_the_path():
    for seed in (0, 1):
        bc = moving_keys_case(seed, size=64)
        k = len(bc.case.keys)
        assert 3 <= k <= 5 and len(bc.key_t) == k and list(bc.key_t) == sorted(bc.key_t)
        ps = paintings(bc)
        assert np.array_equal(bc.truth_at(0.0), ps[0]) and np.array_equal(bc.truth_at(1.0), ps[-1])
        truth = bc.case.truth
        gb = gbuffer(bc.case.mesh, bc.camera)
        for key, p in zip(bc.case.keys, ps):  # every painting is the truth rig at its own light
            assert np.array_equal(np.where(gb.mask, render_tones(truth, gb, key.light, bc.camera), -1), p)
        lights = np.asarray([key.light for key in bc.case.keys])
        centre = lights.sum(0) / np.linalg.norm(lights.sum(0))
        assert max(angle(L, centre) for L in lights) <= 80
        po = np.asarray(truth.pivot)
        for e in truth.edits:  # the locator swings steadily from key to key, the gain keeps its sign
            dirs = [np.asarray(kk.position) - po for kk in e.keys]
            steps = [angle(dirs[0], d) for d in dirs]
            assert steps == sorted(steps) and steps[-1] >= 12 - 1e-6
            assert len({np.sign(kk.gain) for kk in e.keys}) == 1


def test_suzanne_stroke_is_one_stroke_in_shadow_over_a_lit_forehead():
    bc = suzanne_stroke_case(size=64)
    a, b = paintings(bc)
    assert [k.name for k in bc.case.keys] == ["az-60", "az+60"]
    assert np.array_equal(bc.truth_at(0.0), a) and np.array_equal(bc.truth_at(1.0), b)
    s = bc.shape
    assert s.sum() >= 20 and np.all(a[s] == 0) and np.all(b[s] == 0)
    # the plain toon lights the stroke at both keys: painting it is what keeps it
    for t in (0.0, 1.0):
        assert np.mean(plain(bc, t)[s] == 0) < 0.05
    assert np.allclose(slerp(*bc.ends, 0.0), bc.case.keys[0].light)


# ------------------------------------------------------------------ floors (need the fitter)
def fit(bc):
    return fit_rig(bc.case.mesh, bc.case.keys, bc.case.toon, settings=FitSettings(max_edits=8)).rig


def test_suzanne_stroke_keeps_its_pixels_between_the_keys():
    bc = suzanne_stroke_case(size=64)
    kept = kept_along(fit(bc), bc, 17)
    assert float(kept.min()) >= FLOOR_STROKE, np.round(kept, 2).tolist()


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["model", "drawn"])
def test_held_out_sweep_clears_its_floors(kind):
    make = moving_model_case if kind == "model" else moving_drawn_case
    worst = {}
    for seed in SWEEP_SEEDS:
        bc = make(seed, size=SWEEP_SIZE)
        worst[bc.name] = round(min(held_out_iou(fit(bc), bc, HELD_OUT)), 3)
    assert np.median(list(worst.values())) >= SWEEP_MEDIAN[kind], worst
    assert min(worst.values()) >= CASE_FLOOR, worst


@pytest.mark.slow
def test_the_stroke_at_128_keeps_its_pixels_between_the_keys():
    bc = suzanne_stroke_case(size=SWEEP_SIZE)
    kept = kept_along(fit(bc), bc, 17)
    assert float(kept.min()) >= FLOOR_STROKE, np.round(kept, 2).tolist()


# ------------------------------------------------------------------ the ceiling's oracles (benchmarks/between_ceiling.py)
def _ceiling():
    import importlib
    import sys
    from pathlib import Path

    bench = str(Path(__file__).resolve().parents[1] / "benchmarks")
    if bench not in sys.path:
        sys.path.insert(0, bench)  # between_ceiling imports between as a sibling, as it does run as a script
    return importlib.import_module("between_ceiling")


def test_the_ceiling_s_halfway_oracle_holds_the_truth_at_every_pixel_and_none_means_no_rows():
    """What docs/fitter.md reads from ``--halfway truth`` / ``none`` is what they make: the solver's halfway rows
    hold the truth's tones at the halfway light on every pixel both keys paint (none a guess, each at the weight of
    a pixel painted alike), or there are no such rows."""
    from shadingrig.fit.internal import RigSolver
    from shadingrig.fit._pyramid import MID_WEIGHT

    bc_mod = _ceiling()
    bc = moving_model_case(0, 64)
    c = bc.case
    truth_half = bc.truth_at(0.5)
    made = RigSolver(c.mesh, c.keys, c.toon)
    with bc_mod.halfway_rows("truth", truth_half):
        oracle = RigSolver(c.mesh, c.keys, c.toon)
    with bc_mod.halfway_rows("none", truth_half):
        none = RigSolver(c.mesh, c.keys, c.toon)
    assert none.mids == [[], []]
    assert [len(m) for m in oracle.mids] == [len(m) for m in made.mids] == [1, 1]
    painted = (paintings(bc)[0] >= 0) & (paintings(bc)[1] >= 0)
    for mids_o, mids_m in zip(oracle.mids, made.mids):
        o, m = mids_o[0], mids_m[0]
        lv = o.levels[-1]
        (_, flat, (h, w)), = lv.index
        assert len(flat) == int(painted.sum())  # the same pixels as the fitter's own rows
        np.testing.assert_array_equal(lv.label, truth_half.ravel()[flat])
        np.testing.assert_array_equal(o.care[-1], MID_WEIGHT)
        # the fitter's own rows guess somewhere (the keys paint this case differently) and differ from the truth there
        assert (m.care[-1] < MID_WEIGHT).any() and (m.levels[-1].label != lv.label).any()
        np.testing.assert_allclose(o.light, bc.light(0.5), atol=1e-9)
