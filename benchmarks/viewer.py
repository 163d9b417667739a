"""The viewer in headless Chromium (software GL, SwiftShader), in one run: ``python benchmarks/viewer.py``.

Prints:

- the frame time at 1280×720 of Spot with 16 edits of 4 keys each (a model-made rig, linear blend), and
  of the same page with the plain toon shader (the page's "plain toon" mode: ``S = n · L``, the same
  bands), as the median over rounds that alternate the two, and their ratio (the issue's goal: ≤ 3×);
  beside them the same rig with every edit at every pixel (``cull=0``: the page before it culled edits
  cluster by cluster, render/_clusters.py), the rig with the key blend inside the shading pass
  (``blend=inline``), which the page uses where float render targets are missing, and the bundled
  fitted rig (``examples/spot_rig.json``) with and without culling;
- for a 100k-triangle mesh (Spot, midpoint-subdivided twice, and a strip of its triangles once more):
  the page's size in MB (goal ≤ 8), the time ``shadingrig view`` takes to write it, and the page's load
  time (navigation to the first frame drawn and waited for: the page is interactive; goal ≤ 2 s), with
  the page's own marks (JSON parsed, GLSL compiled, buffers uploaded, first frame).

A frame is one draw and a 1-pixel ``readPixels`` that waits for it (``shadingrig.timeFrames``: the light
moves a little every frame, so the blend pass runs each time). Software GL shares the CPU with everything
else on the machine: the load average is printed with the numbers.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from shadingrig.render import Camera, load_mesh, view_rig, viewer_html
from shadingrig.render.internal import CHROMIUM_ARGS, chromium_path, file_url

WIDTH, HEIGHT = 1280, 720
TRIANGLES = 100_000


def rig_16_edits():
    from shadingrig.fit.internal import model_case

    case = model_case(11, size=96, edits=16, keys=4, mesh_name="spot", min_effect=0.0005)
    assert len(case.truth.edits) == 16 and all(len(e.keys) == 4 for e in case.truth.edits)
    return case.truth


def big_mesh(path: Path, triangles: int = TRIANGLES) -> Path:
    """Spot subdivided (every triangle into 4, twice), then a strip of triangles once more, to ``triangles``."""
    import trimesh
    from trimesh.remesh import subdivide

    from shadingrig.examples import example_path

    spot = load_mesh(example_path("meshes/spot.obj"))
    v, f = subdivide(spot.vertices, spot.faces)
    v, f = subdivide(v, f)
    extra = max(0, -(-(triangles - len(f)) // 3))
    if extra:
        v, f = subdivide(v, f, face_index=np.arange(extra))
    trimesh.Trimesh(v, f, process=False).export(path)
    return path


def time_frames(page, frames: int, rounds: int) -> dict[str, float]:
    out: dict[str, list[float]] = {"rig": [], "plain": []}
    for _ in range(rounds):
        for mode in ("rig", "plain"):
            out[mode].append(page.evaluate(f"shadingrig.timeFrames({frames}, '{mode}')"))
    return {k: statistics.median(v) for k, v in out.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=8, help="frames per timing (default 8)")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rig / plain rounds (default 3)")
    ap.add_argument("--loads", type=int, default=3, help="page loads of the 100k-triangle page (default 3)")
    args = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright

    exe = chromium_path()
    if exe is None:
        raise SystemExit("benchmarks/viewer.py: no chromium (apt-get install chromium, or set SHADINGRIG_CHROMIUM)")
    tmp = Path(tempfile.mkdtemp(prefix="viewer-bench-"))
    rig = rig_16_edits()
    mesh = load_mesh(rig.mesh_path)
    cam = Camera.framing(mesh, WIDTH, HEIGHT, direction=(0.55, 0.25, -1.0))
    page_path = tmp / "spot16.html"
    page_path.write_text(viewer_html(rig, mesh), encoding="utf-8")
    from shadingrig.examples import example_path
    from shadingrig.rigs import Rig

    fitted = Rig.load(example_path("spot_rig.json"))  # the demo's fitted rig, on the same mesh and camera
    fitted_path = tmp / "fitted.html"
    fitted_path.write_text(viewer_html(fitted, load_mesh(fitted.mesh_path)), encoding="utf-8")

    big = big_mesh(tmp / "spot_100k.obj")
    big_rig = rig.replace(mesh_path=str(big))
    big_rig_path = tmp / "rig_100k.json"
    big_rig.save(big_rig_path)
    t0 = time.perf_counter()
    big_page = view_rig(big_rig_path, tmp / "rig_100k.html")
    write_s = time.perf_counter() - t0
    n_tri = len(load_mesh(big).faces)

    print(f"page written; timing in chromium {exe}, flags {' '.join(CHROMIUM_ARGS)}; load average {os.getloadavg()[0]:.2f} at the start")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=exe, args=list(CHROMIUM_ARGS))
        page = browser.new_page(viewport={"width": WIDTH, "height": HEIGHT})
        results = {}
        stats = {}
        for blend in ("pass", "nocull", "inline", "fitted", "fitted-nocull"):
            q = {"camera": cam.to_dict(), "ui": "0"}
            if blend == "inline":
                q["blend"] = "inline"
            if blend.endswith("nocull"):
                q["cull"] = "0"
            page.goto(file_url(fitted_path if blend.startswith("fitted") else page_path, q))
            page.wait_for_function("window.shadingrig && window.shadingrig.ready", timeout=120_000)
            w, h = page.evaluate("[document.getElementById('sr-canvas').width, document.getElementById('sr-canvas').height]")
            assert (w, h) == (WIDTH, HEIGHT), (w, h)
            # the inline blend is ~10x slower a frame: fewer frames for it
            results[blend] = time_frames(page, 2, 1) if blend == "inline" else time_frames(page, args.frames, args.rounds)
            stats[blend] = page.evaluate("shadingrig.cullStats || null")
            if blend == "pass":
                cover = page.evaluate("(() => { const t = shadingrig.readTones(); const s = atob(t.tones); let n = 0;"
                                      " for (let i = 0; i < s.length; i++) if (s.charCodeAt(i)) n++; return n / s.length; })()")
        r = results["pass"]
        print(f"frame time at {WIDTH}x{HEIGHT}, Spot {len(rig.edits)} edits x 4 keys (mesh on {100 * cover:.0f} % of the pixels), "
              f"median of {args.rounds} rounds of {args.frames} frames:")
        print(f"  plain toon        {r['plain']:8.1f} ms")
        st = stats["pass"]
        print(f"  rig (blend pass)  {r['rig']:8.1f} ms   ratio {r['rig'] / r['plain']:.2f}x (goal <= 3x); edits culled by cluster: "
              f"{st['meanEdits']:.1f} of {st['edits']} a triangle on average, {st['draws']} draws")
        rn = results["nocull"]
        print(f"  rig, no culling   {rn['rig']:8.1f} ms   ratio {rn['rig'] / rn['plain']:.2f}x (plain {rn['plain']:.1f} ms); "
              f"culling is {rn['rig'] / r['rig']:.2f}x faster a frame")
        rf, rfn, sf = results["fitted"], results["fitted-nocull"], stats["fitted"]
        print(f"  the bundled fitted rig ({sf['edits']} edits): {rf['rig']:.1f} ms, ratio {rf['rig'] / rf['plain']:.2f}x "
              f"({sf['meanEdits']:.1f} edits a triangle); no culling {rfn['rig']:.1f} ms, ratio {rfn['rig'] / rfn['plain']:.2f}x")
        ri = results["inline"]
        print(f"  rig (blend inline){ri['rig']:8.1f} ms   ratio {ri['rig'] / ri['plain']:.2f}x (plain {ri['plain']:.1f} ms)")

        size_mb = big_page.stat().st_size / 1e6
        loads, marks = [], []
        for _ in range(args.loads):
            pg = browser.new_page(viewport={"width": WIDTH, "height": HEIGHT})
            t0 = time.perf_counter()
            pg.goto(file_url(big_page))
            pg.wait_for_function("window.shadingrig && window.shadingrig.ready", timeout=120_000)
            loads.append(time.perf_counter() - t0)
            assert pg.evaluate("shadingrig.error") is None
            marks.append(pg.evaluate("shadingrig.marks"))
            pg.close()
        m = marks[int(np.argsort(loads)[len(loads) // 2])]
        print(f"{n_tri} triangles: page {size_mb:.2f} MB (goal <= 8), written by shadingrig view in {write_s:.2f} s")
        print(f"  load to the first frame: median {statistics.median(loads):.2f} s of {args.loads} "
              f"({', '.join(f'{x:.2f}' for x in loads)}; goal <= 2 s); in the page (ms from navigation): "
              f"script {m['start']:.0f}, data parsed {m['parsed']:.0f}, GLSL compiled {m['compiled']:.0f}, "
              f"buffers {m['uploaded']:.0f}, first frame {m['drawn']:.0f}")
        browser.close()
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
