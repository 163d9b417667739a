"""The solve of a rig: Optimistix Levenberg-Marquardt over an annealing schedule, every key at once.

Each stage runs ``optimistix.least_squares`` with ``LevenbergMarquardt``
(forward-mode Jacobian, formed edit by edit and key by key:
``fit._residual``; normal equations by Cholesky; variables scaled by their
column norms) on one pyramid level, from the previous stage's answer. The
stage's margin, mask softness, ridge, coupling and step budget are traced, so a
problem shape (key count, pixel bucket, edit bucket, neighbour pairs, free
parameters, tone count) compiles once and is reused by every stage and fit
in the process; JAX's persistent compilation cache keeps it across processes.
"""

from __future__ import annotations

import os
import time
import dataclasses
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Callable, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx

from ._residual import Anneal, Coupling, Fixed, KeyData, block_field, column_norms, field_of, make_pushes_sum, residual


COUPLE = 0.05
"""The coupling of neighbouring keys relative to the hinge (``Stage.couple``) while the edits find their shapes."""
COUPLE_FIRM = 0.005
"""The coupling of the full-size stages, a tenth of ``COUPLE`` (see ``DEFAULT_SCHEDULE``)."""


@dataclass(frozen=True)
class Stage:
    """One annealing stage: pyramid level (index), margin, mask softness (rad), ridge, LM steps, coupling.

    ``max_steps`` is a traced step budget (``StepBudget``): stages of any length share one compiled
    solve per problem shape; at most ``MAX_STEPS``. The coupling of neighbouring keys is ``μ = couple · margin²``: it keeps its weight against the hinge,
    whose cost scales with the margin squared.
    """

    level: int
    margin: float
    mask_softness: float
    reg: float = 1e-4
    max_steps: int = 100
    couple: float = COUPLE


MAX_STEPS = 1000
"""The static bound of every solve's loop; a stage's ``max_steps`` is a traced budget below it."""


DEFAULT_SCHEDULE: tuple[Stage, ...] = (
    Stage(level=0, margin=0.15, mask_softness=0.3, reg=1e-5, max_steps=50),
    Stage(level=0, margin=0.08, mask_softness=0.15, reg=1e-6, max_steps=50),
    Stage(level=1, margin=0.04, mask_softness=0.06, reg=1e-6, max_steps=60),
    Stage(level=2, margin=0.025, mask_softness=0.03, reg=1e-7, max_steps=100, couple=COUPLE_FIRM),
    Stage(level=2, margin=0.015, mask_softness=0.02, reg=1e-7, max_steps=100, couple=COUPLE_FIRM),
)
"""Coarse to fine, soft to firm (levels index the pyramid; the last level is full size).

The margin stops at 0.015 (field units) and the mask softness at 0.02 rad: a smaller margin makes a
barely wrong pixel cost almost nothing, so the solve trades many of them for a few far-wrong ones, and
the hard model is what is scored; a stage never replaces a better earlier answer (``RigSolver.solve``).
The coupling of neighbouring keys is annealed too: ``COUPLE`` on the coarse levels, where the edits
find their shapes and each stays one edit from key to key, ``COUPLE_FIRM`` at full size, where a strong
pull between keys would cost each key its fit. The measurements behind every number here are in
docs/fitter.md, "The schedule".
"""


def firm_without_pyramid(schedule: tuple[Stage, ...], factors: list[int]) -> tuple[Stage, ...]:
    """``schedule`` as it runs on a pyramid of downsampling ``factors`` (coarse first).

    The default schedule lets the coupling go from ``COUPLE`` to ``COUPLE_FIRM`` once the edits have
    found their shapes on the coarse levels. An image too small for a pyramid (every factor 1: under
    96 px a side, ``fit._pyramid.level_factors``) has no coarse phase, so its ``COUPLE_FIRM`` stages keep
    ``COUPLE`` (docs/fitter.md, "The schedule": what letting go costs a small image).
    """
    if any(f > 1 for f in factors):
        return schedule
    return tuple(dataclasses.replace(st, couple=COUPLE) if st.couple == COUPLE_FIRM else st for st in schedule)


