"""Names and safe reruns through the ``shadingrig`` command (issue 11).

The job's name (or the mesh's stem) carries through paintover, fit and export, ``--name`` overrides it;
``fit -o DIR`` keeps earlier fits in ``DIR/history/NNN/``; ``paintover`` into a painted folder writes
only what is missing; untouched templates are a warning and exit 1 unless ``--allow-unpainted``;
paintings at a whole multiple of the camera's size are area-downsampled with a note; an ``--init`` rig's
edit order and its ``locked: false`` come back as they were. The solve is stubbed (``fit_rig``) where
what is tested is the command around it: these tests take seconds, not minutes.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageDraw
from _support import load_test_module
from typer.testing import CliRunner

import shadingrig.fit._run as run_module
from shadingrig._cli import app
from shadingrig.examples import example_path
from shadingrig.fit import FitOutcome, read_target
from shadingrig.fit.internal import KeyRecord
from shadingrig.render import Camera, load_mesh
from shadingrig.rigs import Edit, Key, Rig

pytestmark = pytest.mark.xdist_group("reruns_cli")  # module fixtures: one worker runs this file

MESH_PATH = example_path("meshes/suzanne.obj")
SIZE = 32
LIGHTS = {"key0": [-0.6, 0.5, 0.62], "key1": [0.6, 0.5, 0.62]}

runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


one_error_line = load_test_module("test_cli").assert_user_error
"""Exit 2 and one line on stderr, ``shadingrig: error: ...``, holding each fragment (test_cli's helper)."""


@pytest.fixture(scope="module")
def mesh():
    return load_mesh(MESH_PATH)


def write_job(folder: Path, mesh, keys=("key0",), **extra) -> Path:
    """``folder/job.json`` over Suzanne at 32², no name unless given, no targets."""
    folder.mkdir(parents=True, exist_ok=True)
    cam = Camera.framing(mesh, SIZE, SIZE, direction=(0.0, 0.2, 1.0))
    data = {"mesh": str(MESH_PATH), "camera": cam.to_dict(), "keyframes": [{"name": k, "light": LIGHTS[k]} for k in keys],
            **extra}
    path = folder / "job.json"
    path.write_text(json.dumps(data))
    return path


def paint_disc(png: Path) -> None:
    """Paint a dark disc over the middle of the template's lit pixels (alpha kept)."""
    rgba = np.asarray(Image.open(png).convert("RGBA")).copy()
    lit = (rgba[..., 3] > 0) & (rgba[..., 0] > 128)
    ys, xs = np.nonzero(lit)
    assert len(ys) > 20, "too little lit surface to paint over"
    cx, cy, r = xs.mean(), ys.mean(), 4
    rgb = Image.fromarray(rgba[..., :3], "RGB")
    ImageDraw.Draw(rgb).ellipse([cx - r, cy - r, cx + r, cy + r], fill=(40, 40, 40))
    Image.fromarray(np.dstack([np.asarray(rgb), rgba[..., 3]]), "RGBA").save(png)


@pytest.fixture(scope="module")
def painted(tmp_path_factory, mesh):
    """paintover of an unnamed job.json, its one template painted: the folder and the paint folder."""
    root = tmp_path_factory.mktemp("painted")
    job = write_job(root / "shot", mesh)
    paint = root / "shot" / "paint"
    r = run("paintover", job, "-o", paint)
    assert r.exit_code == 0, (r.output, r.exception)
    paint_disc(paint / "key0.png")
    return {"root": root, "job": job, "paint": paint}


@pytest.fixture
def stub_fit(monkeypatch):
    """The solve replaced: with an ``init`` rig, its locked edits first, then its free ones, then one new edit
    (the order ``fit._fit._build_rig`` returns); without, one new edit. Calls are recorded."""
    calls = []

    def fit(mesh, keys, toon, *, up="Y", settings=None, init=None, name=None, progress=None):
        calls.append({"init": init, "name": name})
        L = tuple(float(x) for x in keys[0].light)
        new = Edit("edit_09", (Key(light=L, position=tuple(float(c) + 3.0 for c in mesh.centre), gain=-0.5,
                                   radius=float(mesh.diagonal)),))
        edits = [new]
        if init is not None:
            locked = [e for e in init.edits if e.locked]
            free = [Edit(e.name, tuple(k.replace(light=L) for k in e.keys[:1])) for e in init.edits if not e.locked]
            edits = locked + free + edits
        rig = Rig(edits=tuple(edits), pivot=tuple(float(c) for c in mesh.centre), up=up, toon=toon, name=name,
                  mesh_path=str(mesh.path))
        records = tuple(KeyRecord(name=k.name, light=np.asarray(k.light), iterations=1, seconds=0.01) for k in keys)
        return FitOutcome(rig=rig, records=records, gbuffers={})

    monkeypatch.setattr(run_module, "fit_rig", fit)
    return calls


@pytest.fixture
def no_solve(monkeypatch):
    monkeypatch.setattr(run_module, "fit_rig", lambda *a, **k: pytest.fail("fit_rig was called"))


# ------------------------------------------------------------------------------------ names
def test_the_mesh_name_carries_through_paintover_fit_and_export(painted, tmp_path, stub_fit):
    """A job.json with no name: the rig and what export writes are called after the mesh, not "job"."""
    assert json.loads((painted["paint"] / "job.json").read_text())["name"] == "suzanne"
    out = tmp_path / "fitted"
    r = run("fit", painted["paint"] / "job.json", "-o", out, "--quiet", "--min-iou", "0")
    assert r.exit_code == 0, (r.output, r.exception)
    assert stub_fit[-1]["name"] == "suzanne"
    assert Rig.load(out / "rig.json").name == "suzanne"
    r = run("export", out / "rig.json", "--to", "osl", "-o", tmp_path / "osl")
    assert r.exit_code == 0, (r.output, r.exception)
    assert [Path(p).name for p in r.stdout.split()] == ["suzanne.osl"]
    assert "shader suzanne" in (tmp_path / "osl" / "suzanne.osl").read_text()


def test_name_overrides_on_fit_and_export(painted, tmp_path, stub_fit):
    out = tmp_path / "fitted"
    r = run("fit", painted["paint"] / "job.json", "-o", out, "--quiet", "--min-iou", "0", "--name", "hero_monkey")
    assert r.exit_code == 0, (r.output, r.exception)
    assert Rig.load(out / "rig.json").name == "hero_monkey"
    assert json.loads((out / "summary.json").read_text())["name"] == "hero_monkey"
    r = run("export", out / "rig.json", "--to", "osl", "-o", tmp_path / "osl", "--name", "villain")
    assert r.exit_code == 0, (r.output, r.exception)
    assert (tmp_path / "osl" / "villain.osl").is_file() and not (tmp_path / "osl" / "hero_monkey.osl").exists()
    one_error_line(run("fit", painted["paint"] / "job.json", "-o", tmp_path / "x", "--name", "two\nlines"), "--name")
    one_error_line(run("export", out / "rig.json", "--to", "osl", "-o", tmp_path / "y", "--name", " "), "--name")


def test_a_named_job_names_the_rig_and_a_named_job_file_its_stem(tmp_path, mesh):
    from shadingrig.fit import load_job

    named = write_job(tmp_path / "a", mesh, name="monkey_shot")
    assert load_job(named, require_targets=False).name == "monkey_shot"
    stem = write_job(tmp_path / "b", mesh).rename(tmp_path / "b" / "shot_12.json")
    assert load_job(stem, require_targets=False).name == "shot_12"
    r = run("paintover", named, "-o", tmp_path / "a" / "paint")
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "a" / "paint" / "job.json").read_text())["name"] == "monkey_shot"


