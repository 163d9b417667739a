"""Fitting a rig to paintings: keys in order, edits seeded, solved, re-seeded and pruned.

``fit_rig`` is the library entry: a mesh, keys (a light and the paintings
made under it, each with its camera) and the toon block in; a ``Rig`` and
per-key records out. The job file, targets, report and command line are
layers over it (``fit._run``).

Keys are solved one after another: the first from the painting's own
initialisation (``fit._init``), each next one warm-started from the nearest
already-solved light, its rotations unwrapped to the short way round. The
same edits (same names) carry through every key; an edit added for one key
gets gain 0 at the keys solved before it. ``κ`` is the smallest for which
every key dominates at its own light (MODEL.md).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import jax.numpy as jnp
import numpy as np
from jaxtyping import Float, Int

from shadingrig.render._camera import Camera
from shadingrig.render._gbuffer import GBuffer, gbuffer
from shadingrig.render._mesh import Mesh
from shadingrig.render._model import EditParams, as_params, edit_pushes
from shadingrig.rigs import Edit, Key, Rig, Toon, kappa_for_keys, rig_params
from shadingrig.rigs._errors import ShadingRigError
from shadingrig.rigs._lights import FORWARD_AXES, UP_AXES

from ._init import HIGHLIGHT, LIT, SHADOW, View, seed_edits
from ._params import DEFAULT_FREE, PARAM_NAMES, Scale, check_free, pack, params_to_numpy, unpack
from ._residual import Fixed, KeyData
from ._solve import DEFAULT_SCHEDULE, Stage, StageResult, enable_compilation_cache, hard_field, run_stage

Progress = Callable[[dict[str, Any]], None]


@dataclass(frozen=True)
class Painting:
    """One painted keyframe: its name, its camera and its tones (−1 where not cared for)."""

    name: str
    camera: Camera
    labels: Int[np.ndarray, "H W"]


@dataclass(frozen=True)
class KeySpec:
    """One key: a light (unit, rig space) and every painting made under it."""

    name: str
    light: Float[np.ndarray, " 3"]
    paintings: tuple[Painting, ...]
    frame: float | None = None


@dataclass(frozen=True)
class FitSettings:
    """Solver settings (the job file's ``fit`` block)."""

    max_edits: int = 8
    free: tuple[str, ...] = DEFAULT_FREE
    backend: str = "mitsuba"
    schedule: tuple[Stage, ...] = DEFAULT_SCHEDULE
    reseed_rounds: int = 3
    min_region_fraction: float = 0.002
    prune_fraction: float = 0.0005
    seed: int = 0


@dataclass
class KeyRecord:
    """What the fit did at one key (times in seconds)."""

    name: str
    light: np.ndarray
    iterations: int = 0
    seconds: float = 0.0
    converged: bool = True
    stages: list[dict[str, Any]] = field(default_factory=list)
    warm_start: str | None = None


@dataclass(frozen=True)
class FitOutcome:
    rig: Rig
    records: tuple[KeyRecord, ...]
    gbuffers: dict[str, GBuffer]
    """Full-size G-buffers by painting name (for scoring and reports)."""


# ------------------------------------------------------------------ helpers
def _level_factors(width: int, height: int, n_levels: int = 3) -> list[int]:
    """Downsampling factors per pyramid level (coarse first, last 1); the coarsest keeps ≥ 48 px."""
    out = []
    for lv in range(n_levels):
        f = 2 ** (n_levels - 1 - lv)
        while f > 1 and min(width, height) // f < 48:
            f //= 2
        out.append(f)
    return out


def _downsample_labels(labels: np.ndarray, f: int, w: int, h: int) -> np.ndarray:
    """Nearest sample of a label image at the coarse pixel centres."""
    if f == 1:
        return labels
    ys = np.minimum(((np.arange(h) + 0.5) * f).astype(int), labels.shape[0] - 1)
    xs = np.minimum(((np.arange(w) + 0.5) * f).astype(int), labels.shape[1] - 1)
    return labels[np.ix_(ys, xs)]


def _bucket(n: int) -> int:
    """Pad pixel counts to 2^k or 1.5·2^k (≥ 1024): few shapes, at most 1.5× padding."""
    b = 1024
    while True:
        if n <= b:
            return b
        if n <= b * 3 // 2:
            return b * 3 // 2
        b *= 2


WARM_FIRST_STAGE = 2
"""A warm-started key's short solve starts at this stage of the schedule (``_solve_warm``)."""
WORKING_SET_MIN = 4096
"""Full-size stages on more pixels than this solve on a working set (``_KeySolver._working_set``)."""
WORKING_SET_STEPS = 25
"""LM steps between two choices of the working set (a stage's steps are split into such rounds)."""


def _edit_bucket(e: int) -> int:
    b = 1
    while b < e:
        b *= 2
    return b


@dataclass
class _Level:
    """One pyramid level of one key: pixels of all paintings, and where they came from."""

    p: np.ndarray
    n: np.ndarray
    label: np.ndarray
    vis: np.ndarray | None
    index: list[tuple[int, np.ndarray, tuple[int, int]]]  # (painting i, flat pixel indices, (H, W))
    gbufs: list[GBuffer]
    labels: list[np.ndarray]


def _build_level(mesh: Mesh, key: KeySpec, f: int, backend: str, cast: bool, cache: dict) -> _Level:
    ps, ns, ls, vs, index, gbs, labs = [], [], [], [], [], [], []
    for i, painting in enumerate(key.paintings):
        cam = painting.camera
        w, h = max(1, cam.width // f), max(1, cam.height // f)
        ck = (painting.name, f)
        if ck not in cache:
            cache[ck] = gbuffer(mesh, cam.with_size(w, h) if f > 1 else cam, backend=backend, light=key.light if cast else None)
        gb = cache[ck]
        lab = _downsample_labels(painting.labels, f, w, h)
        sel = gb.mask & (lab >= 0)
        flat = np.flatnonzero(sel.ravel())
        ps.append(gb.position.reshape(-1, 3)[flat])
        ns.append(gb.normal.reshape(-1, 3)[flat])
        ls.append(lab.ravel()[flat])
        if cast:
            vs.append(gb.visible.reshape(-1)[flat])
        index.append((i, flat, (h, w)))
        gbs.append(gb)
        labs.append(lab)
    return _Level(
        p=np.concatenate(ps), n=np.concatenate(ns), label=np.concatenate(ls).astype(np.int32),
        vis=np.concatenate(vs) if cast else None, index=index, gbufs=gbs, labels=labs,
    )


def _key_data(level: _Level, light: np.ndarray, up: str, base_extra: np.ndarray) -> KeyData:
    n_real = len(level.p)
    nb = _bucket(n_real)
    pad = nb - n_real
    dt = jnp.result_type(float)
    base = level.n @ light
    if level.vis is not None:
        base = np.where(level.vis, base, -1.0)
    base = base + base_extra

    def padded(a, fill=0.0):
        width = [(0, pad)] + [(0, 0)] * (a.ndim - 1)
        return np.pad(a, width, constant_values=fill)

    weight = np.ones(n_real)
    n_pad = padded(level.n)
    if pad:
        n_pad[n_real:] = (0.0, 0.0, 1.0)
    return KeyData(
        p=jnp.asarray(padded(level.p), dt),
        n=jnp.asarray(n_pad, dt),
        label=jnp.asarray(padded(level.label, 1), jnp.int32),
        weight=jnp.asarray(padded(weight), dt),
        base=jnp.asarray(padded(base), dt),
        light=jnp.asarray(light, dt),
        up=jnp.asarray(UP_AXES[up], dt),
        forward=jnp.asarray(FORWARD_AXES[up], dt),
    )


def _locked_field(locked: Sequence[dict[str, np.ndarray]], level: _Level, light: np.ndarray, up: str) -> np.ndarray:
    """``Σ B`` of the locked edits at the level's pixels (they stay fixed in the solve)."""
    if not locked or len(level.p) == 0:
        return np.zeros(len(level.p))
    stacked = {k: np.stack([e[k] for e in locked]) for k in locked[0]}
    dt = jnp.result_type(float)
    b = edit_pushes(as_params(stacked), jnp.asarray(level.p, dt), jnp.asarray(level.n, dt), jnp.asarray(light, dt),
                    jnp.asarray(UP_AXES[up], dt), jnp.asarray(FORWARD_AXES[up], dt))
    return np.asarray(jnp.sum(b, axis=0), dtype=np.float64)


def _hard_labels(s: np.ndarray, tau_s: float, tau_h: float | None) -> np.ndarray:
    t = np.where(s <= tau_s, 0, 1)
    if tau_h is not None:
        t = np.where(s > tau_h, 2, t)
    return t


def _stack_rows(rows: Sequence[dict[str, Any]], pivot: np.ndarray, e_pad: int) -> dict[str, np.ndarray]:
    """Stack edit parameter dicts into arrays, padding with copies of the first row."""
    if not rows:
        raise ValueError("no edits to stack")
    full = list(rows) + [rows[0]] * (e_pad - len(rows))
    out = {name: np.asarray([np.asarray(r[name], np.float64) for r in full]) for name in PARAM_NAMES}
    out["pivot"] = np.tile(np.asarray(pivot, np.float64), (e_pad, 1))
    out["projection"] = np.zeros(e_pad)
    return out


def _rows_from_params(p: dict[str, np.ndarray], count: int) -> list[dict[str, Any]]:
    return [{name: (p[name][i].copy() if name == "position" else float(p[name][i])) for name in PARAM_NAMES} for i in range(count)]


# --------------------------------------------------------------- per key
@dataclass
class _KeySolver:
    mesh: Mesh
    key: KeySpec
    toon: Toon
    up: str
    settings: FitSettings
    locked: list[dict[str, np.ndarray]]
    cache: dict
    progress: Progress | None

    def __post_init__(self) -> None:
        cam = self.key.paintings[0].camera
        self.factors = _level_factors(cam.width, cam.height)
        cast = self.toon.cast_shadows
        self.levels = [_build_level(self.mesh, self.key, f, self.settings.backend, cast, self.cache) for f in self.factors]
        self.data = [
            _key_data(lv, self.key.light, self.up, _locked_field(self.locked, lv, self.key.light, self.up)) for lv in self.levels
        ]
        self.pivot = np.asarray(self.mesh.centre, np.float64)
        self.scale = Scale(jnp.asarray(self.pivot, jnp.result_type(float)), jnp.asarray(self.mesh.diagonal, jnp.result_type(float)))
        self.free = check_free(self.settings.free)
        self.tau_s = self.toon.shadow_threshold
        self.tau_h = self.toon.highlight_threshold
        self.n_full = len(self.levels[-1].p)
        if self.n_full == 0:
            names = ", ".join(p.name for p in self.key.paintings)
            raise ShadingRigError(f"key {self.key.name!r} ({names}) has no painted pixel on the mesh")

    # --- fixed data for a set of edit rows
    def _fixed(self, rows: list[dict[str, Any]]) -> tuple[Fixed, np.ndarray, int]:
        e = len(rows)
        e_pad = _edit_bucket(e)
        stacked = _stack_rows(rows, self.pivot, e_pad)
        dt = jnp.result_type(float)
        raw0 = pack(stacked, self.free, self.scale)
        fixed = Fixed(
            params=as_params(stacked),
            active=jnp.asarray(np.arange(e_pad) < e, dt),
            scale=self.scale,
            raw0=jnp.asarray(raw0, dt),
        )
        return fixed, raw0, e

    def _rows(self, raw: np.ndarray, fixed: Fixed, e: int) -> list[dict[str, Any]]:
        p = params_to_numpy(unpack(jnp.asarray(raw, jnp.result_type(float)), fixed.params, self.free, self.scale))
        return _rows_from_params(p, e)

    def field_full(self, rows: list[dict[str, Any]]) -> np.ndarray:
        data = self.data[-1]
        if not rows:
            return np.asarray(data.base)[: self.n_full]
        fixed, raw0, _ = self._fixed(rows)
        return hard_field(raw0, fixed, data, self.free, self.tau_h is not None)[: self.n_full]

    def wrong_fraction(self, rows: list[dict[str, Any]]) -> float:
        s = self.field_full(rows)
        return float(np.mean(_hard_labels(s, self.tau_s, self.tau_h) != self.levels[-1].label))

    def views(self, rows: list[dict[str, Any]]) -> list[View]:
        s = self.field_full(rows)
        lv = self.levels[-1]
        cur = _hard_labels(s, self.tau_s, self.tau_h)
        out, start = [], 0
        for (i, flat, (h, w)), gb, lab in zip(lv.index, lv.gbufs, lv.labels):
            k = len(flat)
            cur_img = np.full(h * w, -1, np.int32)
            s_img = np.zeros(h * w)
            cur_img[flat] = cur[start : start + k]
            s_img[flat] = s[start : start + k]
            start += k
            out.append(View(label=lab, current=cur_img.reshape(h, w), field=s_img.reshape(h, w),
                            position=gb.position, normal=gb.normal, mask=gb.mask))
        return out

    def seeds(self, rows: list[dict[str, Any]], max_new: int) -> list[dict[str, Any]]:
        min_px = max(6, int(self.settings.min_region_fraction * self.n_full))
        return seed_edits(self.views(rows), self.tau_s, self.tau_h, self.pivot, self.mesh.diagonal, self.up, max_new, min_px)

    def _wrong_raw(self, raw: np.ndarray, fixed: Fixed) -> int:
        """Cared-for full-size pixels whose hard tone is wrong, for a raw array."""
        s = hard_field(raw, fixed, self.data[-1], self.free, self.tau_h is not None)[: self.n_full]
        return int(np.sum(_hard_labels(s, self.tau_s, self.tau_h) != self.levels[-1].label))

    def _working_set(self, raw: np.ndarray, fixed: Fixed) -> KeyData:
        """The full-size pixels a stage solves on: all of them, or the ``K`` nearest the thresholds.

        A hinge pixel on the right side of its threshold by more than the margin has residual 0 and a
        zero Jacobian row: it costs the solve time and tells it nothing. Above ``WORKING_SET_MIN``
        pixels, a full-size stage therefore solves on the ``K = bucket(N / 4)`` pixels with the
        smallest signed distance ``d`` to their tone's band (wrong pixels first, then those nearest a
        threshold), ``d = y (S − τ_s)`` with ``y = −1`` painted shadow, ``+1`` lit (and the highlight
        band's side with three tones). Near an answer 3–18 % of the pixels have ``d < 0.1``
        (measured on model cases at 256²), so the quarter nearest covers every pixel a stage can flip.
        Weights are scaled by ``√(K / N)`` so the cost is the full problem's, pixel for pixel; every
        stage's result is still judged on all pixels (``_wrong_raw``).
        """
        data = self.data[-1]
        pick = self.working_set_pixels(raw, fixed)
        if pick is None:
            return data
        take = lambda a: a[pick]  # noqa: E731
        return data._replace(
            p=take(data.p), n=take(data.n), label=take(data.label), base=take(data.base),
            weight=take(data.weight) * np.float32(math.sqrt(len(pick) / self.n_full)),
        )

    @property
    def uses_working_set(self) -> bool:
        """Whether full-size stages solve on a working set (more than ``WORKING_SET_MIN`` pixels)."""
        return self.n_full > WORKING_SET_MIN

    def working_set_pixels(self, raw: np.ndarray, fixed: Fixed) -> np.ndarray | None:
        """Indices (sorted) of the full-size pixels of the working set; ``None``: use them all."""
        if not self.uses_working_set:
            return None
        n = self.n_full
        k = _bucket(n // 4)  # < n: bucket(m) ≤ 1.5 m for m ≥ 1024
        s = hard_field(raw, fixed, self.data[-1], self.free, self.tau_h is not None)[:n]
        pick = np.argpartition(self.band_distance(s), k - 1)[:k]
        pick.sort()
        return pick

    def band_distance(self, s: np.ndarray) -> np.ndarray:
        """Signed distance of each full-size pixel's field to its painted tone's band (< 0: wrong)."""
        label = self.levels[-1].label
        d = np.where(label == SHADOW, self.tau_s - s, s - self.tau_s)
        if self.tau_h is not None:
            d = np.where(label == LIT, np.minimum(d, self.tau_h - s), d)
            d = np.where(label == HIGHLIGHT, s - self.tau_h, d)
        return d

    def _run(self, raw: np.ndarray, fixed: Fixed, st: Stage, level: int) -> StageResult:
        """One stage; at full size on a working set re-chosen every ``WORKING_SET_STEPS`` LM steps."""
        if level < len(self.data) - 1 or not self.uses_working_set:
            return run_stage(raw, fixed, self.data[level], st, self.free, self.tau_s, self.tau_h)
        rounds = max(1, math.ceil(st.max_steps / WORKING_SET_STEPS))
        part = dataclasses.replace(st, max_steps=WORKING_SET_STEPS)
        steps, secs = 0, 0.0
        for _ in range(rounds):
            res = run_stage(raw, fixed, self._working_set(raw, fixed), part, self.free, self.tau_s, self.tau_h)
            steps, secs = steps + res.steps, secs + res.seconds
            if not np.isfinite(res.cost):
                break
            raw = res.raw
            if res.converged:
                break
        return StageResult(raw, res.converged, steps, res.cost, secs)

    def solve(self, rows: list[dict[str, Any]], stages: Sequence[Stage], record: KeyRecord) -> list[dict[str, Any]]:
        """Run the stages from ``rows``; return the best parameters seen at full size.

        "Best" is the fewest wrong pixels of the hard model: a soft, wide-margin
        stage can move a good start away from the answer, and it is not kept then.
        """
        if not rows:
            return rows
        fixed, raw, e = self._fixed(rows)
        best_raw, best_wrong = raw, self._wrong_raw(raw, fixed)
        for st in stages:
            level = min(st.level, len(self.data) - 1)
            res = self._run(raw, fixed, st, level)
            raw = res.raw
            record.iterations += res.steps
            record.converged = record.converged and res.converged
            wrong = self._wrong_raw(raw, fixed)
            if wrong < best_wrong:
                best_raw, best_wrong = raw, wrong
            info = {"key": self.key.name, "level": level, "edits": e, "margin": st.margin, "steps": res.steps,
                    "cost": res.cost, "wrong_px": wrong, "seconds": round(res.seconds, 3)}
            record.stages.append(info)
            if self.progress:
                self.progress({"event": "stage", **info})
        return self._rows(best_raw, fixed, e)


def _solve_warm(ks: _KeySolver, rows: list[dict[str, Any]], settings: FitSettings, rec: KeyRecord) -> list[dict[str, Any]]:
    """A key warm-started from a solved neighbour: the firm stages alone, and the whole schedule; the better.

    From a neighbour's answer the soft, wide first stages can pull a good start apart (and not always
    back) or free it from the neighbour's local minimum: neither wins every time (quality sweep at
    128²: firm stages alone raised the multi-key cases 0.959–0.986 → 0.980–0.995 and dropped one to
    0.898), so both run and the fewer wrong pixels at full size win.
    """
    firm = ks.solve(rows, settings.schedule[WARM_FIRST_STAGE:], rec)
    whole = ks.solve(rows, settings.schedule, rec)
    return firm if ks.wrong_fraction(firm) <= ks.wrong_fraction(whole) else whole


def _unwrap_rotation(rot: float, ref: float) -> float:
    """The representative of ``rot`` (± multiples of 360°) nearest to ``ref``."""
    return rot + 360.0 * round((ref - rot) / 360.0)


def _solve_order(lights: Sequence[np.ndarray]) -> list[tuple[int, int | None]]:
    """(key, warm-start key) pairs: key 0 first, then the unsolved key nearest to any solved one."""
    order: list[tuple[int, int | None]] = [(0, None)]
    solved = {0}
    while len(solved) < len(lights):
        best = max(
            ((float(lights[i] @ lights[j]), i, j) for i in range(len(lights)) if i not in solved for j in solved),
        )
        order.append((best[1], best[2]))
        solved.add(best[1])
    return order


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
    """Solve for the edits whose toon shading under each key's light reproduces its paintings.

    **Arguments:**

    - ``mesh``: the mesh (rig space).
    - ``keys``: one per distinct light, each with its paintings.
    - ``toon``: the toon bands (thresholds, colours) of the rig to fit.
    - ``settings``: ``max_edits``, free parameters, G-buffer backend, schedule.
    - ``init``: start from this rig's edits (evaluated at each key's light)
      instead of seeding; its edits marked ``locked`` keep their values.
    - ``progress``: called with a dict per event (``"key"``, ``"stage"``).

    **Returns:** a ``FitOutcome`` with the hard-model ``Rig`` and per-key records.
    """
    if not keys:
        raise ShadingRigError("nothing to fit: the job has no keyframes")
    enable_compilation_cache()
    lights = [np.asarray(k.light, np.float64) for k in keys]
    cache: dict = {}
    locked_edits = [e for e in (init.edits if init else ()) if e.locked]
    free_init = [e for e in (init.edits if init else ()) if not e.locked]
    max_new_total = max(0, settings.max_edits - len(free_init) - len(locked_edits))

    def locked_at(light: np.ndarray) -> list[dict[str, np.ndarray]]:
        if not locked_edits:
            return []
        rp = rig_params(init.replace(edits=tuple(locked_edits), drive="light"), light)  # type: ignore[union-attr]
        return [{k: rp[k][i] for k in rp} for i in range(len(locked_edits))]

    names: list[str] = [e.name for e in free_init]
    solved: dict[int, list[dict[str, Any]]] = {}
    records: dict[int, KeyRecord] = {}
    solvers: dict[int, _KeySolver] = {}

    for ki, warm in _solve_order(lights):
        key = keys[ki]
        t0 = time.perf_counter()
        rec = KeyRecord(name=key.name, light=lights[ki], warm_start=None if warm is None else keys[warm].name)
        if progress:
            progress({"event": "key", "key": key.name, "index": ki, "of": len(keys), "warm_start": rec.warm_start})
        ks = _KeySolver(mesh, key, toon, up, settings, locked_at(lights[ki]), cache, progress)
        solvers[ki] = ks
        if init is not None and free_init:
            # the given rig at this key's light; edits added since get the nearest solved key's values
            rp = rig_params(init.replace(edits=tuple(free_init), drive="light"), lights[ki])
            rows = _rows_from_params(rp, len(free_init))
            if warm is not None:
                rows += [dict(r) for r in solved[warm][len(free_init):]]
        elif warm is not None:
            rows = [dict(r) for r in solved[warm]]
        else:
            rows = []
        if not rows:
            new = ks.seeds(rows, max_new_total)
            rows = new
            names += _new_names(names + [e.name for e in locked_edits], len(new))
            for other in solved.values():
                other += [dict(r, gain=0.0) for r in new]
        if warm is None:
            rows = ks.solve(rows, settings.schedule, rec)
        else:
            rows = _solve_warm(ks, rows, settings, rec)
        for _ in range(settings.reseed_rounds):
            room = settings.max_edits - len(locked_edits) - len(rows)
            if room <= 0 or ks.wrong_fraction(rows) < 0.002:
                break
            new = ks.seeds(rows, min(room, 2))
            if not new:
                break
            before = ks.wrong_fraction(rows)
            trial = ks.solve(rows + new, settings.schedule[-3:], rec)
            if ks.wrong_fraction(trial) >= before:
                break
            names += _new_names(names + [e.name for e in locked_edits], len(new))
            for other in solved.values():
                other += [dict(r, gain=0.0) for r in new]
            rows = trial
        if warm is not None:
            for r, rw in zip(rows, solved[warm]):
                r["rotation"] = _unwrap_rotation(float(r["rotation"]), float(rw["rotation"]))
        solved[ki] = rows
        rec.seconds = time.perf_counter() - t0
        records[ki] = rec

    # prune edits that do nothing at any key
    keep = list(range(len(names)))
    for i in reversed(range(len(names))):
        if len(keep) <= 1:
            break
        trial_keep = [j for j in keep if j != i]
        harmless = True
        for ki, ks in solvers.items():
            base_rows = [solved[ki][j] for j in keep]
            trial_rows = [solved[ki][j] for j in trial_keep]
            diff = np.mean(
                _hard_labels(ks.field_full(base_rows), ks.tau_s, ks.tau_h)
                != _hard_labels(ks.field_full(trial_rows), ks.tau_s, ks.tau_h)
            )
            if diff > settings.prune_fraction:
                harmless = False
                break
        if harmless:
            keep = trial_keep
    rig = _build_rig(mesh, keys, toon, up, names, solved, keep, locked_edits, name,
                     init.kappa if init is not None else None)
    full = {p.name: cache[(p.name, 1)] for k in keys for p in k.paintings if (p.name, 1) in cache}
    return FitOutcome(rig=rig, records=tuple(records[i] for i in range(len(keys))), gbuffers=full)


BOUNDS: dict[str, tuple[float, float]] = {
    "gain": (-4.0, 4.0),
    "size": (1e-4, 1.0),
    "bend": (-1.0, 1.0),
    "bulge": (-1.0, 1.0),
    "anisotropy": (0.0, 0.98),
    "sharpness": (0.0, 1.0),
    "radius": (1e-9, np.inf),
    "normal_smoothing": (0.0, 1.0),
}


def reproduce_at_keys(rows: list[dict[str, Any]], lights: np.ndarray, kappa: float) -> list[dict[str, Any]]:
    """Key values whose blend reproduces ``rows`` (the values fitted at each key) at every key's light.

    With ``W_kj = w_j(L_k)`` (MODEL.md's weights, ``W_kk ≥ 0.99``), the rig at
    ``L_k`` evaluates ``Σ_j W_kj P_j``; solving ``W P = P_fit`` makes that the
    fitted ``P_fit(L_k)`` exactly, instead of a 1 % blend of the neighbours.
    Values are then clipped into MODEL.md's ranges.
    """
    from shadingrig.rigs import key_weights

    if len(rows) <= 1:
        return [dict(r) for r in rows]
    w = key_weights(lights, lights, kappa)
    out = [dict(r) for r in rows]
    for name in PARAM_NAMES:
        vals = np.asarray([np.asarray(r[name], np.float64) for r in rows])
        solved = np.linalg.solve(w, vals.reshape(len(rows), -1)).reshape(vals.shape)
        if name in BOUNDS:
            solved = np.clip(solved, *BOUNDS[name])
        for k in range(len(rows)):
            out[k][name] = solved[k] if name == "position" else float(solved[k])
    return out


def _new_names(taken: Sequence[str], count: int) -> list[str]:
    """``count`` names ``edit_NN`` that none of ``taken`` has."""
    out: list[str] = []
    i = 0
    while len(out) < count:
        n = f"edit_{i:02d}"
        if n not in taken and n not in out:
            out.append(n)
        i += 1
    return out


def _distinct_lights(lights: Sequence[np.ndarray], eps: float = 1e-6) -> np.ndarray:
    out: list[np.ndarray] = []
    for L in lights:
        if all(np.linalg.norm(L - o) >= eps for o in out):
            out.append(np.asarray(L, np.float64))
    return np.asarray(out).reshape(-1, 3)


def rig_kappa(key_lights: Sequence[np.ndarray], locked_edits: Sequence[Edit], init_kappa: float | None) -> float:
    """MODEL.md's κ for the output rig: the smallest for which every key of every edit (the job's keys and
    the locked edits' own) dominates at its own light; never below the given rig's κ when a locked edit
    has several keys, so that the locked edit blends as it did in the given rig."""
    lights = list(key_lights) + [np.asarray(k.light, np.float64) for e in locked_edits for k in e.keys]
    kappa = kappa_for_keys(_distinct_lights(lights))
    if init_kappa is not None and any(len(e.keys) > 1 for e in locked_edits):
        kappa = max(kappa, float(init_kappa))
    return kappa


def _build_rig(mesh, keys, toon, up, names, solved, keep, locked_edits, name, init_kappa=None) -> Rig:
    lights = [np.asarray(k.light, np.float64) for k in keys]
    kappa = rig_kappa(lights, locked_edits, init_kappa)
    per_edit = {j: reproduce_at_keys([solved[ki][j] for ki in range(len(keys))], np.asarray(lights), kappa) for j in keep}
    edits = []
    for j in keep:
        ks = []
        for ki, key in enumerate(keys):
            r = per_edit[j][ki]
            ks.append(
                Key(
                    light=tuple(float(x) for x in lights[ki]),
                    position=tuple(float(x) for x in np.asarray(r["position"])),
                    gain=float(r["gain"]),
                    size=float(r["size"]),
                    rotation=float(r["rotation"]),
                    bend=float(r["bend"]),
                    bulge=float(r["bulge"]),
                    anisotropy=float(r["anisotropy"]),
                    sharpness=float(r["sharpness"]),
                    radius=float(r["radius"]),
                    normal_smoothing=float(r["normal_smoothing"]),
                    frame=key.frame,
                )
            )
        edits.append(Edit(name=names[j], keys=tuple(ks)))
    return Rig(
        edits=tuple(locked_edits) + tuple(edits),
        pivot=tuple(float(x) for x in mesh.centre),
        mesh_path=str(mesh.path) if getattr(mesh, "path", None) else None,
        mesh_sha256=getattr(mesh, "sha256", None),
        up=up,  # type: ignore[arg-type]
        toon=toon,
        kappa=kappa,
        name=name,
    )
