"""How much of the look between two keys the keys pin down: fits from the seeds against fits started near the truth.

    python benchmarks/between_ceiling.py [--cases 8] [--size 128] [--spoil DEG,SIZE,ROT ...]
        [--halfway painted|none|truth] [--couple FACTOR] [--paint-halfway] [--max-edits N|truth] [--json OUT.json]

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

What the fit is told about the light halfway between the keys (the in-between
rows, ``fit._pyramid.in_between``): ``--halfway painted`` (default) as
``shadingrig fit`` does (pixels painted alike at both keys keep that tone,
the rest guessed from the paintings); ``none``, no in-between rows at all;
``truth``, an oracle no job has: the rows hold the truth's own tones at the
halfway light on every pixel, at the weight of pixels painted alike.
``--couple FACTOR`` scales every stage's coupling between the keys.
``--paint-halfway`` gives each case a third key, at ``t = 0.5``, painted
with the truth there (what a TD who paints one more key gives the fitter);
``t = 0.5`` is then a key, and ``t = 0.25`` and ``0.75`` lie halfway between
keys. ``--max-edits truth`` lets each fit have as many edits as the true rig
(default: ``benchmarks/between.py``'s ``MAX_EDITS``).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import statistics
import sys
import time
from unittest import mock

import numpy as np

from between import HELD_OUT, MAX_EDITS, Scene, key_iou  # benchmarks/ is on sys.path when this runs as a script


def spoil_arg(text: str) -> tuple[float, float, float]:
    try:
        deg, size, rot = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--spoil wants DEG,SIZE,ROT (three numbers, e.g. 4,1.1,5), not {text!r}") from None
    if size <= 0:
        raise argparse.ArgumentTypeError(f"--spoil's SIZE is a factor and must be > 0, not {size}")
    return deg, size, rot


@contextlib.contextmanager
def halfway_rows(mode: str, truth_half):
    """The in-between rows as ``mode`` says (``painted``: as the fitter makes them; ``none``; ``truth``: the truth's
    tones ``truth_half`` at the halfway light on every pixel both keys paint, none counted a guess)."""
    if mode == "painted":
        yield
        return
    if mode == "none":
        with mock.patch("shadingrig.fit._solver.in_between", lambda mesh, keys, *a, **k: [[] for _ in keys]):
            yield
        return
    from shadingrig.fit import KeySpec, Painting
    from shadingrig.fit._pyramid import halfway_key

    def oracle(key_a, key_b, light, plain):
        made = halfway_key(key_a, key_b, light, plain)
        if made is None:
            return None
        half, guessed = made
        paintings = tuple(Painting(p.name, p.camera, np.where(p.labels >= 0, truth_half, -1).astype(p.labels.dtype), p.mesh)
                          for p in half.paintings)
        return KeySpec(half.name, half.light, paintings), [np.zeros_like(g) for g in guessed]

    with mock.patch("shadingrig.fit._pyramid.halfway_key", oracle):
        yield


def with_halfway_key(bc):
    """``bc.case``'s keys with a third between them: the truth's tones at ``t = 0.5``, painted from the keys' camera."""
    from shadingrig.fit import KeySpec, Painting

    a, b = bc.case.keys
    mid = KeySpec("key_half", bc.light(0.5), (Painting("key_half", bc.camera, np.asarray(bc.truth_at(0.5), np.int8)),))
    return (a, mid, b)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=8, help="model-made cases (seeds 0..N-1)")
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--spoil", type=spoil_arg, action="append", help="DEG,SIZE,ROT (repeatable; default 4,1.1,5)")
    ap.add_argument("--halfway", choices=("painted", "none", "truth"), default="painted",
                    help="the in-between rows: as the fitter makes them (default), none, or the truth's tones (an oracle)")
    ap.add_argument("--couple", type=float, default=1.0, help="every stage's coupling between keys times this (default 1)")
    ap.add_argument("--paint-halfway", action="store_true", help="a third key at t = 0.5, painted with the truth there")
    ap.add_argument("--max-edits", default=str(MAX_EDITS), help=f"edits a fit may use, or 'truth': as many as the true rig (default {MAX_EDITS})")
    ap.add_argument("--json", help="write the rows here too")
    a = ap.parse_args(argv)
    if a.cases < 1 or a.size < 16:
        ap.error(f"--cases must be ≥ 1 and --size ≥ 16 (pixels a side), not {a.cases} and {a.size}")
    if not (a.couple >= 0 and np.isfinite(a.couple)):
        ap.error(f"--couple is a factor ≥ 0, not {a.couple}")
    if a.max_edits != "truth" and not (a.max_edits.isdigit() and int(a.max_edits) >= 1):
        ap.error(f"--max-edits wants a whole number ≥ 1 or 'truth', not {a.max_edits!r}")
    if a.paint_halfway and a.halfway == "truth":
        ap.error("--paint-halfway and --halfway truth both give the fit the truth at t = 0.5: use one")
    spoils = a.spoil or [(4.0, 1.1, 5.0)]

    from shadingrig.fit import FitSettings, fit_rig
    from shadingrig.fit.internal import DEFAULT_SCHEDULE, moving_model_case, spoiled

    schedule = tuple(dataclasses.replace(st, couple=st.couple * a.couple) for st in DEFAULT_SCHEDULE)
    settings = FitSettings(max_edits=MAX_EDITS if a.max_edits == "truth" else int(a.max_edits), schedule=schedule)
    load = os.getloadavg()[0]
    print(f"between-keys ceiling at {a.size}²: {a.cases} model-made cases, fits from the seeds and from the truth spoiled by "
          + "; ".join(f"{d:g}° / size ×{s:g} / rotation {r:+g}°" for d, s, r in spoils)
          + f"; in-between rows {a.halfway}; coupling ×{a.couple:g}"
          + ("; a third key painted at t = 0.5" if a.paint_halfway else "")
          + f"; max_edits {a.max_edits if a.max_edits == 'truth' else settings.max_edits}; load average at start {load:.1f}\n")
    cols = ["seeds"] + [f"spoil {d:g},{s:g},{r:g}" for d, s, r in spoils]
    print(f"{'case':34s} " + " ".join(f"{c:>30s}" for c in cols))
    print(f"{'':34s} " + " ".join(f"{'keys  t=.25  .50  .75   E    s':>30s}" for _ in cols))
    rows = []
    for seed in range(a.cases):
        bc = moving_model_case(seed, a.size)
        case = bc.case
        scene = Scene(case, bc.camera)
        truths = {t: bc.truth_at(t) for t in HELD_OUT}  # one render each, for every column
        keys = with_halfway_key(bc) if a.paint_halfway else case.keys
        case_settings = dataclasses.replace(settings, max_edits=len(case.truth.edits)) if a.max_edits == "truth" else settings
        row = {"case": case.name, "truth_edits": len(case.truth.edits), "fits": {}}
        cells = []
        for col, spoil in zip(cols, [None] + spoils):
            init = None if spoil is None else spoiled(case.truth, *spoil)
            t0 = time.perf_counter()
            with halfway_rows(a.halfway, truths[0.5]):
                rig = fit_rig(case.mesh, keys, case.toon, settings=case_settings, init=init).rig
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
            json.dump({"size": a.size, "spoils": spoils, "halfway": a.halfway, "couple": a.couple,
                       "paint_halfway": a.paint_halfway, "max_edits": a.max_edits, "rows": rows}, fh, indent=1)
        os.replace(tmp, a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
