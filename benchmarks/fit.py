"""Fit speed on one problem, in one run: ``python benchmarks/fit.py``.

The problem: a model-made target (``model_case(seed, size=256, edits=8,
keys=1)``), the fitter's own start (``RigSolver.seeds(…, 8)`` → edits →
``start`` → raw) and one key's block of it, the problem ``RigSolver.solve``
hands ``run_stage`` for that key (``block``, ``raw[k:k+1]``, the full-size
pixels, all of them, no working set: ``block_data``; and ``coupling``: for one
key a single zero-weight coupling row), all from ``shadingrig.fit.internal``.
Prints

(a) one key end to end: ``fit_rig`` on the case (G-buffers, seeding, the five
    stages of ``DEFAULT_SCHEDULE``, reseeding), cold and warm (second run in
    the same process), then a fresh process on the same persistent compile
    cache folder (a new, empty ``SHADINGRIG_JAX_CACHE``): is compile repeated?
(b) solvers on one fixed stage at full size (``DEFAULT_SCHEDULE[--stage]``'s
    margin, mask softness and ridge at the full-size level; default 3, the
    first full-size stage the fitter runs), all from
    the same raw0 on the same residual (``fit.internal.residual``: hinge,
    ridge and the coupling rows, zero-weight for one key):
    Optimistix LM through ``run_stage``; scipy ``least_squares(method="trf")``
    with the jitted residual and ``jax.jit(jax.jacfwd(residual))`` of the
    whole residual written plainly (``Σ vmap(edit_push)``, no custom_jvp: as
    a user would write it), and the same with the project's Jacobian
    (``jacfwd`` through ``make_pushes_sum``'s custom_jvp); optax Adam on
    ``Σ r²`` (a short lr sweep, then the best lr). LM runs first; its final
    ``Σ r²`` c* is the target: every other solver stops at ``≤ 1.01 c*`` or at
    its cap (then its time is a lower bound). Times are warm (after compile);
    compile times apart. Hard-model wrong pixels and shadow IoU at the end.
    Also LM in float64, whose Jacobian at raw0 is (c)'s reference.
(c) what Optimistix's ``jax.linearize`` gets from the custom_jvp (the linear
    map's size), what one LM step's Jacobian costs, project vs naive, and how
    far the jitted float32 Jacobians are from the float64 one.

Every measurement runs in its own process (peak memory = that process's
``ru_maxrss``; "base" is its ``ru_maxrss`` just before the solve, after the
problem is loaded). Other jobs may share the machine: compare the ratios
within one run, not absolute times across runs; the load average is printed.
``--blas-threads 1`` (default) sets ``OPENBLAS_NUM_THREADS`` in every worker:
LM's linear solves (lineax → LAPACK) and TRF's SVD run there, and an oversubscribed
OpenBLAS thread pool made one 12k×80 QR 15× slower here, and LM's stage 8×
slower at a load average of 4; ``--blas-diagnostic`` times LM once more with the
inherited setting. About 9 minutes on 2 shared cores.

``--quick``: a smoke run of every part (64², 3 edits, 10 LM steps, every
``fit_rig`` stage capped at 5 steps and one reseed round, short TRF and Adam
caps, two Adam learning rates); the numbers say that it runs, not how fast the
fitter is. Most of its few minutes are XLA compiles.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
WORKER = HERE / "_fitbench.py"
REUSE = False


def worker(mode: str, out_dir: Path, *args: str, env: dict[str, str] | None = None, tag: str | None = None) -> dict:
    """Run ``_fitbench.py MODE`` in a fresh process; return its JSON (with the process's wall time)."""
    tag = tag or mode
    out = out_dir / f"{tag}.json"
    log = out_dir / f"{tag}.log"
    if REUSE and out.exists():
        return json.loads(out.read_text())
    t0 = time.perf_counter()
    with open(log, "w") as fh:
        rc = subprocess.call([sys.executable, str(WORKER), mode, "--out", str(out), *args], stdout=fh, stderr=subprocess.STDOUT,
                             env=env or os.environ.copy())
    wall = time.perf_counter() - t0
    if rc != 0 or not out.exists():
        tail = log.read_text()[-3000:]
        raise RuntimeError(f"worker {tag} failed (rc {rc}):\n{tail}")
    d = json.loads(out.read_text())
    d["process_wall_s"] = wall
    return d


def fmt_s(x: float | None) -> str:
    if x is None:
        return "—"
    return f"{x:8.2f}" if x < 1000 else f"{x:8.0f}"


def ratio(t: float | None, t_lm: float, reached: bool) -> str:
    if t is None:
        return "—"
    r = t / t_lm
    txt = f"{r:.2f}" if r < 1 else f"{r:.1f}"
    return f"{txt:>6s}×" if reached else f">{txt:>5s}×"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--edits", type=int, default=8)
    ap.add_argument("--keys", type=int, default=1, help="keys of the model case (> 1: (b) and (c) solve one key's block "
                    "with live coupling rows towards its neighbours' seeds)")
    ap.add_argument("--key", type=int, default=0, help="the key whose block (b) and (c) solve")
    ap.add_argument("--stage", type=int, default=3, help="DEFAULT_SCHEDULE index whose margin/softness/ridge (b) uses, at full size")
    ap.add_argument("--max-steps", type=int, default=None, help="LM's max_steps in (b) (default: the stage's)")
    ap.add_argument("--fit-steps", type=int, default=None, help="(a): cap every stage's max_steps (default: the schedule's)")
    ap.add_argument("--reseed-rounds", type=int, default=None, help="(a): FitSettings.reseed_rounds (default: the fitter's)")
    ap.add_argument("--lm-repeat", type=int, default=2, help="warm LM runs in (b) (the minimum is shown)")
    ap.add_argument("--blas-threads", default="1", help="OPENBLAS_NUM_THREADS for every worker; 'inherit' leaves it as it is")
    ap.add_argument("--blas-diagnostic", action=argparse.BooleanOptionalAction, default=False,
                    help="also time LM with the inherited OpenBLAS setting (one more LM process, slow where it matters)")
    ap.add_argument("--trf-cap", type=float, default=60.0, help="seconds before TRF is stopped (reported as not reached)")
    ap.add_argument("--adam-sweep", default="1e-3,3e-3,1e-2,3e-2,1e-1")
    ap.add_argument("--adam-sweep-iters", type=int, default=300)
    ap.add_argument("--adam-sweep-cap", type=float, default=10.0)
    ap.add_argument("--adam-iters", type=int, default=8000)
    ap.add_argument("--adam-cap", type=float, default=150.0)
    ap.add_argument("--skip-fit", action="store_true", help="leave out (a)")
    ap.add_argument("--keep", default=None, help="folder for the workers' JSON and logs (default: a temporary one)")
    ap.add_argument("--reuse", action="store_true", help="with --keep: print from the JSON already there, rerun only what is missing")
    ap.add_argument("--quick", action="store_true", help="smoke run: small problem, few steps, short caps (overrides those options)")
    a = ap.parse_args(argv)
    if a.quick:
        a.size, a.edits, a.max_steps, a.fit_steps, a.reseed_rounds, a.lm_repeat = 64, 3, 10, 5, 1, 1
        a.trf_cap, a.adam_sweep, a.adam_sweep_iters, a.adam_sweep_cap, a.adam_iters, a.adam_cap = 10.0, "1e-2,1e-1", 100, 3.0, 300, 5.0
    global REUSE
    REUSE = a.reuse and a.keep is not None

    t_all = time.perf_counter()
    tmp = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="shadingrig-fitbench-"))
    tmp.mkdir(parents=True, exist_ok=True)
    env = os.environ.copy()
    env.pop("SHADINGRIG_JAX_CACHE", None)
    if a.blas_threads != "inherit":
        env["OPENBLAS_NUM_THREADS"] = str(a.blas_threads)
    env_solver = dict(env, SHADINGRIG_JAX_CACHE="off")  # (b), (c): no persistent cache, compile is compile
    load0 = os.getloadavg()

    prob_path = tmp / "problem.pkl"
    common = ["--seed", str(a.seed), "--size", str(a.size), "--edits", str(a.edits), "--keys", str(a.keys), "--stage", str(a.stage)]
    p = worker("problem", tmp, "--problem", str(prob_path), *common, "--key", str(a.key), env=env_solver)
    st = p["stage"]
    blas = env.get("OPENBLAS_NUM_THREADS", "unset")
    n_k, n_e, n_p = p["raw_shape"]
    n_x = n_k * n_e * n_p
    keys_txt = "one key" if p["keys"] == 1 else f"{p['keys']} keys, key {p['key']}'s block"
    print(f"fit benchmark: {p['case']} at {a.size}², {p['edits_truth']} edits in the target, {p['seeded']} seeded "
          f"(raw {n_k}×{n_e}×{n_p}: key × edit bucket × raw numbers), {keys_txt}; {p['n_full']} px at full size "
          f"(bucket {p['n_bucket']}), levels {p['levels_px']} px; {p['coupling_rows']} coupling row(s) "
          f"({p['coupling_live']} with weight > 0)"
          + (f"; {p['groups']} pixel row groups ({p['groups_live']} live: own + in-between)" if p.get("groups", 1) > 1 else ""))
    print(f"JAX {p['jax']}, {os.cpu_count()} CPUs, OPENBLAS_NUM_THREADS={blas}; load average at start "
          f"{load0[0]:.1f} / {load0[1]:.1f} / {load0[2]:.1f} (1/5/15 min)")
    print("Other jobs share this machine: absolute times vary with them; compare the ratios within this run.")
    print()

    # ------------------------------------------------------------- (a) fit_rig end to end
    if not a.skip_fit:
        cache = Path(tempfile.mkdtemp(prefix="jaxcache-", dir=tmp))
        env_fit = dict(env, SHADINGRIG_JAX_CACHE=str(cache))
        fit_opts = (["--fit-steps", str(a.fit_steps)] if a.fit_steps else []) + (
            ["--reseed-rounds", str(a.reseed_rounds)] if a.reseed_rounds is not None else [])
        f1 = worker("fit", tmp, *common, *fit_opts, "--runs", "2", env=env_fit, tag="fit_process1")
        f2 = worker("fit", tmp, *common, *fit_opts, "--runs", "1", env=env_fit, tag="fit_process2")
        rows = [("process 1, run 1 (cold: compile)", f1["runs"][0]), ("process 1, run 2 (warm)", f1["runs"][1]),
                ("process 2, run 1 (cache hit)", f2["runs"][0])]
        capped = f" (smoke run: stages capped at {f1['max_steps']} steps, {f1['reseed_rounds']} reseed round(s))" if fit_opts else ""
        print(f"(a) {'one key' if p['keys'] == 1 else str(p['keys']) + ' keys'} end to end: fit_rig, "
              f"FitSettings(max_edits={a.edits}){capped}, fresh compile cache folder; "
              f"case built outside the timing ({f1['case_s']:.1f} s); IoU: the worst key's")
        print(f"  {'':34s} {'time s':>8s} {'solve s':>8s} {'stages':>6s} {'LM steps':>8s} {'edits':>5s} {'IoU':>6s} "
              f"{'XLA compile s':>13s} {'compiles':>8s} {'cache hit/miss':>14s} {'peak MiB':>8s}")
        for label, r in rows:
            c = r["compile_log"]
            print(f"  {label:34s} {fmt_s(r['seconds'])} {fmt_s(r['solve_s'])} {r['stages']:6d} {r['lm_steps']:8d} {r['edits']:5d} "
                  f"{r['iou']:6.3f} {c['backend_compile_s']:13.1f} {c['backend_compiles']:8d} "
                  f"{c['cache_hits']:>6d}/{c['cache_misses']:<7d} {r['rss_mib']:8.0f}")
        cold, warm, hit = f1["runs"][0]["seconds"], f1["runs"][1]["seconds"], f2["runs"][0]["seconds"]
        goal = ("met" if cold - warm <= 20 else "NOT met") if not fit_opts else "not judged on a smoke run"
        print(f"  compile ≈ cold − warm = {cold - warm:.1f} s (goal ≤ 20 s: {goal}); "
              f"fresh process on the cache: {hit:.1f} s, {hit - warm:+.1f} s over warm "
              f"(XLA compile {f2['runs'][0]['compile_log']['backend_compile_s']:.1f} s vs "
              f"{f1['runs'][0]['compile_log']['backend_compile_s']:.1f} s cold)")
        if p["keys"] == 1 and not fit_opts:
            print(f"  one key warm: {warm:.1f} s (goal ≤ 5 s on 2 cores: {'met' if warm <= 5 else 'NOT met'})")
        else:
            print(f"  warm: {warm:.1f} s (the ≤ 5 s goal is for one key with the fitter's schedule: not judged here)")
        print()

    # ------------------------------------------------------------- (b) solvers on one stage
    steps_opt = ["--max-steps", str(a.max_steps)] if a.max_steps else []
    lm = worker("lm", tmp, "--problem", str(prob_path), "--repeat", str(a.lm_repeat), *steps_opt, env=env_solver)
    target = 1.01 * lm["cost"]
    tgt = ["--target", repr(target)]
    trf_n = worker("trf", tmp, "--problem", str(prob_path), "--jac", "naive", "--time-cap", str(a.trf_cap), *tgt,
                   env=env_solver, tag="trf_naive")
    trf_p = worker("trf", tmp, "--problem", str(prob_path), "--jac", "project", "--time-cap", str(a.trf_cap), *tgt,
                   env=env_solver, tag="trf_project")
    trf_s = worker("trf", tmp, "--problem", str(prob_path), "--jac", "project", "--x-scale", "jac", "--time-cap", str(a.trf_cap),
                   *tgt, env=env_solver, tag="trf_project_xscale")
    adam = worker("adam", tmp, "--problem", str(prob_path), "--lrs", a.adam_sweep, "--sweep-iters", str(a.adam_sweep_iters),
                  "--sweep-time-cap", str(a.adam_sweep_cap), "--max-iters", str(a.adam_iters), "--time-cap", str(a.adam_cap),
                  *tgt, env=env_solver)
    # the float64 Jacobian at raw0, the reference for (c)
    env64 = dict(env_solver, JAX_ENABLE_X64="1")
    j64 = tmp / "jacobian_float64.npy"
    lm64 = worker("lm", tmp, "--problem", str(prob_path), "--repeat", "1", "--save-jac", str(j64), *steps_opt, *tgt, env=env64,
                  tag="lm_float64")
    jc = worker("jaccheck", tmp, "--problem", str(prob_path), "--ref-jac", str(j64), env=env_solver)
    lm_blas = None
    if a.blas_diagnostic and a.blas_threads != "inherit":
        env_inh = dict(env_solver)
        if "OPENBLAS_NUM_THREADS" in os.environ:
            env_inh["OPENBLAS_NUM_THREADS"] = os.environ["OPENBLAS_NUM_THREADS"]
        else:
            env_inh.pop("OPENBLAS_NUM_THREADS", None)
        lm_blas = worker("lm", tmp, "--problem", str(prob_path), "--repeat", "1", *steps_opt, env=env_inh, tag="lm_blas_inherited")

    sq = lm["start_quality"]
    print(f"(b) one stage at full size: margin {st['margin']}, mask softness {st['mask_softness']}, ridge {st['reg']:g}, "
          f"coupling μ = {st['couple']:g}·margin² "
          f"(DEFAULT_SCHEDULE[{st['index']}] moved to level 2), max {lm['max_steps']} LM steps, {lm.get('dtype', 'float32')} "
          f"as the fitter runs; same raw0 for all "
          f"(Σr² {lm['cost_start']:.4g}, {sq['wrong_px']} wrong px, IoU {sq['iou']:.3f})")
    print(f"  LM's final Σr² c* = {lm['cost']:.4g} ({lm['steps']} steps, {'converged' if lm['converged'] else 'stopped at max_steps, not converged by its rtol/atol'}); "
          f"every other solver runs to Σr² ≤ 1.01 c* = {target:.4g} or its cap")
    t_lm = lm["warm_s"]
    hdr = (f"  {'solver':38s} {'reached':>7s} {'warm s':>8s} {'vs LM':>7s} {'iters':>6s} {'Jacs':>5s} {'s/Jac':>7s} "
           f"{'Σr²':>10s} {'wrong px':>8s} {'IoU':>6s} {'compile s':>9s} {'base/peak MiB':>14s}")
    print(hdr)

    def line(name, reached, secs, iters, jacs, s_jac, cost, q, comp, d):
        print(f"  {name:38s} {('yes' if reached else 'NO'):>7s} {fmt_s(secs)} {ratio(secs, t_lm, reached) if name != 'LM' else '   1.0×':>7s} "
              f"{iters:6d} {jacs if isinstance(jacs, str) else f'{jacs:d}':>5s} {s_jac:>7s} {cost:10.4g} {q['wrong_px']:8d} {q['iou']:6.3f} "
              f"{comp:9.1f} {d['rss_baseline_mib']:6.0f}/{d['peak_rss_mib']:<7.0f}")

    jp = jc["project"]
    lm_row = dict(lm, peak_rss_mib=lm["peak_rss_timed_mib"])
    line("Optimistix LM (run_stage)", True, t_lm, lm["steps"], lm["steps"], f"{jp['linearize_as_matrix_s']:.3f}", lm["cost"], lm,
         lm["compile_s"], lm_row)
    for name, d in (("scipy TRF, jacfwd of whole residual", trf_n), ("scipy TRF, project Jacobian", trf_p),
                    ("  the same, x_scale='jac'", trf_s)):
        secs = d["seconds_to_target"] if d["reached"] else d["seconds"]
        line(name, d["reached"], secs, d["iterations"], d["njev"], f"{d['one_jac_s']:.3f}", d["cost"], d, d["compile_s"], d)
    line(f"optax Adam, lr {adam['lr']:g} (grad: reverse mode)", adam["reached"], adam["seconds"], adam["iterations"], "—",
         f"{adam['per_iter_s']:.3f}", adam["cost"], adam, adam["compile_s"], adam)
    if lm_blas is not None:
        print(f"  {'  LM again, OpenBLAS threads inherited':38s} {'':7s} {fmt_s(lm_blas['warm_s'])} "
              f"{lm_blas['warm_s'] / t_lm:6.1f}× (OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}; "
              f"same steps {lm_blas['steps']}, Σr² {lm_blas['cost']:.4g})")
    print("  s/Jac: one warm Jacobian (LM: jax.linearize + as_matrix, what each LM step does; Adam: one value_and_grad step).")
    tr = lm["trajectory"]
    k = tr["first_step_within_1pct"]
    ca = tr["cost_at"]
    print(f"  LM's path (replayed with a verbose hook, same solve): Σr² {', '.join(f'{c:.4g} after {n}' for n, c in ca.items())} "
          f"evaluations; {tr['accepted_steps']} of {tr['steps']} steps accepted; within 1 % of c* first at evaluation {k}")
    if k:
        t_k = t_lm * k / max(lm["steps"], 1)
        print(f"    → LM's own time to ≤ 1.01 c* ≈ {t_k:.2f} s ({k}/{lm['steps']} of its run): against that, TRF naive "
              f"{ratio(trf_n['seconds_to_target'] if trf_n['reached'] else trf_n['seconds'], t_k, trf_n['reached'])}, "
              f"Adam {ratio(adam['seconds'], t_k, adam['reached'])}")
    best = tr.get("best_cost_by_evaluation") or []

    def lm_time_to(cost: float) -> float | None:
        """LM's own time to first reach ``cost`` (its replayed path, scaled by its timed run)."""
        k = next((i + 1 for i, c in enumerate(best) if c <= cost), None)
        return None if k is None else t_lm * k / max(lm["steps"], 1)

    others = [("TRF naive", trf_n), ("TRF project", trf_p), ("TRF project, x_scale='jac'", trf_s), ("Adam", adam)]
    stopped = [(n, d) for n, d in others if not d["reached"]]
    if stopped:
        print("  the other way round, for solvers stopped before c*: LM's time to the cost where each stopped")
        for n, d in stopped:
            secs = d.get("seconds_to_target") if d["reached"] else d["seconds"]
            t = lm_time_to(d["cost"])
            print(f"    {n:28s} stopped at Σr² {d['cost']:.4g} after {secs:.1f} s; LM there after "
                  + (f"{t:.2f} s: {secs / t:.1f}× faster" if t else "— (never)"))
    print(f"  LM warm runs {', '.join(f'{x:.2f}' for x in lm['warm_all_s'])} s (min shown); first call {lm['first_s']:.1f} s "
          f"(XLA compile {lm['compile_log']['backend_compile_s']:.1f} s in {lm['compile_log']['backend_compiles']} executables)")
    for d, name in ((trf_n, "TRF naive"), (trf_p, "TRF project"), (trf_s, "TRF project, x_scale='jac'")):
        why = "reached" if d["reached"] else ("time cap" if d["timed_out"] else d["message"])
        print(f"  {name}: {d['nfev']} residuals ({d['fun_total_s']:.1f} s), {d['njev']} Jacobians ({d['jac_total_s']:.1f} s), "
              f"rest (SVD, trust region) {d['seconds'] - d['fun_total_s'] - d['jac_total_s']:.1f} s; stop: {why}")
    if not trf_n["reached"] and not trf_p["reached"]:
        n = trf_p["njev"]
        print(f"  TRF project stopped at Σr² {trf_p['cost']:.4g} after {n} Jacobians ({trf_p['message']}); "
              f"TRF naive on the same path: {n} × {trf_n['one_jac_s']:.2f} s ≈ {n * trf_n['one_jac_s']:.0f} s of Jacobians (estimate)")
    if not trf_n["reached"] and trf_p["reached"]:
        est = trf_p["njev"] * trf_n["one_jac_s"] + (trf_p["seconds_to_target"] - trf_p["jac_total_s"])
        print(f"  TRF naive, estimated to target: {trf_p['njev']} Jacobians (as TRF project needed) × {trf_n['one_jac_s']:.2f} s "
              f"+ the rest ≈ {est:.0f} s ≈ {est / t_lm:.0f}× LM (an estimate, not a measurement)")
    tr64 = lm64["trajectory"] or {}
    print(f"  the same LM in float64 (JAX_ENABLE_X64=1): {lm64['steps']} steps, {lm64['warm_s']:.2f} s "
          f"({lm64['warm_s'] / t_lm:.2f}× LM), Σr² {lm64['cost']:.4g}, {lm64['wrong_px']} wrong px, IoU {lm64['iou']:.3f}")
    print(f"  Adam lr sweep (≤ {a.adam_sweep_iters} iterations or {a.adam_sweep_cap:g} s each), then lr {adam['lr']:g} "
          f"with ≤ {a.adam_iters} iterations or {a.adam_cap:g} s:")
    for r in adam["sweep"]:
        print(f"    lr {r['lr']:<6g} Σr² {r['cost']:.4g} after {r['iterations']} iterations, {r['seconds']:.1f} s"
              f"{'  (reached)' if r['reached'] else ''}")
    trf_t = trf_n["seconds_to_target"] if trf_n["reached"] else trf_n["seconds"]
    r_trf, r_adam = trf_t / t_lm, adam["seconds"] / t_lm
    print(f"  goals: LM ≥ 5× faster than TRF (as a user writes it): {'' if trf_n['reached'] else '≥ '}{r_trf:.1f}× "
          f"({'met' if r_trf >= 5 else 'not shown' if not trf_n['reached'] else 'NOT met'}"
          f"{'' if trf_n['reached'] else '; TRF stopped at its cap, far from c*: a lower bound'}); "
          f"LM ≥ 10× faster than Adam: {'' if adam['reached'] else '≥ '}{r_adam:.2f}× "
          f"({'met' if r_adam >= 10 else 'not shown' if not adam['reached'] else 'NOT met'}"
          f"{'; Adam is ' + format(1 / r_adam, '.1f') + '× faster' if adam['reached'] and r_adam < 1 else ''})")
    if a.quick:
        print("    (--quick: a smoke problem and capped solvers; the goals are about the default problem, not judged here)")
    t_adam_cost = None if adam["reached"] else lm_time_to(adam["cost"])
    if t_adam_cost:
        print(f"    Adam stopped at its cap above c*; to Adam's own final Σr² {adam['cost']:.4g} LM took {t_adam_cost:.2f} s: "
              f"{adam['seconds'] / t_adam_cost:.1f}× faster ({'met' if adam['seconds'] / t_adam_cost >= 10 else 'NOT met'} at that cost)")
    print()

    # ------------------------------------------------------------- (c) the Jacobian inside LM
    jn = jc["naive"]
    print("(c) the custom_jvp inside Optimistix (jac=\"fwd\" → jax.linearize at every LM step, accepted or not):")
    print(f"  linear map handed to LM: project {jp['linear_map_eqns']} jaxpr equations, stored arrays of ≥ 3 axes "
          f"(largest first) {jp['stored_3d_consts']}; "
          f"naive {jn['linear_map_eqns']} equations, {jn['stored_3d_consts']}")
    print(f"  linearize + as_matrix (one LM step's Jacobian), warm: project {jp['linearize_as_matrix_s']:.3f} s, "
          f"naive {jn['linearize_as_matrix_s']:.3f} s ({jn['linearize_as_matrix_s'] / jp['linearize_as_matrix_s']:.0f}×); "
          f"jax.jacfwd of the project residual {jp['jacfwd_s']:.3f} s")
    m_rows = p.get("groups", 1) * p["n_bucket"] * (1 if p["tau_h"] is None else 2)
    print(f"  LM per step, warm, whole step (Jacobian, Cholesky of Jᵀ J + λ I, J the ({m_rows} hinge + {n_x} ridge + "
          f"{p['coupling_rows'] * n_x} coupling)×{n_x} matrix, residual, loop): {t_lm / max(lm['steps'], 1):.3f} s; the lone "
          "Jacobian timings above come from separate calls, at another moment of the machine's load")
    print(f"  project vs naive Jacobian (float32): max |Δ| {jc['max_abs_diff_project_vs_naive']:.3g} (max |J| {jc['max_abs_jac']:.3g}), "
          f"{jc['rows_over_1pct_of_max']} of {jc['rows']} rows differ by > 1 % of max |J|")
    for kind in ("project", "naive"):
        v = jc[kind].get("vs_float64")
        if v:
            print(f"  float32 {kind} Jacobian (jitted) vs float64 (project = naive there to 1e-16): ‖ΔJ‖/‖J‖ {v['frobenius_rel']:.3g}; "
                  f"{v['columns_over_1pct']} of {v['columns']} live columns off by > 1 % (median {v['column_rel_median']:.3g}, "
                  f"max {v['column_rel_max']:.3g})")
    print("  (edit_push's normal weight is written with jax.nn.relu: on jaxlib 0.10.2, XLA:CPU, float32, vmap(jvp) of "
          "jnp.maximum(·, 0) gave wrong tangents from ~4096 points up; tests/test_residual.py guards it)")
    print()
    load1 = os.getloadavg()
    print(f"total {time.perf_counter() - t_all:.0f} s; load average at end {load1[0]:.1f} / {load1[1]:.1f} / {load1[2]:.1f}; "
          f"worker JSON and logs in {tmp}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