# ---------------------------------------------------------------------------------- history
def test_a_second_fit_keeps_the_first_in_a_numbered_history(painted, tmp_path, stub_fit):
    out = tmp_path / "fitted"
    job = painted["paint"] / "job.json"
    for name in ("first", "second", "third"):
        r = run("fit", job, "-o", out, "--min-iou", "0", "--name", name)
        assert r.exit_code == 0, (r.output, r.exception)
    assert Rig.load(out / "rig.json").name == "third"  # rig.json is the latest
    assert sorted(p.name for p in (out / "history").iterdir()) == ["001", "002"]
    assert "the earlier fit in this folder is kept in" in r.stdout and str(out / "history" / "002") in r.stdout
    for number, name in (("001", "first"), ("002", "second")):
        kept = out / "history" / number
        rig = Rig.load(kept / "rig.json")
        assert rig.name == name
        assert Path(rig.mesh_path) == MESH_PATH.resolve()  # the mesh path still leads to the mesh from there
        assert (kept / "report.html").is_file() and (kept / "report").is_dir()
        summary = json.loads((kept / "summary.json").read_text())
        assert summary["name"] == name and Path(summary["rig"]) == kept / "rig.json"
    latest = json.loads((out / "summary.json").read_text())
    assert latest["earlier"] == str(out / "history" / "002")


