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
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Float, Int

from shadingrig.render._camera import Camera
from shadingrig.render._gbuffer import GBuffer, gbuffer
from shadingrig.rigs import Mesh
from shadingrig.render._model import EditParams, as_params, edit_pushes
from shadingrig.rigs import Edit, Key, Rig, Toon, rig_params
from shadingrig.rigs._errors import ShadingRigError
from shadingrig.rigs._lights import FORWARD_AXES, UP_AXES

from ._init import HIGHLIGHT, LIT, SHADOW, View, group_regions, regions, seed_group
from ._params import DEFAULT_FREE, GAIN_MAX, PARAM_NAMES, SIZE_MIN, Scale, anchor_frames, check_free, pack, params_to_numpy, unpack
from ._residual import Coupling, Fixed, KeyData, coupling_features
from ._shell import SHELL_MAX, SHELL_MIN, make_shell
from ._solve import (DEFAULT_SCHEDULE, Stage, StageResult, block_hard_field, enable_compilation_cache, firm_without_pyramid,
                     hard_field, run_stage)
from ._sweep import neighbour_pairs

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
    gain_range: tuple[float, float] = (0.0, GAIN_MAX)
    """The range of ``|G|`` the fit keeps every edit's gain in (the artist's limit; MODEL.md allows up to 4)."""
    size_range: tuple[float, float] = (SIZE_MIN, 1.0)
    """The range of ``size`` (units of π radians) the fit keeps every edit in."""
    shell_range: tuple[float, float] = (SHELL_MIN, SHELL_MAX)
    """The locator's distance out from the mesh's outer surface, in bounding-box diagonals (``fit._shell``)."""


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


WORKING_SET_MIN = 4096
"""Full-size stages on more pixels than this (at the largest key) solve on a working set (``_RigSolver._working_set``)."""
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


def _key_data(level: _Level, light: np.ndarray, up: str, base_extra: np.ndarray, nb: int, care: float = 1.0) -> KeyData:
    """One row group's pixels at one level, padded to ``nb`` (no leading axis; ``partner`` set at solve time)."""
    n_real = len(level.p)
    pad = nb - n_real
    dt = jnp.result_type(float)
    base = level.n @ light
    if level.vis is not None:
        base = np.where(level.vis, base, -1.0)
    base = base + base_extra

    def padded(a, fill=0.0):
        width = [(0, pad)] + [(0, 0)] * (a.ndim - 1)
        return np.pad(a, width, constant_values=fill)

    weight = np.full(n_real, float(care))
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
        partner=None,  # type: ignore[arg-type]
        w_self=jnp.asarray(1.0, dt),
    )


MID_WEIGHT = 0.5
"""Care weight of the pixels painted alike at two neighbouring keys, at the light halfway between them."""


def _same_camera(a: Camera, b: Camera) -> bool:
    return (a.width, a.height, a.projection, a.fov, a.ortho_height) == (b.width, b.height, b.projection, b.fov, b.ortho_height) \
        and all(np.allclose(x, y, atol=1e-9) for x, y in ((a.position, b.position), (a.target, b.target), (a.up, b.up)))


def _midway(lights: Sequence[np.ndarray], k: int, l: int) -> np.ndarray:
    """The light halfway between keys ``k`` and ``l`` in MODEL.md's blend plane (weights ½, ½ there)."""
    from shadingrig.rigs._blend import blend_plan

    plan = blend_plan(np.asarray(lights))
    c = np.asarray(plan["centre"])
    x = 0.5 * (np.asarray(plan["points"][k]) + np.asarray(plan["points"][l])) - c
    theta = float(np.linalg.norm(x))
    if theta < 1e-12:
        return c
    L = math.cos(theta) * c + math.sin(theta) * x / theta
    return L / np.linalg.norm(L)


def _agreement(key_a: KeySpec, key_b: KeySpec, light: np.ndarray) -> KeySpec | None:
    """The pixels painted alike under two keys (paintings of one camera), as a key at ``light``; None if none."""
    paintings = []
    for pa in key_a.paintings:
        for pb in key_b.paintings:
            if _same_camera(pa.camera, pb.camera) and pa.labels.shape == pb.labels.shape:
                both = (pa.labels == pb.labels) & (pa.labels >= 0)
                if both.any():
                    paintings.append(Painting(pa.name, pa.camera, np.where(both, pa.labels, -1).astype(pa.labels.dtype)))
                break
    if not paintings:
        return None
    return KeySpec(f"{key_a.name}~{key_b.name}", np.asarray(light, np.float64), tuple(paintings))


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


