"""Key interpolation over light direction (and over frame), MODEL.md "Edits under changing light".

Two rules, named by the rig's ``interpolation.kind``:

- ``"linear"`` (rig format version 2, what the fitter writes): piecewise-linear
  weights over a triangulation of the key lights (``rigs._blend``), exact at
  every key and never outside the keys' range; locators blended about their
  pivot (distance and direction apart, ``blend_positions``), every other
  parameter as ``Σ_k w_k P_k``.
- ``"spherical-gaussian"`` (version 1 files, played as before)::

      w_k(L) = exp(κ (L · L_k − 1)) / Σ_j exp(κ (L · L_j − 1))
      P(L)   = Σ_k w_k(L) P_k            (positions too, in Cartesian space)

  computed stably (the largest exponent is subtracted before ``exp``).

A single key is used as it is. A rig whose ``drive`` is ``"frame"``
interpolates its keys linearly in frame instead (held constant before the
first and after the last key).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache

import numpy as np
from jaxtyping import Float

from ._blend import blend_plan, blend_positions, plan_weights
from ._errors import ShadingRigError
from ._lights import Vector3
from ._rig import KEY_PARAMS, Edit, Key, Rig, Vec3, stack_keys

DOMINANCE = 0.99
"""``w_k(L_k)`` that the fitter's κ guarantees at every key's own light."""


def key_weights(
    key_lights: Float[np.ndarray, "K 3"], light: Float[np.ndarray, "*batch 3"], kappa: float
) -> Float[np.ndarray, "*batch K"]:
    """Spherical-Gaussian weights of the keys at ``light`` (they sum to 1 over K)."""
    lk = np.asarray(key_lights, dtype=np.float64)
    x = kappa * (np.asarray(light, dtype=np.float64) @ lk.T - 1.0)
    x = x - np.max(x, axis=-1, keepdims=True)  # the weights are unchanged, and exp cannot underflow to 0 / 0 at large κ
    w = np.exp(x)
    return w / np.sum(w, axis=-1, keepdims=True)


def self_weights(key_lights: Float[np.ndarray, "K 3"], kappa: float) -> Float[np.ndarray, " K"]:
    """``w_k(L_k)`` for every key: how much each key dominates at its own light."""
    lk = np.asarray(key_lights, dtype=np.float64)
    return np.diag(key_weights(lk, lk, kappa))


def kappa_for_keys(
    key_lights: Float[np.ndarray, "K 3"], dominance: float = DOMINANCE, rel_tol: float = 0.01, default: float = 10.0
) -> float:
    """The smallest κ, within ``rel_tol``, for which every key dominates at its own light.

    ``w_k(L_k) = 1 / Σ_j exp(κ (L_k · L_j − 1))`` grows with κ for every k, so
    the smallest κ with ``min_k w_k(L_k) ≥ dominance`` is found by bisection
    and the upper end of the final bracket (which satisfies the rule) is
    returned. One key (or none) returns ``default``: a single key is used as it is.

    Raises ``ShadingRigError`` for two keys with the same light.
    """
    lk = np.asarray(key_lights, dtype=np.float64).reshape(-1, 3)
    if lk.shape[0] <= 1:
        return float(default)
    gram = lk @ lk.T
    off = gram[~np.eye(len(lk), dtype=bool)]
    if np.max(off) > 1.0 - 1e-12:
        raise ShadingRigError("two keys share a light: keyframes that share a light are fitted as one key")

    def ok(k: float) -> bool:
        return bool(np.min(self_weights(lk, k)) >= dominance)

    lo, hi = 0.0, 1.0
    while not ok(hi):
        lo, hi = hi, hi * 2.0
        if hi > 1e12:
            raise ShadingRigError("keys too close in light for any interpolation sharpness to separate them")
    while hi - lo > rel_tol * hi:
        mid = 0.5 * (lo + hi)
        if ok(mid):
            hi = mid
        else:
            lo = mid
    return float(hi)


@lru_cache(maxsize=4096)
def _plan(lights: tuple[Vec3, ...]) -> dict:
    try:
        return blend_plan(np.asarray(lights))
    except ValueError as e:
        raise ShadingRigError(str(e)) from None


def linear_weights(key_lights: Float[np.ndarray, "K 3"], light: Float[np.ndarray, "*batch 3"]) -> Float[np.ndarray, "*batch K"]:
    """MODEL.md version 2's piecewise-linear weights of the keys at ``light`` (``rigs._blend``)."""
    lk = tuple(tuple(float(x) for x in row) for row in np.asarray(key_lights, dtype=np.float64).reshape(-1, 3))
    return plan_weights(_plan(lk), light)


