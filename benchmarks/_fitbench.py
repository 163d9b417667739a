"""The worker half of ``benchmarks/fit.py``: one measurement per process.

    python benchmarks/_fitbench.py MODE --problem P.pkl --out OUT.json [options]

Modes (each runs in its own process, so ``ru_maxrss`` is that solver's peak):

- ``problem``: build the case (``model_case``), the fitter's own start
  (``RigSolver.seeds(…, max_edits)`` → edits → ``start`` → fixed, raw) and
  key ``--key``'s block of it, as ``RigSolver.solve`` hands one key to
  ``run_stage``: ``block(fixed, k)``, ``raw[k:k+1]``, the full-size level's
  pixels, all of them (no working set: ``block_data(raw, fixed, k, level)``,
  the key's own row group and those halfway to its neighbours) and
  ``coupling(raw, k)`` (one zero-weight row for a one-key case); pickle them
  (NumPy leaves) to ``P.pkl``. Everything comes from ``shadingrig.fit.internal``.
- ``fit``: ``fit_rig`` on the case, ``--runs`` times in this process
  (the persistent compile cache folder comes from ``SHADINGRIG_JAX_CACHE``).
- ``lm``: Optimistix LM through the project's ``run_stage`` (first call =
  trace + compile + run, then warm calls), then the same solve replayed with
  a ``verbose`` hook for its cost per step (not timed).
- ``jaccheck``: what ``jax.linearize`` hands Optimistix (project vs naive
  residual), its cost, and the Jacobians against a float64 one (``--ref-jac``).
- ``trf``: scipy ``least_squares(method="trf")`` with the jitted residual and
  ``jax.jit(jax.jacfwd(residual))``; ``--jac naive`` (plain pushes sum, no
  custom_jvp: JAX differentiates the whole sum) or ``--jac project``
  (through ``make_pushes_sum``'s custom_jvp).
- ``adam``: optax Adam on ``Σ r²`` of the same residual, an lr sweep, then
  the best lr with the full iteration cap.

``JAX_ENABLE_X64=1`` in a worker's environment runs it in float64.

Every solver starts at the same raw0, runs the same residual (``fit.internal.residual``:
hinge + ridge + the coupling rows; same Anneal, ``couple`` included) and
stops at ``Σ r² ≤ target`` (``--target``, from the LM run) or at its cap.
Costs are ``Σ r²`` everywhere (scipy's ``cost`` is half of it).
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import resource
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

RSS_UNIT = 1024  # ru_maxrss is in KiB on Linux


def maxrss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * RSS_UNIT / 2**20


# ------------------------------------------------------------------ compile accounting
class CompileLog:
    """Backend compile seconds and persistent-cache hits/misses seen by JAX's monitoring hooks."""

    def __init__(self) -> None:
        import jax.monitoring as mon

        self.compile_s = 0.0
        self.compiles = 0
        self.events: dict[str, int] = {}

        def dur(name: str, secs: float, **_: Any) -> None:
            if name == "/jax/core/compile/backend_compile_duration":
                self.compile_s += secs
                self.compiles += 1

        def ev(name: str, **_: Any) -> None:
            if name.startswith("/jax/compilation_cache/"):
                k = name.rsplit("/", 1)[-1]
                self.events[k] = self.events.get(k, 0) + 1

        mon.register_event_duration_secs_listener(dur)
        mon.register_event_listener(ev)

    def snapshot(self) -> dict[str, Any]:
        return {"backend_compile_s": round(self.compile_s, 3), "backend_compiles": self.compiles,
                "cache_hits": self.events.get("cache_hits", 0), "cache_misses": self.events.get("cache_misses", 0)}

    def since(self, before: dict[str, Any]) -> dict[str, Any]:
        now = self.snapshot()
        return {k: (round(now[k] - before[k], 3) if isinstance(now[k], float) else now[k] - before[k]) for k in now}


