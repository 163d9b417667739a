"""Leave one key out: how well the rig carries to a light it was not fitted at.

For each key ``k`` of a job with at least ``MIN_KEYS`` keys, the rig is
refitted to the other keys (``fit_rig``, the same settings and init) and the
refit is scored at key ``k``'s light against key ``k``'s paintings, as
``run_job`` scores keys (the hard model, outlines off, ``key_metrics``). A key
that its neighbours predict badly is one where the rig between keys cannot be
trusted either: the light between two keys is, to the rig, a left-out key.

The cost is one fit per key: ``run_job(..., loo=False)`` and ``shadingrig fit
--no-loo`` skip it.

Progress events (besides the refits' own ``"key"``/``"stage"`` events, which
carry ``"loo": <left-out key>``):

- ``{"event": "loo", "key": name, "index": i, "of": K}`` before refit ``i``;
- ``{"event": "loo_result", "key": name, "index": i, "of": K, "iou": …, "accuracy": …, "seconds": …}`` after it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from shadingrig.render import GBuffer
from shadingrig.rigs import Mesh, Rig, ShadingRigError, Toon

from ._fit import FitOutcome, FitSettings, KeySpec, Progress

MIN_KEYS = 3
"""Leave-one-key-out runs for jobs with at least this many keys (fewer leave too little to fit)."""


def _scored(rig: Rig, mesh: Mesh, key: KeySpec, backend: str, gbuffers: Mapping[str, GBuffer]) -> list[dict[str, Any]]:
    from shadingrig.render import gbuffer, render_tones

    from ._metrics import key_metrics

    show = rig.replace(toon=rig.toon.replace(outline_threshold=None))
    rows = []
    for p in key.paintings:
        gb = gbuffers.get(p.name) or gbuffer(mesh, p.camera, backend, light=key.light if rig.toon.cast_shadows else None)
        tones = render_tones(show, gb, key.light, p.camera)
        labels = np.asarray(p.labels)
        care = (labels >= 0) & np.asarray(gb.mask, bool)
        m = key_metrics(tones, labels, care, gb.mask)
        rows.append({"name": p.name, "iou": round(m["iou"], 5), "accuracy": round(m["accuracy"], 5)})
    return rows


def leave_one_key_out(
    mesh: Mesh,
    keys: Sequence[KeySpec],
    toon: Toon,
    *,
    fit: Callable[..., FitOutcome] | None = None,
    gbuffers: Mapping[str, GBuffer] | None = None,
    progress: Progress | None = None,
    **fit_args: Any,
) -> list[dict[str, Any]]:
    """Refit without each key in turn and score the refit at the key left out.

    **Arguments:** ``mesh``, ``keys``, ``toon`` and ``fit_args`` (``up``, ``settings``, ``init``) are
    ``fit_rig``'s, handed to every refit as they are; ``progress`` gets the events of the module
    docstring; ``fit`` replaces ``fit_rig`` (tests, benchmarks); ``gbuffers``: full-size G-buffers by
    painting name to score with (``FitOutcome.gbuffers``; traced here where missing, with ``settings``'
    backend, at the key's light where the toon casts shadows).

    **Returns:** one row per key, in ``keys`` order: ``key`` (its name),
    ``iou`` and ``accuracy`` at its light (the worst of its paintings),
    ``seconds`` (the refit and its scoring), ``edits`` (the refit's), and
    ``paintings`` (``name``, ``iou``, ``accuracy`` of each). ``[]`` for fewer
    than ``MIN_KEYS`` keys. A refit that fails with a ``ShadingRigError`` gives
    a row with ``iou``, ``accuracy`` and ``edits`` ``None`` and the message in ``error``.
    """
    if len(keys) < MIN_KEYS:
        return []
    if fit is None:
        from . import _fit

        fit = _fit.fit_rig  # looked up when called: a stand-in put in fit._fit is the one that runs
    backend = fit_args.get("settings", FitSettings()).backend
    out = []
    n = len(keys)
    for i, key in enumerate(keys):
        if progress:
            progress({"event": "loo", "key": key.name, "index": i, "of": n})
        inner = None if progress is None else _tagged(progress, key.name)
        others = [k for j, k in enumerate(keys) if j != i]
        row = _refit_row(fit, mesh, others, toon, key, backend, gbuffers or {}, fit_args, inner)
        out.append(row)
        if progress:
            progress({"event": "loo_result", "key": key.name, "index": i, "of": n, "iou": row["iou"],
                      "accuracy": row["accuracy"], "seconds": row["seconds"], "error": row.get("error")})
    return out


def _refit_row(fit: Callable[..., FitOutcome], mesh: Mesh, others: Sequence[KeySpec], toon: Toon, key: KeySpec,
               backend: str, gbuffers: Mapping[str, GBuffer], fit_args: Mapping[str, Any],
               progress: Progress | None) -> dict[str, Any]:
    """The row of ``key`` left out: the rig fitted to ``others``, scored at ``key``'s light."""
    t0 = time.perf_counter()
    try:
        outcome = fit(mesh, others, toon, name=None, progress=progress, **fit_args)
        per = _scored(outcome.rig, mesh, key, backend, gbuffers)
    except ShadingRigError as e:  # the fit itself stands: say why this refit could not be made
        return {"key": key.name, "iou": None, "accuracy": None, "seconds": round(time.perf_counter() - t0, 3),
                "edits": None, "paintings": [], "error": str(e)}
    return {
        "key": key.name,
        "iou": min(r["iou"] for r in per),
        "accuracy": min(r["accuracy"] for r in per),
        "seconds": round(time.perf_counter() - t0, 3),
        "edits": len(outcome.rig.edits),
        "paintings": per,
    }


def _tagged(progress: Progress, left_out: str) -> Progress:
    def cb(ev: dict[str, Any]) -> None:
        progress({**ev, "loo": left_out})

    return cb


def loo_progress_line(ev: Mapping[str, Any]) -> str | None:
    """The plain progress line of a leave-one-key-out event (``None`` for other events)."""
    if ev.get("event") == "loo":
        return f"leave-one-key-out {ev['index'] + 1}/{ev['of']}: refit without {ev['key']}"
    if ev.get("event") == "loo_result":
        if ev.get("iou") is None:
            return f"  without {ev['key']}: no refit ({ev.get('error')})"
        return (f"  without {ev['key']}: IoU {ev['iou']:.3f} accuracy {ev['accuracy']:.4f} at its light "
                f"({ev['seconds']:.1f} s)")
    return None


def loo_prefix(ev: Mapping[str, Any]) -> str:
    """``"  [without K] "`` for a refit's own events, ``""`` for the main fit's."""
    return f"  [without {ev['loo']}] " if ev.get("loo") else ""


def progress_line(ev: Mapping[str, Any]) -> str | None:
    """The plain line of one of ``fit_rig``'s progress events, as ``shadingrig fit`` prints them off a
    terminal and a batch job's log holds them: a key, a stage, a leave-one-key-out refit (``None`` for
    events with no line, e.g. warnings, which each caller words itself)."""
    pre = loo_prefix(ev)
    if ev.get("event") == "key":
        warm = f", warm start from {ev['warm_start']}" if ev.get("warm_start") else ""
        return f"{pre}key {ev['index'] + 1}/{ev['of']} {ev['key']}{warm}"
    if ev.get("event") == "stage":
        return (f"{pre}  {ev['key']}: level {ev['level']} edits {ev['edits']} margin {ev['margin']:.3g} "
                f"steps {ev['steps']} cost {ev['cost']:.3g} ({ev['seconds']:.2f} s)")
    return loo_progress_line(ev)
