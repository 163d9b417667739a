"""Paintover templates: they read back as the plain toon, and their job.json closes the loop."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from shadingrig.fit import load_job
from shadingrig.fit._paintover import plain_tones, write_paintover
from shadingrig.fit._targets import TEMPLATE_GREYS, check_target, read_target
from shadingrig.render import gbuffer, load_mesh, render_tones
from shadingrig.rigs import Rig, ShadingRigError

MESHES = Path(__file__).resolve().parent.parent / "examples" / "meshes"
# Suzanne's bounding-box centre is about (-2.49, 1.25, 4.10).
CAMERA = {"position": [-2.49, 1.25, 11.5], "target": [-2.49, 1.25, 4.1], "fov": 30, "width": 48, "height": 40}


def _job(tmp_path: Path, **changes) -> Path:
    shutil.copy(MESHES / "suzanne.obj", tmp_path / "suzanne.obj")
    data = {
        "mesh": "suzanne.obj",
        "camera": CAMERA,
        "keyframes": [
            {"name": "key_left", "light": [-0.6, 0.4, 0.7]},
            {"name": "key_side", "light": {"azimuth": 80, "elevation": 10}, "camera": {"position": [2.0, 1.5, 10.5]}},
        ],
        "fit": {"max_edits": 3, "seed": 5, "reseed_rounds": 1},
    }
    data.update(changes)
    p = tmp_path / "job.json"
    p.write_text(json.dumps(data))
    return p


def _expected_tones(job, kf, backend, thresholds=(0.0, None)) -> tuple[np.ndarray, np.ndarray]:
    """The plain toon from first principles: S = n · L, tone by MODEL.md's bands."""
    g = gbuffer(load_mesh(job.mesh_path), kf.camera, backend)
    s = np.einsum("hwc,c->hw", g.normal.astype(np.float64), kf.light)
    lo, hi = thresholds
    t = np.where(s <= lo, 0, 1)
    if hi is not None:
        t = np.where(s > hi, 2, t)
    return np.where(g.mask, t, -1).astype(np.int8), g.mask


def test_templates_read_back_as_the_plain_toon(tmp_path: Path, backend: str):
    job = load_job(_job(tmp_path), require_targets=False)
    out = tmp_path / "paint"
    written = write_paintover(job, out, backend=backend)
    assert written == [out.resolve() / "key_left.png", out.resolve() / "key_side.png", out.resolve() / "job.json"]
    for kf, png in zip(job.keyframes, written):
        img = Image.open(png)
        assert img.mode == "RGBA" and img.size == (48, 40)
        rgba = np.asarray(img)
        labels = read_target(png, 48, 40, tones=2)
        expected, mask = _expected_tones(job, kf, backend)
        assert mask.mean() > 0.1
        # Exactly the plain toon (a rig with no edits) on the mesh, not cared off it.
        g = gbuffer(load_mesh(job.mesh_path), kf.camera, backend)
        plain = render_tones(Rig(edits=(), pivot=(0.0, 0.0, 0.0), toon=job.toon), g, kf.light, kf.camera)
        np.testing.assert_array_equal(labels, plain)
        # ... which is MODEL.md's shadow where S = n · L ≤ 0 (but at float32 rounding of S).
        s = np.einsum("hwc,c->hw", g.normal.astype(np.float64), kf.light)
        sure = mask & (np.abs(s) > 1e-5)
        np.testing.assert_array_equal(labels[sure], expected[sure])
        assert (labels[~mask] == -1).all()
        assert (rgba[~mask, 3] == 0).all() and (rgba[mask, 3] == 255).all()
        greys = set(np.unique(rgba[mask, 0]))
        assert greys <= {round(TEMPLATE_GREYS[2][0] * 255), round(TEMPLATE_GREYS[2][1] * 255)}
        assert len(greys) == 2  # both shadow and lit appear
        np.testing.assert_array_equal(check_target(labels, mask, png), mask)


def test_template_job_closes_the_loop(tmp_path: Path):
    job = load_job(_job(tmp_path), require_targets=False)
    out = tmp_path / "templates"
    write_paintover(job, out, backend="embree")
    d = json.loads((out / "job.json").read_text())
    assert d["mesh"] == "../suzanne.obj"
    assert [k["target"] for k in d["keyframes"]] == ["key_left.png", "key_side.png"]
    again = load_job(out / "job.json")  # targets now exist
    assert again.name == job.name == "suzanne"  # a job.json without a name: the mesh's stem
    assert again.fit_options == job.fit_options
    assert again.camera == job.camera
    assert [k.camera for k in again.keyframes] == [k.camera for k in job.keyframes]
    for a, b in zip(again.keyframes, job.keyframes):
        np.testing.assert_allclose(a.light, b.light, atol=1e-15)
        assert a.target_path == (out / f"{a.name}.png").resolve()


def test_three_tone_templates(tmp_path: Path):
    path = _job(tmp_path, toon={"highlight_threshold": 0.8, "outline_threshold": 0.2}, targets={"tones": 3})
    job = load_job(path, require_targets=False)
    pngs = write_paintover(job, tmp_path / "t3", backend="embree")
    for kf, png in zip(job.keyframes, pngs):
        labels = read_target(png, kf.camera.width, kf.camera.height, tones=3)
        expected, mask = _expected_tones(job, kf, "embree", (0.0, 0.8))
        s = np.einsum("hwc,c->hw", gbuffer(load_mesh(job.mesh_path), kf.camera, "embree").normal.astype(np.float64), kf.light)
        sure = ~mask | ((np.abs(s) > 1e-5) & (np.abs(s - 0.8) > 1e-5))
        np.testing.assert_array_equal(labels[sure], expected[sure])  # outlines are not painted: tones only
        assert set(np.unique(labels[mask])) == {0, 1, 2}
    tones, mask = plain_tones(job, job.keyframes[0], backend="embree")
    assert tones.shape == (40, 48) and mask.dtype == bool


def test_mesh_out_of_view(tmp_path: Path):
    path = _job(tmp_path, keyframes=[
        {"name": "front", "light": [0, 0, 1]},
        {"name": "away", "light": [0, 0, 1], "camera": {"target": [-2.49, 1.25, 30.0], "position": [-2.49, 1.25, 20.0]}},
    ])
    job = load_job(path, require_targets=False)
    with pytest.raises(ShadingRigError) as e:
        write_paintover(job, tmp_path / "out", backend="embree")
    msg = str(e.value)
    assert msg.startswith(f"{path}: the mesh is not in view of keyframe away's camera:") and "suzanne.obj" in msg
    assert not (tmp_path / "out" / "front.png").exists()  # nothing half-written


def test_paintings_are_kept_and_the_missing_templates_written(tmp_path: Path):
    job = load_job(_job(tmp_path), require_targets=False)
    out = tmp_path / "paint"
    out.mkdir()
    (out / "key_side.png").write_bytes(b"my painting")
    written = write_paintover(job, out, backend="embree")
    assert written == [(out / "key_left.png").resolve(), (out / "job.json").resolve()]
    assert (out / "key_side.png").read_bytes() == b"my painting"  # anything that is not its template is a painting
    assert json.loads((out / "job.json").read_text())["keyframes"][1]["target"] == "key_side.png"
    write_paintover(job, out, backend="embree", overwrite=True)
    assert Image.open(out / "key_side.png").size == (48, 40)
