"""The rig solve: every key's numbers, key by key (Gauss-Seidel over the coupled problem), scored and seeded.

:class:`RigSolver` holds every key's pixels at every pyramid level (``fit._pyramid``), the neighbouring
keys and their coupling weights, the mesh's scale and the free parameters; its :meth:`RigSolver.solve`
runs an annealing schedule over :class:`~shadingrig.fit._values.EditSet` edits and keeps the best rig it
saw, :meth:`RigSolver.score` and :meth:`RigSolver.fields` judge a rig by the hard model, and
:meth:`RigSolver.seeds` places new edits on the regions still to paint (``fit._init``).

One stage solves key ``k``'s block with its neighbours held at their latest values: its own pixels,
its in-between row groups (blending its edits with each neighbour's, ``KeyData.partner``) and its
coupling rows (``fit._residual``). At full size on large keys a stage solves on a working set of the
pixels nearest the thresholds (:meth:`RigSolver.working_set`).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Float

from shadingrig.rigs import HIGHLIGHT, LIT, SHADOW, Mesh, ShadingRigError, Toon, band_tones

from ._init import View, group_regions, regions, seed_group
from ._params import Scale, anchor_frames, check_free, movable, pack, unpack
from ._problem import FitSettings, KeySpec, Progress
from ._pyramid import (MID_WEIGHT, Level, LockedEdits, Mid, bucket, group_of, in_between, key_data, key_levels, locked_field,
                       stack_groups)
from ._residual import Coupling, Fixed, KeyData, coupling_features
from ._shell import make_shell
from ._solve import Stage, StageResult, block_hard_field, hard_field, run_stage
from ._sweep import neighbour_pairs
from ._values import EditSet, EditValues, edit_params, from_edit_params, from_seeds, new_names, no_edits, stack_keys

WORKING_SET_MIN = 2048
"""Full-size stages on more pixels than this (at the key) solve on a working set (``RigSolver.working_set``).

