"""``shadingrig view``: the page, and the GLSL model against ``render_tones`` in a real browser.

Headless Chromium (Debian's, installed by tests/run.sh) runs WebGL2 on SwiftShader, driven by Playwright
for Python. Each parity case opens the page at a fixed camera and light (URL parameters, then the page's
``shadingrig.set``), reads the canvas's tone codes back and compares them with ``render_tones`` on the same
camera at the same size: at least 99 % of the mesh pixels (of either image) in the same tone.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import missing  # noqa: E402
from shadingrig._cli import app
from shadingrig.examples import example_path
from shadingrig.render import Camera, gbuffer, load_mesh, render_tones, viewer_html
from shadingrig.render.internal import CHROMIUM_ARGS, chromium_path, file_url, read_tones
from shadingrig.rigs import Edit, Rig, Toon

pytestmark = pytest.mark.xdist_group("view")  # one worker, one browser for the file

RIG = example_path("spot_rig.json")
CAMERA = json.loads(Path(example_path("spot_camera.json")).read_text())
PARITY = 0.99
runner = CliRunner()
DOCS_IMAGES = Path(__file__).resolve().parent.parent / "docs" / "images"


def agreement(ref: np.ndarray, got: np.ndarray) -> float:
    """Fraction of the pixels on the mesh in either image whose tone codes are equal."""
    on = (ref >= 0) | (got >= 0)
    return float(np.mean(ref[on] == got[on]))


@pytest.fixture(scope="module")
def browser():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        missing("playwright is not installed: run tests/run.sh, which installs the test dependencies")
    exe = chromium_path()
    if exe is None:
        missing("Chromium is not installed: run tests/run.sh (it installs Debian's chromium), or set SHADINGRIG_CHROMIUM")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=list(CHROMIUM_ARGS))
        yield b
        b.close()


@pytest.fixture
def page(browser):
    pg = browser.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    yield pg
    pg.close()
    assert not errors, errors


def open_view(page, html: Path, **query) -> None:
    page.goto(file_url(html, query))
    page.wait_for_function("window.shadingrig && window.shadingrig.ready", timeout=60_000)
    assert page.evaluate("shadingrig.error") is None


def tones_at(page, light=None, frame=None, mode=None, only=None) -> np.ndarray:
    opts = {}
    if light is not None:
        opts["light"] = [float(x) for x in light]
    if frame is not None:
        opts["frame"] = float(frame)
    if mode is not None:
        opts["mode"] = mode
    if only is not None:
        opts["only"] = only
    if opts:
        page.evaluate("o => shadingrig.set(o)", opts)
    return read_tones(page)


def write_page(tmp_path: Path, rig: Rig, mesh, name: str = "rig") -> Path:
    path = tmp_path / f"{name}.html"
    path.write_text(viewer_html(rig, mesh), encoding="utf-8")
    return path


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def check_parity(page, rig: Rig, mesh, camera: Camera, cases, label: str) -> list[float]:
    """``cases``: ``(light, frame)`` pairs; every one must agree on ≥ 99 % of mesh pixels."""
    gb = gbuffer(mesh, camera)
    scores = []
    for light, frame in cases:
        ref = render_tones(rig, gb, unit(light), camera, frame)
        got = tones_at(page, light=unit(light), frame=frame)
        assert got.shape == ref.shape
        a = agreement(ref, got)
        scores.append(a)
        print(f"parity {label} light {np.round(unit(light), 3).tolist()} frame {frame}: {100 * a:.2f} %")
        assert a >= PARITY, (label, light, frame, a)
        assert len(np.unique(ref[gb.mask])) >= 2, "a case whose image has one tone tests little"
    return scores


# ---------------------------------------------------------------- the page and the command (no browser)
def test_view_writes_one_self_contained_page(tmp_path):
    rig_path = tmp_path / "spot_rig.json"
    rig = Rig.load(RIG)
    rig.save(rig_path)
    result = runner.invoke(app, ["view", str(rig_path)])
    assert result.exit_code == 0, result.output
    page = tmp_path / "spot_rig.html"  # the default: beside the rig
    assert result.stdout.strip() == str(page)
    text = page.read_text(encoding="utf-8")
    assert "http://" not in text and "https://" not in text  # nothing to fetch: it opens from disk
    assert "<script src" not in text and "<link" not in text
    assert text.count("</script>") == text.count("<script")  # no data closed a script early
    mesh = load_mesh(rig.mesh_path)
    assert 36 * len(mesh.faces) < len(text) < 36 * len(mesh.faces) * 1.34 + 200_000  # binary buffers, base64
    # names are data: an edit called </script> neither ends the data early nor runs
    hostile = rig.replace(name="</script><script>alert(1)</script>",
                          edits=(rig.edits[0].replace(name="</script><b>x"),) + rig.edits[1:])
    text = viewer_html(hostile, mesh)
    assert text.count("</script>") == text.count("<script") == 8 and "<b>x" not in text
    data = text.split('<script type="application/json" id="sr-data">', 1)[1].split("</script>", 1)[0]
    assert json.loads(data)["edits"][0]["name"] == "</script><b>x"
    # a name that reads like one of the page's placeholders is text too: the script is pasted once, not into the title
    placeholder = viewer_html(rig.replace(name="x{{SCRIPT}}{{DATA}}y"), mesh)
    assert "<title>shadingrig view: x{{SCRIPT}}{{DATA}}y</title>" in placeholder
    assert placeholder.count("<script") == text.count("<script")


def test_the_page_parts_ship_as_package_data():
    import tomllib
    from importlib import resources

    from shadingrig.render.internal import TEMPLATE_FILES

    folder = resources.files("shadingrig.render").joinpath("viewer")
    assert sorted(p.name for p in folder.iterdir() if p.is_file()) == sorted(TEMPLATE_FILES)
    pyproject = tomllib.loads((Path(__file__).resolve().parent.parent / "pyproject.toml").read_text())
    assert "viewer/*" in pyproject["tool"]["setuptools"]["package-data"]["shadingrig.render"]
    assert any(d.startswith("playwright==") for d in pyproject["project"]["optional-dependencies"]["test"])


def test_view_bad_rig_is_the_render_error(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "shadingrig.rig", "version": 2', encoding="utf-8")
    nomesh = tmp_path / "nomesh.json"
    d = Rig.load(RIG).to_dict()
    d["mesh"] = {"path": None, "sha256": None}
    nomesh.write_text(json.dumps(d), encoding="utf-8")
    for rig in (bad, tmp_path / "absent.json"):
        view = runner.invoke(app, ["view", str(rig), "-o", str(tmp_path / "v.html")])
        render = runner.invoke(app, ["render", str(rig), "-o", str(tmp_path / "r.png"), "--light", "1,1,1"])
        assert view.exit_code == render.exit_code == 2
        assert view.stderr == render.stderr and len(view.stderr.splitlines()) == 1, (view.stderr, render.stderr)
        assert view.stderr.startswith("shadingrig: error: ") and str(rig) in view.stderr
    view = runner.invoke(app, ["view", str(nomesh), "-o", str(tmp_path / "v.html")])
    assert view.exit_code == 2 and view.stderr == f"shadingrig: error: {nomesh}: the rig names no mesh.path to view\n"
    folder = tmp_path / "afolder"
    folder.mkdir()
    view = runner.invoke(app, ["view", str(RIG), "-o", str(folder)])
    assert view.exit_code == 2 and len(view.stderr.splitlines()) == 1 and str(folder) in view.stderr
    assert not (tmp_path / "v.html").exists()


# ---------------------------------------------------------------- parity with render_tones
def test_parity_bundled_rig_four_lights(tmp_path, page):
    """The demo's rig (version 1: spherical-Gaussian blend, highlights) at 4 lights, from the URL and by set()."""
    rig = Rig.load(RIG)
    mesh = load_mesh(rig.mesh_path)
    cam = Camera.from_dict(CAMERA)
    html = write_page(tmp_path, rig, mesh)
    lights = [(-0.7, 0.4, -0.3), (0.1, 0.9, 0.4), (0.5, 0.6, -0.6), (-0.2, 0.3, -0.9)]
    open_view(page, html, camera=cam.to_dict(), light=unit(lights[3]), ui="0", output="tones")
    ref = render_tones(rig, gbuffer(mesh, cam), unit(lights[3]), cam)
    assert agreement(ref, read_tones(page)) >= PARITY  # the URL's light
    check_parity(page, rig, mesh, cam, [(L, None) for L in lights], "spot bundled")
    # the plain toon and one edit alone, as the mode menu shows them
    gb = gbuffer(mesh, cam)
    L = unit(lights[0])
    assert agreement(render_tones(rig.replace(edits=()), gb, L, cam), tones_at(page, L, mode=1)) >= PARITY
    alone = rig.replace(edits=(rig.edits[1],))
    assert agreement(render_tones(alone, gb, L, cam), tones_at(page, L, mode=2, only=1)) >= PARITY
    assert agreement(render_tones(rig, gb, L, cam), tones_at(page, L, mode=0)) >= PARITY