def _stack_keys(per_key: Sequence[KeyData]) -> KeyData:
    """Row groups of one pixel count stacked on a leading axis (``partner`` left to the solve)."""
    fields = {f: jnp.stack([getattr(d, f) for d in per_key]) for f in KeyData._fields if f != "partner"}
    return KeyData(partner=None, **fields)  # type: ignore[arg-type]


def _key_slice_one(data: KeyData, k: int) -> KeyData:
    """Key ``k``'s own group, without the leading axis."""
    return KeyData(*(None if f == "partner" else getattr(data, f)[k] for f in KeyData._fields))


Rows = list[list[dict[str, Any]]]
"""``rows[k][i]``: edit ``i``'s parameters (MODEL.md's names) at key ``k``."""


# --------------------------------------------------------------- the rig
def _neighbours(lights: Sequence[np.ndarray]) -> list[list[tuple[int, float]]]:
    """Per key its neighbours in MODEL.md's blend and their coupling weights ``1 / Ω`` (radians)."""
    out: list[list[tuple[int, float]]] = [[] for _ in lights]
    if len(lights) < 2:
        return out
    for i, j in neighbour_pairs(np.asarray(lights)):
        w = 1.0 / max(math.acos(float(np.clip(lights[i] @ lights[j], -1.0, 1.0))), 1e-3)
        out[i].append((j, w))
        out[j].append((i, w))
    return out


def _coupling_for(targets: Sequence[np.ndarray], weights: Sequence[float], shape: tuple[int, int]) -> Coupling:
    """The coupling rows of one key's block: its neighbours' features as targets, padded to 1, 2, 4, … rows."""
    q = max(1, len(targets))
    qb = 1
    while qb < q:
        qb *= 2
    t = np.zeros((qb,) + shape)
    w = np.zeros(qb)
    for i, (ti, wi) in enumerate(zip(targets, weights)):
        t[i], w[i] = ti, wi
    dt = jnp.result_type(float)
    return Coupling(jnp.zeros(qb, jnp.int32), jnp.asarray(t, dt), jnp.asarray(w, dt))


_features = jax.jit(coupling_features, static_argnums=1)


