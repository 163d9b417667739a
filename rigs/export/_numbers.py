"""Numbers as the exporters write them: float32 noise rounded away, every other double kept bit for bit.

The fitter solves in float32, so a fitted rig's numbers are float32 values
carried in doubles: ``0.06300243735313416`` for a size, ``9.999912435887381e-07``
for a sharpness that sits at the logistic's floor (the fitter starts it at 0
and clips it 10⁻⁶ off). Their last digits are the solve's rounding, not
information. ``tidy`` writes such a value with the fewest significant digits
that stay within ``FLOAT32_NOISE`` (relative) of it: ``0.063``, ``1e-06``.

A double that is *not* a float32 value (a hand-written ``0.6``, a random
test value, a pivot averaged in float64), and a float32 value that is a short
decimal already (``8.5625``, ``0.5``: at most ``SHORT_DIGITS`` significant
digits), is returned unchanged, so the exporters' round trips stay exact for them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

FLOAT32_NOISE = 2.0**-14
"""Relative tolerance for rounding a float32 value (≈ 6.1e-5, 512 float32 ulps: a float32 solve's last
digits). A locator 2 units from the origin moves ≤ 1.2e-4 units, a gain of 3 by ≤ 1.8e-4."""


SHORT_DIGITS = 9
"""A double whose shortest decimal has at most this many significant digits is a number someone wrote
(or a dyadic one like 8.5625), never noise; a float32 value carried in a double otherwise spells its
binary expansion (``0.30000001192092896``), 16 or 17 digits."""


def significant_digits(x: float) -> int:
    """Significant digits of the shortest decimal that reads back as ``x`` (Python's ``repr``)."""
    mantissa = repr(float(x)).lower().split("e")[0].lstrip("-").replace(".", "")
    return len(mantissa.strip("0")) or 1


def is_float32(x: float) -> bool:
    """``x`` is exactly a float32 value (what a float32 computation leaves in a double)."""
    return math.isfinite(x) and float(np.float32(x)) == x


def tidy(x: float) -> float:
    """``x`` with float32 noise rounded away (see the module doc); any other double unchanged.

    For a float32 value ``x``, the decimal ``y`` with the fewest significant digits (1 to 9) such
    that ``|y − x| ≤ FLOAT32_NOISE · |x|``; short decimals (``SHORT_DIGITS``) are kept.
    """
    x = float(x)
    if x == 0.0 or not is_float32(x) or significant_digits(x) <= SHORT_DIGITS:
        return x
    for digits in range(1, 10):
        y = float(f"{x:.{digits - 1}e}")
        if abs(y - x) <= FLOAT32_NOISE * abs(x):
            return y
    return x  # pragma: no cover - 9 significant digits always hold a float32


def tidy_all(values: Iterable[float]) -> list[float]:
    """``tidy`` of each value."""
    return [tidy(v) for v in values]


def tidy_json(obj: object) -> object:
    """A JSON-ready value with every float ``tidy``'d (dicts and lists walked; other values kept)."""
    if isinstance(obj, dict):
        return {k: tidy_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [tidy_json(v) for v in obj]
    if isinstance(obj, float):
        return tidy(obj)
    return obj