def test_a_fit_into_an_empty_folder_makes_no_history(painted, tmp_path, stub_fit):
    out = tmp_path / "fitted"
    r = run("fit", painted["paint"] / "job.json", "-o", out, "--json", "--min-iou", "0")
    assert r.exit_code == 0, (r.output, r.exception)
    assert json.loads(r.stdout)["earlier"] is None
    assert not (out / "history").exists()


# -------------------------------------------------------------------------------- paintover
def test_paintover_into_a_painted_folder_adds_the_new_keyframe_and_keeps_the_painting(tmp_path, mesh):
    job = write_job(tmp_path / "shot", mesh)
    paint = tmp_path / "shot" / "paint"
    assert run("paintover", job, "-o", paint).exit_code == 0
    paint_disc(paint / "key0.png")
    painting = (paint / "key0.png").read_bytes()
    job = write_job(tmp_path / "shot", mesh, keys=("key0", "key1"))  # a keyframe added
    r = run("paintover", job, "-o", paint)
    assert r.exit_code == 0, (r.output, r.exception)
    assert r.stdout.splitlines() == [str(paint / "key1.png"), str(paint / "job.json")]
    assert f"kept {paint / 'key0.png'}: a painting" in r.stderr
    assert (paint / "key0.png").read_bytes() == painting  # never replaced
    data = json.loads((paint / "job.json").read_text())
    assert [k["target"] for k in data["keyframes"]] == ["key0.png", "key1.png"]
    # a template nobody painted is not a painting: it is written again; the painting still is not
    template = (paint / "key1.png").read_bytes()
    r = run("paintover", job, "-o", paint)
    assert r.stdout.splitlines() == [str(paint / "key1.png"), str(paint / "job.json")]
    assert (paint / "key1.png").read_bytes() == template and (paint / "key0.png").read_bytes() == painting
    # --force asks for fresh templates, paintings included
    r = run("paintover", job, "-o", paint, "--force")
    assert r.stdout.splitlines() == [str(paint / "key0.png"), str(paint / "key1.png"), str(paint / "job.json")]
    assert (paint / "key0.png").read_bytes() != painting


def test_paintover_refuses_to_replace_the_job_file_it_reads(tmp_path, mesh):
    job = write_job(tmp_path / "shot", mesh)
    before = job.read_text()
    one_error_line(run("paintover", job, "-o", job.parent), "is the job file being read")
    assert job.read_text() == before and not (job.parent / "key0.png").exists()


# -------------------------------------------------------------------------------- unpainted
def test_unpainted_templates_are_a_warning_and_exit_1_before_any_solve(tmp_path, mesh, no_solve):
    job = write_job(tmp_path / "shot", mesh, keys=("key0", "key1"))
    paint = tmp_path / "shot" / "paint"
    assert run("paintover", job, "-o", paint).exit_code == 0
    out = tmp_path / "fitted"
    r = run("fit", paint / "job.json", "-o", out)
    assert r.exit_code == 1, (r.output, r.exception)
    assert "nothing painted differs from the plain toon: the targets key0.png, key1.png" in r.stdout
    assert "--allow-unpainted" in r.stderr
    assert not out.exists()  # nothing fitted, nothing written
    r = run("fit", paint / "job.json", "-o", out, "--json")
    assert r.exit_code == 1 and json.loads(r.stdout)["unpainted"] is True
    assert "nothing painted differs" in r.stderr


