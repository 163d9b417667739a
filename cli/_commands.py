"""What the command line's commands do, as library functions (the CLI only parses and prints)."""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from shadingrig.rigs import Rig, ShadingRigError, write_bytes_atomic


def _png_bytes(rgba: np.ndarray) -> bytes:
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgba)).save(buf, format="PNG")
    return buf.getvalue()


def load_camera(path: str | os.PathLike[str]):
    """A camera from a JSON file (a camera, or a job file: its ``camera``), with errors naming the file.

    A job file is told from a camera by its ``keyframes`` or ``mesh`` key.
    """
    from shadingrig.render import Camera

    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ShadingRigError(f"{p}: no such camera file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ShadingRigError(f"{p}: cannot read the camera JSON ({e})") from None
    where = str(p)
    if isinstance(data, dict) and ("keyframes" in data or "mesh" in data):
        if not isinstance(data.get("camera"), dict):
            raise ShadingRigError(f"{p}: a job file without a camera object: give a camera or a job with one")
        data, where = data["camera"], f"{p}: camera"
    try:
        return Camera.from_dict(data, where=where)
    except ShadingRigError as e:
        msg = str(e)
        raise ShadingRigError(msg if str(p) in msg else f"{p}: {msg}") from None


def parse_sweep(text: str, elevation: float, up: str) -> list[tuple[str, np.ndarray]]:
    """``--sweep AZ0:AZ1:N``: ``N ≥ 2`` lights at azimuths evenly from AZ0 to AZ1 (both included), in degrees,
    at ``elevation``; each with its caption ``az A° el E°``."""
    from shadingrig.rigs import light_from_angles

    try:
        a0, a1, n_text = text.split(":")
        az0, az1, n = float(a0), float(a1), int(n_text)
    except ValueError:
        raise ShadingRigError(f"--sweep must be AZ0:AZ1:N (degrees, degrees, a count), e.g. -90:90:7, got {text!r}") from None
    if not (math.isfinite(az0) and math.isfinite(az1) and math.isfinite(elevation)):
        raise ShadingRigError(f"--sweep and --elevation must be finite degrees, got {text!r} at {elevation}")
    if not 2 <= n <= SHEET_MAX:
        raise ShadingRigError(f"--sweep's count must be 2 to {SHEET_MAX} lights, got {n}")
    return [(f"az {az:g}° el {elevation:g}°", light_from_angles(az, elevation, up))  # type: ignore[arg-type]
            for az in np.linspace(az0, az1, n).round(6)]


SHEET_MAX = 64
"""The most lights one ``render`` call puts on a contact sheet."""

SHEET_COLUMNS = 8
"""Tiles per row of a contact sheet."""


def contact_sheet(tiles: list[np.ndarray], captions: list[str]) -> np.ndarray:
    """Tiles (RGBA, one size) in rows of ``SHEET_COLUMNS``, each over a light grey with its caption below.

    **Returns:** an opaque 8-bit RGBA image ``(rows (H + 14), cols W, 4)``.
    """
    from PIL import Image, ImageDraw

    h, w = tiles[0].shape[:2]
    band = 14
    cols = min(len(tiles), SHEET_COLUMNS)
    rows = -(-len(tiles) // cols)
    sheet = Image.new("RGBA", (cols * w, rows * (h + band)), (235, 235, 235, 255))
    draw = ImageDraw.Draw(sheet)
    for i, (tile, caption) in enumerate(zip(tiles, captions)):
        x, y = (i % cols) * w, (i // cols) * (h + band)
        im = Image.fromarray(np.ascontiguousarray(tile), "RGBA")
        sheet.alpha_composite(im, (x, y))
        draw.text((x + 3, y + h + 1), caption, fill=(30, 30, 30, 255))
    return np.asarray(sheet)


def render_rig(
    rig_path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    light: np.ndarray | list[tuple[str, np.ndarray]],
    *,
    camera_path: str | os.PathLike[str] | None = None,
    size: tuple[int, int] | None = None,
    backend: str = "mitsuba",
    frame: float | None = None,
    field_path: str | os.PathLike[str] | None = None,
    plain: bool = False,
) -> list[Path]:
    """``shadingrig render``: the rig's toon image under ``light`` as RGBA PNG (and the field as .npy).

    ``light`` is one unit vector, or a list of ``(caption, light)``: with more than one, ``out`` is a contact
    sheet (:func:`contact_sheet`) of one tile per light, the mesh traced once (once per light where the rig
    casts shadows). ``plain`` renders the toon without the rig's edits.
    """
    from shadingrig.render import Camera, gbuffer, load_mesh, render_field, render_tones, tone_rgba

    from shadingrig.rigs import check_output_file

    lights = [("", np.asarray(light, np.float64))] if isinstance(light, np.ndarray) else list(light)
    if not lights:
        raise ShadingRigError("give the light as --light X,Y,Z or as --azimuth DEG --elevation DEG")
    if len(lights) > SHEET_MAX:
        raise ShadingRigError(f"at most {SHEET_MAX} lights on one contact sheet, got {len(lights)}")
    check_output_file(out)
    if field_path is not None:
        if len(lights) > 1:
            raise ShadingRigError("--field writes one light's field: give one light, not a sweep or a list")
        check_output_file(field_path, "--field")
    rig = Rig.load(rig_path)
    if rig.mesh_path is None:
        raise ShadingRigError(f"{rig_path}: the rig names no mesh.path to render")
    if rig.drive == "frame" and frame is None:
        raise ShadingRigError(f"{rig_path} is driven by frame: give --frame N")
    if frame is not None and not math.isfinite(frame):
        raise ShadingRigError(f"--frame must be a finite number, got {frame}")
    if plain:
        rig = rig.replace(edits=())
    mesh = load_mesh(rig.mesh_path)
    if camera_path is not None:
        camera = load_camera(camera_path)
        if size is not None:
            camera = camera.with_size(*size)
    else:
        w, h = size or (512, 512)
        camera = Camera.framing(mesh, w, h)
    tiles, gb = [], None
    for _, L in lights:
        if gb is None or rig.toon.cast_shadows:
            gb = gbuffer(mesh, camera, backend=backend, light=L if rig.toon.cast_shadows else None)
            if not gb.mask.any():
                raise ShadingRigError(f"the camera does not see the mesh {mesh.path}: aim its target at the mesh")
        tiles.append(tone_rgba(rig, render_tones(rig, gb, L, camera, frame)))
    image = tiles[0] if len(tiles) == 1 else contact_sheet(tiles, [c for c, _ in lights])
    written = [write_bytes_atomic(out, _png_bytes(image))]
    if field_path is not None:
        import io

        buf = io.BytesIO()
        np.save(buf, render_field(rig, gb, lights[0][1], frame).astype(np.float32))
        written.append(write_bytes_atomic(field_path, buf.getvalue()))
    return written


# ---------------------------------------------------------------- the demo
DEMO_LIGHTS = {"key_left": [-0.7, 0.4, -0.3], "key_top": [0.1, 0.9, 0.4], "key_front": [0.5, 0.6, -0.6]}


def _paint_demo(template: np.ndarray, camera, light_name: str) -> np.ndarray:
    """Paint over a template procedurally, as an artist would: shapes in image space.

    A light patch over the face, a shadow crescent under the belly, a shadow
    stroke along the neck (all drawn with Pillow over the template's greys).
    """
    from PIL import Image, ImageDraw

    im = Image.fromarray(template)
    alpha = np.asarray(im)[..., 3].copy()
    draw = ImageDraw.Draw(im)
    lit, shadow = (217, 217, 217, 255), (77, 77, 77, 255)

    def at(p):
        xy, _ = camera.project(np.asarray([p], dtype=np.float64))
        return float(xy[0, 0]), float(xy[0, 1])

    s = camera.height / 256.0
    fx, fy = at([0.15, 0.35, -0.75])  # the face
    draw.ellipse([fx - 34 * s, fy - 24 * s, fx + 30 * s, fy + 30 * s], fill=lit)
    bx, by = at([0.35, -0.35, 0.35])  # the belly: a crescent, an ellipse less an offset one
    crescent = Image.new("L", im.size, 0)
    cd = ImageDraw.Draw(crescent)
    cd.ellipse([bx - 40 * s, by - 10 * s, bx + 34 * s, by + 22 * s], fill=255)
    cd.ellipse([bx - 44 * s, by - 22 * s, bx + 30 * s, by + 6 * s], fill=0)
    im.paste(Image.new("RGBA", im.size, shadow), mask=crescent)
    if light_name != "key_top":
        nx, ny = at([0.4, 0.45, -0.2])  # the neck
        draw.line([nx - 10 * s, ny - 16 * s, nx + 8 * s, ny + 14 * s], fill=shadow, width=max(2, int(6 * s)))
    out = np.asarray(im).copy()
    out[..., 3] = alpha  # painting never extends the cared-for area
    return out


def run_demo(out: str | os.PathLike[str], *, fit: bool = True, quiet: bool = False) -> dict[str, Any] | None:
    """``shadingrig demo``: render the bundled example, then paint over its templates and fit them.

    Writes ``OUT/example/`` (the hand-written rig on Spot, plain and with its
    edits, under three lights), and with ``fit``: ``OUT/paint/`` (templates,
    the procedural paintings, the job) and ``OUT/fit/`` (rig.json,
    report.html, and the fitted rig rendered under every light).
    """
    from shadingrig.examples import example_path
    from shadingrig.render import gbuffer, load_mesh, render_tones, tone_rgba
    from shadingrig.rigs import normalize_light

    out = Path(out)
    ex = out / "example"
    ex.mkdir(parents=True, exist_ok=True)
    mesh_src = example_path("meshes/spot.obj")
    shutil.copyfile(mesh_src, ex / "spot.obj")
    rig = Rig.load(example_path("spot_rig.json"))
    rig = rig.replace(mesh_path=str((ex / "spot.obj").resolve()))
    rig.save(ex / "rig.json")
    camera = load_camera(example_path("spot_camera.json"))
    mesh = load_mesh(ex / "spot.obj")
    gb = gbuffer(mesh, camera)
    plain = rig.replace(edits=())
    for name, L in DEMO_LIGHTS.items():
        L = normalize_light(L)
        write_bytes_atomic(ex / f"{name}_plain.png", _png_bytes(tone_rgba(rig, render_tones(plain, gb, L, camera))))
        write_bytes_atomic(ex / f"{name}_rig.png", _png_bytes(tone_rgba(rig, render_tones(rig, gb, L, camera))))
    if not fit:
        return None

    from shadingrig.fit import load_job, run_job, write_paintover
    from shadingrig.fit.internal import job_from_dict

    paint = out / "paint"
    job_data = {
        "mesh": str((ex / "spot.obj").resolve()),
        "name": "spot_demo_fit",
        "camera": camera.to_dict(),
        "toon": {"shadow_threshold": 0.0},
        "targets": {"tones": 2, "palette": None},
        "keyframes": [{"name": n, "light": DEMO_LIGHTS[n]} for n in ("key_left", "key_front")],
        "fit": {"max_edits": 6},
    }
    job = job_from_dict(job_data, out, name="spot_demo_fit", require_targets=False)
    written = write_paintover(job, paint, overwrite=True)
    from PIL import Image

    for p in written:
        if p.suffix == ".png":
            template = np.asarray(Image.open(p).convert("RGBA"))
            write_bytes_atomic(p, _png_bytes(_paint_demo(template, camera, p.stem)))
    from shadingrig._progress import make_progress

    with make_progress(quiet) as progress:
        summary = run_job(load_job(paint / "job.json"), out / "fit", progress=progress)
    fitted = Rig.load(out / "fit" / "rig.json")
    for name, L in DEMO_LIGHTS.items():
        L = normalize_light(L)
        write_bytes_atomic(out / "fit" / f"{name}_fitted.png", _png_bytes(tone_rgba(fitted, render_tones(fitted, gb, L, camera))))
    return summary
