"""``shadingrig examples``: the bundled meshes, listed and copied out with a starter job.

``copy NAME -o DIR`` writes ``DIR/<mesh>.obj`` and ``DIR/job.json``: the job names the rig after the mesh,
frames the mesh with a 256² camera from its front, and keys two lights at azimuth −60° and +60°
(elevation 30°), with no targets yet: ``shadingrig paintover DIR/job.json -o DIR/paint/`` renders the
templates to paint over, and the loop goes on from there (README, "The loop a TD runs").
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shadingrig.rigs import ShadingRigError, check_output_folder, write_bytes_atomic, write_text_atomic


@dataclass(frozen=True)
class Example:
    """A bundled mesh: its name, its file under ``shadingrig.examples``, what it is, where its front faces."""

    name: str
    file: str
    what: str
    front: tuple[float, float, float]


EXAMPLES: tuple[Example, ...] = (
    Example("suzanne", "meshes/suzanne.obj", "Blender's monkey head, 968 triangles, face towards +Z", (0.0, 0.2, 1.0)),
    Example("spot", "meshes/spot.obj", "Spot the cow (Keenan Crane, CC0), 5,856 triangles, head towards -Z", (0.5, 0.21, -0.84)),
)
"""The bundled meshes (licences: ``examples/meshes/README.md``)."""

STARTER_SIZE = 256
"""The starter job's camera size in pixels (square)."""

STARTER_LIGHTS: tuple[tuple[str, float, float], ...] = (("key_left", -60.0, 30.0), ("key_right", 60.0, 30.0))
"""The starter job's keyframes: name, azimuth and elevation in degrees (about the mesh's up axis)."""


def example_named(name: str) -> Example:
    """The bundled example called ``name``, else a ``ShadingRigError`` listing them."""
    for e in EXAMPLES:
        if e.name == name:
            return e
    raise ShadingRigError(f"no bundled example {name!r}: choose one of {', '.join(e.name for e in EXAMPLES)} "
                          "(`shadingrig examples` lists them)")


def example_lines() -> list[str]:
    """What ``shadingrig examples`` prints: one line per mesh (name, what, file) and how to copy one out."""
    from shadingrig.examples import example_path

    width = max(len(e.name) for e in EXAMPLES)
    lines = [f"{e.name:<{width}}  {e.what}  ({example_path(e.file)})" for e in EXAMPLES]
    lines.append(f"copy one out with a starter job: shadingrig examples copy {EXAMPLES[0].name} -o DIR")
    return lines


def starter_job(example: Example, mesh: Any) -> dict[str, Any]:
    """The starter job of an example: the mesh beside it, a framing camera from its front, two key lights."""
    from shadingrig.render import Camera

    camera = Camera.framing(mesh, STARTER_SIZE, STARTER_SIZE, direction=example.front).to_dict()
    camera = {k: [round(float(x), 4) for x in v] if isinstance(v, (list, tuple)) else v for k, v in camera.items()}
    return {
        "name": example.name,
        "mesh": Path(example.file).name,
        "up": "Y",
        "camera": camera,
        "toon": {"shadow_threshold": 0.0},
        "targets": {"tones": 2, "palette": None},
        "keyframes": [{"name": n, "light": {"azimuth": az, "elevation": el}} for n, az, el in STARTER_LIGHTS],
        "fit": {"max_edits": 8},
    }


def copy_example(name: str, out_dir: str | os.PathLike[str], *, force: bool = False) -> list[Path]:
    """Write the example's mesh and its starter ``job.json`` into ``out_dir`` (created).

    Files already there are kept unless ``force`` (a ``job.json`` there may be the user's): a
    ``ShadingRigError`` names the first one. **Returns:** the paths written (mesh, job).
    """
    from shadingrig.examples import example_path
    from shadingrig.fit import load_job
    from shadingrig.fit.internal import dumps_job
    from shadingrig.render import load_mesh

    example = example_named(name)
    out = check_output_folder(out_dir)
    mesh_out, job_out = out / Path(example.file).name, out / "job.json"
    if not force:
        existing = [p for p in (mesh_out, job_out) if p.exists()]
        if existing:
            raise ShadingRigError(f"{existing[0]} exists already: choose another folder, or --force to replace it")
    src = example_path(example.file)
    job = starter_job(example, load_mesh(src))
    written = [write_bytes_atomic(mesh_out, src.read_bytes()), write_text_atomic(job_out, dumps_job(job))]
    load_job(job_out, require_targets=False)  # the starter job is a job the loop reads
    return written
