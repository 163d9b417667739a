"""How well a fitted tone image matches a painted target.

All three scores look only at *cared-for* pixels: ``care`` (the caller's
mask, normally ``check_target``'s: painted and on the mesh) where the target's
label is ≥ 0. ``pred`` is a tone image (−1 off the mesh, 0 shadow, 1 lit,
2 highlight), ``target`` a label image (−1 not cared, 0, 1, 2).

- **Shadow IoU.** With ``A = {pred = 0} ∩ C`` and ``B = {target = 0} ∩ C``
  over the cared-for pixels ``C``: ``IoU = |A ∩ B| / |A ∪ B|``, and 1 when
  both are empty.
- **Pixel accuracy.** ``|{pred = target} ∩ C| / |C|``; 1 when ``C`` is empty.
- **Boundary error** (pixels). A pixel ``p`` is on the boundary of a tone
  image ``T`` when ``p ∈ C``, on the mesh, and one of its 4-neighbours ``q``
  is on the mesh with a tone ``T(q) ≥ 0`` other than ``T(p)`` (2 tones: the
  other tone; 3 tones: any other tone). With ``∂P``, ``∂T`` the boundaries of
  the fit and of the painting, and ``d(p, X)`` the Euclidean distance in
  pixels from ``p`` to the nearest pixel of ``X``::

      e = ½ ( mean_{p ∈ ∂P} d(p, ∂T) + mean_{p ∈ ∂T} d(p, ∂P) )

  ``e = 0`` when neither has a boundary. When only one has a boundary, the
  other has none to be near: ``e`` is the image diagonal ``√(H² + W²)``, the
  largest distance two pixels can have, so that a missing boundary scores
  worse than any misplaced one.

  For a disc of radius ``R`` shifted by ``k ≪ R`` pixels, each boundary
  point at angle ``φ`` is ``≈ k |cos φ|`` from the other circle, so
  ``e ≈ 2k/π``, and ``e ≤ k`` up to the pixel grid.
"""

from __future__ import annotations

import math

import numpy as np
from jaxtyping import Bool, Int
from scipy.ndimage import distance_transform_edt

from shadingrig.rigs import SHADOW


def _cared(target: Int[np.ndarray, "H W"], care: Bool[np.ndarray, "H W"]) -> Bool[np.ndarray, "H W"]:
    target = np.asarray(target)
    care = np.asarray(care, dtype=bool)
    if target.shape != care.shape:
        raise ValueError(f"target {target.shape} and care {care.shape} must have one shape")
    return care & (target >= 0)


def _same_shape(pred: np.ndarray, target: np.ndarray) -> None:
    if np.shape(pred) != np.shape(target):
        raise ValueError(f"pred {np.shape(pred)} and target {np.shape(target)} must have one shape")


def shadow_iou(pred: Int[np.ndarray, "H W"], target: Int[np.ndarray, "H W"], care: Bool[np.ndarray, "H W"]) -> float:
    """IoU of the shadow regions (tone 0) over the cared-for pixels; 1 when both are empty."""
    _same_shape(pred, target)
    c = _cared(target, care)
    a = (np.asarray(pred) == SHADOW) & c
    b = (np.asarray(target) == SHADOW) & c
    union = int((a | b).sum())
    return 1.0 if union == 0 else float((a & b).sum()) / union


def pixel_accuracy(pred: Int[np.ndarray, "H W"], target: Int[np.ndarray, "H W"], care: Bool[np.ndarray, "H W"]) -> float:
    """Fraction of the cared-for pixels whose fitted tone equals the painted one; 1 when none is cared for."""
    _same_shape(pred, target)
    c = _cared(target, care)
    n = int(c.sum())
    return 1.0 if n == 0 else float((np.asarray(pred)[c] == np.asarray(target)[c]).sum()) / n


def boundary_pixels(
    tone: Int[np.ndarray, "H W"], care: Bool[np.ndarray, "H W"], mesh_mask: Bool[np.ndarray, "H W"]
) -> Bool[np.ndarray, "H W"]:
    """Pixels of ``care ∩ mesh`` with a 4-neighbour on the mesh of another tone (≥ 0)."""
    t = np.asarray(tone)
    m = np.asarray(mesh_mask, dtype=bool) & (t >= 0)
    own = np.asarray(care, dtype=bool) & m
    out = np.zeros(t.shape, dtype=bool)
    # Each pair of 4-neighbours once per axis, marking both sides where the tones differ.
    for axis in (0, 1):
        a = [slice(None)] * 2
        b = [slice(None)] * 2
        a[axis] = slice(None, -1)
        b[axis] = slice(1, None)
        a, b = tuple(a), tuple(b)
        differ = m[a] & m[b] & (t[a] != t[b])
        out[a] |= differ
        out[b] |= differ
    return out & own


def boundary_error(
    pred: Int[np.ndarray, "H W"],
    target: Int[np.ndarray, "H W"],
    care: Bool[np.ndarray, "H W"],
    mesh_mask: Bool[np.ndarray, "H W"],
) -> float:
    """Mean of the two directed mean distances between fitted and painted boundaries, pixels.

    See the module doc: 0 when neither image has a boundary, the image
    diagonal when only one has.
    """
    _same_shape(pred, target)
    c = _cared(target, care)
    bp = boundary_pixels(pred, c, mesh_mask)
    bt = boundary_pixels(target, c, mesh_mask)
    np_, nt = bool(bp.any()), bool(bt.any())
    if not np_ and not nt:
        return 0.0
    if not (np_ and nt):
        h, w = bp.shape
        return math.hypot(h, w)
    d_to_t = distance_transform_edt(~bt)
    d_to_p = distance_transform_edt(~bp)
    return 0.5 * (float(d_to_t[bp].mean()) + float(d_to_p[bt].mean()))


def key_metrics(
    pred: Int[np.ndarray, "H W"],
    target: Int[np.ndarray, "H W"],
    care: Bool[np.ndarray, "H W"],
    mesh_mask: Bool[np.ndarray, "H W"],
) -> dict[str, float]:
    """The three scores of one keyframe: ``{"iou", "accuracy", "boundary_px"}`` (module doc)."""
    c = np.asarray(care, dtype=bool) & np.asarray(mesh_mask, dtype=bool)
    return {
        "iou": shadow_iou(pred, target, c),
        "accuracy": pixel_accuracy(pred, target, c),
        "boundary_px": boundary_error(pred, target, c, mesh_mask),
    }