def _model_rig(mesh_name: str, edits: int, keys: int, seed: int) -> tuple[Rig, Camera]:
    from shadingrig.fit.internal import model_case

    case = model_case(seed, size=96, edits=edits, keys=keys, mesh_name=mesh_name)
    cam = case.keys[0].paintings[0].camera.with_size(256, 256)
    return case.truth, cam


@pytest.mark.parametrize("mesh_name", ["spot", "suzanne"])
@pytest.mark.parametrize("edits", [1, 8])
def test_parity_model_rigs(tmp_path, page, mesh_name, edits):
    """Model-made random rigs (linear blend over their keys), 4 lights: 2 of their keys, 2 between or beyond."""
    rig, cam = _model_rig(mesh_name, edits, 2 if edits == 1 else 3, seed=7 + edits)
    assert len(rig.edits) == edits
    if edits == 8:  # every band: highlight and outline too
        rig = rig.replace(toon=Toon(highlight_threshold=0.75, outline_threshold=0.15, base_color=(0.9, 0.6, 0.5)))
    mesh = load_mesh(rig.mesh_path)
    keys = [np.asarray(k.light) for k in rig.edits[0].keys]
    lights = [keys[0], keys[1], unit(keys[0] + keys[1]), unit(2 * keys[-1] - unit(keys[0] + keys[1]))]
    html = write_page(tmp_path, rig, mesh)
    open_view(page, html, camera=cam.to_dict(), ui="0")
    check_parity(page, rig, mesh, cam, [(L, None) for L in lights], f"{mesh_name} {edits} edits")