def test_allow_unpainted_fits_with_the_warning(tmp_path, mesh, stub_fit):
    job = write_job(tmp_path / "shot", mesh)
    paint = tmp_path / "shot" / "paint"
    assert run("paintover", job, "-o", paint).exit_code == 0
    r = run("fit", paint / "job.json", "-o", tmp_path / "fitted", "--allow-unpainted", "--json", "--min-iou", "0")
    assert r.exit_code == 0, (r.output, r.exception)
    summary = json.loads(r.stdout)
    assert summary["unpainted"] is True and any("nothing painted differs" in w for w in summary["warnings"])
    assert (tmp_path / "fitted" / "rig.json").is_file()


def test_a_painted_job_gives_no_unpainted_warning(painted, tmp_path, stub_fit):
    r = run("fit", painted["paint"] / "job.json", "-o", tmp_path / "fitted", "--json", "--min-iou", "0")
    assert r.exit_code == 0
    summary = json.loads(r.stdout)
    assert summary["unpainted"] is False and not summary["warnings"]


# ------------------------------------------------------------------------ 2× paintings
def upscale(png: Path, k: int, out: Path) -> Path:
    with Image.open(png) as im:
        im.resize((im.width * k, im.height * k), Image.NEAREST).save(out)
    return out


@pytest.mark.parametrize("k", [2, 3])
def test_a_painting_at_a_whole_multiple_of_the_camera_reads_as_the_painting(painted, tmp_path, k):
    src = painted["paint"] / "key0.png"
    big = upscale(src, k, tmp_path / f"key0_{k}x.png")
    notes = []
    labels = read_target(big, SIZE, SIZE, note=notes.append)
    assert np.array_equal(labels, read_target(src, SIZE, SIZE))
    assert len(notes) == 1 and f"{k}× the camera's {SIZE}×{SIZE}: area-downsampled" in notes[0]


def test_area_downsampling_averages_and_ignores_colour_under_transparency():
    from shadingrig.fit._targets import area_downsample

    rgb = np.zeros((2, 4, 3))
    rgb[:, :2] = [[[1.0, 1, 1], [0.0, 0, 0]], [[1.0, 1, 1], [0.0, 0, 0]]]  # block 0: half white, half black
    rgb[:, 2:] = [[[0.2, 0.2, 0.2], [0.9, 0.9, 0.9]], [[0.2, 0.2, 0.2], [0.9, 0.9, 0.9]]]
    alpha = np.ones((2, 4))
    alpha[:, 3] = 0.0  # block 1: the light column transparent
    out_rgb, out_alpha = area_downsample(rgb, alpha, 2)
    np.testing.assert_allclose(out_rgb[0, 0], [0.5, 0.5, 0.5])
    np.testing.assert_allclose(out_rgb[0, 1], [0.2, 0.2, 0.2])  # the transparent light pixels do not count
    np.testing.assert_allclose(out_alpha[0], [1.0, 0.5])


def test_fit_of_a_2x_painting_says_it_downsampled(painted, tmp_path, stub_fit):
    paint = tmp_path / "paint"
    paint.mkdir()
    upscale(painted["paint"] / "key0.png", 2, paint / "key0.png")
    data = json.loads((painted["paint"] / "job.json").read_text())
    data["mesh"] = str(MESH_PATH)
    (paint / "job.json").write_text(json.dumps(data))
    r = run("fit", paint / "job.json", "-o", tmp_path / "fitted", "--min-iou", "0")
    assert r.exit_code == 0, (r.output, r.exception)
    assert f"note: {paint / 'key0.png'} is {2 * SIZE}×{2 * SIZE}, 2× the camera's" in r.stdout


