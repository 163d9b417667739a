"""The pixels a rig solve fits: every key's paintings at every pyramid level, as padded row groups.

A key's pixels at one level are the cared-for mesh pixels of all its paintings, downsampled by the
level's factor (``level_factors``: coarse first, the last level full size). The solve sees them as
``KeyData`` row groups (``fit._residual``): per key its own pixels, and, between neighbouring keys, the
pixels of both keys' paintings at the light halfway between them (``in_between``): those painted alike
with their tone (a shape painted at both keys is a target there too), the rest, at a tenth of the weight,
with the tone the painted shapes morphed halfway give them (``fit._morph``). Pixel counts are padded to a few bucket sizes (``bucket``) so that a problem
shape compiles once; the base field of each group holds ``n · L`` (shadowed pixels at −1 where the toon
casts shadows) and every locked edit, which the solve does not move.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Bool, Float, Int

from shadingrig.render import Camera, EditParams, GBuffer, gbuffer
from shadingrig.render.internal import as_params, edit_pushes
from shadingrig.rigs import Mesh, Rig, band_tones, rig_params
from shadingrig.rigs.internal import FORWARD_AXES, UP_AXES, blend_plan

from ._morph import halfway_guess
from ._problem import KeySpec, Painting
from ._residual import KeyData

PYRAMID_LEVELS = 3
"""Levels of the image pyramid (factors 4, 2, 1 where the image is large enough)."""
COARSE_MIN_PX = 48
"""The coarsest level keeps at least this many pixels a side (a smaller image gets fewer coarse levels)."""
MID_WEIGHT = 0.5
"""Care weight of the pixels painted alike at two neighbouring keys, at the light halfway between them."""
GUESS_WEIGHT = 0.1
"""Care weight of a halfway pixel the two keys paint differently (its tone ``fit._morph.halfway_guess``'s), as a
fraction of ``MID_WEIGHT``.

A guess, weighed as one. On ``benchmarks/between.py``'s 16 moving cases and the Suzanne stroke (128², per case
the worst held-out IoU of t = ¼, ½, ¾; 23 December 2026), against no rows there: at 0.1 drawn shapes median /
worst 0.899 / 0.838 → 0.909 / 0.863, the stroke kept 77 % → 91 %, model-made 0.863 / 0.837 → 0.863 / 0.838;
at 0.25 drawn 0.924 / 0.836 and model-made 0.832 / 0.799; at 1 drawn 0.912 / 0.860, model-made 0.827 / 0.742
(docs/fitter.md, "The in-between rows")."""


def level_factors(width: int, height: int, n_levels: int = PYRAMID_LEVELS) -> list[int]:
    """Downsampling factors per pyramid level (coarse first, last 1); the coarsest keeps ≥ ``COARSE_MIN_PX`` px."""
    out = []
    for lv in range(n_levels):
        f = 2 ** (n_levels - 1 - lv)
        while f > 1 and min(width, height) // f < COARSE_MIN_PX:
            f //= 2
        out.append(f)
    return out


BUCKET_MIN = 512
"""The smallest pixel bucket (``bucket``).

