"""Exporters: a rig (and its mesh) to files that Blender, USD pipelines, OSL renderers and Maya load.

Each exporter is ``export_<name>(rig, out_dir, **options) -> list[Path]`` in a
private module of its own; ``export_rig`` picks one by name. They read a rig
and its mesh and nothing else, and what they write depends on nothing of
shadingrig at run time. Each plays MODEL.md version 2: the rig's
``interpolation`` names the key blend over light ("linear", whose plan the
exporters precompute with ``rigs._blend.blend_plan``, or the
"spherical-gaussian" blend of version 1 rigs, played as before).
"""

from __future__ import annotations

import os
from importlib import import_module
from pathlib import Path
from typing import Any

from .._errors import ShadingRigError
from .._rig import Rig

EXPORTERS: dict[str, tuple[str, str]] = {
    "blender": ("._blender", "export_blender"),
    "usd": ("._usd", "export_usd"),
    "osl": ("._osl", "export_osl"),
    "maya": ("._maya", "export_maya"),
}
"""Exporter name → (module, function), imported on first use (USD needs ``usd-core``)."""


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


def key_blend_plan(lights: Any, edit_name: str) -> dict[str, Any]:
    """``rigs._blend.blend_plan`` of an edit's key lights (MODEL.md version 2's "linear" blend), for the
    exporters that bake it; a set of keys the blend cannot place is a ``ShadingRigError`` naming the edit."""
    import numpy as np

    from .._blend import blend_plan

    try:
        return blend_plan(np.asarray(lights, dtype=np.float64).reshape(-1, 3))
    except ValueError as e:
        raise ShadingRigError(f"edit {edit_name!r}: {e}") from None


def export_rig(rig: Rig, to: str, out_dir: str | os.PathLike[str], *, name: str | None = None, **options: Any) -> list[Path]:
    """Export ``rig`` with the exporter named ``to`` into the folder ``out_dir`` (created).

    ``name`` (``export --name``) replaces the rig's name for this export: what the files, prims and
    shaders are named after (``rig_name``). **Returns:** the paths written.
    """
    if to not in EXPORTERS:
        raise ShadingRigError(f"unknown export target {to!r}: choose one of {', '.join(EXPORTERS)}")
    if name is not None:
        if not name.strip():
            raise ShadingRigError("--name must not be empty: give the name to export the rig under")
        rig = rig.replace(name=name)
    from .._schema import validate_rig

    validate_rig(rig, source=f"export {to}")  # an exporter is given only a rig that a rig file could hold
    from .._atomic import check_output_folder

    check_output_folder(out_dir)
    module, func = EXPORTERS[to]
    fn = getattr(import_module(module, __name__), func)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return list(fn(rig, out, **options))
