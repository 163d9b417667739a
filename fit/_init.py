"""Initialisation from the painting: one edit per region where the painting disagrees.

The same routine seeds the first edits (disagreement with the plain toon
shading) and re-seeds later ones (disagreement with the current fit):

1. Regions: connected components (4-connected, per view) of cared-for mesh
   pixels whose painted tone differs from the current tone, split into
   "needs light" (painted lit or highlight over a darker current tone) and
   "needs shadow" (the reverse). Regions smaller than ``min_pixels`` are noise.
2. One edit per region, largest first, up to the cap:

   - locator: on the ray from the pivot through the region's centroid ``c``,
     a quarter of the bounding-box diagonal outside it,
     ``p_e = p_o + (|c − p_o| + D/4) · normalize(c − p_o)`` (the mean normal
     where ``c`` sits on the pivot), so the edit's axis passes through ``c``;
   - shape: the region's points in the edit's lit-sphere coordinates
     ``q = (θ / r) (d_x, d_y)`` (radians); the principal axes of ``q`` give the
     rotation and the anisotropy ``α = 1 − λ``, ``λ = std_short / std_long``;
     the 90th percentile of ``|q|`` gives the size,
     ``σ = q₉₀ √λ / (0.8 π)``;
   - gain: the sign of the region (+ needs light) times the field's distance
     to the threshold over the region (90th percentile) plus 0.25, in [0.3, 3.5];
   - sharpness ``SEED_SHARPNESS`` (0.05, all but round), where the solver can move it; bend, bulge
     and the rest at the table's defaults.

Across keys (``group_regions``): the regions of every key are matched, so
that one painted shape seeds one edit carried through the keys where it is
painted. Two regions of different keys match when they need the same sign,
and their directions from the pivot (centroid) are within ``MATCH_ANGLE_DEG``;
pairs are joined nearest first, a group holding at most one region per key.
A group's edit is seeded from its region at each of its keys; at the other
keys it starts as the nearest key's seed with a faint gain of its own sign
(``FADE_GAIN``): an edit that exists at some keys fades with the light there.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from jaxtyping import Float, Int
from scipy import ndimage

from shadingrig.render import GBuffer
from shadingrig.rigs import HIGHLIGHT, KEY_DEFAULTS, KEY_PARAMS, LIT, SHADOW
from shadingrig.rigs.internal import FORWARD_AXES, UP_AXES


@dataclass(frozen=True)
class View:
    """One painting of a key as images: what the seeding reads.

    ``label``: painted tones (−1 not cared for); ``current``: the tones of the
    current model (plain toon or the fit so far); ``field``: its ``S``;
    ``gbuffer``: the painting's G-buffer at that size (positions, normals and the mesh mask are read).
    """

    label: Int[np.ndarray, "H W"]
    current: Int[np.ndarray, "H W"]
    field: Float[np.ndarray, "H W"]
    gbuffer: GBuffer


@dataclass(frozen=True)
class Region:
    sign: int  # +1 needs light, −1 needs shadow
    points: Float[np.ndarray, "M 3"]
    normals: Float[np.ndarray, "M 3"]
    field: Float[np.ndarray, " M"]
    threshold: float

    @property
    def area(self) -> int:
        return len(self.points)


def disagreement_components(label: np.ndarray, current: np.ndarray, cared: np.ndarray, min_pixels: int
                            ) -> list[tuple[int, np.ndarray]]:
    """The connected components (4-neighbour) of the cared-for pixels painted brighter (sign +1) and darker
    (−1) than ``current`` shows, of at least ``min_pixels`` pixels: ``(sign, mask)`` pairs, brighter
    first, each in component order."""
    out = []
    for sign, sel in ((+1, cared & (label > current)), (-1, cared & (label < current))):
        lab, count = ndimage.label(sel)
        if count == 0:
            continue
        sizes = np.bincount(lab.ravel())
        out += [(sign, lab == k) for k in np.nonzero(sizes >= min_pixels)[0] if k != 0]
    return out


def regions(
    views: Sequence[View],
    tau_s: float,
    tau_h: float | None,
    min_pixels: int,
) -> list[Region]:
    """Connected regions of disagreement over all views, largest first."""
    out: list[Region] = []
    for v in views:
        cared = v.gbuffer.mask & (v.label >= 0)
        for sign, m in disagreement_components(v.label, v.current, cared, min_pixels):
            # the threshold the region must cross: τ_h where it needs highlight over lit
            thr = tau_s
            if tau_h is not None:
                painted = v.label[m]
                current = v.current[m]
                if sign > 0 and np.median(painted) == HIGHLIGHT and np.median(current) >= LIT:
                    thr = tau_h
                if sign < 0 and np.median(painted) == LIT and np.median(current) == HIGHLIGHT:
                    thr = tau_h
            out.append(Region(sign, v.gbuffer.position[m].astype(np.float64), v.gbuffer.normal[m].astype(np.float64),
                              v.field[m].astype(np.float64), thr))
    out.sort(key=lambda r: -r.area)
    return out


def _frame(z: np.ndarray, up: str) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(UP_AXES[up])
    if abs(a @ z) > 0.999:
        a = np.asarray(FORWARD_AXES[up])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    return x, np.cross(z, x)


def seed_edit(region: Region, pivot: np.ndarray, diagonal: float, up: str) -> dict[str, float | np.ndarray]:
    """MODEL.md parameters of one edit seeded on ``region`` (see the module docstring)."""
    c = region.points.mean(axis=0)
    u = c - pivot
    if np.linalg.norm(u) < 1e-3 * diagonal:
        u = region.normals.mean(axis=0)
    if np.linalg.norm(u) < 1e-9:
        u = np.asarray(UP_AXES[up], dtype=np.float64)
    u = u / np.linalg.norm(u)
    pe = pivot + (float(np.linalg.norm(c - pivot)) + 0.25 * diagonal) * u
    z = u
    x, y = _frame(z, up)
    d = pe[None, :] - region.points
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    dx, dy, dz = d @ x, d @ y, d @ z
    r = np.hypot(dx, dy)
    theta = np.arctan2(r, dz)
    k = np.where(r > 1e-9, theta / np.maximum(r, 1e-12), 1.0)
    q = np.stack([dx * k, dy * k], axis=1)
    if len(q) >= 3:
        qc = q - q.mean(axis=0)
        cov = qc.T @ qc / len(q)
        evals, evecs = np.linalg.eigh(cov)
        std_short, std_long = math.sqrt(max(evals[0], 1e-12)), math.sqrt(max(evals[1], 1e-12))
        lam = float(np.clip(std_short / std_long, 0.35, 1.0))
        long_axis = evecs[:, 1]
        rotation = -math.degrees(math.atan2(long_axis[1], long_axis[0]))
    else:
        lam, rotation = 1.0, 0.0
    q90 = float(np.percentile(np.linalg.norm(q, axis=1), 90)) if len(q) else 0.1
    size = float(np.clip(q90 * math.sqrt(lam) / (0.8 * math.pi), 0.03, 0.9))
    gap = region.threshold - region.field if region.sign > 0 else region.field - region.threshold
    gain = region.sign * float(np.clip(np.percentile(gap, 90) + 0.25, 0.3, 3.5))
    seeded = {"position": pe, "gain": gain, "size": size, "rotation": rotation,
              "anisotropy": float(np.clip(1.0 - lam, 0.0, 0.9)), "radius": float(diagonal),
              "sharpness": SEED_SHARPNESS}
    # in the table's order; what the region does not measure (bend, bulge, k_n) starts at its default
    return {n: seeded[n] if n in seeded else KEY_DEFAULTS[n] for n in KEY_PARAMS}


def seed_edits(
    views: Sequence[View],
    tau_s: float,
    tau_h: float | None,
    pivot: np.ndarray,
    diagonal: float,
    up: str,
    max_new: int,
    min_pixels: int,
) -> list[dict[str, float | np.ndarray]]:
    """Seeds for up to ``max_new`` edits, one per region of disagreement, largest first."""
    if max_new <= 0:
        return []
    regs = regions(views, tau_s, tau_h, min_pixels)[:max_new]
    return [seed_edit(r, np.asarray(pivot, np.float64), diagonal, up) for r in regs]


SEED_SHARPNESS = 0.05
"""A seed's sharpness: inside its range, not at the table's default 0 (round), where the solver could not move it.