# ------------------------------------------------------------------ the problem
def stage_for(index: int, max_steps: int | None):
    """``DEFAULT_SCHEDULE[index]`` moved to the full-size level (the last one)."""
    import dataclasses

    from shadingrig.fit.internal import DEFAULT_SCHEDULE

    st = DEFAULT_SCHEDULE[index]
    return dataclasses.replace(st, level=2, max_steps=max_steps or st.max_steps)


ARRAYS = ("fixed", "data", "coupling", "raw0")
"""The pickled problem's array trees (everything else in it is plain)."""


def build_problem(seed: int, size: int, edits: int, keys: int, key: int, stage_index: int, path: str) -> dict[str, Any]:
    import jax

    from shadingrig.fit import FitSettings
    from shadingrig.fit.internal import model_case
    from shadingrig.fit.internal import RigSolver

    t0 = time.perf_counter()
    case = model_case(seed, size=size, edits=edits, keys=keys)
    t_case = time.perf_counter() - t0
    settings = FitSettings(max_edits=edits)
    t0 = time.perf_counter()
    rs = RigSolver(case.mesh, case.keys, case.toon, "Y", settings)
    fixed, raw, e = rs.start(rs.seeds(rs.no_edits(), settings.max_edits))
    t_seed = time.perf_counter() - t0
    k = key
    fixed_k, raw0, coupling = rs.block(fixed, k), np.asarray(raw[k : k + 1]), rs.coupling(raw, k)
    data = rs.block_data(raw, fixed, k, rs.n_levels - 1)  # the key's own pixels, then those halfway to each neighbour
    st = stage_for(stage_index, None)
    to_np = lambda tree: jax.tree_util.tree_map(np.asarray, tree)  # noqa: E731
    blob = {
        "case": case.name, "seed": seed, "size": size, "edits_truth": len(case.truth.edits), "seeded": e,
        "keys": rs.n_keys, "key": k, "coupling_rows": int(coupling.weight.shape[0]),
        "coupling_live": int(np.sum(np.asarray(coupling.weight) > 0)),
        "free": rs.free, "tau_s": rs.tau_s, "tau_h": rs.tau_h, "n_full": rs.n_full[k], "n_bucket": int(data.p.shape[1]),
        "groups": int(data.p.shape[0]), "groups_live": int(np.sum(np.asarray(data.weight).sum(axis=1) > 0)),
        "fixed": to_np(fixed_k), "data": to_np(data), "coupling": to_np(coupling), "raw0": raw0,
        "stage": {"index": stage_index, "margin": st.margin, "mask_softness": st.mask_softness, "reg": st.reg,
                  "couple": st.couple},
        "levels_px": [len(lv.p) for lv in rs.levels[k]],
        "working_set": bool(rs.uses_working_set(k)),
    }
    with open(path, "wb") as fh:
        pickle.dump(blob, fh)
    return {k: v for k, v in blob.items() if k not in ARRAYS} | {
        "seconds_case": round(t_case, 2), "seconds_seed": round(t_seed, 2), "raw_shape": list(np.shape(raw0))}


@dataclass
class Problem:
    fixed: Any
    data: Any
    anneal: Any
    coupling: Any
    raw0: np.ndarray
    free: tuple[str, ...]
    three: bool
    tau_s: float
    tau_h: float | None
    n_full: int
    info: dict[str, Any]

    @property
    def args(self) -> tuple:
        """What the flat residual takes after ``x``: ``(fixed, data, anneal, coupling)``."""
        return (self.fixed, self.data, self.anneal, self.coupling)


