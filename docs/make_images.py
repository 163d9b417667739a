"""Regenerate the README's pictures into docs/images/.

    python docs/make_images.py [--demo DIR]

1. ``spot_plain_vs_rig.png``: the bundled example, plain toon above and with
   its hand-written rig below, under three lights.
2. ``blender_vs_shadingrig.png``: the same rig rendered by shadingrig (left)
   and by Blender's Cycles through the exported add-on (right), two lights.
   Needs the bpy venv (``SHADINGRIG_BPY_PYTHON`` or ``.venv-bpy``, which
   ``tests/run.sh`` creates).
3. ``demo_fit.png``: from a ``shadingrig demo`` folder (``--demo DIR``): per
   keyframe the painting, the fitted rig and the difference overlay.
4. ``suzanne_between.png``: issue 9's example, fitted here (``fit_rig`` on
   ``fit._synthetic.suzanne_stroke_case``, 128², about a minute on 2 cores):
   one forehead shadow stroke painted at azimuth −60° and +60° (elevation 30°).
   Top row, the fitted rig: key A's painting, the rig at 5 lights between the
   keys (``slerp``, ``t = 1/6 … 5/6``), key B's painting; bottom row, the plain
   toon at the same 7 lights. ``--no-between`` leaves it out.
"""

from __future__ import annotations

import argparse
import io
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

HERE = Path(__file__).resolve().parent
OUT = HERE / "images"
LIGHTS = {"key_left": [-0.7, 0.4, -0.3], "key_top": [0.1, 0.9, 0.4], "key_front": [0.5, 0.6, -0.6]}


def _on_white(rgba: np.ndarray) -> np.ndarray:
    a = rgba[..., 3:4].astype(np.float64) / 255.0
    rgb = rgba[..., :3].astype(np.float64) * a + 255.0 * (1 - a)
    return rgb.astype(np.uint8)


def _grid(rows: list[list[np.ndarray]], gap: int = 6) -> np.ndarray:
    h, w = rows[0][0].shape[:2]
    out = np.full((len(rows) * h + (len(rows) - 1) * gap, len(rows[0]) * w + (len(rows[0]) - 1) * gap, 3), 255, np.uint8)
    for r, row in enumerate(rows):
        for c, im in enumerate(row):
            out[r * (h + gap) : r * (h + gap) + h, c * (w + gap) : c * (w + gap) + w] = im[..., :3]
    return out


def example_images() -> None:
    from shadingrig._commands import load_camera
    from shadingrig.examples import example_path
    from shadingrig.render import gbuffer, load_mesh, render_tones, tone_rgba
    from shadingrig.rigs import Rig, normalize_light

    rig = Rig.load(example_path("spot_rig.json"))
    cam = load_camera(example_path("spot_camera.json"))
    mesh = load_mesh(rig.mesh_path)
    gb = gbuffer(mesh, cam)
    plain = rig.replace(edits=())
    top, bottom = [], []
    for L in LIGHTS.values():
        L = normalize_light(L)
        top.append(_on_white(tone_rgba(rig, render_tones(plain, gb, L, cam))))
        bottom.append(_on_white(tone_rgba(rig, render_tones(rig, gb, L, cam))))
    Image.fromarray(_grid([top, bottom])).save(OUT / "spot_plain_vs_rig.png")


