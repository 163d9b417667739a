"""Fit quality at the keys over a fixed sweep, from the fitter's own initialisation, against today's fitter.

    python benchmarks/quality.py [--size 128] [--model 12] [--drawn 8] [--old-commit feda408 | --no-old]
                                 [--keep DIR] [--json OUT.json]

Model-made targets (random rigs: 1-6 edits, 1-4 keys, both bundled meshes) and
shapes drawn in image space, fitted with ``max_edits`` 8. Prints per case IoU
(min over keys), boundary error (median over keys), edits and time; then the
medians and worst against the goals (model: IoU median ≥ 0.98, worst ≥ 0.95,
boundary median ≤ 0.75 px; drawn: IoU ≥ 0.92) and against today's fitter on
the same cases in the same run (issue 9: the keys must not get worse).

Today's fitter is the tree at ``--old-commit`` (default feda408, before issue
9's rig solve), laid out as a ``shadingrig`` package and run first on
``PYTHONPATH`` (``benchmarks/between.py``'s ``package_from_commit``). Each
fitter runs in its own process (``benchmarks/_betweenfit.py``, one warm-up
fit first, so that compiles fall in no case's time) and the two take the same
jobs in turn, one at a time, alternating which goes first, so that a drift in
the machine's load falls on both alike. Both are scored here, by the working
tree's hard model (today's rigs are format version 1 and play as version 1
files play). ``--no-old`` fits with the working tree only.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from between import Fitter, check_commit, job_of, load_rig, package_from_commit  # noqa: E402

GOALS = {"model_median": 0.98, "model_worst": 0.95, "boundary_px": 0.75, "drawn": 0.92}


def case_row(result: dict | None, case) -> dict | None:
    """IoU (min and mean over keys), boundary error (median over keys), edits and seconds of one fit."""
    from shadingrig.fit.internal import score

    if result is None:
        return None
    rig = load_rig(result["rig"])
    m = score(rig, case)
    return {"iou_min": min(x["iou"] for x in m), "iou_mean": float(np.mean([x["iou"] for x in m])),
            "boundary_px": float(np.median([x["boundary_px"] for x in m])),
            "accuracy": float(np.mean([x["accuracy"] for x in m])), "edits": len(rig.edits),
            "seconds": round(result["seconds"], 2), "compile_s": round(result["compile_s"], 2)}


def stats(rows: list[dict], who: str) -> dict:
    ious = [r[who]["iou_min"] for r in rows]
    return {"iou_median": float(np.median(ious)), "iou_worst": float(min(ious)),
            "boundary_median_px": float(np.median([r[who]["boundary_px"] for r in rows])),
            "seconds": float(sum(r[who]["seconds"] for r in rows))}


def main(argv=None) -> int:
    from shadingrig.fit.internal import drawn_case, model_case

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--model", type=int, default=12, help="model-made cases (seeds 0..N-1)")
    ap.add_argument("--drawn", type=int, default=8, help="drawn cases (seeds 0..N-1)")
    ap.add_argument("--old-commit", default="feda408", help="today's fitter: the commit to score against")
    ap.add_argument("--no-old", action="store_true", help="leave today's fitter out")
    ap.add_argument("--keep", default=None, help="folder for the jobs, the workers' JSON and logs (default: a temporary one)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if not a.no_old:
        check_commit(a.old_commit, "--old-commit")

    t_all = time.perf_counter()
    tmp = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="shadingrig-quality-"))
    tmp.mkdir(parents=True, exist_ok=True)
    cases = [("model", model_case(s, a.size)) for s in range(a.model)] + [("drawn", drawn_case(s, a.size)) for s in range(a.drawn)]
    jobs = [job_of(case.name, case) for _, case in cases]
    new = Fitter("new", jobs, tmp, None)
    old = None if a.no_old else Fitter("old", jobs, tmp, lambda: package_from_commit(a.old_commit, tmp / "old-src"))
    print(f"quality at the keys, {a.size}²: {a.model} model-made and {a.drawn} drawn cases, max_edits 8; "
          f"today's fitter: {'left out' if old is None else a.old_commit}", flush=True)
    rows = []
    try:
        for i, (kind, case) in enumerate(cases):
            order = [("new", new), ("old", old)] if i % 2 == 0 else [("old", old), ("new", new)]
            got = {who: f.run(i) for who, f in order if f is not None}
            row = {"kind": kind, "case": case.name, "true_edits": None if case.truth is None else len(case.truth.edits),
                   "new": case_row(got["new"], case), "old": case_row(got.get("old"), case)}
            rows.append(row)
            n, o = row["new"], row["old"]
            line = (f"{kind:6s} {case.name:40s} IoU {n['iou_min']:.3f}  boundary {n['boundary_px']:.2f} px  "
                    f"edits {n['edits']}/{row['true_edits']}  {n['seconds']:5.1f} s")
            if o is not None:
                line += f"   today's: IoU {o['iou_min']:.3f}  edits {o['edits']}  {o['seconds']:5.1f} s"
            print(line, flush=True)
    finally:
        new.close()
        if old is not None:
            old.close()

    out = {}
    for kind in ("model", "drawn"):
        kr = [r for r in rows if r["kind"] == kind]
        if not kr:
            continue
        out[kind] = {"new": stats(kr, "new")} | ({"old": stats(kr, "old")} if old is not None else {})
        s = out[kind]["new"]
        if kind == "model":
            print(f"model: IoU median {s['iou_median']:.3f} (goal ≥ {GOALS['model_median']}), worst {s['iou_worst']:.3f} "
                  f"(goal ≥ {GOALS['model_worst']}), boundary median {s['boundary_median_px']:.2f} px (goal ≤ {GOALS['boundary_px']})")
        else:
            print(f"drawn: IoU median {s['iou_median']:.3f}, worst {s['iou_worst']:.3f} (goal ≥ {GOALS['drawn']})")
        if old is not None:
            o = out[kind]["old"]
            wins = sum(r["new"]["iou_min"] >= r["old"]["iou_min"] for r in kr)
            ok = s["iou_median"] >= o["iou_median"] and s["iou_worst"] >= o["iou_worst"]
            print(f"       today's fitter ({a.old_commit}) on the same cases: median {o['iou_median']:.3f}, worst {o['iou_worst']:.3f}, "
                  f"boundary median {o['boundary_median_px']:.2f} px; at or above it: {'met' if ok else 'not met'} "
                  f"(at or above on {wins} of {len(kr)} cases); fit time {s['seconds']:.0f} s vs {o['seconds']:.0f} s")
    print(f"({time.perf_counter() - t_all:.0f} s in all)")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"summary": out, "rows": rows, "size": a.size, "old_commit": None if a.no_old else a.old_commit}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
