"""Fitting a rig to paintings: one solve over every key, edits seeded across keys, re-seeded, merged, pruned.

``fit_rig`` is the library entry: a mesh, keys (a light and the paintings
made under it, each with its camera) and the toon block in; a ``Rig`` and
per-key records out. The job file, targets, report and command line are
layers over it (``fit._run``).

The unknowns are the rig itself: every edit's stored keys at once
(``fit._residual``). MODEL.md version 2's linear blend is exact at the keys,
so each painting is scored against the rig as it plays at its light, and the
keys are coupled: each edit changes as little as it can between neighbouring
keys, keeps the sign of its gain (it fades, it does not flip), keeps its
rotation unwrapped, and keeps its locator in a shell just outside the mesh
(``fit._shell``). Seeding matches the regions to paint across keys, so one
painted shape is one edit carried through its keys (``fit._init``); edits
that end up doing the same thing are merged, edits that do nothing pruned.

The steps, in order: the first edits (``init``'s free edits, or seeds), the
whole schedule (``fit._solver.RigSolver.solve``), rounds of re-seeding where
the rig is still wrong, merging, pruning, a polish of the keys with the
in-between held (``_polish``), and the rig (``fit._assemble``).
docs/fitter.md says what each step holds and why its thresholds are what they are.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence

import numpy as np
from jaxtyping import Float

from shadingrig.rigs import Mesh, Rig, ShadingRigError, Toon
from shadingrig.rigs.internal import blend_plan

from ._assemble import build_rig, unwrap_rotations
from ._params import movable
from ._problem import FitOutcome, FitSettings, KeyRecord, KeySpec, Painting, Progress
from ._pyramid import LockedEdits, level_factors
from ._solve import Stage, enable_compilation_cache, firm_without_pyramid
from ._solver import RigSolver, SolveLog
from ._values import EditSet, EditValues, from_rig

__all__ = ["FitOutcome", "FitSettings", "KeyRecord", "KeySpec", "Painting", "Progress", "fit_rig"]

INIT_GAIN_MIN = 0.02
"""An ``init`` edit's gain magnitude at least this at every key, so that its sign (the edit's own) is defined."""
RESEED_DONE = 0.002
"""A rig with fewer wrong pixels than this fraction (mean over keys) gets no more edits."""
RESEED_NEW = 2
"""Edits seeded per re-seeding round at most (the largest regions still wrong)."""
RESEED_STAGES = 3
"""A re-seeded rig runs the schedule's last this many stages (the new edits start near their regions)."""
MERGE_ANGLE_DEG = 12.0
"""Two edits of one sign whose locators are within this angle (from the pivot) at every key are tried as one."""
MERGE_ROUNDS = 3
"""Pairs of similar edits tried for merging at most."""
MERGE_SLACK = 0.0005
"""A merge is kept if the rig's wrong fraction grows by at most this much: one edit fewer is worth it."""
POLISH_STEPS = 50
"""LM steps of the polish per key: the schedule's last stage once more, uncoupled, with the in-between held
(``_polish``). Measured as "30" until 24 December 2026, when a full-size stage's working-set rounds of 25 steps
(``fit._solver.WORKING_SET_STEPS``) ran it as 50; the rounds now end at a stage's own budget."""