def enable_compilation_cache(path: str | os.PathLike[str] | None = None) -> Path | None:
    """Turn on JAX's persistent compilation cache in a user cache folder.

    ``SHADINGRIG_JAX_CACHE`` overrides the folder; ``SHADINGRIG_JAX_CACHE=off`` disables it.
    Default: ``$XDG_CACHE_HOME/shadingrig/jax`` (``~/.cache/shadingrig/jax``).
    """
    env = os.environ.get("SHADINGRIG_JAX_CACHE")
    if env == "off":
        return None
    folder = Path(path or env or Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "shadingrig" / "jax")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None  # a read-only home: fits still run, they compile every time
    jax.config.update("jax_compilation_cache_dir", str(folder))
    # the solves take 10-25 s to compile and are worth keeping; programs under half a second are not
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder


_SCALE_FLOOR = 1e-2
"""Column norms below this fraction of the largest are raised to it (dead numbers stay put)."""


def lm_solver(verbose=None) -> optx.LevenbergMarquardt:
    """The fitter's Optimistix LM (``verbose``: Optimistix's hook, for benchmarks that trace a solve).

    The damped step solves ``[J; √λ I] δ = [r; 0]``; here through the normal equations
    ``(JᵀJ + λI) δ = Jᵀr`` with Cholesky: one (N × P) matrix product and a P × P factorisation,
    where QR (Optimistix's default) factorises the tall matrix itself (the ridge and the column
    scaling below keep JᵀJ well conditioned). The trust region grows (λ ÷ 3.5) when a step achieves
    half the reduction its linear model predicted, not 99 % (Optimistix's default): the hinge's model
    is rarely that good. docs/fitter.md, "The solver", has the timings and costs of both choices.
    """
    kw = {} if verbose is None else {"verbose": verbose}
    lm = optx.LevenbergMarquardt(rtol=1e-4, atol=1e-7, linear_solver=lx.Normal(lx.Cholesky()), **kw)
    return eqx.tree_at(lambda s: s.search, lm, optx.ClassicalTrustRegion(high_cutoff=0.5, low_cutoff=0.01,
                                                                          high_constant=3.5, low_constant=0.25))


class StepBudget(optx.AbstractLeastSquaresSolver):
    """``solver`` stopped after ``options["budget"]`` steps, a traced integer.

    Optimistix's ``max_steps`` is static: every value compiles the whole solve again (docs/fitter.md,
    "Compiling once"). With the budget traced, stages of 25, 50, 60 or 100 steps share one program;
    the inner solver's iterates are unchanged, and a solve stopped by its budget reports
    ``nonlinear_max_steps_reached`` as one stopped by ``max_steps`` does.
    """

    solver: optx.AbstractLeastSquaresSolver
    rtol: float
    atol: float
    norm: Callable

    def __init__(self, solver: optx.AbstractLeastSquaresSolver):
        self.solver, self.rtol, self.atol, self.norm = solver, solver.rtol, solver.atol, solver.norm

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        return self.solver.init(fn, y, args, options, f_struct, aux_struct, tags), jnp.array(0)

    def step(self, fn, y, args, options, state, tags):
        inner, n = state
        y, inner, aux = self.solver.step(fn, y, args, options, inner, tags)
        return y, (inner, n + 1), aux

    def terminate(self, fn, y, args, options, state, tags):
        inner, n = state
        done, result = self.solver.terminate(fn, y, args, options, inner, tags)
        spent = n >= options["budget"]
        return done | spent, optx.RESULTS.where(done | ~spent, result, optx.RESULTS.nonlinear_max_steps_reached)

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return self.solver.postprocess(fn, y, aux, args, options, state[0], tags, result)


def solve_scaled(solver, raw0, fixed: Fixed, data: KeyData, anneal: Anneal, coupling: Coupling, free: tuple[str, ...],
                 three_tones: bool, max_steps, pushes_sum=None):
    """LM on the rig's residual in scaled variables ``z = d ⊙ raw`` (traceable; ``jit`` it).

    ``d``: the raw numbers' column norms at the start (``column_norms``), floored at ``_SCALE_FLOOR``
    of the largest: LM's ``λ I`` damping then weighs every parameter by its influence on the field,
    so weak ones (anisotropy, bend, bulge) move as readily as position (Marquardt's scaling, fixed
    for the solve). ``max_steps`` may be traced (``StepBudget``). Returns ``(raw, optimistix solution, Σ r²)``.
    """
    pushes_sum = pushes_sum or make_pushes_sum(free)

    def fn(z, args):
        fixed, data, anneal, coupling, d = args
        return residual(z / d, fixed, data, anneal, coupling, pushes_sum, three_tones, free)

    norms = column_norms(raw0, fixed, data, anneal.mask_softness, free)
    d = jnp.maximum(norms, _SCALE_FLOOR * jnp.max(norms))
    d = jnp.where(fixed.active[None, :, None] > 0, d, 1.0)  # padding edits have norm 0: leave them unscaled
    args = (fixed, data, anneal, coupling, d)
    sol = optx.least_squares(fn, StepBudget(solver), raw0 * d, args=args, options={"budget": max_steps},
                             max_steps=MAX_STEPS, throw=False)
    r = fn(sol.value, args)  # Σ r² at the answer, for the stage's record
    return sol.value / d, sol, jnp.sum(r * r)