def test_parity_three_keys_between(tmp_path, page):
    """A 3-key rig (one triangle of the linear blend) inside its triangle, on an edge, and outside it."""
    from shadingrig.fit.internal import moving_keys_case

    bc = moving_keys_case(1, size=96, keys=3, edits=3)
    rig = bc.case.truth
    assert all(len(e.keys) == 3 for e in rig.edits)
    from shadingrig.rigs.internal import blend_plan

    k = [np.asarray(x.light) for x in rig.edits[0].keys]
    assert len(blend_plan(np.asarray(k))["triangles"]) == 1
    mesh = load_mesh(rig.mesh_path)
    cam = bc.camera.with_size(256, 256)
    lights = [unit(k[0] + k[1] + k[2]), unit(k[0] + 2 * k[2]), unit(k[0] + k[1]), unit(3 * k[1] - k[0] - k[2])]
    html = write_page(tmp_path, rig, mesh)
    open_view(page, html, camera=cam.to_dict(), ui="0")
    check_parity(page, rig, mesh, cam, [(L, None) for L in lights], "3 keys between")


def test_parity_frame_driven(tmp_path, page):
    """A rig driven by frame: keys at frames 0, 10 and 24, played between them and held outside."""
    base, cam = _model_rig("suzanne", 4, 3, seed=3)
    frames = (0.0, 10.0, 24.0)
    # stored out of frame order: the page sorts each edit's keys by frame, as the exporters do
    edits = tuple(Edit(e.name, tuple(kk.replace(frame=f) for kk, f in zip(e.keys, frames))[::-1], projection=e.projection)
                  for e in base.edits)
    rig = base.replace(edits=edits, drive="frame")
    mesh = load_mesh(rig.mesh_path)
    html = write_page(tmp_path, rig, mesh)
    L = np.asarray(base.edits[0].keys[0].light)
    open_view(page, html, camera=cam.to_dict(), ui="0", frame="4")
    gb = gbuffer(mesh, cam)
    assert agreement(render_tones(rig, gb, L, cam, 4.0), tones_at(page, L)) >= PARITY
    check_parity(page, rig, mesh, cam, [(L, f) for f in (3.0, 10.0, 17.5, 30.0, -5.0)], "frame-driven")
    assert agreement(render_tones(rig, gb, L, cam, 3.0), render_tones(rig, gb, L, cam, 17.5)) < 0.995  # frames differ


