"""The fitting half of ``benchmarks/between.py``: fit jobs, on request, with whichever ``shadingrig`` imports first.

    python benchmarks/_betweenfit.py JOBS.pkl OUT_DIR [--warmup]

``between.py`` starts this twice, once with the working tree's package and
once with today's fitter (an extracted commit laid out as a ``shadingrig``
package, first on ``PYTHONPATH``), and hands the two processes the same jobs
in turn, one job at a time, so that a change in the machine's load falls on
both alike. ``JOBS.pkl`` holds plain data only (the mesh path, cameras as
``Camera.to_dict()``, lights and label arrays), which both versions read.

Protocol: the worker prints ``ready`` once it has loaded (and, with
``--warmup``, fitted the first job once, untimed: its compile and
compile-cache loads are then in no job's time); then for each line ``I`` it
reads on stdin it runs job ``I``, writes ``OUT_DIR/I.json`` and prints
``done I``. An empty line or end of input ends it. Everything else the
process writes to stdout goes to stderr.

A job is ``fit_rig(mesh, keys, toon, settings=FitSettings(max_edits=M))``; its
JSON holds the fitted rig (``Rig.to_dict()``), the call's wall time (G-buffers,
seeding, solves, pruning: the whole call) and the XLA compile seconds JAX
reported during it. A job with ``"loo": true`` is a leave-one-key-out instead:
``fit.leave_one_key_out`` where the package has it (its rows: ``key``,
``iou`` at the key left out, ...), else the same loop here (refit without key
k, shadow IoU of the refit at key k's light against its painting).
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import sys
import time


class Compiles:
    """XLA compile seconds seen by JAX's monitoring hook."""

    def __init__(self) -> None:
        import jax.monitoring as mon

        self.seconds = 0.0

        def dur(name: str, secs: float, **_) -> None:
            if name == "/jax/core/compile/backend_compile_duration":
                self.seconds += secs

        mon.register_event_duration_secs_listener(dur)


def leave_one_key_out(mesh, keys, toon, settings) -> tuple[list[dict], str]:
    """Rows ``{"key", "iou", "edits"}``, one per key, and where they came from."""
    try:  # an older commit may have none: then the refits are made here, below
        from shadingrig.fit import leave_one_key_out as loo
    except ImportError:
        loo = None
    if loo is not None:
        return [{k: r[k] for k in ("key", "iou", "edits")} for r in loo(mesh, keys, toon, settings=settings)], "fit.leave_one_key_out"
    import numpy as np

    from shadingrig.fit import fit_rig, shadow_iou
    from shadingrig.render import gbuffer, render_tones

    rows = []
    for i, key in enumerate(keys):
        rig = fit_rig(mesh, [k for j, k in enumerate(keys) if j != i], toon, settings=settings).rig
        ious = []
        for p in key.paintings:
            gb = gbuffer(mesh, p.camera)
            lab = np.asarray(p.labels)
            ious.append(shadow_iou(render_tones(rig, gb, key.light, p.camera), lab, (lab >= 0) & gb.mask))
        rows.append({"key": key.name, "iou": min(ious), "edits": len(rig.edits)})
    return rows, "loop over fit_rig"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("jobs")
    ap.add_argument("out_dir")
    ap.add_argument("--warmup", action="store_true")
    a = ap.parse_args(argv)
    proto = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # anything else written to stdout (Python or C) goes to the log

    import numpy as np

    import shadingrig
    from shadingrig.fit import FitSettings, KeySpec, Painting, fit_rig
    from shadingrig.render import Camera, load_mesh
    from shadingrig.rigs import Toon

    comp = Compiles()
    with open(a.jobs, "rb") as fh:
        jobs = pickle.load(fh)
    meshes: dict[str, object] = {}

    def build(job):
        if job["mesh"] not in meshes:
            meshes[job["mesh"]] = load_mesh(job["mesh"])
        keys = tuple(
            KeySpec(k["name"], np.asarray(k["light"], np.float64),
                    tuple(Painting(p["name"], Camera.from_dict(p["camera"]), np.asarray(p["labels"], np.int8)) for p in k["paintings"]))
            for k in job["keys"])
        toon = {k: tuple(v) if isinstance(v, list) else v for k, v in job.get("toon", {}).items()}
        return meshes[job["mesh"]], keys, Toon(**toon)

    def run(job) -> dict:
        mesh, keys, toon = build(job)
        settings = FitSettings(max_edits=job["max_edits"])
        c0 = comp.seconds
        t0 = time.perf_counter()
        if job.get("loo"):
            rows, how = leave_one_key_out(mesh, keys, toon, settings)
            res = {"loo": rows, "loo_from": how}
        else:
            res = {"rig": fit_rig(mesh, keys, toon, settings=settings).rig.to_dict()}
        return {"name": job["name"], "seconds": time.perf_counter() - t0, "compile_s": comp.seconds - c0, **res}

    warm = None
    if a.warmup and jobs:
        warm = run(jobs[0])["seconds"]
    print(json.dumps({"ready": True, "package": os.path.dirname(shadingrig.__file__), "warmup_s": warm}), file=proto)
    for line in sys.stdin:
        line = line.strip()
        if not line:
            break
        i = int(line)
        r = run(jobs[i])
        tmp = os.path.join(a.out_dir, f"{i}.json.part")
        with open(tmp, "w") as fh:
            json.dump(r, fh)
        os.replace(tmp, os.path.join(a.out_dir, f"{i}.json"))
        print(f"{jobs[i]['name']}: {r['seconds']:.1f} s (XLA compile {r['compile_s']:.1f} s)", file=sys.stderr, flush=True)
        print(f"done {i}", file=proto)
    return 0


if __name__ == "__main__":
    sys.exit(main())
