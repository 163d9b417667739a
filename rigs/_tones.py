"""MODEL.md's tone codes and the thresholding that turns a field ``S`` into tones ("Combining edits, toon bands").

A tone image holds one code a pixel: :data:`OFF` (−1, off the mesh or not painted), :data:`SHADOW` (0),
:data:`LIT` (1), :data:`HIGHLIGHT` (2), :data:`OUTLINE` (3). Painted targets use the first four (a painting
has no outline); the renderers, the viewer and the exporters' shaders write all five.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from jaxtyping import Float, Int

OFF, SHADOW, LIT, HIGHLIGHT, OUTLINE = -1, 0, 1, 2, 3
"""MODEL.md's tone codes."""

TONE_NAME: dict[int, str] = {OFF: "off", SHADOW: "shadow", LIT: "lit", HIGHLIGHT: "highlight", OUTLINE: "outline"}
"""Each code's name, as jobs' palettes and the report say it."""


def band_tones(
    s: Float[Any, "*batch"], shadow_threshold: float, highlight_threshold: float | None = None
) -> Int[Any, "*batch"]:
    """The toon bands of the field ``s``: :data:`SHADOW` where ``S ≤ τ_s``, :data:`HIGHLIGHT` where
    ``S > τ_h`` (with ``τ_h`` given), :data:`LIT` elsewhere; no outline, no mask.

    Any shape; the array library of ``s`` does the work, so NumPy gives NumPy and JAX (traced or not)
    gives JAX. The integer type is the library's default for Python ints (``np.where``'s int64,
    JAX's int32).
    """
    xp = s.__array_namespace__() if hasattr(s, "__array_namespace__") else np
    t = xp.where(s <= shadow_threshold, SHADOW, LIT)
    if highlight_threshold is not None:
        t = xp.where(s > highlight_threshold, HIGHLIGHT, t)
    return t