def test_other_sizes_stay_an_error(painted, tmp_path, no_solve):
    paint = tmp_path / "paint"
    paint.mkdir()
    with Image.open(painted["paint"] / "key0.png") as im:
        im.resize((SIZE * 3 // 2, SIZE * 3 // 2)).save(paint / "key0.png")
    data = json.loads((painted["paint"] / "job.json").read_text())
    data["mesh"] = str(MESH_PATH)
    (paint / "job.json").write_text(json.dumps(data))
    one_error_line(run("fit", paint / "job.json", "-o", tmp_path / "fitted"),
                   f"is 48×48 but the camera is {SIZE}×{SIZE} (or 2× to 8× that)")


# ------------------------------------------------------------------------------ --init order
def test_init_rig_comes_back_in_its_order_with_its_locked_fields(painted, tmp_path, mesh, stub_fit):
    L = tuple(LIGHTS["key0"])

    def edit(name, gain, **kw):
        return Edit(name, (Key(light=L, position=tuple(float(c) + 2.5 for c in mesh.centre), gain=gain,
                               radius=float(mesh.diagonal)),), **kw)

    init_rig = Rig(edits=(edit("brow", -0.5, locked_stated=True), edit("cheek", 0.6, locked=True), edit("chin", 0.4)),
                   pivot=tuple(float(c) for c in mesh.centre), mesh_path=str(MESH_PATH))
    init_path = init_rig.save(tmp_path / "init.json")
    assert [e.get("locked") for e in json.loads(init_path.read_text())["edits"]] == [False, True, None]
    out = tmp_path / "fitted"
    r = run("fit", painted["paint"] / "job.json", "-o", out, "--init", init_path, "--quiet", "--min-iou", "0")
    assert r.exit_code == 0, (r.output, r.exception)
    given = stub_fit[-1]["init"]
    assert [e.name for e in given.edits] == ["brow", "cheek", "chin"]
    edits = json.loads((out / "rig.json").read_text())["edits"]
    assert [e["name"] for e in edits][:3] == ["brow", "cheek", "chin"]  # the init's order, new edits after
    assert re.fullmatch(r"shadow(_(upper|lower|left|right|front|back))+", edits[3]["name"])  # named by fit._names
    assert [e.get("locked") for e in edits] == [False, True, None, None]  # as the init rig said them
    assert Rig.load(out / "rig.json").edit("cheek").keys == Rig.load(init_path).edit("cheek").keys  # locked: as given


# ------------------------------------------------------------------------- with the real solve
def test_a_real_refit_with_init_keeps_order_locked_false_and_the_earlier_fit(painted, tmp_path):
    """The solve not stubbed (32², one key): fit, then refit into the same folder from the first rig with a
    free copy of its first edit put first (``locked: false``) and its own edits locked after it: the output
    keeps that order (the solve returns locked edits first) and those fields, the locked keys bit for bit,
    and the first fit is kept in history/001."""
    job = json.loads((painted["paint"] / "job.json").read_text())
    job["mesh"] = str(MESH_PATH)
    job["fit"].update({"max_edits": 3, "loo": False})
    job["keyframes"] = [dict(k, target="paint/" + k["target"]) for k in job["keyframes"]]
    job_path = painted["paint"].parent / "small_fit.json"
    job_path.write_text(json.dumps(job))
    out = tmp_path / "fitted"
    r = run("fit", job_path, "-o", out, "--quiet", "--min-iou", "0")
    assert r.exit_code == 0, (r.output, r.exception)
    first = json.loads((out / "rig.json").read_text())
    assert first["name"] == "suzanne" and first["edits"]
    edits = [dict(first["edits"][0], name="extra", locked=False)] + [dict(e, locked=True) for e in first["edits"]]
    init = dict(first, edits=edits, mesh=dict(first["mesh"], path=str(MESH_PATH)))
    init_path = tmp_path / "init.json"
    init_path.write_text(json.dumps(init))
    r = run("fit", job_path, "-o", out, "--init", init_path, "--quiet", "--min-iou", "0")
    assert r.exit_code == 0, (r.output, r.exception)
    again = json.loads((out / "rig.json").read_text())
    assert [(e["name"], e.get("locked")) for e in again["edits"]][: len(edits)] == [(e["name"], e["locked"]) for e in edits]
    for e in first["edits"]:
        assert Rig.load(out / "rig.json").edit(e["name"]).keys == Rig.load(init_path).edit(e["name"]).keys
    earlier = json.loads((out / "history" / "001" / "rig.json").read_text())
    assert earlier["edits"] == first["edits"] and Path(Rig.load(out / "history" / "001" / "rig.json").mesh_path) == MESH_PATH