@pytest.mark.parametrize("blend, where", [("pass", "uniform buffer"), ("texture", "texture"), ("inline", "inline")])
def test_parity_where_the_blend_goes(tmp_path, page, blend, where):
    """The blend pass's output in a uniform buffer (the default), in a float texture (rigs with more edits than
    a uniform block holds), or the key blend inside the shading pass (no float render targets): one image."""
    rig, cam = _model_rig("spot", 3, 3, seed=5)
    rig = rig.replace(edits=(rig.edits[0].replace(projection="light"),) + rig.edits[1:])  # z = L for one edit
    mesh = load_mesh(rig.mesh_path)
    html = write_page(tmp_path, rig, mesh)
    open_view(page, html, camera=cam.to_dict(), ui="0", blend=blend)
    assert page.evaluate("shadingrig.paramsIn") == where
    assert page.evaluate("shadingrig.culling") is (blend != "inline")  # culling reads the blend pass back
    k = [np.asarray(x.light) for x in rig.edits[0].keys]
    check_parity(page, rig, mesh, cam, [(unit(k[0] + k[1] + k[2]), None), (k[1], None)], f"blend {blend}")


def test_parity_orthographic_outline_and_no_edits(tmp_path, page):
    """An orthographic camera (the view vector is the camera's direction for the outline), and a rig with
    no edits at all (the plain toon)."""
    rig = Rig.load(RIG)
    rig = rig.replace(toon=rig.toon.replace(outline_threshold=0.3))
    mesh = load_mesh(rig.mesh_path)
    c = Camera.from_dict(CAMERA)
    ortho = Camera(position=c.position, target=c.target, up=c.up, width=256, height=192, projection="orthographic",
                   ortho_height=1.1 * mesh.diagonal, fov=None)
    html = write_page(tmp_path, rig, mesh)
    open_view(page, html, camera=ortho.to_dict(), ui="0")
    check_parity(page, rig, mesh, ortho, [((-0.7, 0.4, -0.3), None), ((0.5, 0.6, -0.6), None)], "orthographic, outline")
    assert (render_tones(rig, gbuffer(mesh, ortho), unit((0.5, 0.6, -0.6)), ortho) == 3).sum() > 200  # outlines drawn
    bare = rig.replace(edits=())
    html = write_page(tmp_path, bare, mesh, "bare")
    open_view(page, html, camera=ortho.to_dict(), ui="0")
    check_parity(page, bare, mesh, ortho, [((0.2, 0.5, -0.8), None)], "no edits")


