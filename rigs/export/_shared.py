"""What the exporters share: identifiers made from the user's names, the table's DCC attribute names,
and the linear blend's plan of an edit's keys."""

from __future__ import annotations

from dataclasses import fields
from typing import Any

from .._errors import ShadingRigError
from .._parameters import PARAMETERS
from .._rig import Rig, Toon


IDENTIFIER_MAX = 64
"""The longest identifier an exporter writes (node, prim, shader and file names): longer names keep their
first characters and end in ``_`` and 8 hex digits of the name's SHA-1, so they stay distinct."""


def safe_identifier(name: str, prefix: str = "_") -> str:
    """``name`` made a valid node/prim/shader identifier: ASCII letters, digits and ``_`` (anything else
    becomes ``_``), not starting with a digit (``prefix`` put before), at most ``IDENTIFIER_MAX`` characters.

    This is the only form in which a user's text reaches an exporter's code or file names: names as
    the user wrote them travel as data (JSON, ``repr``, USD's API), never spliced into code.
    """
    import hashlib
    import re

    safe = re.sub(r"[^A-Za-z0-9_]", "_", name, flags=re.ASCII)
    if not safe or safe[0].isdigit():
        safe = prefix + safe
    if len(safe) > IDENTIFIER_MAX:
        safe = safe[: IDENTIFIER_MAX - 9] + "_" + hashlib.sha1(name.encode("utf-8", "surrogatepass")).hexdigest()[:8]
    return safe


def rig_name(rig: Rig, fallback: str = "rig") -> str:
    """The rig's name for file and prim names: ``rig.name``, else the fallback, made identifier-safe
    (``safe_identifier``, ``rig_`` before a leading digit)."""
    return safe_identifier(rig.name or fallback, prefix="rig_")


def unique_identifiers(names: list[str]) -> list[str]:
    """``safe_identifier`` of each name, made unique in order (``_2``, ``_3``, ... on clashes)."""
    seen: set[str] = set()
    out = []
    for n in names:
        base = safe_identifier(n)
        name, i = base, 2
        while name in seen:
            name, i = f"{base}_{i}", i + 1
        seen.add(name)
        out.append(name)
    return out


def edit_identifiers(rig: Rig) -> list[str]:
    """The rig's edits' names as identifiers, unique, in order (``unique_identifiers``): the names of
    their USD prims, Maya locators and the OSL shader's list of edits."""
    return unique_identifiers([e.name for e in rig.edits])


KEY_ATTRIBUTES: dict[str, str] = {p.name: p.attribute for p in PARAMETERS if p.width == 1}
"""A key's scalar parameter → its attribute name in a DCC (the table's camelCase ``attribute``): USD's
``shadingRig:<attribute>`` and a Maya locator's attribute (``normal_smoothing`` → ``normalSmoothing``).
``position`` has none: it is the locator's translate."""


def _camel(name: str) -> str:
    """``shade_intensity`` → ``shadeIntensity``: a field's name as DCC attributes spell it."""
    first, *rest = name.split("_")
    return first + "".join(part.capitalize() for part in rest)


TOON_ATTRIBUTES: dict[str, str] = {f.name: _camel(f.name) for f in fields(Toon)}
"""A toon field → its DCC attribute name (camelCase): USD's ``shadingRig:toon:<attribute>`` and the Maya
group's attribute (``shade_intensity`` → ``shadeIntensity``), in ``Toon``'s order."""


def key_blend_plan(lights: Any, edit_name: str) -> dict[str, Any]:
    """``rigs._blend.blend_plan`` of an edit's key lights (MODEL.md version 2's "linear" blend), for the
    exporters that bake it; a set of keys the blend cannot place is a ``ShadingRigError`` naming the edit."""
    import numpy as np

    from .._blend import blend_plan

    try:
        return blend_plan(np.asarray(lights, dtype=np.float64).reshape(-1, 3))
    except ValueError as e:
        raise ShadingRigError(f"edit {edit_name!r}: {e}") from None
