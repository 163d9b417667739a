"""Exporters: a rig (and its mesh) to files that Blender, USD pipelines, OSL renderers and Maya load.

Each exporter is ``export_<name>(rig, out_dir, **options) -> list[Path]`` in a
private module of its own, exported here with what a user of its files needs (``read_usd_rig``,
``shader_text``, ``addon_source``, ``script_text``); ``export_rig`` picks one by name. They read a rig
and its mesh and nothing else, and what they write depends on nothing of
shadingrig at run time. Each plays MODEL.md version 2: the rig's
``interpolation`` names the key blend over light ("linear", whose plan the
exporters precompute with ``rigs._blend.blend_plan``, or the
"spherical-gaussian" blend of version 1 rigs, played as before).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .._errors import ShadingRigError
from .._rig import Rig
from ._shared import (
    IDENTIFIER_MAX as IDENTIFIER_MAX,
    KEY_ATTRIBUTES as KEY_ATTRIBUTES,
    TOON_ATTRIBUTES as TOON_ATTRIBUTES,
    edit_identifiers as edit_identifiers,
    key_blend_plan as key_blend_plan,
    rig_name as rig_name,
    safe_identifier as safe_identifier,
    unique_identifiers as unique_identifiers,
)
from ._blender import addon_source as addon_source, export_blender as export_blender
from ._maya import export_maya as export_maya, script_text as script_text
from ._osl import (
    blend_defaults as blend_defaults,
    export_osl as export_osl,
    ordered_keys as ordered_keys,
    shader_defaults as shader_defaults,
    shader_name as shader_name,
    shader_text as shader_text,
    uses_linear_blend as uses_linear_blend,
)
from ._usd import export_usd as export_usd, read_usd_rig as read_usd_rig

EXPORTERS: dict[str, Callable[..., list[Path]]] = {
    "blender": export_blender,
    "usd": export_usd,
    "osl": export_osl,
    "maya": export_maya,
}
"""Exporter name → its function (USD's imports usd-core only when it runs)."""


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
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return list(EXPORTERS[to](rig, out, **options))