def edit_weights(edit: Edit, light: Float[np.ndarray, "*batch 3"], interpolation: str = "linear",
                 kappa: float = 10.0) -> Float[np.ndarray, "*batch K"]:
    """The weights of the edit's keys at ``light`` under the rig's interpolation rule."""
    light = np.asarray(light, dtype=np.float64)
    if len(edit.keys) == 1:
        return np.ones(light.shape[:-1] + (1,))
    lights = np.asarray([k.light for k in edit.keys])
    if interpolation == "linear":
        return linear_weights(lights, light)
    if interpolation == "spherical-gaussian":
        return key_weights(lights, light, kappa)
    raise ShadingRigError(f'unknown interpolation {interpolation!r}: use "linear" or "spherical-gaussian"')


def blend_keys(keys: Sequence[Key], weights: Float[np.ndarray, "*batch K"],
               pivot: Vec3 | None = None) -> dict[str, np.ndarray]:
    """``Σ_k w_k P_k`` for every parameter: ``position (*batch, 3)``, scalars ``(*batch,)``.

    With ``pivot``, positions are blended about it (``blend_positions``, version 2);
    without, in Cartesian space (version 1).
    """
    stacked = stack_keys(keys)
    w = np.asarray(weights, dtype=np.float64)
    out = {name: np.tensordot(w, stacked[name], axes=([-1], [0])) for name in KEY_PARAMS}
    if pivot is not None and len(keys) > 1:
        out["position"] = blend_positions(stacked["position"], pivot, w)
    return out


def edit_at_light(edit: Edit, light: Float[np.ndarray, "*batch 3"], rig: Rig) -> dict[str, np.ndarray]:
    """The edit's parameters at ``light`` under ``rig``'s interpolation (one key as it is)."""
    w = edit_weights(edit, light, rig.interpolation, rig.kappa)
    pivot = edit.pivot_or(rig.pivot) if rig.interpolation == "linear" else None
    return blend_keys(edit.keys, w, pivot)


def frame_weights(frames: Sequence[float], frame: float) -> np.ndarray:
    """Linear-in-frame weights (hat functions), constant outside the keyed range."""
    f = np.asarray(frames, dtype=np.float64)
    order = np.argsort(f)
    fs = f[order]
    w_sorted = np.zeros(len(fs))
    if frame <= fs[0]:
        w_sorted[0] = 1.0
    elif frame >= fs[-1]:
        w_sorted[-1] = 1.0
    else:
        i = int(np.searchsorted(fs, frame, side="right")) - 1
        t = (frame - fs[i]) / (fs[i + 1] - fs[i])
        w_sorted[i], w_sorted[i + 1] = 1.0 - t, t
    w = np.zeros(len(fs))
    w[order] = w_sorted
    return w


def edit_at_frame(edit: Edit, frame: float) -> dict[str, np.ndarray]:
    """The edit's parameters at ``frame``, linear between the neighbouring keys."""
    frames = [k.frame for k in edit.keys]
    if any(f is None for f in frames):
        raise ShadingRigError(f"edit {edit.name!r}: every key needs a frame to be driven by frame")
    return blend_keys(edit.keys, frame_weights(frames, frame))  # type: ignore[arg-type]


def rig_params(rig: Rig, light: Vector3, frame: float | None = None) -> dict[str, np.ndarray]:
    """Every edit's parameters at ``light`` (or ``frame`` for ``drive: "frame"``), stacked over edits.

    **Returns:** ``position (E, 3)``, ``pivot (E, 3)``, scalars ``(E,)`` for
    each of MODEL.md's parameters, and ``projection (E,)`` (0 pivot, 1 light).
    """
    if frame is not None and not math.isfinite(float(frame)):
        raise ShadingRigError(f"the frame must be a finite number, got {frame!r}")
    rows = []
    for e in rig.edits:
        if rig.drive == "frame":
            if frame is None:
                raise ShadingRigError('this rig is driven by frame: give a frame number to evaluate it')
            rows.append(edit_at_frame(e, frame))
        else:
            rows.append(edit_at_light(e, np.asarray(light, dtype=np.float64), rig))
    out = {name: np.asarray([r[name] for r in rows], dtype=np.float64).reshape((len(rows),) + ((3,) if name == "position" else ()))
           for name in KEY_PARAMS}
    out["pivot"] = np.asarray([e.pivot_or(rig.pivot) for e in rig.edits], dtype=np.float64).reshape(len(rows), 3)
    out["projection"] = np.asarray([1.0 if e.projection == "light" else 0.0 for e in rig.edits], dtype=np.float64)
    return out
