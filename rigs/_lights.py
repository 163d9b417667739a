"""Directional lights and the rig's up axis (MODEL.md, "Spaces and inputs").

A light ``L`` is the unit vector from the surface towards a directional light,
in rig space. It may be given as a vector (normalised here) or as azimuth and
elevation in degrees::

    L = (cos el · sin az, sin el, cos el · cos az)        for up = "Y"
    (x, y, z) → (x, −z, y)                                for up = "Z"
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, Literal, Union

import jaxtyping
import numpy as np

from ._errors import ShadingRigError

Up = Literal["Y", "Z"]

Vector3 = Union[jaxtyping.Real[np.ndarray, " 3"], Sequence[Union[float, int]]]
"""Three numbers as a user gives a direction: a ``(3,)`` array (floats or ints) or a list or tuple."""
LightLike = Union[Vector3, Mapping[str, Union[float, int]]]
"""A light as ``normalize_light`` reads it: three numbers ``[x, y, z]`` or ``{"azimuth": deg, "elevation": deg}``."""

UP_AXES: dict[str, tuple[float, float, float]] = {"Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}
"""The rig's up axis ``a`` for each ``up`` value."""

FORWARD_AXES: dict[str, tuple[float, float, float]] = {"Y": (0.0, 0.0, 1.0), "Z": (0.0, -1.0, 0.0)}
"""The fallback axis where the edit's axis is (anti)parallel to up (MODEL.md step 1)."""


def given_numbers(value: Any, where: str, not_a_list: str, not_numbers: str) -> np.ndarray:
    """A list, tuple or array of numbers a user gave, as float64 (any shape: the caller checks it).

    Text, a mapping, a single number and the like raise ``ShadingRigError`` ``"<where> <not_a_list>, got …"``;
    a list whose items are not numbers (or are ragged) ``"<where> <not_numbers>, got …"``.
    """
    # text is a Sequence too: it is refused as not a list, not as a list of bad items
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ShadingRigError(f"{where} {not_a_list}, got {value!r}")
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ShadingRigError(f"{where} {not_numbers}, got {value!r}") from None


def check_up(up: str, where: str = "up") -> Up:
    """Return ``up`` if it is ``"Y"`` or ``"Z"``, else raise a ``ShadingRigError``."""
    if up not in UP_AXES:
        raise ShadingRigError(f'{where} must be "Y" or "Z", got {up!r}')
    return up  # type: ignore[return-value]


def light_from_angles(azimuth: float | int, elevation: float | int, up: Up = "Y") -> np.ndarray:
    """The unit light vector for azimuth/elevation in degrees (MODEL.md's formula).

    **Arguments:** ``azimuth`` about the up axis, 0 towards +Z (Y up) in
    degrees; ``elevation`` above the horizon in degrees; ``up`` the rig's up axis.

    **Returns:** a float64 array of shape ``(3,)``, unit length.
    """
    az, el = math.radians(float(azimuth)), math.radians(float(elevation))
    v = np.array([math.cos(el) * math.sin(az), math.sin(el), math.cos(el) * math.cos(az)])
    if check_up(up) == "Z":
        v = np.array([v[0], -v[2], v[1]])
    return v / np.linalg.norm(v)


def normalize_light(value: Any, up: Up = "Y", where: str = "light") -> np.ndarray:
    """Read a light given as ``[x, y, z]`` or ``{"azimuth": deg, "elevation": deg}``.

    Vectors are normalised; a zero-length, non-finite or malformed light raises
    ``ShadingRigError`` naming ``where``.

    **Returns:** a float64 array of shape ``(3,)``, unit length, rig space.
    """
    if isinstance(value, Mapping):
        if set(value) - {"azimuth", "elevation"} or not {"azimuth", "elevation"} <= set(value):
            raise ShadingRigError(
                f"{where} must be [x, y, z] or {{\"azimuth\": deg, \"elevation\": deg}}, got {dict(value)!r}"
            )
        try:
            az, el = float(value["azimuth"]), float(value["elevation"])
        except (TypeError, ValueError, OverflowError):
            raise ShadingRigError(f"{where}: azimuth and elevation must be numbers in degrees, got {dict(value)!r}") from None
        if not (math.isfinite(az) and math.isfinite(el)):
            raise ShadingRigError(f"{where}: azimuth and elevation must be finite, got {dict(value)!r}")
        return light_from_angles(az, el, up)
    v = given_numbers(value, where, 'must be [x, y, z] or {"azimuth": deg, "elevation": deg}', "must be three numbers")
    if v.shape != (3,):
        raise ShadingRigError(f"{where} must be three numbers [x, y, z], got {value!r}")
    if not np.all(np.isfinite(v)):
        raise ShadingRigError(f"{where} must be finite, got {value!r}")
    big = float(np.max(np.abs(v)))
    if big < 1e-12:
        raise ShadingRigError(f"{where} has zero length: give the direction towards the light, e.g. [0.5, 0.5, 0.7]")
    n = float(np.linalg.norm(v)) if big < 1e150 else math.inf
    if abs(n - 1.0) < 1e-12:
        return v  # already unit: kept bit for bit, so rig files round-trip exactly
    u = v / big  # scaled first: |v| of [1e300, ...] overflows, |v / max|v_i|| is in [1, √3]
    return u / float(np.linalg.norm(u))


def parse_light_arg(text: str, up: Up = "Y", where: str = "--light") -> np.ndarray:
    """Parse ``"X,Y,Z"`` from the command line into a unit light vector."""
    try:
        parts = [float(t) for t in text.replace(" ", "").split(",")]
    except ValueError:
        raise ShadingRigError(f"{where} must be three numbers X,Y,Z, got {text!r}") from None
    return normalize_light(parts, up, where)