def load_problem(path: str) -> Problem:
    import jax
    import jax.numpy as jnp

    from shadingrig.fit.internal import Anneal

    with open(path, "rb") as fh:
        b = pickle.load(fh)
    dt = jnp.result_type(float)
    to_j = lambda tree: jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.int32 if a.dtype.kind in "iu" else dt), tree)  # noqa: E731
    st = b["stage"]
    # as fit.internal.run_stage builds it (the coupling is μ = couple · margin²)
    anneal = Anneal(margin=jnp.asarray(st["margin"], dt), mask_softness=jnp.asarray(st["mask_softness"], dt),
                    reg=jnp.asarray(st["reg"], dt), tau_s=jnp.asarray(b["tau_s"], dt),
                    tau_h=jnp.asarray(0.0 if b["tau_h"] is None else b["tau_h"], dt),
                    couple=jnp.asarray(st["couple"] * st["margin"] ** 2, dt))
    info = {k: v for k, v in b.items() if k not in ARRAYS}
    return Problem(to_j(b["fixed"]), to_j(b["data"]), anneal, to_j(b["coupling"]), np.asarray(b["raw0"]), tuple(b["free"]),
                   b["tau_h"] is not None, b["tau_s"], b["tau_h"], b["n_full"], info)


def naive_pushes_sum(free: tuple[str, ...]):
    """``Σ_i a_i B_i`` over one row group as a user would write it: ``vmap`` of ``edit_push``, summed; no custom_jvp.

    Same signature as ``make_pushes_sum``'s: ``(raw, params, active, anchor, scale, data, softness)``; where the
    fitter's ``KeyData`` has row groups, each edit plays ``blend_pair(own, partner, w_self)`` as it does there.
    """
    import jax
    import jax.numpy as jnp

    from shadingrig.fit.internal import blend_pair, unpack_one
    from shadingrig.render import edit_push

    def pushes_sum(raw, params, active, anchor, scale, data, softness):
        def one(raw_i, fixed_i, anchor_i, partner_i):
            e = blend_pair(unpack_one(raw_i, fixed_i, anchor_i, free, scale), partner_i, data.w_self)
            return edit_push(e, data.p, data.n, data.light, data.up, data.forward, softness)

        b = jax.vmap(one)(raw, params, anchor, data.partner)
        return jnp.sum(b * active[:, None], axis=0)

    return pushes_sum


def pushes_for(kind: str, free: tuple[str, ...]):
    from shadingrig.fit.internal import make_pushes_sum

    return make_pushes_sum(free) if kind == "project" else naive_pushes_sum(free)


def flat_residual(prob: Problem, kind: str):
    """``(x_flat, fixed, data, anneal, coupling) ↦ r``: the fitter's ``residual`` (hinge, ridge, coupling
    rows) with the chosen pushes sum."""
    from shadingrig.fit.internal import residual

    shape = prob.raw0.shape
    ps = pushes_for(kind, prob.free)
    three, free = prob.three, prob.free

    def r(x, fixed, data, anneal, coupling):
        return residual(x.reshape(shape), fixed, data, anneal, coupling, ps, three, free)

    return r


def quality(prob: Problem, raw: np.ndarray) -> dict[str, Any]:
    """Hard-model (mask softness 0) wrong pixels and shadow IoU at the key's own full-size pixels."""
    from shadingrig.fit.internal import block_hard_field
    from shadingrig.rigs import band_tones

    # the block's row groups: its own pixels first
    s = block_hard_field(np.asarray(raw).reshape(prob.raw0.shape), prob.fixed, prob.data, prob.free, prob.three)[0, : prob.n_full]
    pred = band_tones(s, prob.tau_s, prob.tau_h)
    lab = np.asarray(prob.data.label)[0, : prob.n_full]
    a, b = pred == 0, lab == 0
    union = int((a | b).sum())
    return {"wrong_px": int((pred != lab).sum()), "iou": 1.0 if union == 0 else float((a & b).sum()) / union}


def cost_of(prob: Problem, raw: np.ndarray, kind: str = "project") -> float:
    import jax
    import jax.numpy as jnp

    f = flat_residual(prob, kind)
    r = jax.jit(f)(jnp.asarray(np.ravel(raw), jnp.result_type(float)), *prob.args)
    return float(jnp.sum(r * r))