@dataclass
class _RigSolver:
    """Every key's pixels at every pyramid level, stacked; the solve, scoring and seeding of a rig."""

    mesh: Mesh
    keys: Sequence[KeySpec]
    toon: Toon
    up: str
    settings: FitSettings
    locked: list[list[dict[str, np.ndarray]]]  # per key, the locked edits' values there
    cache: dict
    progress: Progress | None
    locked_at: Callable[[np.ndarray], list[dict[str, np.ndarray]]] | None = None  # locked edits' values at any light

    def __post_init__(self) -> None:
        cast = self.toon.cast_shadows
        self.lights = [np.asarray(k.light, np.float64) for k in self.keys]
        self.levels: list[list[_Level]] = []  # [key][level]
        for key in self.keys:
            cam = key.paintings[0].camera
            factors = _level_factors(cam.width, cam.height)
            self.levels.append([_build_level(self.mesh, key, f, self.settings.backend, cast, self.cache) for f in factors])
        self.n_levels = len(self.levels[0])
        self.n_full = [len(lv[-1].p) for lv in self.levels]
        for key, n in zip(self.keys, self.n_full):
            if n == 0:
                names = ", ".join(p.name for p in key.paintings)
                raise ShadingRigError(f"key {key.name!r} ({names}) has no painted pixel on the mesh")
        self.data: list[KeyData] = []
        nbs = [_bucket(max(len(lv[li].p) for lv in self.levels)) for li in range(self.n_levels)]
        for li in range(self.n_levels):
            self.data.append(_stack_keys([
                _key_data(lv[li], L, self.up, _locked_field(lk, lv[li], L, self.up), nbs[li])
                for lv, L, lk in zip(self.levels, self.lights, self.locked)
            ]))
        # in-between row groups: per key, the pixels painted alike with each neighbour, halfway to it
        self.neighbours = _neighbours(self.lights)
        self.mids: list[list[tuple[int, list[_Level], np.ndarray]]] = [[] for _ in self.keys]
        if not cast and len(self.keys) > 1:
            for k, nb in enumerate(self.neighbours):
                for l, _ in nb:
                    L = _midway(self.lights, k, l)
                    agree = _agreement(self.keys[k], self.keys[l], L)
                    if agree is None:
                        continue
                    lvls = [_build_level(self.mesh, agree, f, self.settings.backend, False, self.cache)
                            for f in _level_factors(agree.paintings[0].camera.width, agree.paintings[0].camera.height)]
                    if len(lvls) == self.n_levels and len(lvls[-1].p):
                        self.mids[k].append((l, lvls, L))
        self.blocks: list[list[KeyData]] = []  # [level][key]: the key's own group, then its in-between groups
        for li in range(self.n_levels):
            row = []
            for k in range(self.K):
                groups = [_key_slice_one(self.data[li], k)]
                for l, lvls, L in self.mids[k]:
                    locked_mid = self.locked_at(L) if self.locked_at is not None else []
                    groups.append(_key_data(lvls[li], L, self.up, _locked_field(locked_mid, lvls[li], L, self.up), nbs[li],
                                            care=MID_WEIGHT))
                while len(groups) & (len(groups) - 1):
                    groups.append(groups[0]._replace(weight=jnp.zeros_like(groups[0].weight)))
                row.append(_stack_keys(groups))
            self.blocks.append(row)
        self.pivot = np.asarray(self.mesh.centre, np.float64)
        dt = jnp.result_type(float)
        self.scale = Scale(jnp.asarray(self.pivot, dt), jnp.asarray(self.mesh.diagonal, dt), make_shell(self.mesh, self.pivot),
                           *map(float, self.settings.gain_range + self.settings.size_range + self.settings.shell_range))
        self.free = check_free(self.settings.free)
        self.tau_s = self.toon.shadow_threshold
        self.tau_h = self.toon.highlight_threshold
        self.iterations = 0
        self.converged = True
        self.stages: list[dict[str, Any]] = []

    @property
    def K(self) -> int:
        return len(self.keys)

    # --- fixed data for a set of edit rows
    def _fixed(self, rows: Rows, anchors: Sequence[np.ndarray]) -> tuple[Fixed, np.ndarray, int]:
        e = len(anchors)
        e_pad = _edit_bucket(e)
        stacked = [_stack_rows(r, self.pivot, e_pad) for r in rows]
        per_key = {name: np.stack([s[name] for s in stacked]) for name in stacked[0]}
        anchor = anchor_frames(list(anchors) + [anchors[0]] * (e_pad - e))
        dt = jnp.result_type(float)
        raw0 = np.stack([pack(s, self.free, self.scale, anchor) for s in stacked])
        fixed = Fixed(
            params=as_params(per_key),
            active=jnp.asarray(np.arange(e_pad) < e, dt),
            anchor=jnp.asarray(anchor, dt),
            scale=self.scale,
            raw0=jnp.asarray(raw0, dt),
        )
        return fixed, raw0, e

    def _rows(self, raw: np.ndarray, fixed: Fixed, e: int) -> Rows:
        dt = jnp.result_type(float)
        out = []
        for k in range(self.K):
            params_k = type(fixed.params)(*(x[k] for x in fixed.params))
            p = params_to_numpy(unpack(jnp.asarray(raw[k], dt), params_k, fixed.anchor, self.free, self.scale))
            out.append(_rows_from_params(p, e))
        return out

    def _field_raw(self, raw: np.ndarray, fixed: Fixed) -> list[np.ndarray]:
        s = hard_field(raw, fixed, self._keys_data(fixed), self.free, self.tau_h is not None)
        return [s[k, : self.n_full[k]] for k in range(self.K)]

    def fields(self, rows: Rows, anchors: Sequence[np.ndarray]) -> list[np.ndarray]:
        """The hard field at every key's full-size pixels."""
        if not anchors:
            return [np.asarray(self.data[-1].base[k])[: self.n_full[k]] for k in range(self.K)]
        fixed, raw0, _ = self._fixed(rows, anchors)
        return self._field_raw(raw0, fixed)

    def wrong_fractions(self, fields: Sequence[np.ndarray]) -> np.ndarray:
        """Per key, the fraction of cared-for full-size pixels whose hard tone is wrong."""
        return np.asarray([
            float(np.mean(_hard_labels(s, self.tau_s, self.tau_h) != lv[-1].label)) for s, lv in zip(fields, self.levels)
        ])

    def score(self, rows: Rows, anchors: Sequence[np.ndarray]) -> float:
        """The mean over keys of the wrong fraction (every key counts alike)."""
        return float(np.mean(self.wrong_fractions(self.fields(rows, anchors))))

    def _score_raw(self, raw: np.ndarray, fixed: Fixed) -> float:
        """Mean wrong fraction over the keys, plus half the mean over the in-between groups."""
        keys = float(np.mean(self.wrong_fractions(self._field_raw(raw, fixed))))
        mids = self._mid_wrong(raw, fixed)
        return keys + (0.5 * float(np.mean(mids)) if mids else 0.0)

    def views(self, k: int, field: np.ndarray) -> list[View]:
        lv = self.levels[k][-1]
        cur = _hard_labels(field, self.tau_s, self.tau_h)
        out, start = [], 0
        for (i, flat, (h, w)), gb, lab in zip(lv.index, lv.gbufs, lv.labels):
            n = len(flat)
            cur_img = np.full(h * w, -1, np.int32)
            s_img = np.zeros(h * w)
            cur_img[flat] = cur[start : start + n]
            s_img[flat] = field[start : start + n]
            start += n
            out.append(View(label=lab, current=cur_img.reshape(h, w), field=s_img.reshape(h, w),
                            position=gb.position, normal=gb.normal, mask=gb.mask))
        return out

    def seeds(self, rows: Rows, anchors: Sequence[np.ndarray], max_new: int) -> tuple[Rows, list[np.ndarray]]:
        """New edits for the regions still to paint, matched across keys: ``(rows per key, anchors)``."""
        if max_new <= 0:
            return [[] for _ in range(self.K)], []
        fields = self.fields(rows, anchors)
        per_key = []
        for k in range(self.K):
            min_px = max(6, int(self.settings.min_region_fraction * self.n_full[k]))
            per_key.append(regions(self.views(k, fields[k]), self.tau_s, self.tau_h, min_px))
        groups = group_regions(per_key, self.lights, self.pivot)[:max_new]
        new_rows: Rows = [[] for _ in range(self.K)]
        new_anchors = []
        for g in groups:
            seeded, anchor = seed_group(g, self.lights, self.pivot, self.mesh.diagonal, self.up)
            for k in range(self.K):
                new_rows[k].append(seeded[k])
            new_anchors.append(anchor)
        return new_rows, new_anchors

    # --- the solve: key by key (Gauss-Seidel over the coupled problem)
    def _block(self, fixed: Fixed, k: int) -> Fixed:
        """Key ``k``'s block of the fixed data (leading axis 1)."""
        return fixed._replace(params=type(fixed.params)(*(x[k : k + 1] for x in fixed.params)), raw0=fixed.raw0[k : k + 1])

    def _coupling(self, raw: np.ndarray, k: int) -> Coupling:
        """Key ``k``'s coupling rows: its neighbours' current features as targets."""
        nb = self.neighbours[k]
        feats = np.asarray(_features(jnp.asarray(raw, jnp.result_type(float)), self.free)) if nb else None
        return _coupling_for([feats[j] for j, _ in nb] if nb else [], [w for _, w in nb], raw.shape[1:])

    def _partners(self, raw: np.ndarray, fixed: Fixed, k: int) -> tuple[Any, np.ndarray]:
        """Key ``k``'s block's row-group partners: its own start values for its own group (weight 1),
        each neighbour's current values for the groups halfway to it (weight ½), padding as its own."""
        dt = jnp.result_type(float)
        own = type(fixed.params)(*(x[k] for x in fixed.params))
        parts, ws = [own], [1.0]
        for l, _, _ in self.mids[k]:
            params_l = type(fixed.params)(*(x[l] for x in fixed.params))
            parts.append(unpack(jnp.asarray(raw[l], dt), params_l, fixed.anchor, self.free, self.scale))
            ws.append(0.5)
        g = self.blocks[0][k].w_self.shape[0]
        parts += [own] * (g - len(parts))
        ws += [1.0] * (g - len(ws))
        stacked = type(fixed.params)(*(jnp.stack(f) for f in zip(*parts)))
        return stacked, np.asarray(ws)

    def _block_data(self, raw: np.ndarray, fixed: Fixed, k: int, level: int) -> KeyData:
        partner, ws = self._partners(raw, fixed, k)
        d = self.blocks[level][k]
        return d._replace(partner=partner, w_self=jnp.asarray(ws, d.base.dtype))

    def _keys_data(self, fixed: Fixed) -> KeyData:
        """Every key's own pixels at full size, each key's edits playing its own values (for scoring)."""
        d = self.data[-1]
        return d._replace(partner=fixed.params, w_self=jnp.ones(self.K, d.base.dtype))

    def _mid_wrong(self, raw: np.ndarray, fixed: Fixed) -> list[float]:
        """The wrong fraction of every in-between row group (pixels painted alike at two keys, halfway between)."""
        out = []
        for k in range(self.K):
            if not self.mids[k]:
                continue
            d = self._block_data(raw, fixed, k, self.n_levels - 1)
            s = block_hard_field(raw[k : k + 1], self._block(fixed, k), d, self.free, self.tau_h is not None)
            for g, (_, lvls, _) in enumerate(self.mids[k], start=1):
                n = len(lvls[-1].p)
                out.append(float(np.mean(_hard_labels(s[g, :n], self.tau_s, self.tau_h) != lvls[-1].label)))
        return out

    def _working_set(self, data: KeyData, s: np.ndarray, k: int) -> KeyData:
        """The full-size pixels key ``k``'s block solves on: in each row group the ``M`` nearest the thresholds.

        A hinge pixel on the right side of its threshold by more than the margin has residual 0 and a
        zero Jacobian row: it costs the solve time and tells it nothing. Above ``WORKING_SET_MIN``
        pixels, a full-size stage therefore solves on the ``M = bucket(N / 4)`` pixels (``N`` the key's
        own) of each row group with the smallest signed distance ``d`` to their tone's band (wrong pixels
        first, then those nearest a threshold), ``d = y (S − τ_s)`` with ``y = −1`` painted shadow, ``+1``
        lit (and the highlight band's side with three tones). Near an answer 3–18 % of the pixels have
        ``d < 0.1`` (measured on model cases at 256²), so the quarter nearest covers every pixel a stage
        can flip. Weights are scaled by ``√(M_g / N_g)`` so each group's cost is its full problem's, pixel
        for pixel; every stage's result is still judged on all pixels.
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
            w[g, len(p):] = 0.0
            n_g = self._group_count(k, g)
            if n_g:
                w[g] *= math.sqrt(len(p) / n_g)
        return data._replace(p=take(data.p), n=take(data.n), label=take(data.label), base=take(data.base),
                             weight=jnp.asarray(w, data.weight.dtype))

    def _group_count(self, k: int, g: int) -> int:
        if g == 0:
            return self.n_full[k]
        if g <= len(self.mids[k]):
            return len(self.mids[k][g - 1][1][-1].p)
        return 0

    def _group_labels(self, k: int, g: int) -> np.ndarray:
        if g == 0:
            return self.levels[k][-1].label
        return self.mids[k][g - 1][1][-1].label

    def uses_working_set(self, k: int) -> bool:
        """Whether key ``k``'s full-size stages solve on a working set (more than ``WORKING_SET_MIN`` pixels)."""
        return self.n_full[k] > WORKING_SET_MIN

    def working_set_pixels(self, s: np.ndarray, k: int) -> list[np.ndarray] | None:
        """Per row group of key ``k``'s block (field ``s (G, N)``), the indices (sorted) of its working set;
        ``None``: use every pixel."""
        if not self.uses_working_set(k):
            return None
        m = _bucket(self.n_full[k] // 4)  # < n: bucket(m) ≤ 1.5 m for m ≥ 1024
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
            pick.sort()
            out.append(pick)
        return out

    def band_distance(self, label: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Signed distance of each pixel's field ``s`` to its painted tone's band (< 0: wrong)."""
        d = np.where(label == SHADOW, self.tau_s - s, s - self.tau_s)
        if self.tau_h is not None:
            d = np.where(label == LIT, np.minimum(d, self.tau_h - s), d)
            d = np.where(label == HIGHLIGHT, s - self.tau_h, d)
        return d

    def _run(self, raw: np.ndarray, fixed: Fixed, k: int, st: Stage, level: int) -> StageResult:
        """One stage of key ``k``'s block (neighbours held at ``raw``); at full size on a working set
        re-chosen every ``WORKING_SET_STEPS`` steps."""
        fixed_k, coupling = self._block(fixed, k), self._coupling(raw, k)
        data = self._block_data(raw, fixed, k, level)
        raw_k = raw[k : k + 1]
        if level < self.n_levels - 1 or not self.uses_working_set(k):
            return run_stage(raw_k, fixed_k, data, coupling, st, self.free, self.tau_s, self.tau_h)
        rounds = max(1, math.ceil(st.max_steps / WORKING_SET_STEPS))
        part = dataclasses.replace(st, max_steps=WORKING_SET_STEPS)
        steps, secs = 0, 0.0
        for _ in range(rounds):
            s = block_hard_field(raw_k, fixed_k, data, self.free, self.tau_h is not None)
            res = run_stage(raw_k, fixed_k, self._working_set(data, s, k), coupling, part, self.free, self.tau_s, self.tau_h)
            steps, secs = steps + res.steps, secs + res.seconds
            if not np.isfinite(res.cost):
                break
            raw_k = res.raw
            if res.converged:
                break
        return StageResult(raw_k, res.converged, steps, res.cost, secs)

    def solve(self, rows: Rows, anchors: Sequence[np.ndarray], stages: Sequence[Stage]) -> Rows:
        """Run the stages from ``rows``; return the best rig seen at full size.

        Each stage sweeps the keys in order, solving one key's numbers with its neighbours' held
        (their latest values: Gauss-Seidel). "Best" is the fewest wrong pixels of the hard model (the
        mean over keys, plus half the mean over the in-between groups): a soft, wide-margin stage can
        move a good start away from the answer, and it is not kept then.
        """
        if not anchors:
            return rows
        fixed, raw, e = self._fixed(rows, anchors)
        raw = np.array(raw)
        best_raw, best = raw.copy(), self._score_raw(raw, fixed)
        for st in stages:
            level = min(st.level, self.n_levels - 1)
            steps, secs, cost, ok = 0, 0.0, 0.0, True
            for k in range(self.K):
                res = self._run(raw, fixed, k, st, level)
                raw[k] = res.raw[0]
                steps, secs, ok = steps + res.steps, secs + res.seconds, ok and res.converged
                cost += res.cost if np.isfinite(res.cost) else 0.0
            self.iterations += steps
            self.converged = self.converged and ok
            score = self._score_raw(raw, fixed)
            if score < best:
                best_raw, best = raw.copy(), score
            info = {"key": ", ".join(k.name for k in self.keys), "level": level, "edits": e, "margin": st.margin, "steps": steps,
                    "cost": cost, "wrong_px": int(round(score * float(np.mean(self.n_full)))),
                    "wrong_fraction": round(score, 6), "seconds": round(secs, 3)}
            self.stages.append(info)
            if self.progress:
                self.progress({"event": "stage", **info})
        return self._rows(best_raw, fixed, e)


def _key_slice(data: KeyData, k: int) -> KeyData:
    """Key ``k``'s own pixels with a leading axis of 1 (padded to the stack's bucket; no partner)."""
    return KeyData(*(None if f == "partner" else getattr(data, f)[k : k + 1] for f in KeyData._fields))


def _select(rows: Rows, keep: Sequence[int]) -> Rows:
    return [[r[j] for j in keep] for r in rows]


def _add(rows: Rows, new: Rows) -> Rows:
    return [a + b for a, b in zip(rows, new)]


def _direction(p: np.ndarray, pivot: np.ndarray) -> np.ndarray:
    v = np.asarray(p, np.float64) - pivot
    return v / max(float(np.linalg.norm(v)), 1e-12)


def _unwrap_rotation(rot: float, ref: float) -> float:
    """The representative of ``rot`` (± multiples of 360°) nearest to ``ref``."""
    return rot + 360.0 * round((ref - rot) / 360.0)


def _unwrap_rows(rows: Rows, lights: Sequence[np.ndarray]) -> Rows:
    """Rotations unwrapped key to key along the blend's neighbour pairs (breadth first from key 0)."""
    out = [[dict(r) for r in rk] for rk in rows]
    if len(rows) < 2:
        return out
    pairs = neighbour_pairs(np.asarray(lights))
    seen, queue = {0}, [0]
    while queue:
        k = queue.pop(0)
        for a, b in pairs:
            for here, there in ((a, b), (b, a)):
                if here == k and there not in seen:
                    for r_new, r_ref in zip(out[there], out[k]):
                        r_new["rotation"] = _unwrap_rotation(float(r_new["rotation"]), float(r_ref["rotation"]))
                    seen.add(there)
                    queue.append(there)
    return out


MERGE_ANGLE_DEG = 12.0
"""Two edits of one sign whose locators are within this angle (from the pivot) at every key are tried as one."""


def _similar_pairs(rows: Rows, pivot: np.ndarray) -> list[tuple[int, int]]:
    """Pairs ``(keep, drop)`` of same-sign edits whose locators stay within ``MERGE_ANGLE_DEG`` at every key;
    the weaker (smaller Σ |gain| · size²) is the one to drop."""
    e = len(rows[0])
    cos_max = math.cos(math.radians(MERGE_ANGLE_DEG))
    out = []
    for i in range(e):
        for j in range(i + 1, e):
            if any(np.sign(rk[i]["gain"]) != np.sign(rk[j]["gain"]) for rk in rows):
                continue
            if all(_direction(rk[i]["position"], pivot) @ _direction(rk[j]["position"], pivot) >= cos_max for rk in rows):
                wi = sum(abs(rk[i]["gain"]) * rk[i]["size"] ** 2 for rk in rows)
                wj = sum(abs(rk[j]["gain"]) * rk[j]["size"] ** 2 for rk in rows)
                out.append((i, j) if wi >= wj else (j, i))
    return out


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
    lights = [np.asarray(k.light, np.float64) for k in keys]
    if len(lights) > 1:
        from shadingrig.rigs._blend import blend_plan

        try:
            blend_plan(np.asarray(lights))
        except ValueError as e:
            raise ShadingRigError(f"the keyframes' lights cannot make one rig: {e}") from None
    cache: dict = {}
    locked_edits = [e for e in (init.edits if init else ()) if e.locked]
    free_init = [e for e in (init.edits if init else ()) if not e.locked]

    def at_lights(edits: Sequence[Edit]) -> list[dict[str, np.ndarray]]:
        out = []
        for L in lights:
            rp = rig_params(init.replace(edits=tuple(edits), drive="light", interpolation="linear"), L)  # type: ignore[union-attr]
            out.append({k: rp[k] for k in rp})
        return out

    def locked_at(L: np.ndarray) -> list[dict[str, np.ndarray]]:
        if not locked_edits:
            return []
        rp = rig_params(init.replace(edits=tuple(locked_edits), drive="light", interpolation="linear"), L)  # type: ignore[union-attr]
        return [{k: v[i] for k, v in rp.items()} for i in range(len(locked_edits))]

    locked = [locked_at(L) for L in lights]
    if progress:
        progress({"event": "key", "key": ", ".join(k.name for k in keys), "index": 0, "of": 1, "warm_start": None,
                  "keys": [k.name for k in keys]})
    rs = _RigSolver(mesh, keys, toon, up, settings, locked, cache, progress, locked_at)
    budget = settings.max_edits - len(locked_edits)

    if free_init:
        rows = [_rows_from_params(rp, len(free_init)) for rp in at_lights(free_init)]
        anchors = [_direction(np.mean([rk[i]["position"] for rk in rows], axis=0), rs.pivot) for i in range(len(free_init))]
        for i in range(len(free_init)):  # one sign per edit: the sign where it is strongest
            g = np.asarray([rk[i]["gain"] for rk in rows])
            sign = 1.0 if g[np.argmax(np.abs(g))] >= 0 else -1.0
            for rk in rows:
                rk[i]["gain"] = sign * max(abs(rk[i]["gain"]), 0.02) if rk[i]["gain"] * sign > 0 else sign * 0.02
        names = [e.name for e in free_init]
    else:
        rows, anchors = rs.seeds([[] for _ in keys], [], budget)
        names = _new_names([e.name for e in locked_edits], len(anchors))
    cam = keys[0].paintings[0].camera
    schedule = firm_without_pyramid(settings.schedule, _level_factors(cam.width, cam.height))
    rows = rs.solve(rows, anchors, schedule)

    for _ in range(settings.reseed_rounds):
        room = budget - len(anchors)
        before = rs.score(rows, anchors)
        if room <= 0 or before < 0.002:
            break
        new_rows, new_anchors = rs.seeds(rows, anchors, min(room, 2))
        if not new_anchors:
            break
        trial = rs.solve(_add(rows, new_rows), anchors + new_anchors, schedule[-3:])
        if rs.score(trial, anchors + new_anchors) >= before:
            break
        names += _new_names(names + [e.name for e in locked_edits], len(new_anchors))
        rows, anchors = trial, anchors + new_anchors

    # merge edits that do the same thing: drop the weaker of a similar pair, re-solve, keep if no worse
    tried: set[tuple[str, str]] = set()
    for _ in range(3):
        cands = [(i, j) for i, j in _similar_pairs(rows, rs.pivot) if (names[i], names[j]) not in tried]
        if not cands or len(anchors) <= 1:
            break
        i, j = cands[0]
        tried.add((names[i], names[j]))
        keep = [x for x in range(len(anchors)) if x != j]
        before = rs.score(rows, anchors)
        trial = rs.solve(_select(rows, keep), [anchors[x] for x in keep], schedule[-1:])
        if rs.score(trial, [anchors[x] for x in keep]) <= before + 0.0005:
            rows, anchors, names = trial, [anchors[x] for x in keep], [names[x] for x in keep]

    # prune edits that do nothing at any key
    keep = list(range(len(anchors)))
    for i in reversed(range(len(anchors))):
        if len(keep) <= 1:
            break
        trial_keep = [j for j in keep if j != i]
        base = rs.fields(_select(rows, keep), [anchors[j] for j in keep])
        trial = rs.fields(_select(rows, trial_keep), [anchors[j] for j in trial_keep])
        diff = [np.mean(_hard_labels(a, rs.tau_s, rs.tau_h) != _hard_labels(b, rs.tau_s, rs.tau_h)) for a, b in zip(base, trial)]
        if max(diff) <= settings.prune_fraction:
            keep = trial_keep
    rows = _unwrap_rows(_select(rows, keep), lights)
    names = [names[j] for j in keep]
    rig = _build_rig(mesh, keys, toon, up, names, rows, locked_edits, name)
    seconds = time.perf_counter() - t0
    records = tuple(
        KeyRecord(name=k.name, light=L, iterations=rs.iterations, seconds=seconds / len(keys), converged=rs.converged,
                  stages=list(rs.stages))
        for k, L in zip(keys, lights)
    )
    full = {p.name: cache[(p.name, 1)] for k in keys for p in k.paintings if (p.name, 1) in cache}
    return FitOutcome(rig=rig, records=records, gbuffers=full)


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


def _build_rig(mesh, keys, toon, up, names, rows: Rows, locked_edits, name) -> Rig:
    """The output rig: the fitted values stored as they are at every key (the linear blend plays them there)."""
    lights = [np.asarray(k.light, np.float64) for k in keys]
    edits = []
    for j, edit_name in enumerate(names):
        ks = []
        for ki, key in enumerate(keys):
            r = rows[ki][j]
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
        edits.append(Edit(name=edit_name, keys=tuple(ks)))
    return Rig(
        edits=tuple(locked_edits) + tuple(edits),
        pivot=tuple(float(x) for x in mesh.centre),
        mesh_path=str(mesh.path) if getattr(mesh, "path", None) else None,
        mesh_sha256=getattr(mesh, "sha256", None),
        up=up,  # type: ignore[arg-type]
        toon=toon,
        interpolation="linear",
        name=name,
    )