2048, not 4096 as first chosen: a 128² painting of a bundled mesh has ~2700 mesh pixels, and its full-size
stages on a quarter of them take half the time for the same fits (docs/fitter.md, "The working set")."""
WORKING_SET_STEPS = 25
"""LM steps between two choices of the working set (a stage's steps are split into such rounds)."""


def edit_bucket(e: int) -> int:
    """Edit stacks are padded to 1, 2, 4, 8, … rows (padding rows inactive): a few shapes to compile."""
    b = 1
    while b < e:
        b *= 2
    return b


def neighbours(lights: Sequence[Float[np.ndarray, " 3"]]) -> list[list[tuple[int, float]]]:
    """Per key its neighbours in MODEL.md's blend and their coupling weights ``1 / Ω`` (radians)."""
    out: list[list[tuple[int, float]]] = [[] for _ in lights]
    if len(lights) < 2:
        return out
    for i, j in neighbour_pairs(np.asarray(lights)):
        # closer keys are held closer; the floor keeps two near-identical lights from a runaway weight
        w = 1.0 / max(math.acos(float(np.clip(lights[i] @ lights[j], -1.0, 1.0))), 1e-3)
        out[i].append((j, w))
        out[j].append((i, w))
    return out


def coupling_for(targets: Sequence[np.ndarray], weights: Sequence[float], shape: tuple[int, int]) -> Coupling:
    """The coupling rows of one key's block: its neighbours' features as targets, padded to 1, 2, 4, … rows."""
    q = max(1, len(targets))  # a key with no neighbour keeps one zero-weight row: one program for every key
    qb = edit_bucket(q)
    t = np.zeros((qb,) + shape)
    w = np.zeros(qb)
    for i, (ti, wi) in enumerate(zip(targets, weights)):
        t[i], w[i] = ti, wi
    dt = jnp.result_type(float)
    return Coupling(jnp.zeros(qb, jnp.int32), jnp.asarray(t, dt), jnp.asarray(w, dt))


_features = jax.jit(coupling_features, static_argnums=1)  # (raw, free, scale)
_unpack = jax.jit(unpack, static_argnums=3)  # (raw, fixed, anchor, free, scale): called eagerly, its vmap was traced at every call


class Start(NamedTuple):
    """What a solve of some edits starts from: the data it holds fixed, the raw numbers ``(K, E', P)`` of the
    edits padded to ``E' = edit_bucket(count)``, and ``count``, the real edits among them."""

    fixed: Fixed
    raw: Float[np.ndarray, "K E P"]
    count: int


@dataclass
class SolveLog:
    """What the solver did over a whole fit: LM steps, whether every stage converged, one row per stage."""

    iterations: int = 0
    converged: bool = True
    stages: list[dict[str, Any]] = field(default_factory=list)


class RigSolver:
    """Every key's pixels at every pyramid level, stacked; the solve, scoring and seeding of a rig.

    **Arguments:** ``mesh``, ``keys``, ``toon``, ``up`` and ``settings`` as ``fit_rig``'s; ``locked``: the
    ``init`` rig's locked edits (part of every base field); ``cache``: G-buffers by ``(painting, factor)``,
    shared with the caller (``fit_rig`` hands the full-size ones back); ``progress``: called with a
    ``"stage"`` event per stage.

    Raises ``ShadingRigError`` for a key with no painted pixel on the mesh.
    """

    def __init__(self, mesh: Mesh, keys: Sequence[KeySpec], toon: Toon, up: str = "Y", settings: FitSettings = FitSettings(),
                 *, locked: LockedEdits = LockedEdits(), cache: dict | None = None, progress: Progress | None = None):
        self.mesh, self.keys, self.toon, self.up, self.settings = mesh, keys, toon, up, settings
        self.locked, self.progress = locked, progress
        self.cache: dict = {} if cache is None else cache
        self.lights = [np.asarray(k.light, np.float64) for k in keys]
        self.n_keys = len(keys)
        cast = toon.cast_shadows
        self.levels: list[list[Level]] = [key_levels(mesh, k, settings.backend, cast, self.cache) for k in keys]  # [key][level]
        self.n_levels = len(self.levels[0])
        self.n_full = [len(lv[-1].p) for lv in self.levels]
        _check_painted(keys, self.n_full)
        self.neighbours = neighbours(self.lights)
        # under cast shadows every in-between light would need a shadow trace of its own, which the fitter
        # does not make: a toon that casts shadows fits its keys alone
        self.mids: list[list[Mid]] = (in_between(mesh, keys, self.neighbours, self.n_levels, settings.backend, self.cache,
                                                 (toon.shadow_threshold, toon.highlight_threshold), locked, up)
                                      if not cast and len(keys) > 1 else [[] for _ in keys])
        self.buckets = [bucket(max(len(lv[li].p) for lv in self.levels)) for li in range(self.n_levels)]
        self.data: list[KeyData] = self._keys_at_levels(self.buckets)  # [level]: every key's own group (leading K)
        self.blocks: list[list[KeyData]] = self._blocks(self.buckets)  # [level][key]: own group, then in-between
        self.pivot = np.asarray(mesh.centre, np.float64)
        dt = jnp.result_type(float)
        self.scale = Scale(jnp.asarray(self.pivot, dt), jnp.asarray(mesh.diagonal, dt), make_shell(mesh, self.pivot),
                           *map(float, settings.gain_range + settings.size_range + settings.shell_range))
        self.free = check_free(settings.free)
        self.tau_s = toon.shadow_threshold
        self.tau_h = toon.highlight_threshold
        self.log = SolveLog()
        self.held = False  # True for ``held_between``'s copy

    def _keys_at_levels(self, buckets: Sequence[int]) -> list[KeyData]:
        locked = [self.locked.at(L) for L in self.lights]
        return [stack_groups([key_data(lv[li], L, self.up, locked_field(lk, lv[li], L, self.up), buckets[li])
                              for lv, L, lk in zip(self.levels, self.lights, locked)])
                for li in range(self.n_levels)]

    def _blocks(self, buckets: Sequence[int]) -> list[list[KeyData]]:
        return [self._level_blocks(li, buckets[li]) for li in range(self.n_levels)]

    def _level_blocks(self, li: int, nb: int) -> list[KeyData]:
        """Every key's block at pyramid level ``li`` (pixel bucket ``nb``): its own group, then its in-between ones."""
        row = []
        for k in range(self.n_keys):
            groups = [group_of(self.data[li], k)]
            for mid in self.mids[k]:
                lvl = mid.levels[li]
                base = locked_field(self.locked.at(mid.light), lvl, mid.light, self.up)
                groups.append(key_data(lvl, mid.light, self.up, base, nb, care=mid.care[li]))
            # 2^k or 1.5·2^k groups (1, 2, 3, 4, 6, 8, …), padded with weightless copies: few block shapes
            # to compile, at most a third of a block's rows weightless (a power of two wasted up to half)
            pad = groups[0]._replace(weight=jnp.zeros_like(groups[0].weight))
            groups += [pad] * (bucket(len(groups), floor=1) - len(groups))
            row.append(stack_groups(groups))
        return row

    # ------------------------------------------------------------ edits <-> the solve's arrays
    def no_edits(self) -> EditSet:
        """An empty set of edits at these keys."""
        return EditSet(no_edits(self.n_keys), np.zeros((0, 3)), ())

    def start(self, edits: EditSet) -> Start:
        """The fixed data and raw start of a solve of ``edits`` (padded to an edit bucket with copies of the first)."""
        e = edits.count
        e_pad = edit_bucket(e)
        padded = edits.values.padded(e_pad)
        anchor = anchor_frames(np.concatenate([edits.anchors, np.repeat(edits.anchors[:1], e_pad - e, axis=0)]))
        dt = jnp.result_type(float)
        raw0 = np.stack([pack(padded.at(k), self.free, self.scale, anchor) for k in range(self.n_keys)])
        fixed = Fixed(
            params=edit_params(padded, self.pivot),
            active=jnp.asarray(np.arange(e_pad) < e, dt),
            anchor=jnp.asarray(anchor, dt),
            scale=self.scale,
            raw0=jnp.asarray(raw0, dt),
        )
        return Start(fixed, raw0, e)

    def values(self, raw: Float[np.ndarray, "K E P"], fixed: Fixed, count: int) -> EditValues:
        """The first ``count`` edits' values at every key, from raw numbers."""
        dt = jnp.result_type(float)
        per_key = []
        for k in range(self.n_keys):
            params_k = type(fixed.params)(*(x[k] for x in fixed.params))
            per_key.append(from_edit_params(_unpack(jnp.asarray(raw[k], dt), params_k, fixed.anchor, self.free, self.scale), count))
        return stack_keys(per_key)

    # ------------------------------------------------------------ scoring (the hard model)
    def key_fields(self, raw: Float[np.ndarray, "K E P"], fixed: Fixed) -> list[np.ndarray]:
        """The hard field at every key's full-size pixels, from raw numbers."""
        s = hard_field(raw, fixed, self.keys_data(fixed), self.free, self.tau_h is not None)
        return [s[k, : self.n_full[k]] for k in range(self.n_keys)]

    def fields(self, edits: EditSet) -> list[np.ndarray]:
        """The hard field at every key's full-size pixels."""
        if edits.count == 0:
            return [np.asarray(self.data[-1].base[k])[: self.n_full[k]] for k in range(self.n_keys)]
        fixed, raw0, _ = self.start(edits)
        return self.key_fields(raw0, fixed)

    def tones(self, s: np.ndarray) -> np.ndarray:
        """The toon's hard tones of field values ``s`` (no outline)."""
        return band_tones(s, self.tau_s, self.tau_h)

    def wrong_fractions(self, fields: Sequence[np.ndarray]) -> np.ndarray:
        """Per key, the fraction of cared-for full-size pixels whose hard tone is wrong."""
        return np.asarray([float(np.mean(self.tones(s) != lv[-1].label)) for s, lv in zip(fields, self.levels)])

    def score(self, edits: EditSet) -> float:
        """The mean over keys of the wrong fraction (every key counts alike, whatever its pixel count)."""
        return float(np.mean(self.wrong_fractions(self.fields(edits))))

    def score_raw(self, raw: Float[np.ndarray, "K E P"], fixed: Fixed) -> float:
        """Mean wrong fraction over the keys, plus half the mean over the in-between groups."""
        # the in-between pixels are inferred (painted alike at both keys, or guessed), not painted at that light: half
        # weight; every in-between pixel counts alike here, guessed or not (docs/fitter.md, "The in-between rows")
        keys = float(np.mean(self.wrong_fractions(self.key_fields(raw, fixed))))
        mids = self.mid_wrong(raw, fixed)
        return keys + (0.5 * float(np.mean(mids)) if mids else 0.0)

    def mid_tones(self, raw: Float[np.ndarray, "K E P"], fixed: Fixed) -> list[list[np.ndarray]]:
        """Per key, the hard tones the rig plays at each of its in-between row groups' full-size pixels (``Mid``)."""
        out: list[list[np.ndarray]] = []
        for k in range(self.n_keys):
            if not self.mids[k]:
                out.append([])
                continue
            d = self.block_data(raw, fixed, k, self.n_levels - 1)
            s = block_hard_field(raw[k : k + 1], self.block(fixed, k), d, self.free, self.tau_h is not None)
            out.append([self.tones(s[g, : len(mid.levels[-1].p)]) for g, mid in enumerate(self.mids[k], start=1)])
        return out

    def mid_wrong(self, raw: Float[np.ndarray, "K E P"], fixed: Fixed) -> list[float]:
        """The wrong fraction of every in-between row group (both keys' pixels halfway between them, ``Mid``)."""
        return [float(np.mean(t != mid.levels[-1].label))
                for mids, tones in zip(self.mids, self.mid_tones(raw, fixed)) for mid, t in zip(mids, tones)]

    def held_between(self, edits: EditSet) -> RigSolver:
        """This solver with its in-between rows holding what ``edits`` play there, for a solve that may refine the
        keys but not move the in-between (``fit._fit``'s polish).

        At full size, each halfway group's guessed pixels (those the two keys paint differently, ``Mid.care``
        below ``MID_WEIGHT``) take the tone ``edits`` play there and the full ``MID_WEIGHT``; the pixels painted
        alike keep their painted tone and weight, and the coarse levels are as they were. Everything else (the
        keys' levels, the log, the G-buffer cache) is this solver's own; this solver is left as it is.
        """
        if edits.count == 0 or not any(self.mids):
            return self
        fixed, raw, _ = self.start(edits)
        held = copy.copy(self)
        held.held = True
        held.mids = []
        for mids, tones in zip(self.mids, self.mid_tones(np.asarray(raw), fixed)):
            row = []
            for mid, t in zip(mids, tones):
                lv = mid.levels[-1]
                guessed = np.asarray(mid.care[-1]) < MID_WEIGHT
                label = np.where(guessed, t, lv.label).astype(lv.label.dtype)
                row.append(mid._replace(levels=[*mid.levels[:-1], dataclasses.replace(lv, label=label)],
                                        care=[*mid.care[:-1], np.full(len(label), MID_WEIGHT)]))
            held.mids.append(row)
        last = self.n_levels - 1  # only the full-size rows change: the coarse blocks are this solver's own
        held.blocks = [*self.blocks[:last], held._level_blocks(last, self.buckets[last])]
        return held

    # ------------------------------------------------------------ seeding
    def views(self, k: int, field: np.ndarray) -> list[View]:
        """Key ``k``'s paintings as images of the painted, current and field values (what the seeding reads)."""
        lv = self.levels[k][-1]
        cur = self.tones(field)
        out, start = [], 0
        for (i, flat, (h, w)), gb, lab in zip(lv.index, lv.gbufs, lv.labels):
            n = len(flat)
            cur_img = np.full(h * w, -1, np.int32)
            s_img = np.zeros(h * w)
            cur_img[flat] = cur[start : start + n]
            s_img[flat] = field[start : start + n]
            start += n
            out.append(View(label=lab, current=cur_img.reshape(h, w), field=s_img.reshape(h, w), gbuffer=gb))
        return out

    def seeds(self, edits: EditSet, max_new: int, taken: Sequence[str] = ()) -> EditSet:
        """Up to ``max_new`` new edits for the regions ``edits`` still leave to paint, matched across keys
        (``fit._init``), named ``edit_NN`` apart from ``taken`` and ``edits``' names."""
        if max_new <= 0:
            return self.no_edits()
        fields = self.fields(edits)
        per_key = []
        for k in range(self.n_keys):
            min_px = max(6, int(self.settings.min_region_fraction * self.n_full[k]))  # 6 px: below that, noise
            per_key.append(regions(self.views(k, fields[k]), self.tau_s, self.tau_h, min_px))
        groups = group_regions(per_key, self.lights, self.pivot)[:max_new]
        seeded = [seed_group(g, self.lights, self.pivot, self.mesh.diagonal, self.up) for g in groups]
        values = movable(from_seeds([rows for rows, _ in seeded], self.n_keys), self.free)
        anchors = np.asarray([anchor for _, anchor in seeded], np.float64).reshape(-1, 3)
        return EditSet(values, anchors, tuple(new_names(tuple(taken) + edits.names, len(seeded))))

    # ------------------------------------------------------------ one key's block
    def block(self, fixed: Fixed, k: int) -> Fixed:
        """Key ``k``'s block of the fixed data (leading axis 1)."""
        return fixed._replace(params=type(fixed.params)(*(x[k : k + 1] for x in fixed.params)), raw0=fixed.raw0[k : k + 1])

    def coupling(self, raw: Float[np.ndarray, "K E P"], k: int) -> Coupling:
        """Key ``k``'s coupling rows: its neighbours' current features as targets."""
        nb = self.neighbours[k]
        feats = np.asarray(_features(jnp.asarray(raw, jnp.result_type(float)), self.free, self.scale)) if nb else None
        return coupling_for([feats[j] for j, _ in nb] if nb else [], [w for _, w in nb], raw.shape[1:])

    def partners(self, raw: Float[np.ndarray, "K E P"], fixed: Fixed, k: int) -> tuple[Any, np.ndarray]:
        """Key ``k``'s block's row-group partners: its own start values for its own group (weight 1),
        each neighbour's current values for the groups halfway to it (weight ½), padding as its own."""
        dt = jnp.result_type(float)
        own = type(fixed.params)(*(x[k] for x in fixed.params))
        parts, ws = [own], [1.0]
        for mid in self.mids[k]:
            params_l = type(fixed.params)(*(x[mid.neighbour] for x in fixed.params))
            parts.append(_unpack(jnp.asarray(raw[mid.neighbour], dt), params_l, fixed.anchor, self.free, self.scale))
            ws.append(0.5)  # halfway: MODEL.md's blend gives each key weight ½ there
        g = self.blocks[0][k].w_self.shape[0]
        parts += [own] * (g - len(parts))
        ws += [1.0] * (g - len(ws))
        stacked = type(fixed.params)(*(jnp.stack(f) for f in zip(*parts)))
        return stacked, np.asarray(ws)

    def block_data(self, raw: Float[np.ndarray, "K E P"], fixed: Fixed, k: int, level: int) -> KeyData:
        """Key ``k``'s row groups at ``level``, its neighbours playing their values in ``raw``."""
        partner, ws = self.partners(raw, fixed, k)
        d = self.blocks[level][k]
        return d._replace(partner=partner, w_self=jnp.asarray(ws, d.base.dtype))

    def keys_data(self, fixed: Fixed) -> KeyData:
        """Every key's own pixels at full size, each key's edits playing its own values (for scoring)."""
        d = self.data[-1]
        return d._replace(partner=fixed.params, w_self=jnp.ones(self.n_keys, d.base.dtype))

    # ------------------------------------------------------------ the working set
    def uses_working_set(self, k: int) -> bool:
        """Whether key ``k``'s full-size stages solve on a working set (more than ``WORKING_SET_MIN`` pixels)."""
        return self.n_full[k] > WORKING_SET_MIN

    def working_set(self, data: KeyData, s: np.ndarray, k: int) -> KeyData:
        """The full-size pixels key ``k``'s block solves on: in each row group the ``M`` nearest the thresholds.

        A hinge pixel on the right side of its threshold by more than the margin has residual 0 and a
        zero Jacobian row: it costs the solve time and tells it nothing. Above ``WORKING_SET_MIN``
        pixels, a full-size stage therefore solves on the ``M = bucket(N / 4)`` pixels (``N`` the key's
        own) of each row group with the smallest signed distance ``d`` to their tone's band (wrong pixels
        first, then those nearest a threshold), ``d = y (S − τ_s)`` with ``y = −1`` painted shadow, ``+1``
        lit (and the highlight band's side with three tones); docs/fitter.md, "The working set", says why
        a quarter is enough. Weights are scaled by ``√(M_g / N_g)`` so each group's cost is its full
        problem's, pixel for pixel; every stage's result is still judged on all pixels.
        """
        picks = self.working_set_pixels(s, k)
        if picks is None:
            return data
        m = max(len(p) for p in picks)
        idx = np.stack([np.concatenate([p, np.full(m - len(p), p[0] if len(p) else 0)]) for p in picks])
        g_idx = np.arange(len(picks))[:, None]
        take = lambda a: a[g_idx, idx]  # noqa: E731
        w = np.asarray(take(data.weight)).copy()
        for g, p in enumerate(picks):
            w[g, len(p):] = 0.0  # a group with fewer pixels than M: the repeats that fill it weigh nothing
            n_g = self._group_count(k, g)
            if n_g:
                w[g] *= math.sqrt(len(p) / n_g)
        return data._replace(p=take(data.p), n=take(data.n), label=take(data.label), base=take(data.base),
                             weight=jnp.asarray(w, data.weight.dtype))

    def _group_count(self, k: int, g: int) -> int:
        if g == 0:
            return self.n_full[k]
        if g <= len(self.mids[k]):
            return len(self.mids[k][g - 1].levels[-1].p)
        return 0  # a padding group

    def _group_labels(self, k: int, g: int) -> np.ndarray:
        if g == 0:
            return self.levels[k][-1].label
        return self.mids[k][g - 1].levels[-1].label

    def working_set_pixels(self, s: np.ndarray, k: int) -> list[np.ndarray] | None:
        """Per row group of key ``k``'s block (field ``s (G, N)``), the indices (sorted) of its working set;
        ``None``: use every pixel."""
        if not self.uses_working_set(k):
            return None
        m = bucket(self.n_full[k] // 4)  # < n: n > 2048, so n // 4 ≥ 512 and bucket(n // 4) ≤ 1.5 n / 4
        out = []
        for g in range(s.shape[0]):
            n = self._group_count(k, g)
            if n == 0:
                out.append(np.zeros(0, np.int64))
                continue
            if n <= m:
                out.append(np.arange(n))
                continue
            pick = np.argpartition(self.band_distance(self._group_labels(k, g), s[g, :n]), m - 1)[:m]
            pick.sort()  # pixel order kept: the same pixels in another order would be another float sum
            out.append(pick)
        return out

    def band_distance(self, label: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Signed distance of each pixel's field ``s`` to its painted tone's band (< 0: wrong)."""
        d = np.where(label == SHADOW, self.tau_s - s, s - self.tau_s)
        if self.tau_h is not None:
            d = np.where(label == LIT, np.minimum(d, self.tau_h - s), d)
            d = np.where(label == HIGHLIGHT, s - self.tau_h, d)
        return d

    # ------------------------------------------------------------ stages
    def run_block(self, raw: Float[np.ndarray, "K E P"], fixed: Fixed, k: int, st: Stage, level: int) -> StageResult:
        """One stage of key ``k``'s block (neighbours held at ``raw``); at full size on a working set
        re-chosen every ``WORKING_SET_STEPS`` steps."""
        fixed_k, coupling = self.block(fixed, k), self.coupling(raw, k)
        data = self.block_data(raw, fixed, k, level)
        raw_k = raw[k : k + 1]
        if level < self.n_levels - 1 or not self.uses_working_set(k):
            return run_stage(raw_k, fixed_k, data, coupling, st, self.free, self.tau_s, self.tau_h)
        # the pixels near a threshold move as the edits do: re-choose them every few steps
        # rounds of WORKING_SET_STEPS, the last one what is left: a stage never runs more than its max_steps
        rounds = max(1, math.ceil(st.max_steps / WORKING_SET_STEPS))
        steps, secs = 0, 0.0
        for r in range(rounds):
            part = dataclasses.replace(st, max_steps=min(WORKING_SET_STEPS, st.max_steps - r * WORKING_SET_STEPS))
            s = block_hard_field(raw_k, fixed_k, data, self.free, self.tau_h is not None)
            res = run_stage(raw_k, fixed_k, self.working_set(data, s, k), coupling, part, self.free, self.tau_s, self.tau_h)
            steps, secs = steps + res.steps, secs + res.seconds
            if not np.isfinite(res.cost):
                break
            raw_k = res.raw
            if res.converged:
                break
        return StageResult(raw_k, res.converged, steps, res.cost, secs)

    def _sweep_keys(self, raw: Float[np.ndarray, "K E P"], fixed: Fixed, st: Stage, level: int) -> dict[str, Any]:
        """One stage over every key in order, each solved with its neighbours at their latest values
        (``raw`` is updated in place: Gauss-Seidel); returns the stage's steps, cost, seconds, convergence."""
        steps, secs, cost, ok = 0, 0.0, 0.0, True
        for k in range(self.n_keys):
            res = self.run_block(raw, fixed, k, st, level)
            raw[k] = res.raw[0]
            steps, secs, ok = steps + res.steps, secs + res.seconds, ok and res.converged
            cost += res.cost if np.isfinite(res.cost) else 0.0
        return {"steps": steps, "cost": cost, "seconds": secs, "converged": ok}

    def solve(self, edits: EditSet, stages: Sequence[Stage]) -> EditSet:
        """Run the stages from ``edits``; return them with the best values seen at full size.

        Each stage sweeps the keys in order, solving one key's numbers with its neighbours' held
        (their latest values: Gauss-Seidel). "Best" is the fewest wrong pixels of the hard model (the
        mean over keys, plus half the mean over the in-between groups): a soft, wide-margin stage can
        move a good start away from the answer, and it is not kept then.
        """
        if edits.count == 0:
            return edits
        fixed, raw, e = self.start(edits)
        raw = np.array(raw)
        best_raw, best = raw.copy(), self.score_raw(raw, fixed)
        for st in stages:
            level = min(st.level, self.n_levels - 1)  # a schedule may name a level past the pyramid: full size
            swept = self._sweep_keys(raw, fixed, st, level)
            self.log.iterations += swept["steps"]
            self.log.converged = self.log.converged and swept["converged"]
            score = self.score_raw(raw, fixed)
            if score < best:
                best_raw, best = raw.copy(), score
            self._record(st, level, e, swept, score)
        return edits.with_values(self.values(best_raw, fixed, e))

    def _record(self, st: Stage, level: int, e: int, swept: dict[str, Any], score: float) -> None:
        # "in_between": what the in-between rows scored against: the paintings and the guess, or (the polish)
        # the rig's own halfway tones, which it starts right on; the two stages' wrong fractions do not compare
        info = {"key": ", ".join(k.name for k in self.keys), "level": level, "edits": e, "margin": st.margin,
                "in_between": "held" if self.held else "painted",
                "steps": swept["steps"], "cost": swept["cost"], "wrong_px": int(round(score * float(np.mean(self.n_full)))),
                "wrong_fraction": round(score, 6), "seconds": round(swept["seconds"], 3)}
        self.log.stages.append(info)
        if self.progress:
            self.progress({"event": "stage", **info})


def _check_painted(keys: Sequence[KeySpec], n_full: Sequence[int]) -> None:
    for key, n in zip(keys, n_full):
        if n == 0:
            names = ", ".join(p.name for p in key.paintings)
            raise ShadingRigError(f"key {key.name!r} ({names}) has no painted pixel on the mesh")
