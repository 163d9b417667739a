"""A guess at the tones halfway between two keys where their paintings differ: the painted shapes morphed.

Where two keys' paintings (of one camera) paint a pixel alike, the in-between rows take that tone
(``fit._pyramid.in_between``); where they differ, the paintings do not say when the pixel changes tone.
This guesses it from how the painter's shapes move. At each key the *edit regions* are where the painting
differs from the plain toon under that key's light (with an ``init`` rig's locked edits, which the fit holds
fixed: ``fit._pyramid.in_between`` hands those tones in):

- needs shadow: painted shadow where the plain toon is lit or highlight;
- needs light: painted lit or highlight where the plain toon is shadow.

Halfway between the keys each kind of region is the zero set of the mean of its two signed distance fields
(pixels, negative inside)::

    d(p) = ½ (d_a(p) + d_b(p)) < 0

so a shape that moves less than its own width and resizes in the image between the keys is halfway moved and
resized (two discs of radius 12 and 16 px, 16 px apart, give one of 14 px halfway between them). Shapes that do
not overlap at the two keys have no inside in common and are guessed gone halfway, as is a region painted at one
key only (``d = +∞`` at the other). The guess is the plain toon at the halfway light
with those regions laid over it: shadow inside the needs-shadow region, lit inside the needs-light region
where the plain toon is shadow (where both regions claim a pixel, the one it lies deeper inside wins).

It is a guess, and the fitter weighs it as one (``fit._pyramid.GUESS_WEIGHT``): right on 95.8–99.9 % of the
differing pixels of ``benchmarks/between.py``'s drawn shapes halfway (the fitted rig: 89.8–98.4 %), but on only
57–86 % of its model-made cases' (the rig: 74–94 %), whose edits move the terminator itself
(docs/fitter.md, "What limits the look between keys today").
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Bool, Int
from scipy import ndimage

from shadingrig.rigs import LIT, SHADOW

FAR = 1e6
"""The signed distance of every pixel to a region that is not there (pixels): it fades halfway."""


def signed_distance(region: Bool[np.ndarray, "H W"]) -> np.ndarray:
    """Euclidean distance in pixels to the region's edge: positive outside, negative inside (``±FAR`` for an
    empty or a full image)."""
    if not region.any():
        return np.full(region.shape, FAR)
    if region.all():
        return np.full(region.shape, -FAR)
    return ndimage.distance_transform_edt(~region) - ndimage.distance_transform_edt(region)


def halfway_guess(label_a: Int[np.ndarray, "H W"], label_b: Int[np.ndarray, "H W"], plain_a: Int[np.ndarray, "H W"],
                  plain_b: Int[np.ndarray, "H W"], plain_mid: Int[np.ndarray, "H W"]) -> Int[np.ndarray, "H W"]:
    """The guessed tone halfway between two keys at every pixel both paint (−1 elsewhere): see the module docstring.

    ``label_*``: the two paintings (tones, −1 not painted); ``plain_*``: the plain toon's tones at the two keys'
    lights and at the halfway light (−1 off the mesh).
    """
    care = (label_a >= 0) & (label_b >= 0) & (plain_mid >= 0)
    shadow_d, light_d = [], []
    for label, plain in ((label_a, plain_a), (label_b, plain_b)):
        shadow_d.append(signed_distance(care & (label == SHADOW) & (plain != SHADOW) & (plain >= 0)))
        light_d.append(signed_distance(care & (label > SHADOW) & (plain == SHADOW)))
    ds = 0.5 * (shadow_d[0] + shadow_d[1])
    dl = 0.5 * (light_d[0] + light_d[1])
    out = np.where(care, plain_mid, -1)
    out = np.where(care & (ds < 0) & (ds <= dl), SHADOW, out)
    out = np.where(care & (dl < 0) & (dl < ds) & (out == SHADOW), LIT, out)
    return out.astype(label_a.dtype)