def test_parity_z_up(tmp_path, page):
    """A Z-up rig (Blender's convention): the model rig turned (x, y, z) → (x, −z, y) with its mesh and camera."""
    import trimesh

    base, cam = _model_rig("spot", 4, 3, seed=21)
    turn = lambda v: (float(v[0]), float(-v[2]), float(v[1]))  # noqa: E731
    src = load_mesh(base.mesh_path)
    trimesh.Trimesh(np.asarray([turn(v) for v in src.vertices]), src.faces, process=False).export(tmp_path / "spot_z.obj")
    mesh = load_mesh(tmp_path / "spot_z.obj")
    edits = tuple(e.replace(keys=tuple(k.replace(light=turn(k.light), position=turn(k.position)) for k in e.keys),
                            pivot=None if e.pivot is None else turn(e.pivot)) for e in base.edits)
    rig = base.replace(edits=edits, pivot=turn(base.pivot), up="Z", mesh_path=str(tmp_path / "spot_z.obj"))
    zcam = Camera(position=turn(cam.position), target=turn(cam.target), up=(0.0, 0.0, 1.0), fov=cam.fov, width=256, height=256)
    html = write_page(tmp_path, rig, mesh)
    open_view(page, html, camera=zcam.to_dict(), ui="0")
    k = [np.asarray(x.light) for x in rig.edits[0].keys]
    check_parity(page, rig, mesh, zcam, [(k[0], None), (unit(k[0] + k[1] + k[2]), None)], "Z up")
    # the same picture as the Y-up rig it was turned from
    y_ref = render_tones(base, gbuffer(src, cam.with_size(256, 256)), base.edits[0].keys[0].light, cam.with_size(256, 256))
    assert agreement(y_ref, tones_at(page, k[0])) >= PARITY
    # azimuth and elevation follow the rig's up axis: elevation 90° is +Z
    page.evaluate("document.getElementById('sr-el').value = 90; document.getElementById('sr-el').dispatchEvent(new Event('input'))")
    page.wait_for_timeout(50)
    assert np.allclose(page.evaluate("shadingrig.state.light"), [0.0, 0.0, 1.0], atol=1e-6)



def test_clusters_cover_the_mesh_and_bound_it():
    """render/_clusters.py: every triangle in exactly one cluster, one index range each, the triangles of a
    cluster near one another, and each cluster's sphere and normal cone hold its vertices and normals."""
    from shadingrig.render.internal import mesh_clusters

    mesh = load_mesh(example_path("meshes/spot.obj"))
    cl = mesh_clusters(mesh.vertices, mesh.faces, mesh.normals)
    assert sorted(cl.order.tolist()) == list(range(len(mesh.faces)))
    assert cl.ranges[0, 0] == 0 and np.all(cl.ranges[1:, 0] == np.cumsum(cl.ranges[:, 1])[:-1])
    assert cl.ranges[:, 1].sum() == len(mesh.faces) and 128 <= len(cl.ranges) <= 512
    faces = np.asarray(mesh.faces)[cl.order]
    v, n = np.asarray(mesh.vertices), np.asarray(mesh.normals)
    extents = []
    for (first, count), b in zip(cl.ranges, cl.bounds):
        vs = np.unique(faces[first:first + count])
        assert np.linalg.norm(v[vs] - b[:3], axis=1).max() <= b[3]
        if b[7] < np.pi:
            nn = n[vs] / np.linalg.norm(n[vs], axis=1, keepdims=True)
            assert np.arccos(np.clip(nn @ b[4:7], -1, 1)).max() <= b[7] + 1e-9 and b[7] < np.pi / 2
        extents.append(b[3])
    assert np.median(extents) < 0.1 * mesh.diagonal  # small pieces, not stripes across the mesh
    assert mesh_clusters(v, np.zeros((0, 3), np.int64), n).ranges.shape == (0, 2)


def test_culled_edits_change_no_pixel(tmp_path, page):
    """The page draws cluster by cluster with the edits that can reach each (``cull=0``: every edit
    everywhere): the same tones at every light and in the one-edit view, and with small, near edits
    (a fitted rig's) most edits are culled from most of the mesh."""
    rig, cam = _model_rig("suzanne", 8, 3, seed=15)
    mesh = load_mesh(rig.mesh_path)
    near = rig.replace(edits=tuple(e.replace(keys=tuple(k.replace(size=0.05, radius=0.35 * mesh.diagonal) for k in e.keys))
                                   for e in rig.edits))
    k = [np.asarray(x.light) for x in rig.edits[0].keys]
    lights = [k[0], unit(k[0] + k[1] + k[2]), unit(2 * k[2] - k[1])]
    for label, r in (("broad", rig), ("near", near)):
        html = write_page(tmp_path, r, mesh, label)
        got = {}
        for cull in ("1", "0"):
            open_view(page, html, camera=cam.to_dict(), ui="0", cull=cull)
            assert page.evaluate("shadingrig.culling") is (cull == "1")
            got[cull] = []
            for L in lights:
                got[cull].append(tones_at(page, light=L, mode=0))
                if cull == "1":
                    stats = page.evaluate("shadingrig.cullStats")
                    print(label, stats)
                    assert stats["edits"] == 8 and stats["draws"] > 1
                    assert stats["meanEdits"] < (0.5 * 8 if label == "near" else 8)
            got[cull].append(tones_at(page, light=lights[1], mode=2, only=3))
            if cull == "1":
                assert page.evaluate("shadingrig.cullStats.meanEdits") <= 1.0  # the one edit at most
        for a, b in zip(got["1"], got["0"]):
            assert (a >= 0).sum() > 1000 and np.mean(a == b) >= 0.9999, label
    ref = render_tones(near, gbuffer(mesh, cam), lights[1], cam)
    assert agreement(ref, got["1"][1]) >= PARITY


