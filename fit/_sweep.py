"""What a rig does between its keys: neighbouring keys, sweeps of light, stability, kept shapes.

A *sweep* from key light ``A`` to ``B`` is the great-circle path
``L(t) = slerp(A, B, t) = (sin((1 − t) Ω) A + sin(t Ω) B) / sin Ω``,
``Ω = arccos(A · B)``, ``t ∈ [0, 1]``. *Neighbouring* keys are the pairs that
MODEL.md's linear blend joins: the edges of its triangles and its segments
(``rigs._blend.blend_plan``), so two keys with a third between them are not
neighbours.

- **Stability** of a sweep: the fraction of the mesh pixels (on the mesh at
  every light of the sweep) whose tone changes more than once along it.
  Under the plain toon ``n · L(t)`` is ``a cos(tΩ) + b sin(tΩ)``, which changes
  sign at most once for ``Ω < π``: a pixel that flips twice is the rig's doing
  (a shape that blinks, pulses or passes over). That holds for a shadow
  threshold of 0 without a highlight band; with another threshold, a highlight
  band or cast shadows the plain toon can flip twice too, so a rig's figure is
  read beside the plain toon's on the same sweep. ``flicker`` is the pixels
  themselves.
- **Kept fraction** of a painted shape along a sweep: ``|P ∩ T(t)| / |P|``
  with ``P`` the pixels painted ``tone`` at *both* keys (the shape that the
  painter kept) and ``T(t)`` the pixels of that tone at ``L(t)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from jaxtyping import Bool, Float, Int

from shadingrig.rigs.internal import blend_plan


def slerp(a: Float[np.ndarray, " 3"], b: Float[np.ndarray, " 3"], t: float | Float[np.ndarray, " T"]) -> Float[np.ndarray, "*T 3"]:
    """Unit lights on the great circle from ``a`` to ``b`` at fractions ``t`` of the angle (``a`` at 0)."""
    a = np.asarray(a, np.float64) / np.linalg.norm(a)
    b = np.asarray(b, np.float64) / np.linalg.norm(b)
    t = np.asarray(t, np.float64)
    omega = float(np.arccos(np.clip(a @ b, -1.0, 1.0)))
    if omega < 1e-9:  # one light twice: sin Ω would divide by zero, and every t is that light
        return np.broadcast_to(a, t.shape + (3,)).copy()
    s = np.sin(omega)
    out = (np.sin((1.0 - t) * omega)[..., None] * a + np.sin(t * omega)[..., None] * b) / s
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def neighbour_pairs(key_lights: Float[np.ndarray, "K 3"]) -> list[tuple[int, int]]:
    """Index pairs ``(i, j)``, ``i < j``, of keys that the linear blend joins (sorted)."""
    lk = np.asarray(key_lights, np.float64).reshape(-1, 3)
    if len(lk) < 2:
        return []
    plan = blend_plan(lk)  # the blend's own triangulation: neighbours are exactly the keys it mixes together
    pairs = {tuple(sorted(s)) for s in plan["segments"]}
    for t in plan["triangles"]:
        pairs |= {tuple(sorted((t[0], t[1]))), tuple(sorted((t[1], t[2]))), tuple(sorted((t[0], t[2])))}
    return sorted((int(a), int(b)) for a, b in pairs)


def tone_changes(tones: Int[np.ndarray, "T H W"]) -> Int[np.ndarray, "H W"]:
    """How many times each pixel's tone changes between consecutive images of a sweep."""
    t = np.asarray(tones)
    return np.sum(t[1:] != t[:-1], axis=0)


def flicker(tones: Int[np.ndarray, "T H W"]) -> Bool[np.ndarray, "H W"]:
    """The pixels on the mesh at every light of a sweep whose tone changes more than once along it."""
    t = np.asarray(tones)
    return np.all(t >= 0, axis=0) & (tone_changes(t) > 1)


def stability(tones: Int[np.ndarray, "T H W"]) -> float:
    """Fraction of pixels on the mesh at every light whose tone changes more than once (0 is best)."""
    t = np.asarray(tones)
    on = np.all(t >= 0, axis=0)
    n = int(on.sum())
    if n == 0:
        return 0.0
    return float(np.sum(flicker(t))) / n


def angle_deg(a: Float[np.ndarray, " 3"], b: Float[np.ndarray, " 3"]) -> float:
    """The angle between two lights, in degrees (``Ω`` of their sweep)."""
    a = np.asarray(a, np.float64) / np.linalg.norm(a)
    b = np.asarray(b, np.float64) / np.linalg.norm(b)
    return float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))


def kept_fraction(
    tones: Int[np.ndarray, "T H W"], painted_a: Int[np.ndarray, "H W"], painted_b: Int[np.ndarray, "H W"], tone: int = 0
) -> Float[np.ndarray, " T"]:
    """Per light of a sweep, the fraction of the pixels painted ``tone`` at both keys that have it.

    ``painted_a``/``painted_b`` are label images of one camera (−1 not cared for). With no pixel
    painted ``tone`` at both keys the result is all ones (nothing to keep).
    """
    both = (np.asarray(painted_a) == tone) & (np.asarray(painted_b) == tone)
    n = int(both.sum())
    t = np.asarray(tones)
    if n == 0:
        return np.ones(len(t))
    return np.asarray([float(np.sum((ti == tone) & both)) / n for ti in t])


def region_kept(
    tones: Int[np.ndarray, "T H W"], region: Bool[np.ndarray, "H W"], tone: int = 0
) -> Float[np.ndarray, " T"]:
    """Per light of a sweep, the fraction of ``region``'s pixels that have ``tone`` (1 for an empty region)."""
    r = np.asarray(region, bool)
    n = int(r.sum())
    t = np.asarray(tones)
    if n == 0:
        return np.ones(len(t))
    return np.asarray([float(np.sum((ti == tone) & r)) / n for ti in t])


def sweep_ts(count: int, include_ends: bool = False) -> Float[np.ndarray, " T"]:
    """``count`` evenly spaced fractions strictly between the keys (or from 0 to 1 with the ends).

    ``sweep_ts(5)`` is ``1/6, 2/6, …, 5/6``; ``sweep_ts(17, include_ends=True)`` is ``0, 1/16, …, 1``.
    """
    if include_ends:
        return np.linspace(0.0, 1.0, count)
    return np.arange(1, count + 1) / (count + 1)


def pairs_text(names: Sequence[str], pairs: Sequence[tuple[int, int]]) -> list[str]:
    """``"a → b"`` labels of key pairs."""
    return [f"{names[i]} → {names[j]}" for i, j in pairs]