def fit_rig(
    mesh: Mesh,
    keys: Sequence[KeySpec],
    toon: Toon,
    *,
    up: str = "Y",
    settings: FitSettings = FitSettings(),
    init: Rig | None = None,
    name: str | None = None,
    progress: Progress | None = None,
) -> FitOutcome:
    """Solve for the rig whose toon shading under each key's light reproduces its paintings.

    **Arguments:**

    - ``mesh``: the mesh (rig space).
    - ``keys``: one per distinct light, each with its paintings.
    - ``toon``: the toon bands (thresholds, colours) of the rig to fit.
    - ``settings``: ``max_edits``, free parameters, G-buffer backend, schedule.
    - ``init``: start from this rig's edits (evaluated at each key's light)
      instead of seeding; its edits marked ``locked`` keep their values.
    - ``progress``: called with a dict per event (``"key"``, ``"stage"``).

    **Returns:** a ``FitOutcome`` with the hard-model ``Rig`` (MODEL.md version 2, linear blend)
    and per-key records.
    """
    if not keys:
        raise ShadingRigError("nothing to fit: the job has no keyframes")
    enable_compilation_cache()
    t0 = time.perf_counter()
    lights = _key_lights(keys)
    locked = LockedEdits.of(init)
    if progress:
        progress({"event": "key", "key": ", ".join(k.name for k in keys), "index": 0, "of": 1, "warm_start": None,
                  "keys": [k.name for k in keys]})
    cache: dict = {}  # G-buffers by (painting, factor): the full-size ones go back with the outcome, for scoring
    solver = RigSolver(mesh, keys, toon, up, settings, locked=locked, cache=cache, progress=progress)
    budget = settings.max_edits - len(locked.edits)  # locked edits count towards max_edits
    taken = [e.name for e in locked.edits]  # new edits' names must not clash with theirs

    cam = keys[0].paintings[0].camera  # the pyramid's depth, as the solver's levels have it
    schedule = firm_without_pyramid(settings.schedule, level_factors(cam.width, cam.height))
    edits = solver.solve(_first_edits(solver, init, budget, taken), schedule)
    edits = _reseed(solver, edits, budget, taken, schedule, settings.reseed_rounds)
    edits = _merge(solver, edits, schedule)
    edits = _prune(solver, edits, settings.prune_fraction)
    edits = _polish(solver, edits, schedule)

    rig = build_rig(mesh, keys, toon, up, edits.names, unwrap_rotations(edits.values, lights), locked.edits, name)
    records = _records(keys, lights, solver.log, time.perf_counter() - t0)
    full = {p.name: cache[(p.name, 1)] for k in keys for p in k.paintings if (p.name, 1) in cache}
    return FitOutcome(rig=rig, records=records, gbuffers=full)


def _key_lights(keys: Sequence[KeySpec]) -> list[Float[np.ndarray, " 3"]]:
    """The keys' lights, checked to make one rig: MODEL.md's blend must place them (``rigs._blend``)."""
    lights = [np.asarray(k.light, np.float64) for k in keys]
    if len(lights) > 1:
        try:
            blend_plan(np.asarray(lights))
        except ValueError as e:
            raise ShadingRigError(f"the keyframes' lights cannot make one rig: {e}") from None
    return lights


def _direction(p: Float[np.ndarray, " 3"], pivot: Float[np.ndarray, " 3"]) -> Float[np.ndarray, " 3"]:
    v = np.asarray(p, np.float64) - pivot
    return v / max(float(np.linalg.norm(v)), 1e-12)


def _first_edits(solver: RigSolver, init: Rig | None, budget: int, taken: Sequence[str]) -> EditSet:
    """The edits the schedule starts from: ``init``'s free edits as they play at each key, else seeds."""
    free_init = tuple(e for e in (init.edits if init else ()) if not e.locked)
    if not free_init:
        return solver.seeds(solver.no_edits(), budget, taken)
    values = from_rig(init.replace(edits=free_init), solver.lights)  # type: ignore[union-attr]
    # an edit's anchor: the mean direction of its locators over the keys, so every key's tangent numbers are small
    anchors = np.asarray([_direction(np.mean(values.position[:, i], axis=0), solver.pivot) for i in range(values.count)])
    # an artist's sharpness or anisotropy of 0 (the table's default) would start where the solve cannot move it
    values = movable(values.replace(gain=_one_sign_per_edit(values.gain)), solver.free)
    return EditSet(values, anchors.reshape(-1, 3), tuple(e.name for e in free_init))


def _one_sign_per_edit(gain: Float[np.ndarray, "K E"]) -> Float[np.ndarray, "K E"]:
    """Each edit's gains given the sign of its strongest key, at least ``INIT_GAIN_MIN`` in magnitude.

    The solve keeps an edit's sign (``fit._params``: it fades, it does not flip), so an ``init`` edit that
    changes sign between keys starts faint, of its main sign, where it had the other.
    """
    out = np.array(gain)
    for i in range(gain.shape[1]):
        g = gain[:, i]
        sign = 1.0 if g[np.argmax(np.abs(g))] >= 0 else -1.0
        out[:, i] = np.where(g * sign > 0, sign * np.maximum(np.abs(g), INIT_GAIN_MIN), sign * INIT_GAIN_MIN)
    return out


def _reseed(solver: RigSolver, edits: EditSet, budget: int, taken: Sequence[str], schedule: Sequence[Stage],
            rounds: int) -> EditSet:
    """Up to ``rounds`` rounds of new edits on the regions still wrong, each kept only if the rig gets better."""
    for _ in range(rounds):
        room = budget - edits.count
        before = solver.score(edits)
        if room <= 0 or before < RESEED_DONE:
            break
        new = solver.seeds(edits, min(room, RESEED_NEW), taken)
        if new.count == 0:
            break
        trial = solver.solve(edits.joined(new), schedule[-RESEED_STAGES:])
        if solver.score(trial) >= before:
            break  # the next round would seed the same regions again
        edits = trial
    return edits


