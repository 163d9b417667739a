"""Throughput of ``shadingrig batch``: 1 vs 2 local workers on one manifest, and the Dask path's per-job overhead.

    python benchmarks/batch.py [--jobs 16] [--size 64] [--workers 1,2] [--no-dask] [--json FILE]

Makes ``--jobs`` alike small fit jobs (Suzanne at 64², one keyframe lit from the front, a painted shadow
ellipse, jittered, per job; at most 2 edits), warms one JAX compilation cache with a first pass, then
times ``run_batch(..., force=True)`` on the local pool with each worker count, on the first half of the
manifest and on all of it, and on a Dask ``LocalCluster`` with the largest count. Every timed pass fits
the same jobs from the same warm cache; a local pass includes starting its worker processes (about 3 s of
imports, and the first job of each process traces the solve anew), a Dask pass runs on a cluster started
beforehand (its start is reported apart), twice: with fresh workers, then with warm ones.

Reported per pass: wall seconds, jobs per minute, the sum of the jobs' own seconds (grows when workers
slow each other down), and the dispatch overhead per job, ``(wall × workers − Σ job seconds) / jobs``.
"Once running" is the throughput of the second half alone: its jobs over the extra seconds of the long
pass. The Dask overhead per job against the local pool is ``(wall_dask − wall_local) / jobs`` at the same
worker count. For local passes the workers' CPU seconds per job and the cores they kept busy are printed
too (from the reaped children's rusage): with one thread per worker the CPU per job stays the same for 1
and 2 workers, and on idle cores the busy cores are about the worker count. First of all, the throughput of 2 vs 1 pure-Python CPU-bound processes is measured: on a
shared machine other processes take cores too, and that ratio is the ceiling of any 2-worker speed-up.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

MESH = Path(__file__).resolve().parent.parent / "examples" / "meshes" / "suzanne.obj"


def make_jobs(root: Path, n: int, size: int) -> Path:
    """``n`` small jobs under ``root`` and ``root/manifest.jsonl`` listing them."""
    from PIL import Image, ImageDraw

    from shadingrig.fit.internal import job_from_dict
    from shadingrig.fit import write_paintover

    rng = np.random.default_rng(0)
    camera = {"position": [-2.494, 1.252, 11.76], "target": [-2.494, 1.252, 4.104], "up": [0, 1, 0], "fov": 30,
              "width": size, "height": size}
    lines = []
    for i in range(n):
        light = [0.5 + float(rng.uniform(-0.05, 0.05)), 0.5, 0.7]  # alike jobs: every one has the same work to do
        name = f"job{i:02d}"
        data = {"mesh": str(MESH), "name": name, "camera": camera, "keyframes": [{"name": "k", "light": light}],
                "fit": {"max_edits": 2, "min_iou": 0.5, "reseed_rounds": 0}}
        png = write_paintover(job_from_dict(data, root / name, name=name, require_targets=False), root / name)[0]
        im = Image.open(png).convert("RGBA")
        alpha = np.asarray(im)[..., 3].copy()
        s = size / 64
        cx, cy = 28 + rng.uniform(-4, 4), 28 + rng.uniform(-3, 3)
        ImageDraw.Draw(im).ellipse([(cx - 8) * s, (cy - 6) * s, (cx + 8) * s, (cy + 6) * s], fill=(77, 77, 77, 255))
        out = np.asarray(im).copy()
        out[..., 3] = alpha
        Image.fromarray(out).save(png)
        lines.append(json.dumps(f"{name}/job.json"))
    manifest = root / "manifest.jsonl"
    manifest.write_text("\n".join(lines) + "\n")
    return manifest


def calibrate(seconds: float = 1.5) -> float:
    """Throughput of 2 vs 1 pure-Python CPU-bound processes on this machine now: the ceiling for any 2-worker run."""
    import subprocess

    loop = "import time\nt=time.perf_counter()\nwhile time.perf_counter()-t<0.05: pass\nn=0\nfor i in range(%d): n+=i"
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "n=0\nfor i in range(4000000): n+=i"], check=True)
    probe = time.perf_counter() - t0
    iters = max(1, int(4_000_000 * seconds / max(probe, 1e-3)))
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", loop % iters], check=True)
    one = time.perf_counter() - t0
    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, "-c", loop % iters]) for _ in range(2)]
    for p in procs:
        p.wait()
    two = time.perf_counter() - t0
    return 2 * one / two


def _children_cpu() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed(label: str, fn, n_jobs: int, workers: int) -> dict:
    cpu0 = _children_cpu()
    t0 = time.perf_counter()
    summary = fn()
    wall = time.perf_counter() - t0
    cpu = _children_cpu() - cpu0  # the local pool's workers, reaped at the end of the pass (0 on Dask)
    bad = [r["name"] for r in summary["jobs"] if r["status"] not in ("ok", "low_iou")]
    if bad:
        raise SystemExit(f"{label}: jobs failed: {bad}: {[r['error'] for r in summary['jobs'] if r['name'] in bad]}")
    job_s = sum(float(r["seconds"]) for r in summary["jobs"])
    row = {"pass": label, "workers": workers, "jobs": n_jobs, "wall_s": round(wall, 2),
           "jobs_per_min": round(60 * n_jobs / wall, 2), "sum_job_s": round(job_s, 2),
           "overhead_per_job_s": round((wall * workers - job_s) / n_jobs, 3), "load": round(os.getloadavg()[0], 2),
           "worker_cpu_s_per_job": round(cpu / n_jobs, 3) if cpu > 0 else None,
           "cores_busy": round(cpu / wall, 2) if cpu > 0 else None}
    cpu_text = f"  CPU {cpu / n_jobs:5.2f} s/job, {cpu / wall:4.2f} cores busy" if cpu > 0 else ""
    print(f"  {label:<24} {workers} worker(s) {n_jobs:3d} jobs: {wall:7.2f} s wall  {row['jobs_per_min']:6.2f} jobs/min  "
          f"Σ job {job_s:7.2f} s  overhead/job {row['overhead_per_job_s']:6.3f} s{cpu_text}  (load {row['load']})", flush=True)
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=16, help="jobs of the manifest (its first half is timed too)")
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--workers", default="1,2", help="worker counts of the local pool, comma-separated")
    ap.add_argument("--no-dask", action="store_true", help="leave out the Dask LocalCluster passes")
    ap.add_argument("--json", type=Path, help="also write the results as JSON")
    args = ap.parse_args()
    counts = [int(x) for x in args.workers.split(",")]
    n, half = args.jobs, args.jobs // 2

    tmp = Path(tempfile.mkdtemp(prefix="shadingrig-bench-batch-"))
    os.environ.setdefault("SHADINGRIG_JAX_CACHE", str(tmp / "jax-cache"))
    from shadingrig.batch import dask_client, run_batch

    manifest = make_jobs(tmp / "jobs", n, args.size)
    first = tmp / "jobs" / "first-half.jsonl"
    first.write_text("".join(manifest.read_text().splitlines(keepends=True)[:half]))
    out = tmp / "out"
    print(f"batch benchmark: {n} jobs at {args.size}², {os.cpu_count()} cores, cache {os.environ['SHADINGRIG_JAX_CACHE']}",
          flush=True)
    ceiling = calibrate()
    print(f"  this machine now runs 2 CPU-bound processes at {ceiling:.2f}× the throughput of 1 (the ceiling below)",
          flush=True)
    rows = [timed("warm-up (not counted)", lambda: run_batch(manifest, out, workers=max(counts), force=True), n, max(counts))]
    local: dict[int, dict] = {}
    marginal: dict[int, float] = {}
    for w in counts:
        h = timed("local pool", lambda w=w: run_batch(first, out, workers=w, force=True), half, w)
        local[w] = timed("local pool", lambda w=w: run_batch(manifest, out, workers=w, force=True), n, w)
        marginal[w] = 60 * (n - half) / max(1e-9, local[w]["wall_s"] - h["wall_s"])
        print(f"  {'':<24} {w} worker(s): {marginal[w]:.2f} jobs/min once the workers run "
              f"(the {n - half} jobs more of the long pass over its extra seconds)", flush=True)
        rows += [h, local[w]]
    result: dict = {"rows": rows, "ceiling_2_vs_1": round(ceiling, 3), "marginal_jobs_per_min": marginal}
    if len(counts) > 1:
        lo, hi = min(counts), max(counts)
        result["speedup"] = round(local[lo]["wall_s"] / local[hi]["wall_s"], 3)
        result["speedup_marginal"] = round(marginal[hi] / marginal[lo], 3)
        print(f"throughput {hi} vs {lo} workers: {result['speedup']:.2f}× end to end ({n} jobs), "
              f"{result['speedup_marginal']:.2f}× once running; machine ceiling now {ceiling:.2f}× (goal ≥ 1.8× for 2 vs 1)",
              flush=True)
    if not args.no_dask:
        w = max(counts)
        t0 = time.perf_counter()
        with dask_client(None, "local", w, 1) as client:
            start = time.perf_counter() - t0
            print(f"  dask LocalCluster start: {start:.2f} s", flush=True)
            d = timed("dask LocalCluster", lambda: run_batch(manifest, out, client=client, force=True), n, w)
            d2 = timed("dask, workers warm", lambda: run_batch(manifest, out, client=client, force=True), n, w)
        rows += [d, d2]
        per_job = (d["wall_s"] - local[w]["wall_s"]) / n
        warm_local = 60 * n / marginal[w]
        per_job_warm = (d2["wall_s"] - warm_local) / n
        result.update(dask_start_s=round(start, 2), dask_overhead_per_job_s=round(per_job, 3),
                      dask_warm_overhead_per_job_s=round(per_job_warm, 3))
        print(f"Dask overhead per job vs the local pool ({w} workers): {per_job:+.3f} s end to end; "
              f"{per_job_warm:+.3f} s with warm workers on both (cluster start {start:.2f} s, once per batch)", flush=True)
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