# ---------------------------------------------------------------- interaction
def test_drag_the_light(tmp_path, page):
    """Dragging on the light sphere moves the light to the point under the pointer; the picture follows the rig."""
    rig = Rig.load(RIG)
    mesh = load_mesh(rig.mesh_path)
    cam = Camera.from_dict(CAMERA)
    html = write_page(tmp_path, rig, mesh)
    page.set_viewport_size({"width": 900, "height": 560})
    view = {k: v for k, v in cam.to_dict().items() if k not in ("width", "height")}  # the canvas fills the page
    open_view(page, html, camera=view, light=unit((-0.7, 0.4, -0.3)), locators="1")
    size = page.evaluate("[document.getElementById('sr-canvas').width, document.getElementById('sr-canvas').height]")
    assert size[0] > 500 and size[1] > 500
    cam = cam.with_size(*size)
    gb = gbuffer(mesh, cam)
    before = read_tones(page)
    L0 = np.asarray(page.evaluate("shadingrig.state.light"))
    assert agreement(render_tones(rig, gb, L0, cam), before) >= PARITY
    box = page.locator("#sr-sphere").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(cx - 30, cy - 20)
    page.mouse.down()
    end = (cx + 45, cy - 35)
    for i in range(1, 6):
        page.mouse.move(cx - 30 + (end[0] - cx + 30) * i / 5, cy - 20 + (end[1] - cy + 20) * i / 5)
    page.mouse.up()
    page.wait_for_timeout(100)
    L1 = np.asarray(page.evaluate("shadingrig.state.light"))
    # the light under the pointer: x = L.r, y = L.u on the disc, the hemisphere towards the camera
    r, u, f = cam.frame()
    radius = box["width"] / 2 - 10
    x, y = (end[0] - cx) / radius, (cy - end[1]) / radius
    expected = x * r + y * u - np.sqrt(1 - x * x - y * y) * f
    assert np.allclose(L1, expected, atol=2e-3), (L1, expected)
    after = read_tones(page)
    ref_before, ref_after = render_tones(rig, gb, L0, cam), render_tones(rig, gb, L1, cam)
    assert agreement(ref_after, after) >= PARITY
    changed_ref, changed = ref_before != ref_after, before != after
    assert changed_ref[gb.mask].mean() > 0.05  # the drag changes the picture a lot...
    assert np.mean(changed_ref[gb.mask] == changed[gb.mask]) >= PARITY  # ...where the rig says
    # the locators follow the light: the blend pass's locators are the rig's at L1
    from shadingrig.rigs import rig_params

    locs = page.evaluate("shadingrig.locators()")
    assert np.allclose([loc["position"] for loc in locs], rig_params(rig, L1)["position"], atol=1e-4)
    # clicking a key's marker jumps to that key's light
    key = page.evaluate("shadingrig.data.keyLights[1]")
    sx, sy, _ = page.evaluate("L => shadingrig.sphereXY(L)", key["light"])
    page.mouse.click(box["x"] + sx, box["y"] + sy)
    page.wait_for_timeout(100)
    assert np.allclose(page.evaluate("shadingrig.state.light"), unit(key["light"]), atol=1e-9)
    # play: the light moves along the great circle from the first key towards the next, key after key
    marks = [unit(m["light"]) for m in page.evaluate("shadingrig.data.keyLights")]
    page.evaluate("shadingrig.goToKey(shadingrig.data.keyLights[0].name)")
    page.locator("#sr-play").click()
    # until a frame has played the light off the first key (a fixed wait is too short when SwiftShader is slow)
    page.wait_for_function("""() => { const a = shadingrig.state.light, b = shadingrig.data.keyLights[0].light;
        const c = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / (Math.hypot(...a) * Math.hypot(...b));
        return Math.acos(Math.min(1, c)) > 0.01; }""", timeout=60_000)
    page.locator("#sr-play").click()
    Lp = unit(page.evaluate("shadingrig.state.light"))
    ang = lambda a, b: np.arccos(np.clip(a @ b, -1, 1))  # noqa: E731
    assert not page.evaluate("shadingrig.state.playing")
    segments = [(marks[i], marks[(i + 1) % len(marks)]) for i in range(len(marks))]  # a slow frame may pass a key
    assert min(ang(Lp, m) for m in marks) > 1e-3, Lp
    assert any(abs(ang(Lp, a) + ang(Lp, b) - ang(a, b)) < 1e-5 for a, b in segments), (Lp, marks)
    page.evaluate("shadingrig.goToKey(shadingrig.data.keyLights[1].name)")
    page.locator("#sr-influence").check()  # the influence tint changes colours, not tones
    assert page.evaluate("shadingrig.state.influence") is True
    assert np.array_equal(read_tones(page), render_tones(rig, gb, unit(key["light"]), cam)) or \
        agreement(render_tones(rig, gb, unit(key["light"]), cam), read_tones(page)) >= PARITY
    shot = tmp_path / "viewer.png"
    page.screenshot(path=str(shot))
    if os.environ.get("SHADINGRIG_DOCS_IMAGES"):  # the README's screenshot
        shutil.copyfile(shot, DOCS_IMAGES / "viewer.png")


