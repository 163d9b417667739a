"""Fit quality over a fixed sweep, from the fitter's own initialisation.

    python benchmarks/quality.py [--size 128] [--model 12] [--drawn 8] [--json OUT.json]

Model-made targets (random rigs: 1-6 edits, 1-4 keys, both bundled meshes) and
shapes drawn in image space. Prints per case IoU (min over keys), boundary
error (median over keys), edits and time; then the medians and worst
against the goals (model: IoU median ≥ 0.98, worst ≥ 0.95, boundary median
≤ 0.75 px; drawn: IoU ≥ 0.92).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np


def run(kind: str, seeds, size: int, verbose: bool = True) -> list[dict]:
    from shadingrig.fit import FitSettings, fit_rig
    from shadingrig.fit.internal import drawn_case, model_case, score

    rows = []
    for seed in seeds:
        case = model_case(seed, size) if kind == "model" else drawn_case(seed, size)
        t0 = time.perf_counter()
        out = fit_rig(case.mesh, case.keys, case.toon, settings=FitSettings(max_edits=8))
        secs = time.perf_counter() - t0
        m = score(out.rig, case)
        row = {
            "case": case.name,
            "iou_min": min(x["iou"] for x in m),
            "iou_mean": float(np.mean([x["iou"] for x in m])),
            "boundary_px": float(np.median([x["boundary_px"] for x in m])),
            "accuracy": float(np.mean([x["accuracy"] for x in m])),
            "edits": len(out.rig.edits),
            "true_edits": None if case.truth is None else len(case.truth.edits),
            "seconds": round(secs, 2),
        }
        rows.append(row)
        if verbose:
            print(f"{kind:6s} {case.name:40s} IoU {row['iou_min']:.3f}  boundary {row['boundary_px']:.2f} px  "
                  f"edits {row['edits']}/{row['true_edits']}  {secs:.1f} s", flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--model", type=int, default=12, help="model-made cases (seeds 0..N-1)")
    ap.add_argument("--drawn", type=int, default=8, help="drawn cases (seeds 0..N-1)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    model = run("model", range(a.model), a.size)
    drawn = run("drawn", range(a.drawn), a.size)
    out = {}
    if model:
        ious = [r["iou_min"] for r in model]
        bnd = [r["boundary_px"] for r in model]
        out["model"] = {"iou_median": float(np.median(ious)), "iou_worst": float(min(ious)), "boundary_median_px": float(np.median(bnd)),
                        "seconds_median": float(np.median([r["seconds"] for r in model]))}
        print(f"model: IoU median {out['model']['iou_median']:.3f} (goal ≥ 0.98), worst {out['model']['iou_worst']:.3f} (goal ≥ 0.95), "
              f"boundary median {out['model']['boundary_median_px']:.2f} px (goal ≤ 0.75)")
    if drawn:
        ious = [r["iou_min"] for r in drawn]
        out["drawn"] = {"iou_median": float(np.median(ious)), "iou_worst": float(min(ious)),
                        "seconds_median": float(np.median([r["seconds"] for r in drawn]))}
        print(f"drawn: IoU median {out['drawn']['iou_median']:.3f}, worst {out['drawn']['iou_worst']:.3f} (goal ≥ 0.92)")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"summary": out, "model": model, "drawn": drawn}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
