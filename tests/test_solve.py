"""The full-size working set and the scaled LM solve of one stage of the rig solve."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

from shadingrig.fit.internal import model_case
from shadingrig.fit.internal import (MAX_STEPS, WORKING_SET_MIN, Anneal, RigSolver, Stage, StepBudget, bucket, compiled,
                                     lm_solver, make_pushes_sum, residual, run_stage)

pytestmark = pytest.mark.xdist_group("solve")  # module fixtures: one worker runs this file


@pytest.fixture(scope="module")
def solver_and_start():
    case = model_case(0, size=256, edits=3, keys=1)
    rs = RigSolver(case.mesh, case.keys, case.toon)
    assert rs.uses_working_set(0) and rs.n_full[0] > WORKING_SET_MIN  # the working set is in use at this size
    fixed, raw, _ = rs.start(rs.seeds(rs.no_edits(), 3))
    return rs, fixed, raw, rs.coupling(raw, 0), rs.block_data(raw, fixed, 0, rs.n_levels - 1)


def _cost(rs, raw, fixed, data, coupling, margin):
    dt = jnp.float32
    anneal = Anneal(*(jnp.asarray(x, dt) for x in (margin, 0.0, 0.0, rs.tau_s, 0.0, 0.0)))
    r = residual(jnp.asarray(raw, dt), fixed, data, anneal, coupling, make_pushes_sum(rs.free), False, rs.free)
    return float(jnp.sum(r * r))


def test_working_set_is_the_quarter_nearest_the_threshold_and_keeps_the_cost(solver_and_start):
    rs, fixed, raw, coupling, data = solver_and_start
    s = rs.key_fields(raw, fixed)[0]
    ws = rs.working_set(data, s[None], 0)
    n = rs.n_full[0]
    k = bucket(n // 4)
    assert ws.p.shape[1] == k < n

    (pick,) = rs.working_set_pixels(s[None], 0)
    picked = np.zeros(n, bool)
    picked[pick] = True
    assert np.array_equal(np.asarray(ws.p[0]), np.asarray(rs.data[-1].p[0])[pick])
    d = rs.band_distance(rs.levels[0][-1].label, s)
    # every wrong pixel is in (there are fewer than K of them here), and nothing left out is nearer than what is in
    assert 0 < (d < 0).sum() < k and picked[d < 0].all()
    assert d[~picked].min() >= d[picked].max() - 1e-6

    # pixels left out have zero hinge residual below their distance: the cost is the full problem's
    margin = 0.9 * float(d[~picked].min())
    full = _cost(rs, raw, fixed, data, coupling, margin)
    part = _cost(rs, raw, fixed, ws, coupling, margin)
    assert full > 0
    assert part == pytest.approx(full, rel=1e-4)


def test_a_full_size_stage_on_the_working_set_runs_no_more_steps_than_its_budget(solver_and_start):
    """The working set is chosen again every WORKING_SET_STEPS (25) steps; a budget that is not a multiple of it
    ends inside the last round (27 steps: 25 + 2, not two rounds of 25). From the seeds the full-size stage does
    not converge that soon, so the budget is what stops it."""
    from shadingrig.fit.internal import DEFAULT_SCHEDULE

    rs, fixed, raw, _, _ = solver_and_start
    level = rs.n_levels - 1
    st = dataclasses.replace(DEFAULT_SCHEDULE[-1], max_steps=27)
    res = rs.run_block(np.array(raw), fixed, 0, st, level)
    assert not res.converged and res.steps == 27


@pytest.mark.slow  # ~2 min of a worker: in CI (CI=true), out of the default run kept under 15 min
def test_a_full_size_stage_never_returns_more_wrong_pixels_than_its_start_judged_on_all_pixels(solver_and_start):
    rs, fixed, raw, coupling, data = solver_and_start
    st = Stage(level=2, margin=0.025, mask_softness=0.03, reg=1e-7, max_steps=50)
    before = rs.score_raw(raw, fixed)
    res = rs.run_block(raw, fixed, 0, st, level=2)
    assert np.all(np.isfinite(res.raw)) and res.steps > 0
    assert rs.score_raw(res.raw, fixed) < before
    # the same stage on every pixel lands within a few pixels of the working-set answer
    full = run_stage(raw, fixed, data, coupling, st, rs.free, rs.tau_s, rs.tau_h)
    n = rs.n_full[0]
    assert abs(rs.score_raw(full.raw, fixed) - rs.score_raw(res.raw, fixed)) * n <= max(10, 0.2 * before * n)


def _rosenbrock(y, args):
    return jnp.stack([10.0 * (y[1] - y[0] ** 2), 1.0 - y[0]])


@pytest.mark.parametrize("steps", [1, 4, 9])
def test_a_step_budget_stops_where_static_max_steps_would(steps):
    """The traced budget takes the same iterates as Optimistix's static ``max_steps`` and reports alike."""
    lm = lm_solver()
    y0 = jnp.asarray([-1.2, 1.0])
    ref = optx.least_squares(_rosenbrock, lm, y0, max_steps=steps, throw=False)

    @jax.jit
    def run(budget):
        sol = optx.least_squares(_rosenbrock, StepBudget(lm), y0, options={"budget": budget}, max_steps=MAX_STEPS, throw=False)
        return sol.value, sol.stats["num_steps"], sol.result == optx.RESULTS.nonlinear_max_steps_reached, \
            sol.result == optx.RESULTS.successful

    value, n, stopped, _ = run(jnp.asarray(steps))
    assert int(n) == int(ref.stats["num_steps"]) == steps
    assert np.array_equal(np.asarray(value), np.asarray(ref.value))
    assert bool(stopped) and ref.result == optx.RESULTS.nonlinear_max_steps_reached
    # a budget past convergence stops where the solver converges, successfully
    _, n, _, ok = run(jnp.asarray(MAX_STEPS))
    free = optx.least_squares(_rosenbrock, lm, y0, max_steps=MAX_STEPS, throw=False)
    assert bool(ok) and free.result == optx.RESULTS.successful and int(n) == int(free.stats["num_steps"]) < MAX_STEPS


