"""Parameter packing and bounds by reparameterisation (Optimistix has no box constraints).

The solver works on an unconstrained array ``raw (E, P)``: one row per edit,
one column per *free* raw number (``position`` takes three). Each raw number
maps to MODEL.md's parameter through a smooth bijection onto its range::

    position = p_o + (R(u) + D h) u,    u = normalize(u_e + a t_e + b t'_e),
               h = h_min + (h_max − h_min) σ(raw_h)        (raw = (a, b, raw_h))
    gain     = s_e · G_max σ(raw)       ∈ s_e · (0, G_max)

Positions are the edit's direction from the pivot ``p_o`` (two tangent numbers
about the edit's *anchor* direction ``u_e``, with ``t_e``, ``t'_e`` completing
its frame; the anchor is shared by every key of the edit, so its keys' numbers
compare) and its height ``h`` above the mesh's outer radius ``R(u)`` in
bounding-box diagonals (``fit._shell``: the locator stays in a shell just
outside the surface it pushes). The gain's sign ``s_e`` is the edit's own
(the sign of its starting gain): an edit never flips from light to shadow, it
fades. Every other parameter::

    size     = s_min + (s_max − s_min) σ(raw)   ∈ (s_min, s_max) ⊆ (0, 1]
    rotation = raw · 180/π              (degrees; raw in radians)
    bend, bulge = tanh(raw)             ∈ (−1, 1)
    anisotropy  = 0.98 σ(raw)           ∈ (0, 0.98)
    sharpness, normal_smoothing = σ(raw) ∈ (0, 1)
    radius   = D · exp(raw)             > 0

with σ the logistic function. The ranges are MODEL.md's (``rigs.PARAMETER``: 0.98 is anisotropy's
``high``), open where a bijection cannot reach its end; gain and size are held within the fitter's own
(``GAIN_MAX``, ``SIZE_MIN``; the artist's limits, ``Scale``). Parameters that are not free are fixed
arrays. docs/fitter.md says why the fitter reparameterises rather than clips.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from shadingrig.render import EditParams
from shadingrig.rigs import KEY_PARAMS, PARAMETER

from ._shell import SHELL_MAX, SHELL_MIN, Shell, outer_radius, outer_radius_np
from ._values import EditValues

SIZE_MIN = 0.01
"""The smallest size the fitter reaches (π/100 rad); MODEL.md allows (0, 1]."""

DEFAULT_FREE: tuple[str, ...] = tuple(n for n in KEY_PARAMS if n not in ("radius", "normal_smoothing"))
"""The edit parameters a fit frees by default (a job's ``fit.free``): all but ``radius`` and
``normal_smoothing``, which keep their seeded values (docs/fitter.md, "Free parameters")."""

GAIN_MAX = 3.0
"""The largest gain magnitude the fitter reaches (MODEL.md allows 4: a readable rig needs less)."""

ANISOTROPY_MAX = PARAMETER["anisotropy"].high
"""MODEL.md's largest anisotropy (0.98): the logistic map's upper end."""

_EPS = 1e-6


def width(name: str) -> int:
    """Raw numbers a parameter takes (3 for ``position``)."""
    return PARAMETER[name].width


def check_free(free: Sequence[str]) -> tuple[str, ...]:
    """Validate and order a list of free parameter names (the table's order, ``rigs.KEY_PARAMS``)."""
    unknown = [f for f in free if f not in KEY_PARAMS]
    if unknown:
        raise ValueError(f"unknown free parameters {unknown}: choose from {', '.join(KEY_PARAMS)}")
    return tuple(n for n in KEY_PARAMS if n in free)


class Scale(NamedTuple):
    """The mesh's scale for the position and radius maps: pivot, diagonal, outer-radius shell; and the ranges the
    fitter keeps ``|G|`` (``gain_min``/``gain_max``), ``size`` (``size_min``/``size_max``, units of π) and the
    locator's height over the shell (``shell_min``/``shell_max``, bounding-box diagonals) within (the artist's
    limits, ``FitSettings``; defaults ``GAIN_MAX``, ``SIZE_MIN`` to 1, ``SHELL_MIN`` to ``SHELL_MAX``)."""

    centre: Float[Array, "3"]
    diagonal: Float[Array, ""]
    shell: Shell
    gain_min: float = 0.0
    gain_max: float = GAIN_MAX
    size_min: float = SIZE_MIN
    size_max: float = PARAMETER["size"].high
    shell_min: float = SHELL_MIN
    shell_max: float = SHELL_MAX


def anchor_frames(directions: Float[np.ndarray, "E 3"]) -> Float[np.ndarray, "E 3 3"]:
    """Per edit the rows ``(u_e, t_e, t'_e)``: its unit anchor direction and two tangents (NumPy)."""
    u = np.asarray(directions, np.float64).reshape(-1, 3)
    u = u / np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
    out = np.zeros((len(u), 3, 3))
    for i, ui in enumerate(u):
        # crossed with the axis least aligned with u, the tangent is never near zero length
        a = np.zeros(3)
        a[int(np.argmin(np.abs(ui)))] = 1.0
        t1 = np.cross(a, ui)
        t1 /= np.linalg.norm(t1)
        out[i] = (ui, t1, np.cross(ui, t1))
    return out


def position_from_raw(raw: Float[Array, "3"], anchor: Float[Array, "3 3"], scale: Scale) -> Float[Array, "3"]:
    """The locator of raw ``(a, b, raw_h)`` about the edit's anchor frame (JAX)."""
    v = anchor[0] + raw[0] * anchor[1] + raw[1] * anchor[2]
    u = v / jnp.sqrt(jnp.sum(v * v))
    return scale.centre + (outer_radius(scale.shell, u) + scale.diagonal * height_from_raw(raw[2], scale)) * u


def height_from_raw(raw_h: Float[Array, "..."], scale: Scale) -> Float[Array, "..."]:
    """The locator's height above the shell's outer radius, in bounding-box diagonals:
    ``h = h_min + (h_max − h_min) σ(raw_h)``, within the job's shell ``[shell_min, shell_max]`` (JAX)."""
    return scale.shell_min + (scale.shell_max - scale.shell_min) / (1.0 + jnp.exp(-raw_h))


def position_to_raw(p: Float[np.ndarray, "*E 3"], anchor: Float[np.ndarray, "*E 3 3"], scale: Scale) -> Float[np.ndarray, "*E 3"]:
    """Raw ``(a, b, raw_h)`` of locators (NumPy; directions more than ~87° from the anchor, and heights
    outside the shell, are clipped to the nearest representable value)."""
    p = np.asarray(p, np.float64)
    anchor = np.asarray(anchor, np.float64)
    rel = p - np.asarray(scale.centre, np.float64)
    r = np.linalg.norm(rel, axis=-1)
    u = rel / np.maximum(r, 1e-12)[..., None]
    # the tangent numbers are u's gnomonic coordinates about the anchor: cos ≥ 0.05 keeps them finite (≤ ~87°)
    cu = np.maximum(np.sum(u * anchor[..., 0, :], axis=-1), 0.05)
    a = np.sum(u * anchor[..., 1, :], axis=-1) / cu
    b = np.sum(u * anchor[..., 2, :], axis=-1) / cu
    v = anchor[..., 0, :] + a[..., None] * anchor[..., 1, :] + b[..., None] * anchor[..., 2, :]
    u = v / np.linalg.norm(v, axis=-1, keepdims=True)  # the direction as the numbers give it back (clipped or not)
    h = (r - outer_radius_np(scale.shell, u)) / float(scale.diagonal)
    raw_h = _logit((h - scale.shell_min) / (scale.shell_max - scale.shell_min))
    return np.stack([a, b, raw_h], axis=-1)


MOVABLE = 0.021
"""How far inside its range a free shape parameter starts at least, as a fraction of the range (``movable``)."""
_MOVABLE_LOGISTIC = ("anisotropy", "sharpness", "normal_smoothing")
_MOVABLE_TANH = ("bend", "bulge")


def movable(values: EditValues, free: Sequence[str]) -> EditValues:
    """``values`` with every free shape parameter moved off its range's ends, so that the solve can move it.

    A logistic packing ``v = lo + R σ(raw)`` has slope ``R σ (1 − σ)``: at a range's end (an artist's
    sharpness 0 or anisotropy 0, the table's defaults) there is no raw number, the value is clipped to
    ``σ = 1e-6``, and its slope of 1e-6 keeps it there whatever the paintings ask. Anisotropy, sharpness and
    ``normal_smoothing`` are brought into ``[lo + f R, hi − f R]``, ``f = MOVABLE``, where the slope is
    ``f (1 − f) R`` (2.06 % of the range; sharpness 0 → 0.021, a change no pixel shows); bend and bulge
    (``tanh``, range 2, slope ``1 − v²``) into ``|v| ≤ 1 − 2f`` (slope 4.1 %). Values inside those bounds are
    kept. Gain and size keep their own clips (``to_raw``): a faint gain, a small size are starts the fitter
    itself chooses (``fit._init.FADE_GAIN``, ``SIZE_MIN``).
    """
    out = {}
    for name in free:
        if name in _MOVABLE_LOGISTIC:
            lo, hi = PARAMETER[name].low, PARAMETER[name].high
            out[name] = np.clip(getattr(values, name), lo + MOVABLE * (hi - lo), hi - MOVABLE * (hi - lo))
        elif name in _MOVABLE_TANH:
            out[name] = np.clip(getattr(values, name), -(1.0 - 2.0 * MOVABLE), 1.0 - 2.0 * MOVABLE)
    return values.replace(**out) if out else values


def _logit(x):
    # a value at its range's end (an init rig's size 1; shape parameters are moved in first, ``movable``) has
    # no finite raw number: clip in
    x = np.clip(x, _EPS, 1.0 - _EPS)
    return np.log(x) - np.log1p(-x)


def to_raw(name: str, value: np.ndarray, scale: Scale, anchor: np.ndarray | None = None) -> np.ndarray:
    """The raw numbers of ``value`` (NumPy, for initial values; clipped into the open range).

    ``position`` needs the edits' ``anchor`` frames; ``gain`` maps its magnitude (the sign is the edit's).
    """
    v = np.asarray(value, dtype=np.float64)
    d = float(scale.diagonal)
    if name == "position":
        if anchor is None:
            raise ValueError("position needs the edits' anchor frames")
        return position_to_raw(v, anchor, scale)
    if name == "gain":
        g0, g1 = float(scale.gain_min), float(scale.gain_max)
        # 1e-4, wider than _EPS: a gain seeded at a limit starts with slope σ' ≈ 1e-4 to move on, not 1e-6
        return _logit(np.clip((np.abs(v) - g0) / (g1 - g0), 1e-4, 1 - 1e-4))
    if name == "size":
        s0, s1 = float(scale.size_min), float(scale.size_max)
        return _logit((v - s0) / (s1 - s0))
    if name == "rotation":
        return np.deg2rad(v)
    if name in ("bend", "bulge"):
        return np.arctanh(np.clip(v, -1 + 1e-4, 1 - 1e-4))
    if name == "anisotropy":
        return _logit(v / ANISOTROPY_MAX)
    if name in ("sharpness", "normal_smoothing"):
        return _logit(v)
    if name == "radius":
        return np.log(np.maximum(v, 1e-9) / d)  # in diagonals: one raw unit is a factor e at any mesh scale
    raise KeyError(name)


def from_raw(name: str, raw: Float[Array, "*E"], scale: Scale) -> Float[Array, "*E"]:
    """MODEL.md's value of a scalar parameter ``name`` from its raw number (JAX, differentiable).

    ``gain`` gives the magnitude; ``unpack_one`` applies the edit's sign (``position``: ``position_from_raw``).
    """
    if name == "gain":
        return scale.gain_min + (scale.gain_max - scale.gain_min) / (1.0 + jnp.exp(-raw))
    if name == "size":
        return scale.size_min + (scale.size_max - scale.size_min) * (1.0 / (1.0 + jnp.exp(-raw)))
    if name == "rotation":
        return jnp.rad2deg(raw)
    if name in ("bend", "bulge"):
        return jnp.tanh(raw)
    if name == "anisotropy":
        return ANISOTROPY_MAX / (1.0 + jnp.exp(-raw))
    if name in ("sharpness", "normal_smoothing"):
        return 1.0 / (1.0 + jnp.exp(-raw))
    if name == "radius":
        return scale.diagonal * jnp.exp(raw)
    raise KeyError(name)


def pack(values: EditValues, free: Sequence[str], scale: Scale, anchor: Float[np.ndarray, "E 3 3"] | None = None
         ) -> Float[np.ndarray, "E P"]:
    """Raw array ``(E, P)`` of the free parameters of one key's edits (NumPy), columns in ``free``'s order."""
    cols = []
    for name in free:
        r = to_raw(name, getattr(values, name), scale, anchor)
        cols.append(r.reshape(r.shape[0], width(name)))
    return np.concatenate(cols, axis=1) if cols else np.zeros((values.count, 0))


def unpack_one(
    raw: Float[Array, " P"], fixed: EditParams, anchor: Float[Array, "3 3"], free: Sequence[str], scale: Scale
) -> EditParams:
    """One edit's ``EditParams`` from its raw row, its fixed values and its anchor frame.

    The gain's sign is the sign of ``fixed.gain`` (the edit's start; 0 counts as +).
    """
    values = fixed._asdict()
    i = 0
    for name in free:
        w = width(name)
        r = raw[i : i + w] if w > 1 else raw[i]
        if name == "position":
            values[name] = position_from_raw(r, anchor, scale)
        elif name == "gain":
            values[name] = jnp.where(fixed.gain < 0, -1.0, 1.0) * from_raw(name, r, scale)
        else:
            values[name] = from_raw(name, r, scale)
        i += w
    return EditParams(**values)


def unpack(raw: Float[Array, "E P"], fixed: EditParams, anchor: Float[Array, "E 3 3"], free: Sequence[str],
           scale: Scale) -> EditParams:
    """Stacked ``EditParams`` from the raw array (JAX)."""
    return jax.vmap(unpack_one, in_axes=(0, 0, 0, None, None))(raw, fixed, anchor, tuple(free), scale)