The solver packs sharpness by a logistic (``fit._params``), so 0 itself has no raw number: a seed at 0 was clipped
to σ⁻¹(1e-6) and its slope, σ' ≈ 1e-6, kept every fitted edit at 0 (every rig of ``benchmarks/between.py``, 21
December 2026). From 0.05 (slope 0.05; all but round, ``|v|^1.95``) the fit moves it. 0.2 was tried first
(slope 0.16): the Suzanne stroke kept 78 % along the sweep, but drawn shapes lost (held-out median 0.909 →
0.878, worst 0.830 → 0.754); 0.05 keeps the drawn shapes (0.910 / 0.828) and the stroke keeps 84.6 %.
"""
MATCH_ANGLE_DEG = 35.0
"""Regions of two keys whose centroids are within this angle from the pivot (and of one sign) are one shape."""
FADE_GAIN = 0.05
"""The starting gain magnitude of an edit at the keys where its shape is not painted."""


def _region_direction(r: Region, pivot: np.ndarray) -> np.ndarray:
    u = r.points.mean(axis=0) - pivot
    if np.linalg.norm(u) < 1e-9:
        u = r.normals.mean(axis=0)
    n = float(np.linalg.norm(u))
    return u / n if n > 1e-12 else np.array([0.0, 1.0, 0.0])


def group_regions(
    per_key: Sequence[Sequence[Region]], lights: Sequence[np.ndarray], pivot: np.ndarray
) -> list[dict[int, Region]]:
    """Regions of every key grouped into painted shapes (see the module docstring), largest total area first.

    **Arguments:** ``per_key[k]``: key ``k``'s regions; ``lights``: the keys' unit lights; ``pivot``: the rig pivot.
    **Returns:** per group, ``{key index: region}``.
    """
    pivot = np.asarray(pivot, np.float64)
    items = [(k, r) for k, regs in enumerate(per_key) for r in regs]
    dirs = [_region_direction(r, pivot) for _, r in items]
    parent = list(range(len(items)))
    keys_of = [{k} for k, _ in items]

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    cos_max = math.cos(math.radians(MATCH_ANGLE_DEG))
    cands = []
    for i in range(len(items)):
        for j in range(i + 1, len(items)):
            (ki, ri), (kj, rj) = items[i], items[j]
            if ki == kj or ri.sign != rj.sign or ri.threshold != rj.threshold:
                continue
            c = float(dirs[i] @ dirs[j])
            if c >= cos_max:
                cands.append((-c, -min(ri.area, rj.area), i, j))
    for _, _, i, j in sorted(cands):
        a, b = find(i), find(j)
        if a != b and not (keys_of[a] & keys_of[b]):
            parent[b] = a
            keys_of[a] |= keys_of[b]
    groups: dict[int, dict[int, Region]] = {}
    for i, (k, r) in enumerate(items):
        groups.setdefault(find(i), {})[k] = r
    out = list(groups.values())
    out.sort(key=lambda g: -sum(r.area for r in g.values()))
    return out


def seed_group(
    group: dict[int, Region], lights: Sequence[np.ndarray], pivot: np.ndarray, diagonal: float, up: str
) -> tuple[list[dict[str, float | np.ndarray]], np.ndarray]:
    """One edit for a group of matched regions: its parameters at every key, and its anchor direction.

    **Returns:** ``(rows, anchor)``: ``rows[k]`` the edit at key ``k`` (``seed_edit`` of its region there;
    elsewhere the nearest seeded key's values with gain ``± FADE_GAIN``), ``anchor`` the unit mean of the
    seeded locators' directions from the pivot.
    """
    pivot = np.asarray(pivot, np.float64)
    seeded = {k: seed_edit(r, pivot, diagonal, up) for k, r in group.items()}
    dirs = [np.asarray(v["position"]) - pivot for v in seeded.values()]
    anchor = np.mean([d / np.linalg.norm(d) for d in dirs], axis=0)
    anchor = anchor / max(float(np.linalg.norm(anchor)), 1e-12)
    sign = 1.0 if next(iter(group.values())).sign > 0 else -1.0
    rows = []
    for k, L in enumerate(lights):
        if k in seeded:
            rows.append(seeded[k])
            continue
        near = max(seeded, key=lambda j: float(np.asarray(lights[j]) @ np.asarray(L)))
        rows.append(dict(seeded[near], gain=sign * FADE_GAIN))
    return rows, anchor
