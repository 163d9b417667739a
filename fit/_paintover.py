"""Paintover templates: the plain toon shading of each keyframe, ready to paint over.

For every keyframe, the mesh is shaded with no edits (a rig with zero edits
and the job's toon block, outlines off) under the keyframe's light, from its
camera, and written as an 8-bit RGBA PNG at the camera's size: each tone in
the grey of ``TEMPLATE_GREYS`` (2 tones: shadow 0.3, lit 0.85; 3 tones:
0.15, 0.5, 0.9), the mesh mask as alpha (0 off the mesh). These greys read
back as their own tones, so an untouched template is a target that asks for
the plain toon. Beside them ``job.json`` points its targets at the templates:
paint over them and run the fit on that file.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from ..rigs._atomic import check_output_folder, write_bytes_atomic
from ..rigs._errors import ShadingRigError
from ..rigs._rig import Rig
from ._job import Job, Keyframe, write_job
from ._targets import label_rgba, png_bytes


def plain_tones(job: Job, keyframe: Keyframe, mesh=None, backend: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The plain toon tones of one keyframe (no edits, outlines off) and its mesh mask.

    **Arguments:** ``job``; ``keyframe`` one of its keyframes; ``mesh`` the
    loaded mesh (read from ``job.mesh_path`` when ``None``); ``backend`` the
    G-buffer backend (default the job's).

    **Returns:** ``(tones, mask)``: int ``(H, W)`` tones (−1 off the mesh, 0
    shadow, 1 lit, 2 highlight) and the bool mesh mask ``(H, W)``.

    Raises ``ShadingRigError`` when the mesh is not in view of the keyframe's camera.
    """
    from ..render import gbuffer, load_mesh, render_tones

    mesh = load_mesh(job.mesh_path) if mesh is None else mesh
    backend = backend or job.fit_options.backend
    cam = keyframe.camera
    g = gbuffer(mesh, cam, backend, light=keyframe.light if job.toon.cast_shadows else None)
    if not g.mask.any():
        centre = ", ".join(f"{c:.4g}" for c in mesh.centre)
        raise ShadingRigError(
            f"{job.path}: the mesh is not in view of keyframe {keyframe.name}'s camera: none of its {cam.width}×{cam.height} "
            f"rays hits {Path(job.mesh_path).name}; aim the camera's target at the mesh (its bounding-box "
            f"centre is [{centre}]) and move it back until the mesh fits"
        )
    rig = Rig(edits=(), pivot=tuple(float(c) for c in mesh.centre), up=job.up, toon=job.toon.replace(outline_threshold=None))
    tones = np.asarray(render_tones(rig, g, keyframe.light, cam, keyframe.frame))
    return tones, np.asarray(g.mask, dtype=bool)


def write_paintover(
    job: Job, out_dir: str | os.PathLike[str], backend: str | None = None, *, overwrite: bool = False
) -> list[Path]:
    """Write a template per keyframe, ``DIR/<keyframe>.png``, and ``DIR/job.json`` pointing at them.

    **Arguments:**

    - ``job``: a loaded job (its targets need not exist:
      ``load_job(path, require_targets=False)``).
    - ``out_dir``: the folder, created if needed.
    - ``backend``: G-buffer backend, default ``job.fit_options.backend``.
    - ``overwrite``: with ``False`` (default) nothing is written when any of
      the files exists already (it may be a painting).

    **Returns:** the paths written: the PNGs in keyframe order, then ``job.json``.

    ``DIR/job.json`` is the job with every target pointing at its template and
    the mesh path relative to ``DIR``. Every file is written atomically.
    Raises ``ShadingRigError`` when a keyframe's camera does not see the mesh,
    or when files exist and ``overwrite`` is ``False``.
    """
    from ..render import load_mesh

    out = check_output_folder(out_dir).resolve()
    pngs = [out / f"{k.name}.png" for k in job.keyframes]
    job_path = out / "job.json"
    if not overwrite:
        existing = [p for p in (*pngs, job_path) if p.exists()]
        if existing:
            raise ShadingRigError(
                f"{existing[0]} exists already (it may be a painting): choose an empty folder or overwrite"
                + (f" ({len(existing)} files would be replaced)" if len(existing) > 1 else "")
            )
    mesh = load_mesh(job.mesh_path)
    images = []
    for k in job.keyframes:
        tones, _ = plain_tones(job, k, mesh, backend)
        images.append(png_bytes(label_rgba(tones, job.tones)))
    written = [write_bytes_atomic(p, data) for p, data in zip(pngs, images)]
    template_job = dataclasses.replace(
        job,
        path=job_path,
        keyframes=tuple(dataclasses.replace(k, target_path=p) for k, p in zip(job.keyframes, pngs)),
    )
    written.append(write_job(template_job, job_path))
    return written
