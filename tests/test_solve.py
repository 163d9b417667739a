"""The full-size working set and the scaled LM solve of one stage."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from shadingrig.fit import FitSettings
from shadingrig.fit._fit import WORKING_SET_MIN, _bucket, _KeySolver
from shadingrig.fit._residual import Anneal, make_pushes_sum, residual
from shadingrig.fit._solve import Stage, run_stage
from shadingrig.fit._synthetic import model_case


@pytest.fixture(scope="module")
def solver_and_start():
    case = model_case(0, size=256, edits=3, keys=1)
    ks = _KeySolver(case.mesh, case.keys[0], case.toon, "Y", FitSettings(), [], {}, None)
    assert ks.n_full > WORKING_SET_MIN  # the working set is in use at this size
    fixed, raw, _ = ks._fixed(ks.seeds([], 3))
    return ks, fixed, raw


def _cost(ks, raw, fixed, data, margin):
    dt = jnp.float32
    anneal = Anneal(*(jnp.asarray(x, dt) for x in (margin, 0.0, 0.0, ks.tau_s, 0.0)))
    r = residual(jnp.asarray(raw, dt), fixed, data, anneal, make_pushes_sum(ks.free), False)
    return float(jnp.sum(r * r))


def test_working_set_is_the_quarter_nearest_the_threshold_and_keeps_the_cost(solver_and_start):
    ks, fixed, raw = solver_and_start
    ws = ks._working_set(raw, fixed)
    k = _bucket(ks.n_full // 4)
    assert ws.p.shape[0] == k < ks.n_full

    pick = ks.working_set_pixels(raw, fixed)
    picked = np.zeros(ks.n_full, bool)
    picked[pick] = True
    assert np.array_equal(np.asarray(ws.p), np.asarray(ks.data[-1].p)[pick])
    d = ks.band_distance(ks.field_full(ks._rows(raw, fixed, int(np.sum(np.asarray(fixed.active))))))
    # every wrong pixel is in (there are fewer than K of them here), and nothing left out is nearer than what is in
    assert 0 < (d < 0).sum() < k and picked[d < 0].all()
    assert d[~picked].min() >= d[picked].max() - 1e-6

    # pixels left out have zero hinge residual below their distance: the cost is the full problem's
    margin = 0.9 * float(d[~picked].min())
    full = _cost(ks, raw, fixed, ks.data[-1], margin)
    part = _cost(ks, raw, fixed, ws, margin)
    assert full > 0
    assert part == pytest.approx(full, rel=1e-4)


def test_a_full_size_stage_never_returns_more_wrong_pixels_than_its_start_judged_on_all_pixels(solver_and_start):
    ks, fixed, raw = solver_and_start
    st = Stage(level=2, margin=0.025, mask_softness=0.03, reg=1e-7, max_steps=50)
    before = ks._wrong_raw(raw, fixed)
    res = ks._run(raw, fixed, st, level=2)
    assert np.all(np.isfinite(res.raw)) and res.steps > 0
    assert ks._wrong_raw(res.raw, fixed) < before
    # the same stage on every pixel lands within a few pixels of the working-set answer
    full = run_stage(raw, fixed, ks.data[-1], st, ks.free, ks.tau_s, ks.tau_h)
    assert abs(ks._wrong_raw(full.raw, fixed) - ks._wrong_raw(res.raw, fixed)) <= max(10, 0.2 * before)