def _polish(solver: RigSolver, edits: EditSet, schedule: Sequence[Stage]) -> EditSet:
    """The keys refined with the in-between held where the coupled fit left it.

    The coupling keeps each edit one edit from key to key, which is what carries the look between the keys, and
    costs each key some of its fit. The polish lets it go: ``POLISH_STEPS`` more steps of the schedule's last
    stage with no coupling, on ``RigSolver.held_between(edits)``, whose halfway rows hold the tones ``edits`` play
    there where the keys paint differently (the painted tone where they paint alike). A key may then gain what
    leaves the halfway image as it was; the solve keeps the best it sees, ``edits`` included (docs/fitter.md,
    "The polish").
    """
    if edits.count == 0:
        return edits
    stage = dataclasses.replace(schedule[-1], max_steps=POLISH_STEPS, couple=0.0)
    return solver.held_between(edits).solve(edits, [stage])


def similar_pairs(values: EditValues, pivot: Float[np.ndarray, " 3"]) -> list[tuple[int, int]]:
    """Pairs ``(keep, drop)`` of same-sign edits whose locators stay within ``MERGE_ANGLE_DEG`` at every key;
    the weaker (smaller Σ |gain| · size²) is the one to drop."""
    cos_max = math.cos(math.radians(MERGE_ANGLE_DEG))
    n_keys, e = values.gain.shape
    out = []
    for i in range(e):
        for j in range(i + 1, e):
            if any(np.sign(values.gain[k, i]) != np.sign(values.gain[k, j]) for k in range(n_keys)):
                continue
            if all(_direction(values.position[k, i], pivot) @ _direction(values.position[k, j], pivot) >= cos_max
                   for k in range(n_keys)):
                # |gain| · size²: how much field an edit puts on the mesh (its push times its solid angle)
                wi = sum(abs(float(values.gain[k, i])) * float(values.size[k, i]) ** 2 for k in range(n_keys))
                wj = sum(abs(float(values.gain[k, j])) * float(values.size[k, j]) ** 2 for k in range(n_keys))
                out.append((i, j) if wi >= wj else (j, i))
    return out


def _merge(solver: RigSolver, edits: EditSet, schedule: Sequence[Stage]) -> EditSet:
    """Edits that do the same thing merged: the weaker of a similar pair dropped, the rest re-solved (the
    schedule's last stage), kept if the rig is no worse than ``MERGE_SLACK``."""
    tried: set[tuple[str, str]] = set()  # by name: indices shift as edits go
    for _ in range(MERGE_ROUNDS):
        cands = [(i, j) for i, j in similar_pairs(edits.values, solver.pivot)
                 if (edits.names[i], edits.names[j]) not in tried]
        if not cands or edits.count <= 1:
            break
        i, j = cands[0]
        tried.add((edits.names[i], edits.names[j]))
        before = solver.score(edits)
        trial = solver.solve(edits.select([x for x in range(edits.count) if x != j]), schedule[-1:])
        if solver.score(trial) <= before + MERGE_SLACK:
            edits = trial
    return edits


def _prune(solver: RigSolver, edits: EditSet, prune_fraction: float) -> EditSet:
    """Edits that do nothing dropped: last first, each whose removal changes at most ``prune_fraction`` of
    every key's hard tones (no re-solve: what is left is what was fitted); one edit is always kept."""
    keep = list(range(edits.count))
    for i in reversed(range(edits.count)):
        if len(keep) <= 1:
            break
        trial_keep = [j for j in keep if j != i]
        base = solver.fields(edits.select(keep))
        trial = solver.fields(edits.select(trial_keep))
        diff = [np.mean(solver.tones(a) != solver.tones(b)) for a, b in zip(base, trial)]
        if max(diff) <= prune_fraction:
            keep = trial_keep
    return edits.select(keep)


def _records(keys: Sequence[KeySpec], lights: Sequence[np.ndarray], log: SolveLog, seconds: float) -> tuple[KeyRecord, ...]:
    """One record per key; the keys are solved together, so each holds the whole solve's steps and stages
    and an even share of its time."""
    return tuple(KeyRecord(name=k.name, light=L, iterations=log.iterations, seconds=seconds / len(keys),
                           converged=log.converged, stages=list(log.stages)) for k, L in zip(keys, lights))