def blender_images() -> None:
    from shadingrig._commands import load_camera
    from shadingrig.examples import example_path
    from shadingrig.render import gbuffer, load_mesh, render_tones, tone_rgba
    from shadingrig.rigs import Rig, normalize_light
    from shadingrig.rigs.export import export_rig

    py = os.environ.get("SHADINGRIG_BPY_PYTHON") or str(HERE.parent / ".venv-bpy" / "bin" / "python")
    rig = Rig.load(example_path("spot_rig.json"))
    cam = load_camera(example_path("spot_camera.json"))
    mesh = load_mesh(rig.mesh_path)
    gb = gbuffer(mesh, cam)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        export_rig(rig, "blender", tmp / "blender")
        (tmp / "camera.json").write_text(Path(example_path("spot_camera.json")).read_text())
        names = ["key_left", "key_top"]
        cmd = [py, str(tmp / "blender" / "shadingrig_blender.py"), "--", str(next((tmp / "blender").glob("*.json"))),
               str(tmp / "out.blend"), "--camera", str(tmp / "camera.json")]
        for n in names:
            cmd += ["--light", ",".join(str(x) for x in LIGHTS[n])]
        cmd += ["--render", str(tmp / "render{i}.png")]
        subprocess.run(cmd, check=True, capture_output=True, timeout=600)
        for i, n in enumerate(names):
            ours = _on_white(tone_rgba(rig, render_tones(rig, gb, normalize_light(LIGHTS[n]), cam)))
            theirs = _on_white(np.asarray(Image.open(tmp / f"render{i}.png").convert("RGBA")))
            rows.append([ours, theirs])
    Image.fromarray(_grid(rows)).save(OUT / "blender_vs_shadingrig.png")


def demo_images(demo: Path) -> None:
    rows = []
    for key in ("key_left", "key_front"):
        ims = [np.asarray(Image.open(demo / "fit" / "report" / f"{key}_{k}.png").convert("RGBA")) for k in ("target", "fit", "diff")]
        rows.append([_on_white(im) for im in ims])
    Image.fromarray(_grid(rows)).save(OUT / "demo_fit.png")


def between_strip(rig, bc, count: int = 5) -> np.ndarray:
    """Rig row (key A's painting, the rig at ``count`` lights strictly between the keys, key B's painting)
    over the plain row (the plain toon at the same lights), cropped to the mesh."""
    from shadingrig.fit.internal import sweep_ts
    from shadingrig.render import gbuffer, render_tones, tone_rgba

    gb = gbuffer(bc.case.mesh, bc.camera)
    plain = rig.replace(edits=())
    ts = [0.0, *sweep_ts(count).tolist(), 1.0]
    paint = [k.paintings[0].labels for k in bc.case.keys]
    top = [paint[0]] + [render_tones(rig, gb, bc.light(t), bc.camera) for t in ts[1:-1]] + [paint[1]]
    bottom = [render_tones(plain, gb, bc.light(t), bc.camera) for t in ts]
    ys, xs = np.nonzero(gb.mask)
    pad = 2
    y0, y1 = max(0, ys.min() - pad), min(gb.mask.shape[0], ys.max() + pad + 1)
    x0, x1 = max(0, xs.min() - pad), min(gb.mask.shape[1], xs.max() + pad + 1)
    crop = lambda t: _on_white(tone_rgba(rig, np.asarray(t)))[y0:y1, x0:x1]  # noqa: E731
    return _grid([[crop(t) for t in top], [crop(t) for t in bottom]], gap=4)


def suzanne_between_images(size: int = 128) -> None:
    from shadingrig.fit import FitSettings, fit_rig
    from shadingrig.fit.internal import suzanne_stroke_case

    bc = suzanne_stroke_case(size)
    rig = fit_rig(bc.case.mesh, bc.case.keys, bc.case.toon, settings=FitSettings(max_edits=8)).rig
    Image.fromarray(between_strip(rig, bc)).save(OUT / "suzanne_between.png")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demo", type=Path, default=None, help="a folder written by `shadingrig demo`")
    ap.add_argument("--no-blender", action="store_true")
    ap.add_argument("--no-between", action="store_true", help="leave out suzanne_between.png (it runs a fit)")
    a = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    example_images()
    if not a.no_blender:
        blender_images()
    if a.demo:
        demo_images(a.demo)
    if not a.no_between:
        suzanne_between_images()
    return 0


if __name__ == "__main__":
    sys.exit(main())