# ------------------------------------------------------------------ solvers
def run_lm(prob: Problem, a) -> dict[str, Any]:
    from shadingrig.fit.internal import run_stage

    st = stage_for(prob.info["stage"]["index"], a.max_steps)
    log = CompileLog()
    rss0 = maxrss_mib()
    before = log.snapshot()
    t0 = time.perf_counter()
    res = run_stage(prob.raw0, prob.fixed, prob.data, prob.coupling, st, prob.free, prob.tau_s, prob.tau_h)
    first = time.perf_counter() - t0
    comp = log.since(before)
    warm = []
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        res = run_stage(prob.raw0, prob.fixed, prob.data, prob.coupling, st, prob.free, prob.tau_s, prob.tau_h)
        warm.append(time.perf_counter() - t0)
    out = {"solver": "LM", "first_s": first, "warm_s": min(warm), "warm_all_s": warm, "compile_s": first - min(warm),
           "compile_log": comp, "steps": res.steps, "converged": res.converged, "cost": res.cost,
           "cost_start": cost_of(prob, prob.raw0), "raw": np.asarray(res.raw).tolist(), "max_steps": st.max_steps,
           **quality(prob, res.raw), "start_quality": quality(prob, prob.raw0)}
    out["rss_baseline_mib"] = rss0
    out["peak_rss_timed_mib"] = maxrss_mib()  # before the instrumented replay below
    out["dtype"] = str(prob.fixed.raw0.dtype)
    if a.save_jac:
        import jax
        import jax.numpy as jnp

        x0 = jnp.asarray(prob.raw0.ravel(), jnp.result_type(float))
        np.save(a.save_jac, np.asarray(jax.jit(jax.jacfwd(flat_residual(prob, "project")))(x0, *prob.args)))
    out["trajectory"] = None if a.skip_trajectory else lm_trajectory(prob, st.max_steps, a.target)
    return out


