"""How much of the look between two keys the keys pin down: fits from the seeds against fits started near the truth.

    python benchmarks/between_ceiling.py [--cases 8] [--size 128] [--spoil DEG,SIZE,ROT ...] [--json OUT.json]

On ``benchmarks/between.py``'s model-made cases (``moving_model_case``: edits
that move between two keys, the truth's parameters linear in ``t``), each case
is fitted to its two paintings

- from the seeds, as ``shadingrig fit`` does (``fit_rig``), and
- from the true rig moved off a little (``fit.internal.spoiled``: every locator
  turned ``DEG`` degrees about the pivot, sizes times ``SIZE``, rotations plus
  ``ROT`` degrees, alike at both keys; default ``4,1.1,5``; ``0,1,0`` is the
  truth itself), as ``init`` (``fit_rig(..., init=...)``).

Each fit is scored at its keys (shadow IoU, min over the keys) and at the
held-out lights ``t = 0.25, 0.5, 0.75`` against the truth there (the worst of
the three per case, as issue 9's goals read: model-made median ≥ 0.97, worst
≥ 0.93). A fit that starts near the truth and comes back to the keys (≥ 0.98)
but not to the in-between shows a rig the keys cannot tell from the truth:
the gap between its held-out IoU and 1 is what no seeding can win back.
Same machine, same run, one process: compare the columns within a run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

from between import HELD_OUT, MAX_EDITS, Scene, key_iou  # benchmarks/ is on sys.path when this runs as a script


def spoil_arg(text: str) -> tuple[float, float, float]:
    try:
        deg, size, rot = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--spoil wants DEG,SIZE,ROT (three numbers, e.g. 4,1.1,5), not {text!r}") from None
    if size <= 0:
        raise argparse.ArgumentTypeError(f"--spoil's SIZE is a factor and must be > 0, not {size}")
    return deg, size, rot


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=8, help="model-made cases (seeds 0..N-1)")
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--spoil", type=spoil_arg, action="append", help="DEG,SIZE,ROT (repeatable; default 4,1.1,5)")
    ap.add_argument("--json", help="write the rows here too")
    a = ap.parse_args(argv)
    if a.cases < 1 or a.size < 16:
        ap.error(f"--cases must be ≥ 1 and --size ≥ 16 (pixels a side), not {a.cases} and {a.size}")
    spoils = a.spoil or [(4.0, 1.1, 5.0)]

    from shadingrig.fit import FitSettings, fit_rig
    from shadingrig.fit.internal import moving_model_case, spoiled

    settings = FitSettings(max_edits=MAX_EDITS)
    load = os.getloadavg()[0]
    print(f"between-keys ceiling at {a.size}²: {a.cases} model-made cases, fits from the seeds and from the truth spoiled by "
          + "; ".join(f"{d:g}° / size ×{s:g} / rotation {r:+g}°" for d, s, r in spoils)
          + f"; max_edits {MAX_EDITS}; load average at start {load:.1f}\n")
    cols = ["seeds"] + [f"spoil {d:g},{s:g},{r:g}" for d, s, r in spoils]
    print(f"{'case':34s} " + " ".join(f"{c:>30s}" for c in cols))
    print(f"{'':34s} " + " ".join(f"{'keys  t=.25  .50  .75   E    s':>30s}" for _ in cols))
    rows = []
    for seed in range(a.cases):
        bc = moving_model_case(seed, a.size)
        case = bc.case
        scene = Scene(case, bc.camera)
        truths = {t: bc.truth_at(t) for t in HELD_OUT}  # one render each, for every column
        row = {"case": case.name, "truth_edits": len(case.truth.edits), "fits": {}}
        cells = []
        for col, spoil in zip(cols, [None] + spoils):
            init = None if spoil is None else spoiled(case.truth, *spoil)
            t0 = time.perf_counter()
            rig = fit_rig(case.mesh, case.keys, case.toon, settings=settings, init=init).rig
            secs = time.perf_counter() - t0
            held = [scene.iou(scene.rig_tones(rig, bc.light(t)), truths[t]) for t in HELD_OUT]
            fit = {"keys": key_iou(scene, rig), "held_out": held, "worst": min(held), "edits": len(rig.edits), "seconds": secs}
            if init is not None:
                fit["start_keys"] = key_iou(scene, init)
            row["fits"][col] = fit
            cells.append(f"{fit['keys']:.3f} " + " ".join(f"{h:.3f}".removeprefix("0") for h in held) + f" {fit['edits']:3d} {secs:5.0f}")
        rows.append(row)
        print(f"{case.name:34s} " + " ".join(f"{c:>30s}" for c in cells), flush=True)
    print()
    for col in cols:
        worst = [r["fits"][col]["worst"] for r in rows]
        keys = [r["fits"][col]["keys"] for r in rows]
        start = [r["fits"][col].get("start_keys") for r in rows]
        extra = f", the start's own keys median {statistics.median(start):.3f}" if start[0] is not None else ""
        print(f"{col:16s} held-out (per case the worst of t = 0.25/0.5/0.75) median {statistics.median(worst):.3f}, "
              f"worst {min(worst):.3f} (goals ≥ 0.97 / ≥ 0.93); keys median {statistics.median(keys):.3f}, "
              f"worst {min(keys):.3f}{extra}")
    if a.json:
        tmp = a.json + ".part"
        with open(tmp, "w") as fh:
            json.dump({"size": a.size, "spoils": spoils, "rows": rows}, fh, indent=1)
        os.replace(tmp, a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