512, not 1024 as first chosen: at 128² a key's coarse levels (~620 mesh pixels) and its full-size working
set (a quarter of ~2500) were padded to 1024 rows, two fifths of them weightless, and a step's cost is its
rows (docs/fitter.md, "Compiling once")."""


def bucket(n: int, floor: int = BUCKET_MIN) -> int:
    """Pad counts to 2^k or 1.5·2^k (≥ ``floor``): few shapes, at most 1.5× padding (above the floor)."""
    # every distinct pixel count is a new XLA program (10-25 s to compile on 2 cores); these buckets keep a
    # whole fit, and fits of like images, on a handful of shapes at a cost of at most half a bucket of padding
    b = floor
    while True:
        if n <= b:
            return b
        if n <= b * 3 // 2:
            return b * 3 // 2
        b *= 2


def _downsample_labels(labels: Int[np.ndarray, "H W"], f: int, w: int, h: int) -> Int[np.ndarray, "h w"]:
    """Nearest sample of a label image at the coarse pixel centres."""
    # nearest, not a mode or mean: a label is a category, and the coarse G-buffer is traced at these centres
    if f == 1:
        return labels
    ys = np.minimum(((np.arange(h) + 0.5) * f).astype(int), labels.shape[0] - 1)
    xs = np.minimum(((np.arange(w) + 0.5) * f).astype(int), labels.shape[1] - 1)
    return labels[np.ix_(ys, xs)]


@dataclass(frozen=True)
class Level:
    """One pyramid level of one key: the cared-for pixels of all its paintings, and where they came from.

    ``index[j]``: painting ``j``'s ``(painting index, flat pixel indices, (H, W))`` at this level;
    ``gbufs``/``labels``: its G-buffer and downsampled labels there (the seeding reads them as images).
    """

    p: Float[np.ndarray, "N 3"]
    n: Float[np.ndarray, "N 3"]
    label: Int[np.ndarray, " N"]
    vis: Bool[np.ndarray, " N"] | None
    index: list[tuple[int, np.ndarray, tuple[int, int]]]
    gbufs: list[GBuffer]
    labels: list[np.ndarray]


def painting_gbuffer(mesh: Mesh, painting: Painting, f: int, backend: str, light, cache: dict) -> GBuffer:
    """The G-buffer of ``painting``'s camera downsampled by ``f`` (``light``: trace cast shadows towards it), traced
    once per painting name and factor (``cache``)."""
    cam = painting.camera
    ck = (painting.name, f)
    if ck not in cache:
        w, h = max(1, cam.width // f), max(1, cam.height // f)
        cache[ck] = gbuffer(painting.mesh_or(mesh), cam.with_size(w, h) if f > 1 else cam, backend=backend, light=light)
    return cache[ck]


def build_level(mesh: Mesh, key: KeySpec, f: int, backend: str, cast: bool, cache: dict) -> Level:
    """Key ``key``'s pixels at downsampling factor ``f`` (G-buffers traced once per painting and factor: ``cache``)."""
    ps, ns, ls, vs, index, gbs, labs = [], [], [], [], [], [], []
    for i, painting in enumerate(key.paintings):
        cam = painting.camera
        w, h = max(1, cam.width // f), max(1, cam.height // f)
        gb = painting_gbuffer(mesh, painting, f, backend, key.light if cast else None, cache)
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
    return Level(
        p=np.concatenate(ps), n=np.concatenate(ns), label=np.concatenate(ls).astype(np.int32),
        vis=np.concatenate(vs) if cast else None, index=index, gbufs=gbs, labels=labs,
    )


def key_levels(mesh: Mesh, key: KeySpec, backend: str, cast: bool, cache: dict) -> list[Level]:
    """Every pyramid level of one key (factors from its first painting's camera)."""
    cam = key.paintings[0].camera
    return [build_level(mesh, key, f, backend, cast, cache) for f in level_factors(cam.width, cam.height)]


def key_data(level: Level, light: Float[np.ndarray, " 3"], up: str, base_extra: Float[np.ndarray, " N"], nb: int,
             care: float | Float[np.ndarray, " N"] = 1.0) -> KeyData:
    """One row group's pixels at one level, padded to ``nb`` (no leading axis; ``partner`` set at solve time);
    ``care``: the pixels' care weight, one for all or one each."""
    n_real = len(level.p)
    pad = nb - n_real
    dt = jnp.result_type(float)
    base = level.n @ light
    if level.vis is not None:
        # a pixel in cast shadow starts below every threshold (n · L = −1): no edit can be asked to light it alone
        base = np.where(level.vis, base, -1.0)
    base = base + base_extra

    def padded(a, fill=0.0):
        width = [(0, pad)] + [(0, 0)] * (a.ndim - 1)
        return np.pad(a, width, constant_values=fill)

    weight = np.broadcast_to(np.asarray(care, np.float64), (n_real,))
    n_pad = padded(level.n)
    if pad:
        n_pad[n_real:] = (0.0, 0.0, 1.0)  # a unit normal keeps the model finite at padding (weight 0 drops it)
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


def stack_groups(per_group: Sequence[KeyData]) -> KeyData:
    """Row groups of one pixel count stacked on a leading axis (``partner`` left to the solve)."""
    fields = {f: jnp.stack([getattr(d, f) for d in per_group]) for f in KeyData._fields if f != "partner"}
    return KeyData(partner=None, **fields)  # type: ignore[arg-type]


def group_of(data: KeyData, k: int) -> KeyData:
    """Group ``k`` of stacked row groups, without the leading axis (no partner)."""
    return KeyData(*(None if f == "partner" else getattr(data, f)[k] for f in KeyData._fields))


# ------------------------------------------------------------------ locked edits
@dataclass(frozen=True)
class LockedEdits:
    """An ``init`` rig's locked edits: they keep their values, so every row group adds them to its base field.

    ``rig`` holds only those edits, played by light with MODEL.md's linear blend (``None``: none locked).
    """

    rig: Rig | None = None

    @staticmethod
    def of(init: Rig | None) -> LockedEdits:
        locked = tuple(e for e in (init.edits if init else ()) if e.locked)
        if not locked:
            return LockedEdits()
        return LockedEdits(init.replace(edits=locked, drive="light", interpolation="linear"))  # type: ignore[union-attr]

    @property
    def edits(self) -> tuple:
        return self.rig.edits if self.rig is not None else ()

    def at(self, light: Float[np.ndarray, " 3"]) -> EditParams | None:
        """The locked edits' parameters at ``light`` (``None`` when none is locked)."""
        return None if self.rig is None else as_params(rig_params(self.rig, light))


def locked_pushes(locked: EditParams | None, p: Float[np.ndarray, "N 3"], n: Float[np.ndarray, "N 3"],
                  light: Float[np.ndarray, " 3"], up: str) -> Float[np.ndarray, " N"]:
    """``Σ B`` of the locked edits at surface points ``p`` with normals ``n`` (0 where none is locked)."""
    if locked is None or len(p) == 0:
        return np.zeros(len(p))
    dt = jnp.result_type(float)
    b = edit_pushes(locked, jnp.asarray(p, dt), jnp.asarray(n, dt), jnp.asarray(light, dt),
                    jnp.asarray(UP_AXES[up], dt), jnp.asarray(FORWARD_AXES[up], dt), 0.0)  # the hard mask
    return np.asarray(jnp.sum(b, axis=0), dtype=np.float64)


def locked_field(locked: EditParams | None, level: Level, light: Float[np.ndarray, " 3"], up: str) -> Float[np.ndarray, " N"]:
    """``Σ B`` of the locked edits at the level's pixels (they stay fixed in the solve)."""
    return locked_pushes(locked, level.p, level.n, light, up)


# ------------------------------------------------------------------ between neighbouring keys
class Mid(NamedTuple):
    """Key ``k``'s in-between row group towards neighbour ``neighbour``: its pixels at every level, at ``light``,
    and their care weights per level (``MID_WEIGHT``, times ``GUESS_WEIGHT`` where the tone is a guess)."""

    neighbour: int
    levels: list[Level]
    light: Float[np.ndarray, " 3"]
    care: list[Float[np.ndarray, " N"]]


def _same_camera(a: Camera, b: Camera) -> bool:
    return (a.width, a.height, a.projection, a.fov, a.ortho_height) == (b.width, b.height, b.projection, b.fov, b.ortho_height) \
        and all(np.allclose(x, y, atol=1e-9) for x, y in ((a.position, b.position), (a.target, b.target), (a.up, b.up)))


def midway(lights: Sequence[np.ndarray], k: int, l: int) -> Float[np.ndarray, " 3"]:
    """The light halfway between keys ``k`` and ``l`` in MODEL.md's blend plane (weights ½, ½ there)."""
    plan = blend_plan(np.asarray(lights))
    c = np.asarray(plan["centre"])
    x = 0.5 * (np.asarray(plan["points"][k]) + np.asarray(plan["points"][l])) - c
    theta = float(np.linalg.norm(x))
    if theta < 1e-12:
        return c
    L = math.cos(theta) * c + math.sin(theta) * x / theta  # back from the plane to the sphere (gnomonic inverse)
    return L / np.linalg.norm(L)


def halfway_key(key_a: KeySpec, key_b: KeySpec, light: Float[np.ndarray, " 3"], plain) -> tuple[KeySpec, list[np.ndarray]] | None:
    """The pixels of two keys' paintings (of one camera) as a key at ``light`` halfway between them: those painted
    alike with their tone, the rest with ``fit._morph.halfway_guess``'s; and per painting which pixels are guesses.

    ``plain(painting, light)``: the plain toon's tones of that painting's view under ``light``. None if the keys
    share no camera.
    """
    paintings, guessed = [], []
    for pa in key_a.paintings:
        for pb in key_b.paintings:
            # only one camera's paintings compare pixel for pixel; the first match is enough
            # (and one posed mesh: a pixel of two poses is not one point of the surface)
            if _same_camera(pa.camera, pb.camera) and pa.labels.shape == pb.labels.shape and pa.mesh is pb.mesh:
                both = (pa.labels == pb.labels) & (pa.labels >= 0)
                guess = halfway_guess(pa.labels, pb.labels, plain(pa, key_a.light), plain(pa, key_b.light), plain(pa, light))
                labels = np.where(both, pa.labels, np.where((pa.labels >= 0) & (pb.labels >= 0), guess, -1))
                if (labels >= 0).any():
                    paintings.append(Painting(pa.name, pa.camera, labels.astype(pa.labels.dtype), pa.mesh))
                    guessed.append(~both & (labels >= 0))
                break
    if not paintings:
        return None
    return KeySpec(f"{key_a.name}~{key_b.name}", np.asarray(light, np.float64), tuple(paintings)), guessed


def _level_care(level: Level, f: int, guessed: Sequence[np.ndarray]) -> Float[np.ndarray, " N"]:
    """``MID_WEIGHT`` per pixel of ``level`` (downsampling factor ``f``), times ``GUESS_WEIGHT`` where its tone is a
    guess (``guessed``: per painting, at full size)."""
    parts = []
    for j, flat, (h, w) in level.index:
        parts.append(_downsample_labels(guessed[j].astype(np.int8), f, w, h).ravel()[flat] > 0)
    return np.where(np.concatenate(parts), MID_WEIGHT * GUESS_WEIGHT, MID_WEIGHT)


def in_between(mesh: Mesh, keys: Sequence[KeySpec], neighbours: Sequence[Sequence[tuple[int, float]]], n_levels: int,
               backend: str, cache: dict, thresholds: tuple[float, float | None], locked: LockedEdits = LockedEdits(),
               up: str = "Y") -> list[list[Mid]]:
    """Per key, a row group per neighbour: both keys' painted pixels at the light halfway between them
    (``halfway_key``: alike ones with their tone, the rest guessed; ``thresholds``: the toon's ``(τ_s, τ_h)``).

    The guess morphs what each painting changes against the toon the fit starts from: the plain toon with the
    ``locked`` edits (an ``init`` rig's, which every row group's base field holds), at each key's light and at
    the halfway light, so a locked edit plays between the keys as the rig plays it. Keys with no painting of a
    common camera, or whose halfway key has fewer pyramid levels than the keys (a smaller image), have none
    towards each other.
    """
    lights = [np.asarray(k.light, np.float64) for k in keys]

    def plain(painting: Painting, light) -> np.ndarray:
        # cast shadows are not traced here: in_between is only built for toons that cast none
        gb = painting_gbuffer(mesh, painting, 1, backend, None, cache)
        L = np.asarray(light, np.float64) / np.linalg.norm(light)
        s = gb.normal @ L
        m = gb.mask
        s[m] += locked_pushes(locked.at(L), gb.position[m], gb.normal[m], L, up)
        return np.where(m, band_tones(s, *thresholds), -1)

    out: list[list[Mid]] = [[] for _ in keys]
    for k, nb in enumerate(neighbours):
        for l, _ in nb:
            L = midway(lights, k, l)
            half = halfway_key(keys[k], keys[l], L, plain)
            if half is None:
                continue
            lvls = key_levels(mesh, half[0], backend, False, cache)
            if len(lvls) == n_levels and len(lvls[-1].p):
                cam = half[0].paintings[0].camera  # key_levels' factors
                care = [_level_care(lv, f, half[1]) for lv, f in zip(lvls, level_factors(cam.width, cam.height))]
                out[k].append(Mid(l, lvls, L, care))
    return out