def test_stages_of_different_lengths_share_one_compiled_solve():
    case = model_case(1, size=48, edits=1, keys=1)
    rs = RigSolver(case.mesh, case.keys, case.toon)
    fixed, raw, _ = rs.start(rs.seeds(rs.no_edits(), 1))
    coupling, data = rs.coupling(raw, 0), rs.block_data(raw, fixed, 0, rs.n_levels - 1)
    run = compiled(rs.free, rs.tau_h is not None).solve
    before = run._cache_size()
    for n in (3, 7):
        st = Stage(level=2, margin=0.15, mask_softness=0.3, reg=1e-7, max_steps=n)
        res = run_stage(raw, fixed, data, coupling, st, rs.free, rs.tau_s, rs.tau_h)
        assert res.steps == n and not res.converged
    assert run._cache_size() - before <= 1
    with pytest.raises(ValueError, match="max_steps"):
        run_stage(raw, fixed, data, coupling, Stage(level=2, margin=0.1, mask_softness=0.1, max_steps=MAX_STEPS + 1),
                  rs.free, rs.tau_s, rs.tau_h)


def test_the_default_schedule_lets_the_coupling_go_at_full_size_only_after_a_coarse_level():
    from shadingrig.fit.internal import COUPLE, COUPLE_FIRM, DEFAULT_SCHEDULE, firm_without_pyramid, level_factors

    couples = [st.couple for st in DEFAULT_SCHEDULE]
    full = max(st.level for st in DEFAULT_SCHEDULE)
    assert couples == [COUPLE if st.level < full else COUPLE_FIRM for st in DEFAULT_SCHEDULE]
    assert COUPLE_FIRM < COUPLE
    # 128²: a pyramid (2, 2, 1): the schedule runs as written
    assert level_factors(128, 128) == [2, 2, 1]
    assert firm_without_pyramid(DEFAULT_SCHEDULE, level_factors(128, 128)) == DEFAULT_SCHEDULE
    # 64²: no coarse level, so the coupling is held at COUPLE throughout; nothing else changes
    held = firm_without_pyramid(DEFAULT_SCHEDULE, level_factors(64, 64))
    assert [st.couple for st in held] == [COUPLE] * len(DEFAULT_SCHEDULE)
    assert [st.margin for st in held] == [st.margin for st in DEFAULT_SCHEDULE]
    # a schedule of the user's own (no COUPLE_FIRM stage) is left as it is
    own = (Stage(level=0, margin=0.1, mask_softness=0.1, couple=0.0),)
    assert firm_without_pyramid(own, [1, 1, 1]) == own