class Compiled(NamedTuple):
    """The jitted programs of one ``(free parameters, tone count)``: a stage's solve, and the hard model's
    field at every key's own pixels and at one key's block."""

    solve: Callable
    keys_field: Callable
    block_field: Callable


@lru_cache(maxsize=None)
def compiled(free: tuple[str, ...], three_tones: bool) -> Compiled:
    """The programs for ``free`` and the tone count, made once per process (JAX then compiles each once per
    problem shape; the persistent cache keeps that across processes)."""
    pushes_sum = make_pushes_sum(free)
    solver = lm_solver()

    @jax.jit
    def solve(raw0, fixed: Fixed, data: KeyData, anneal: Anneal, coupling: Coupling, max_steps):
        raw, sol, cost = solve_scaled(solver, raw0, fixed, data, anneal, coupling, free, three_tones, max_steps, pushes_sum)
        return raw, sol.result == optx.RESULTS.successful, sol.stats["num_steps"], cost

    # mask softness 0 in both: the hard model, which is what a painting is scored against and a DCC shows
    @jax.jit
    def keys_field(raw, fixed: Fixed, data: KeyData):
        return field_of(raw, fixed, data, pushes_sum, 0.0)

    @jax.jit
    def one_block_field(raw, fixed: Fixed, data: KeyData):
        return block_field(raw, fixed, data, pushes_sum, 0.0)

    return Compiled(solve, keys_field, one_block_field)


@dataclass(frozen=True)
class StageResult:
    """One stage's answer: the raw numbers, whether LM converged within its budget, its steps, ``Σ r²``."""

    raw: np.ndarray
    converged: bool
    steps: int
    cost: float
    seconds: float


def run_stage(
    raw: np.ndarray,
    fixed: Fixed,
    data: KeyData,
    coupling: Coupling,
    stage: Stage,
    free: tuple[str, ...],
    tau_s: float,
    tau_h: float | None,
) -> StageResult:
    """One LM solve of one stage from ``raw (K, E, P)``; returns the new raw array and solver stats."""
    three = tau_h is not None
    if not 1 <= stage.max_steps <= MAX_STEPS:
        raise ValueError(f"a stage's max_steps must be in 1..{MAX_STEPS}, not {stage.max_steps}")
    dt = jnp.result_type(float)
    anneal = Anneal(
        margin=jnp.asarray(stage.margin, dt),
        mask_softness=jnp.asarray(stage.mask_softness, dt),
        reg=jnp.asarray(stage.reg, dt),
        tau_s=jnp.asarray(tau_s, dt),
        tau_h=jnp.asarray(0.0 if tau_h is None else tau_h, dt),
        couple=jnp.asarray(stage.couple * stage.margin ** 2, dt),
    )
    solve = compiled(free, three).solve
    t0 = time.perf_counter()
    value, ok, steps, cost = solve(jnp.asarray(raw, dt), fixed, data, anneal, coupling, jnp.asarray(stage.max_steps, jnp.int32))
    value = np.asarray(value)
    secs = time.perf_counter() - t0
    if not np.all(np.isfinite(value)):
        # keep the start: a non-finite step is a solver failure, not an answer
        return StageResult(np.asarray(raw), False, int(steps), float("nan"), secs)
    return StageResult(value, bool(ok), int(steps), float(cost), secs)


def hard_field(raw: np.ndarray, fixed: Fixed, data: KeyData, free: tuple[str, ...], three: bool) -> np.ndarray:
    """The hard model's field at every key's pixels ``(K, N)`` (mask softness 0)."""
    return np.asarray(compiled(free, three).keys_field(jnp.asarray(raw, jnp.result_type(float)), fixed, data))


def block_hard_field(raw: np.ndarray, fixed: Fixed, data: KeyData, free: tuple[str, ...], three: bool) -> np.ndarray:
    """The hard model's field of one key's block at each of its row groups' pixels ``(G, N)``."""
    return np.asarray(compiled(free, three).block_field(jnp.asarray(raw, jnp.result_type(float)), fixed, data))