def test_job_paintings_over_their_keys(tmp_path, page):
    """--job: each keyframe's painting is shown when the view is at its camera and light, and not elsewhere."""
    from shadingrig.fit import load_job, write_paintover
    from shadingrig.fit.internal import job_from_dict

    rig = Rig.load(RIG)
    cam = dict(CAMERA, width=128, height=128)
    data = {"mesh": rig.mesh_path, "name": "viewjob", "camera": cam, "toon": {"shadow_threshold": 0.0},
            "keyframes": [{"name": "left", "light": [-0.7, 0.4, -0.3]}, {"name": "top", "light": [0.1, 0.9, 0.4]}]}
    written = write_paintover(job_from_dict(data, tmp_path, name="viewjob", require_targets=False), tmp_path / "paint")
    job_path = [p for p in written if p.name == "job.json"][0]
    rig_path = tmp_path / "rig.json"
    rig.save(rig_path)
    result = runner.invoke(app, ["view", str(rig_path), "--job", str(job_path), "-o", str(tmp_path / "v.html")])
    assert result.exit_code == 0, result.output
    open_view(page, tmp_path / "v.html")
    assert page.evaluate("shadingrig.paintingShown") is None or page.evaluate("shadingrig.paintingShown") == "left"
    page.evaluate("shadingrig.goToKey('top')")
    assert page.evaluate("shadingrig.paintingShown") == "top"
    assert page.locator("#sr-painting").is_visible()
    page.evaluate("shadingrig.set({light: [0.3, 0.5, -0.8]})")
    assert page.evaluate("shadingrig.paintingShown") is None
    assert not page.locator("#sr-painting").is_visible()
    assert [b.inner_text() for b in page.locator(".sr-key").all()] == [k.name for k in load_job(job_path).keyframes]