def lm_trajectory(prob: Problem, max_steps: int, target: float = 0.0) -> dict[str, Any]:
    """The same LM solve as ``fit.internal.compiled(...).solve`` (``lm_solver`` + ``solve_scaled``), replayed with a
    ``verbose`` hook that records, per step, the cost of the trial point and of the last accepted one.

    Not timed (the host callback slows it); it tells at which step LM first got within 1 % of its final cost.
    """
    import jax
    import jax.numpy as jnp

    from shadingrig.fit.internal import lm_solver, make_pushes_sum, solve_scaled

    ps = make_pushes_sum(prob.free)
    rec: list[tuple[int, float, float, float]] = []

    def host(step, trial, accepted, size):
        rec.append((int(step), 2.0 * float(trial), 2.0 * float(accepted), float(size)))

    def verbose(**kw):
        jax.debug.callback(host, kw["num_steps"][1], kw["loss_this_step"][1], kw["loss_last_accepted_step"][1],
                           kw["step_size"][1], ordered=True)

    solver = lm_solver(verbose=verbose)

    @jax.jit
    def run(raw0, fixed, data, anneal, coupling):
        raw, sol, cost = solve_scaled(solver, raw0, fixed, data, anneal, coupling, prob.free, prob.three, max_steps, ps)
        return raw, sol.stats["num_steps"], cost

    _, steps, cost = jax.block_until_ready(run(jnp.asarray(prob.raw0, jnp.result_type(float)), *prob.args))
    cost = float(cost)
    # step k evaluates (and linearises) the trial point y_k, y_0 the start; the best trial cost so far is the
    # cost of the last accepted point (the trust region only accepts decreases)
    trial = [t for _, t, _, _ in sorted(rec)]
    best = list(np.minimum.accumulate(np.asarray(trial))) if trial else []
    first_within = next((k + 1 for k, c in enumerate(best) if c <= 1.01 * cost), None)  # in evaluations
    first_target = next((k + 1 for k, c in enumerate(best) if c <= target), None) if target > 0 else None
    accepted = sum(1 for k in range(1, len(trial)) if trial[k] < best[k - 1])
    acc = [float(c) for c in best]
    return {"steps": int(steps), "cost": cost, "recorded": len(rec), "first_step_within_1pct": first_within,
            "first_eval_to_target": first_target,
            "cost_at": {k: acc[k - 1] for k in (1, 10, 25, 50, 75, 100) if k <= len(acc)}, "first_trials": trial[:4],
            "accepted_steps": accepted, "cost_by_step": [round(c, 8) for c in acc][:: max(1, len(acc) // 50)],
            "best_cost_by_evaluation": acc}


def jacobian_check(prob: Problem, repeat: int = 2, ref_jac: str | None = None) -> dict[str, Any]:
    """What Optimistix's ``jac="fwd"`` gets from ``jax.linearize``, and what one LM step's Jacobian costs.

    Optimistix's Gauss-Newton step (``optimistix/_solver/gauss_newton.py``) calls
    ``jax.linearize(fn, y)`` at every step, accepted or not, and wraps the
    linear map in a ``lineax.FunctionLinearOperator``; LM's Cholesky solve (lineax.Normal)
    materialises it (``as_matrix``: the map applied to each of the E·P basis
    vectors). That pair is timed here (jitted, warm) for the project's
    residual and for the naive one, and the size of the linear map's jaxpr
    is counted: with the custom_jvp in effect it is one contraction against
    a stored (G, E, N, P) Jacobian (G: the block's pixel row groups, 1 for one key). Also ``jax.jacfwd`` of the project residual
    (what TRF gets) and the largest difference between the two Jacobians.
    """
    import jax
    import jax.numpy as jnp
    import lineax as lx

    x0 = jnp.asarray(prob.raw0.ravel(), jnp.result_type(float))
    args = prob.args
    out: dict[str, Any] = {}
    mats: dict[str, np.ndarray] = {}

    def timed(fn, reps):
        t0 = time.perf_counter()
        res = jax.block_until_ready(fn(x0, *args))
        first = time.perf_counter() - t0
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            res = jax.block_until_ready(fn(x0, *args))
            ts.append(time.perf_counter() - t0)
        return res, first, min(ts)

    for kind in ("project", "naive"):
        f = flat_residual(prob, kind)

        @jax.jit
        def lin_matrix(x, fixed, data, anneal, coupling, f=f):
            r, lin = jax.linearize(lambda y: f(y, fixed, data, anneal, coupling), x)
            return r, lx.FunctionLinearOperator(lin, jax.eval_shape(lambda: x)).as_matrix()

        _, lin = jax.linearize(lambda y: f(y, *args), x0)
        jpr = jax.make_jaxpr(lin)(x0)
        row: dict[str, Any] = {
            "linear_map_eqns": len(jpr.jaxpr.eqns),
            # (G, E, N, P) with the custom_jvp: the stored edit-by-edit Jacobian (largest first; G = 1 for one key)
            "stored_3d_consts": [tuple(np.shape(c)) for c in sorted((c for c in jpr.consts if np.ndim(c) >= 3),
                                                                      key=np.size, reverse=True)][:4],
        }
        (_, m), row["linearize_as_matrix_first_s"], row["linearize_as_matrix_s"] = timed(lin_matrix, repeat if kind == "project" else 1)
        mats[kind] = np.asarray(m)
        if kind == "project":
            _, row["jacfwd_first_s"], row["jacfwd_s"] = timed(jax.jit(jax.jacfwd(f)), repeat)
        out[kind] = row
    jp, jn = mats["project"], mats["naive"]
    out["max_abs_diff_project_vs_naive"] = float(np.max(np.abs(jp - jn)))
    out["max_abs_jac"] = float(np.max(np.abs(jn)))
    out["rows_over_1pct_of_max"] = int(np.sum(np.max(np.abs(jp - jn), 1) > 0.01 * np.max(np.abs(jn))))
    out["rows"] = int(jn.shape[0])
    if ref_jac and os.path.exists(ref_jac):
        ref = np.load(ref_jac)
        live = np.linalg.norm(ref, axis=0) > 0
        for kind in ("project", "naive"):
            ce = np.linalg.norm(mats[kind] - ref, axis=0)[live] / np.linalg.norm(ref, axis=0)[live]
            out[kind]["vs_float64"] = {"frobenius_rel": float(np.linalg.norm(mats[kind] - ref) / np.linalg.norm(ref)),
                                       "columns": int(live.sum()), "columns_over_1pct": int(np.sum(ce > 0.01)),
                                       "column_rel_median": float(np.median(ce)), "column_rel_max": float(np.max(ce))}
    return out


def run_trf(prob: Problem, a) -> dict[str, Any]:
    import jax
    import jax.numpy as jnp
    from scipy.optimize import least_squares

    dt = jnp.result_type(float)
    f = flat_residual(prob, a.jac)
    fun_j = jax.jit(f)
    jac_j = jax.jit(jax.jacfwd(f))
    args = prob.args
    x0 = prob.raw0.ravel().astype(np.float64)
    rss0 = maxrss_mib()
    log = CompileLog()
    before = log.snapshot()
    t0 = time.perf_counter()
    jax.block_until_ready(fun_j(jnp.asarray(x0, dt), *args))
    jax.block_until_ready(jac_j(jnp.asarray(x0, dt), *args))
    first = time.perf_counter() - t0
    comp = log.since(before)
    # warm cost of one evaluation and one Jacobian (min of 3; of 1 for the slow naive Jacobian)
    tf, tj = [], []
    for _ in range(3 if a.jac == "project" else 1):
        t0 = time.perf_counter()
        jax.block_until_ready(fun_j(jnp.asarray(x0, dt), *args))
        tf.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        jax.block_until_ready(jac_j(jnp.asarray(x0, dt), *args))
        tj.append(time.perf_counter() - t0)
    counts = {"nfev": 0, "njev": 0, "fun_s": 0.0, "jac_s": 0.0}

    def counted(fn_j, n_key: str, s_key: str):
        """``fn_j`` for scipy (float64 NumPy in and out), counting its calls and seconds."""

        def f(x):
            counts[n_key] += 1
            t = time.perf_counter()
            out = np.asarray(fn_j(jnp.asarray(x, dt), *args), np.float64)
            counts[s_key] += time.perf_counter() - t
            return out

        return f

    fun, jac = counted(fun_j, "nfev", "fun_s"), counted(jac_j, "njev", "jac_s")

    trace: list[tuple[float, float]] = []
    state = {"reached": False, "timed_out": False, "best": np.inf, "best_x": x0}
    t_start = time.perf_counter()

    def callback(intermediate_result):
        c = 2.0 * float(intermediate_result.cost)
        el = time.perf_counter() - t_start
        trace.append((el, c))
        if c < state["best"]:
            state["best"], state["best_x"] = c, np.array(intermediate_result.x)
        if c <= a.target:
            state["reached"] = True
            raise StopIteration
        if el > a.time_cap:
            state["timed_out"] = True
            raise StopIteration

    x_scale = None if a.x_scale == "default" else a.x_scale
    # scipy's own ftol/xtol/gtol are off: the solve runs to the common target (or the caps), as the others do
    # (scipy wants one above machine epsilon: gtol 1e-15, never reached with float32 residuals)
    tols = dict(ftol=None, xtol=None, gtol=1e-15) if a.tol == "off" else dict(ftol=float(a.tol), xtol=float(a.tol), gtol=float(a.tol))
    res = least_squares(fun, x0, jac=jac, method="trf", callback=callback, max_nfev=a.max_nfev, x_scale=x_scale, **tols)
    secs = time.perf_counter() - t_start
    final_cost = 2.0 * float(res.cost)
    x_end = res.x if final_cost <= state["best"] else state["best_x"]
    t_reach = next((t for t, c in trace if c <= a.target), None)
    return {"solver": f"TRF ({a.jac} Jacobian)", "jac": a.jac, "x_scale": a.x_scale, "tol": a.tol, "seconds": secs, "reached": state["reached"],
            "timed_out": state["timed_out"], "seconds_to_target": t_reach, "cost": min(final_cost, state["best"]),
            "iterations": len(trace), "status": int(res.status), "message": str(res.message),
            "nfev": counts["nfev"], "njev": counts["njev"], "fun_total_s": counts["fun_s"], "jac_total_s": counts["jac_s"],
            "one_fun_s": min(tf), "one_jac_s": min(tj), "compile_s": first - min(tf) - min(tj), "compile_log": comp,
            **quality(prob, x_end), "rss_baseline_mib": rss0, "trace": trace[:: max(1, len(trace) // 40)]}


def run_adam(prob: Problem, a) -> dict[str, Any]:
    import jax
    import jax.numpy as jnp
    import optax

    dt = jnp.result_type(float)
    f = flat_residual(prob, a.grad)
    args = prob.args

    def loss(x, *args):
        r = f(x, *args)
        return jnp.sum(r * r)

    rss0 = maxrss_mib()
    log = CompileLog()
    lrs = [float(x) for x in a.lrs.split(",")]

    def make_step(lr):
        opt = optax.adam(lr)

        @jax.jit
        def step(x, s, *args):
            l, g = jax.value_and_grad(loss)(x, *args)
            u, s = opt.update(g, s, x)
            return optax.apply_updates(x, u), s, l

        return opt, step

    def solve(lr, max_iters, time_cap):
        opt, step = make_step(lr)
        x = jnp.asarray(prob.raw0.ravel(), dt)
        s = opt.init(x)
        before = log.snapshot()
        t0 = time.perf_counter()
        jax.block_until_ready(step(x, s, *args))  # compile (result discarded)
        compile_s = time.perf_counter() - t0
        comp = log.since(before)
        best, best_x, it, reached = np.inf, np.asarray(x), 0, False
        t0 = time.perf_counter()
        trace = []
        while it < max_iters:
            x_new, s, l = step(x, s, *args)
            l = float(l)  # the loss at x (before this update)
            if l < best:
                best, best_x = l, np.asarray(x)
            if not np.isfinite(l):
                break
            if it % 25 == 0:
                trace.append((time.perf_counter() - t0, l))
            if l <= a.target:
                reached = True
                break
            x = x_new
            it += 1
            if time.perf_counter() - t0 > time_cap:
                break
        secs = time.perf_counter() - t0
        return {"lr": lr, "iterations": it, "seconds": secs, "reached": reached, "cost": float(best),
                "per_iter_s": secs / max(it, 1), "compile_s": compile_s, "compile_log": comp, "best_x": best_x, "trace": trace}

    sweep = []
    for lr in lrs:
        r = solve(lr, a.sweep_iters, a.sweep_time_cap)
        sweep.append({k: v for k, v in r.items() if k not in ("best_x", "trace")})
    # best lr: reached the target fastest, else lowest cost after the sweep cap
    reached = [r for r in sweep if r["reached"]]
    best_lr = min(reached, key=lambda r: r["seconds"])["lr"] if reached else min(sweep, key=lambda r: r["cost"])["lr"]
    if reached:
        final = solve(best_lr, a.sweep_iters, a.sweep_time_cap)
    else:
        final = solve(best_lr, a.max_iters, a.time_cap)
    x_end = final.pop("best_x")
    return {"solver": f"Adam (lr {best_lr:g})", "grad": a.grad, **final, **quality(prob, x_end), "sweep": sweep,
            "rss_baseline_mib": rss0}


# ------------------------------------------------------------------ fit_rig end to end
def run_fit(a) -> dict[str, Any]:
    import dataclasses

    log = CompileLog()
    from shadingrig.fit import FitSettings, fit_rig
    from shadingrig.fit.internal import model_case, score

    t0 = time.perf_counter()
    case = model_case(a.seed, size=a.size, edits=a.edits, keys=a.keys)
    t_case = time.perf_counter() - t0
    settings = FitSettings(max_edits=a.edits)
    if a.fit_steps:  # --quick: every stage capped (a smoke run, not the fitter's schedule)
        settings = dataclasses.replace(settings, schedule=tuple(
            dataclasses.replace(st, max_steps=min(st.max_steps, a.fit_steps)) for st in settings.schedule))
    if a.reseed_rounds is not None:
        settings = dataclasses.replace(settings, reseed_rounds=a.reseed_rounds)
    runs = []
    for i in range(a.runs):
        before = log.snapshot()
        t0 = time.perf_counter()
        out = fit_rig(case.mesh, case.keys, case.toon, settings=settings)
        secs = time.perf_counter() - t0
        rec = out.records[0]  # the rig's stages (every key of a stage in one entry), the same in every record
        m = score(out.rig, case)
        runs.append({"seconds": secs, "solve_s": sum(s["seconds"] for s in rec.stages), "stages": len(rec.stages),
                     "lm_steps": rec.iterations, "edits": len(out.rig.edits), "iou": min(x["iou"] for x in m),
                     "compile_log": log.since(before), "rss_mib": maxrss_mib()})
    return {"case": case.name, "case_s": t_case, "runs": runs, "cache_dir": os.environ.get("SHADINGRIG_JAX_CACHE"),
            "max_steps": [st.max_steps for st in settings.schedule], "reseed_rounds": settings.reseed_rounds}


# ------------------------------------------------------------------ entry
def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=("problem", "fit", "lm", "jaccheck", "trf", "adam"))
    ap.add_argument("--problem", default=None)
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--edits", type=int, default=8)
    ap.add_argument("--keys", type=int, default=1, help="keys of the model case")
    ap.add_argument("--key", type=int, default=0, help="problem: the key whose block is solved")
    ap.add_argument("--stage", type=int, default=0)
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--max-steps", type=int, default=None)
    ap.add_argument("--fit-steps", type=int, default=None, help="fit: cap every stage's max_steps (smoke runs)")
    ap.add_argument("--reseed-rounds", type=int, default=None, help="fit: FitSettings.reseed_rounds (default: the fitter's)")
    ap.add_argument("--target", type=float, default=0.0)
    ap.add_argument("--jac", choices=("naive", "project"), default="naive")
    ap.add_argument("--grad", choices=("naive", "project"), default="naive")
    ap.add_argument("--max-nfev", type=int, default=400)
    ap.add_argument("--x-scale", choices=("default", "jac"), default="default")
    ap.add_argument("--save-jac", default=None, help="lm: save jacfwd of the project residual at raw0 (.npy)")
    ap.add_argument("--ref-jac", default=None, help="jaccheck: compare the Jacobians with this one (float64)")
    ap.add_argument("--skip-trajectory", action="store_true")
    ap.add_argument("--tol", default="off", help="scipy's ftol = xtol = gtol, or 'off' (None: only the target and caps stop TRF)")
    ap.add_argument("--time-cap", type=float, default=120.0)
    ap.add_argument("--lrs", default="1e-3,3e-3,1e-2,3e-2,1e-1")
    ap.add_argument("--sweep-iters", type=int, default=300)
    ap.add_argument("--sweep-time-cap", type=float, default=25.0)
    ap.add_argument("--max-iters", type=int, default=3000)
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    import jax

    t_import = time.perf_counter() - t0
    rss_import = maxrss_mib()
    if a.mode == "problem":
        out = build_problem(a.seed, a.size, a.edits, a.keys, a.key, a.stage, a.problem)
    elif a.mode == "fit":
        out = run_fit(a)
    else:
        prob = load_problem(a.problem)
        runner = {"lm": run_lm, "trf": run_trf, "adam": run_adam, "jaccheck": lambda p, a: jacobian_check(p, ref_jac=a.ref_jac)}[a.mode]
        out = runner(prob, a)
    out["x64"] = bool(jax.config.jax_enable_x64)
    out["import_s"] = t_import
    out["rss_after_import_mib"] = rss_import
    out["peak_rss_mib"] = maxrss_mib()
    out["jax"] = f"{jax.__version__} on {jax.devices()[0].platform}"
    with open(a.out, "w") as fh:
        json.dump(out, fh, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))
    return 0


if __name__ == "__main__":
    sys.exit(main())