def test_no_webgl2_message(browser, tmp_path):
    """Where WebGL2 is missing the page says so in words, not with a blank canvas."""
    rig = Rig.load(RIG)
    html = write_page(tmp_path, rig, load_mesh(rig.mesh_path))
    pg = browser.new_page()
    pg.add_init_script("""(() => { const get = HTMLCanvasElement.prototype.getContext;
        HTMLCanvasElement.prototype.getContext = function (kind, o) { return kind === 'webgl2' ? null : get.call(this, kind, o); }; })()""")
    pg.goto(file_url(html))
    pg.wait_for_function("window.shadingrig && window.shadingrig.ready")
    assert pg.evaluate("document.body.dataset.state") == "no-webgl2"
    msg = pg.locator("#sr-message")
    assert msg.is_visible() and "WebGL2" in msg.inner_text()
    assert not pg.locator("#sr-canvas").is_visible()
    pg.close()


# ---------------------------------------------------------------- the fit report embeds the viewer
@pytest.mark.slow  # a fit (two keys, 96², two edits): about 1 minute on an idle 2-core machine, 4 under load
def test_report_embeds_the_live_rig(tmp_path, page):
    """A fit's report.html holds the viewer (one file still): its frame plays the fitted rig, and a key
    section's button takes it to that key's camera and light, where its painting shows."""
    import re

    from PIL import Image

    from shadingrig._commands import _paint_demo, _png_bytes
    from shadingrig.fit import load_job, run_job, write_paintover
    from shadingrig.fit.internal import job_from_dict
    from shadingrig.rigs import write_bytes_atomic

    cam = dict(CAMERA, width=96, height=96)
    data = {"mesh": Rig.load(RIG).mesh_path, "name": "live", "camera": cam, "toon": {"shadow_threshold": 0.0},
            "keyframes": [{"name": "key_left", "light": [-0.7, 0.4, -0.3]}, {"name": "key_front", "light": [0.5, 0.6, -0.6]}],
            "fit": {"max_edits": 2, "loo": False}}
    written = write_paintover(job_from_dict(data, tmp_path, name="live", require_targets=False), tmp_path / "paint")
    camera = Camera.from_dict(cam)
    for p in written:
        if p.suffix == ".png":
            template = np.asarray(Image.open(p).convert("RGBA"))
            write_bytes_atomic(p, _png_bytes(_paint_demo(template, camera, p.stem)))
    job_path = tmp_path / "paint" / "job.json"
    run_job(load_job(job_path), tmp_path / "fit")
    report = tmp_path / "fit" / "report.html"
    text = report.read_text(encoding="utf-8")
    assert 'id="sr-live-frame"' in text and "srcdoc=" in text
    assert not re.search(r"""(src|href)=["']?(https?:|//)""", text)  # still one file, nothing fetched
    page.set_viewport_size({"width": 1400, "height": 800})
    page.goto(report.as_uri())
    frame = page.frame_locator("#sr-live-frame")
    page.wait_for_function("document.getElementById('sr-live-frame').contentWindow.shadingrig"
                           " && document.getElementById('sr-live-frame').contentWindow.shadingrig.ready", timeout=60_000)
    live = "document.getElementById('sr-live-frame').contentWindow.shadingrig"
    assert page.evaluate(f"{live}.error") is None
    buttons = page.locator("button.sr-go")
    assert buttons.count() == 2
    buttons.nth(1).click()
    page.wait_for_function(f"{live}.paintingShown === 'key_front'", timeout=10_000)
    fitted = Rig.load(tmp_path / "fit" / "rig.json")
    mesh = load_mesh(fitted.mesh_path)
    assert np.allclose(page.evaluate(f"{live}.state.light"), unit([0.5, 0.6, -0.6]))
    size = page.evaluate("[document.getElementById('sr-live-frame').contentDocument.getElementById('sr-canvas').width,"
                         " document.getElementById('sr-live-frame').contentDocument.getElementById('sr-canvas').height]")
    raw = page.evaluate(f"{live}.readTones()")
    import base64

    got = np.frombuffer(base64.b64decode(raw["tones"]), np.uint8).reshape(raw["height"], raw["width"]).astype(int) - 1
    view = camera.with_size(*size)
    ref = render_tones(fitted, gbuffer(mesh, view), unit([0.5, 0.6, -0.6]), view)
    assert agreement(ref, got) >= PARITY
    assert frame.locator("#sr-keys button").count() == 2
