"""``shadingrig paintover`` and ``shadingrig fit`` on the command line.

Bad input ends in exit code 2 and one line on stderr before any solve; the paint → fit
loop on a small problem (Suzanne at 64², one keyframe, a dark ellipse painted over the lit
face) writes a rig with its ``fit`` block and a report with embedded images, and
``--min-iou`` decides the exit code.
"""

from __future__ import annotations

import base64
import io
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _support import load_test_module
from PIL import Image, ImageDraw
from typer.testing import CliRunner

import shadingrig.fit._run as run_module
from shadingrig._cli import app
from shadingrig.fit import FitOutcome
from shadingrig.fit.internal import KeyRecord
from shadingrig.render import Camera, gbuffer, load_mesh, render_tones
from shadingrig.rigs import Rig

pytestmark = pytest.mark.xdist_group("fit_cli")  # module fixtures: one worker runs this file


ft = load_test_module("test_fit")
MESH_PATH, LIGHT, SIZE = ft.MESH_PATH, ft.LIGHT, ft.SIZE

runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def assert_user_error(result, *fragments: str) -> str:
    """Exit code 2 and exactly one line on stderr, ``shadingrig: error: ...``, no traceback."""
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("shadingrig: error: "), lines[0]
    assert "Traceback" not in result.output
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def mesh():
    return load_mesh(MESH_PATH)


@pytest.fixture
def no_solve(monkeypatch):
    def refuse(*args, **kwargs):
        pytest.fail("fit_rig was called: the input should have been refused before any solve")

    monkeypatch.setattr(run_module, "fit_rig", refuse)


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("case", ft.BAD_INPUTS)
def test_bad_input_exits_2_with_one_line_before_any_solve(tmp_path, mesh, no_solve, case):
    job, fragments = ft.make_bad_job(case, tmp_path / "job", mesh)
    out = tmp_path / "out"
    assert_user_error(run("fit", job, "-o", out), *fragments)
    assert not out.exists()


def test_bad_min_iou_and_init_exit_2_before_any_solve(tmp_path, mesh, no_solve):
    cam = ft.framing(mesh)
    ft.write_labels_png(tmp_path / "key0.png", ft.painting(ft.plain_rig(mesh), mesh, cam, LIGHT))
    job = ft.write_job(tmp_path, [{"name": "key0", "light": list(LIGHT), "target": "key0.png"}], cam)
    out = tmp_path / "out"
    assert_user_error(run("fit", job, "-o", out, "--min-iou", "1.01"), "--min-iou", "1.01")
    assert_user_error(run("fit", job, "-o", out, "--min-iou", "-0.5"), "--min-iou")
    assert_user_error(run("fit", job, "-o", out, "--init", tmp_path / "nope.json"), "nope.json", "no such rig file")
    assert not out.exists()


def test_python_m_shadingrig_fit_bad_input_is_one_line(tmp_path, mesh):
    job, fragments = ft.make_bad_job("not_a_png", tmp_path / "job", mesh)
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "shadingrig", "fit", str(job), "-o", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, (p.stdout, p.stderr)
    lines = p.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("shadingrig: error: "), p.stderr
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    assert p.stdout == ""
    assert not out.exists()


# -------------------------------------------------------------- paint -> fit
def read_labels(path: Path) -> np.ndarray:
    """A 2-tone painting as labels, decoded here: −1 transparent, 0 dark, 1 light."""
    a = np.asarray(Image.open(path).convert("RGBA"), dtype=np.float64) / 255.0
    lab = (a[..., :3].mean(axis=-1) >= 0.5).astype(np.int8)
    lab[a[..., 3] < 0.5] = -1
    return lab


def paint_ellipse(template: Path, painted: Path) -> None:
    """A dark ellipse over the lit part of the face, alpha (the mesh mask) kept as it is."""
    im = Image.open(template)
    assert im.mode == "RGBA"
    rgba = np.asarray(im).copy()
    lab = read_labels(template)
    ys, xs = np.nonzero(lab == 1)
    assert len(ys) > 100, "the template shows too little lit surface to paint over"
    cx, cy = xs.mean(), ys.mean()
    rx, ry = 0.3 * np.ptp(xs), 0.3 * np.ptp(ys)
    rgb = Image.fromarray(rgba[..., :3], "RGB")
    ImageDraw.Draw(rgb).ellipse([cx - rx, cy - ry, cx + rx, cy + ry], fill=(45, 45, 45))
    out = np.dstack([np.asarray(rgb), rgba[..., 3]])
    Image.fromarray(out, "RGBA").save(painted)


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    """paintover JOB -o DIR; paint DIR/key0.png; fit DIR/job.json -o OUT --json --min-iou 0.5."""
    root = tmp_path_factory.mktemp("loop")
    mesh = load_mesh(MESH_PATH)
    cam = Camera.framing(mesh, SIZE, SIZE, direction=(0.0, 0.2, 1.0))
    job = ft.write_job(root, [{"name": "key0", "light": [float(x) for x in LIGHT]}], cam)
    paint = root / "paint"
    r = run("paintover", job, "-o", paint)
    assert r.exit_code == 0, (r.output, r.exception)
    assert r.stdout.splitlines() == [str(paint / "key0.png"), str(paint / "job.json")]
    template = paint / "key0.png"
    with Image.open(template) as im:
        assert (im.mode, im.size) == ("RGBA", (SIZE, SIZE))
    plain = read_labels(template)
    paint_ellipse(template, template)
    target = read_labels(template)
    out = root / "out"
    r = run("fit", paint / "job.json", "-o", out, "--json", "--min-iou", "0.5")
    return {"root": root, "mesh": mesh, "camera": cam, "paint": paint, "out": out, "result": r,
            "plain": plain, "target": target}


def test_the_painting_asks_for_an_edit(loop):
    plain, target = loop["plain"], loop["target"]
    assert np.array_equal(plain >= 0, target >= 0)  # alpha kept
    assert ft.shadow_iou(plain, target) < 0.85  # the plain toon does not already pass the test below


def test_fit_exits_0_and_prints_the_summary(loop):
    r = loop["result"]
    assert r.exit_code == 0, (r.output, r.exception)
    summary = json.loads(r.stdout)
    assert summary["ok"] is True
    assert Path(summary["rig"]) == loop["out"] / "rig.json"
    assert Path(summary["report"]) == loop["out"] / "report.html"
    (row,) = summary["keys"]
    assert row["name"] == "key0"
    for field in ("iou", "accuracy", "boundary_px"):
        assert isinstance(row[field], float) and np.isfinite(row[field]), field
    assert 0.5 <= row["iou"] <= 1.0 and 0.0 <= row["accuracy"] <= 1.0 and row["boundary_px"] >= 0.0
    assert isinstance(row["iterations"], int) and row["iterations"] > 0
    assert row["seconds"] > 0
    assert row["status"] in ("converged", "max steps")
    assert row["ok"] is True
    assert summary["edits"] >= 1
    assert json.loads((loop["out"] / "summary.json").read_text()) == summary


def test_the_fitted_rig_reproduces_the_painting(loop):
    rig = Rig.load(loop["out"] / "rig.json")
    assert rig.edits
    cam = loop["camera"]
    tones = render_tones(rig, gbuffer(loop["mesh"], cam), LIGHT, cam)
    iou = ft.shadow_iou(tones, loop["target"])
    assert iou >= 0.85, iou
    summary = json.loads(loop["result"].stdout)
    assert summary["keys"][0]["iou"] == pytest.approx(iou, abs=1e-4)  # the summary scores the rig as saved


def test_rig_has_a_fit_block_with_per_key_metrics(loop):
    rig = Rig.load(loop["out"] / "rig.json")
    summary = json.loads(loop["result"].stdout)
    assert rig.fit is not None
    assert rig.fit["min_iou"] == 0.5
    assert rig.fit["edits"] == len(rig.edits)
    assert rig.fit["keys"] == [{k: v for k, v in row.items() if k != "seconds"} for row in summary["keys"]]
    for field in ("iou", "accuracy", "boundary_px", "iterations", "status"):
        assert field in rig.fit["keys"][0], field
    assert "seconds" not in json.dumps(rig.fit)  # timings live in summary.json: a rig is reproducible byte for byte


def test_report_embeds_the_images(loop):
    html = (loop["out"] / "report.html").read_text(encoding="utf-8")
    srcs = re.findall(r'<img[^>]*\ssrc="([^"]+)"', html)
    assert len(srcs) >= 3, srcs[:5]  # at least painting, fit and difference
    for src in srcs:
        assert src.startswith("data:image/png;base64,"), src[:60]
        im = Image.open(io.BytesIO(base64.b64decode(src.split(",", 1)[1])))
        im.load()
        assert im.size[0] >= SIZE and im.size[1] >= SIZE
    assert "key0" in html


def test_quiet_real_fit_prints_nothing_and_min_iou_decides_the_exit_code(loop, tmp_path):
    """The same job again, with --quiet and a threshold above what the first fit reached."""
    first = json.loads(loop["result"].stdout)["keys"][0]["iou"]
    threshold = 0.99999
    r = run("fit", loop["paint"] / "job.json", "-o", tmp_path / "out", "--quiet", "--min-iou", threshold)
    assert r.stdout == ""
    assert r.exit_code == (1 if first < threshold else 0), (r.exit_code, first, r.stderr)
    again = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert again["keys"][0]["iou"] == pytest.approx(first, abs=1e-9)  # one job, one answer
    assert again["ok"] is (first >= threshold)
    assert Rig.load(tmp_path / "out" / "rig.json").fit["min_iou"] == threshold
    # the same job gives the same rig file: everything but what the threshold decides is equal
    a, b = (json.loads(p.read_text()) for p in (loop["out"] / "rig.json", tmp_path / "out" / "rig.json"))
    for d in (a, b):
        d["fit"]["min_iou"] = None
        for row in d["fit"]["keys"]:
            row["ok"] = None
    assert a == b


# ---------------------------------------------------- the CLI around a stub fit
@pytest.fixture
def stub_fit(monkeypatch):
    """Replace the solve by one that places no edit (the plain toon), reporting progress like the real one."""
    calls = []

    def plain_fit(mesh, keys, toon, *, up="Y", settings=None, init=None, name=None, progress=None):
        calls.append({"keys": keys, "init": init, "progress": progress})
        for i, k in enumerate(keys):
            if progress:
                progress({"event": "key", "key": k.name, "index": i, "of": len(keys), "warm_start": None})
                progress({"event": "stage", "key": k.name, "level": 0, "edits": 0, "margin": 0.1, "steps": 1,
                          "cost": 0.5, "wrong_px": 10, "seconds": 0.01})
        rig = Rig(edits=(), pivot=tuple(float(c) for c in mesh.centre), up=up, toon=toon, name=name)
        records = tuple(KeyRecord(name=k.name, light=np.asarray(k.light), iterations=1, seconds=0.01) for k in keys)
        return FitOutcome(rig=rig, records=records, gbuffers={})

    monkeypatch.setattr(run_module, "fit_rig", plain_fit)
    return calls


def test_unreachable_min_iou_exits_1_and_still_writes_the_outputs(loop, tmp_path, stub_fit):
    out = tmp_path / "out"
    r = run("fit", loop["paint"] / "job.json", "-o", out, "--json", "--min-iou", "0.9")
    assert r.exit_code == 1, (r.output, r.exception)
    summary = json.loads(r.stdout)
    assert summary["ok"] is False and summary["keys"][0]["ok"] is False and summary["min_iou"] == 0.9
    assert summary["keys"][0]["iou"] < 0.9
    assert (out / "rig.json").is_file() and (out / "report.html").is_file()
    # printed, the key's line and a last word say which threshold it missed, and where to look
    r = run("fit", loop["paint"] / "job.json", "-o", tmp_path / "printed", "--min-iou", "0.9")
    assert r.exit_code == 1
    lines = r.stdout.splitlines()
    assert lines[0].startswith("key0: IoU ") and lines[0].endswith("(below min_iou 0.9)")
    (last,) = [line for line in lines if line.startswith("not ok:")]
    assert last.startswith("not ok: 1 of 1 keys below min_iou 0.9") and "difference images" in last
    # the same fit passes a threshold it does reach, and says nothing of it
    r = run("fit", loop["paint"] / "job.json", "-o", tmp_path / "low", "--json", "--min-iou", "0.0")
    assert r.exit_code == 0 and json.loads(r.stdout)["min_iou"] == 0.0
    r = run("fit", loop["paint"] / "job.json", "-o", tmp_path / "low_printed", "--min-iou", "0.0")
    assert r.exit_code == 0 and "below min_iou" not in r.stdout and "not ok:" not in r.stdout


def test_quiet_prints_nothing_and_gives_no_progress(loop, tmp_path, stub_fit):
    r = run("fit", loop["paint"] / "job.json", "-o", tmp_path / "q", "--quiet", "--min-iou", "0")
    assert r.exit_code == 0, (r.output, r.exception)
    assert r.stdout == ""
    assert stub_fit[-1]["progress"] is None
    # without --quiet: per-key lines on stdout, progress on stderr only
    r = run("fit", loop["paint"] / "job.json", "-o", tmp_path / "v", "--min-iou", "0")
    assert r.exit_code == 0
    assert r.stdout.splitlines()[0].startswith("key0: IoU ")
    assert "key 1/1 key0" in r.stderr and "key 1/1" not in r.stdout


def test_init_reaches_the_fit_with_its_locked_edits(loop, tmp_path, stub_fit):
    mesh = loop["mesh"]
    gb = gbuffer(mesh, loop["camera"])
    tones = render_tones(ft.plain_rig(mesh), gb, LIGHT, loop["camera"])
    e0 = ft.edit_over("a", mesh, gb, tones == 1, LIGHT, -1.0).replace(locked=True)
    e1 = ft.edit_over("b", mesh, gb, tones == 0, LIGHT, 1.0)
    init = ft.plain_rig(mesh).replace(edits=(e0, e1), mesh_path=str(MESH_PATH)).save(tmp_path / "init.json")
    r = run("fit", loop["paint"] / "job.json", "-o", tmp_path / "out", "--init", init, "--quiet", "--min-iou", "0")
    assert r.exit_code == 0, (r.output, r.exception)
    given = stub_fit[-1]["init"]
    assert isinstance(given, Rig)
    assert [(e.name, e.locked) for e in given.edits] == [("a", True), ("b", False)]
    assert given.edits == Rig.load(init).edits


# ------------------------------------------- three keys: between keys and leave-one-key-out
from shadingrig.fit._report import strip_scale  # noqa: E402
from shadingrig.fit.internal import neighbour_pairs, slerp  # noqa: E402

KEY_NAMES = ("key_a", "key_b", "key_c")
KEY_LIGHTS = dict(zip(KEY_NAMES, slerp(ft.unit((-0.7, 0.5, 0.45)), ft.unit((0.5, 0.55, 0.65)), np.array([0.0, 0.45, 1.0]))))
"""Three keys on one great circle: two neighbouring pairs, a → b and b → c (a and c are not neighbours)."""


def _three_job(root: Path):
    """A 3-key job at 64², painted from a rig with one shadow edit on the face (the same at every key)."""
    mesh = load_mesh(MESH_PATH)
    cam = ft.framing(mesh)
    gb = gbuffer(mesh, cam)
    lit = render_tones(ft.plain_rig(mesh), gb, KEY_LIGHTS["key_a"], cam) == 1
    one = ft.edit_over("face", mesh, gb, lit, KEY_LIGHTS["key_a"], -1.5)
    k0 = one.keys[0]
    edit = one.replace(keys=tuple(k0.replace(light=tuple(float(x) for x in L)) for L in KEY_LIGHTS.values()))
    truth = ft.plain_rig(mesh).replace(edits=(edit,))
    kfs = []
    for name, L in KEY_LIGHTS.items():
        ft.write_labels_png(root / f"{name}.png", ft.painting(truth, mesh, cam, L))
        kfs.append({"name": name, "light": [float(x) for x in L], "target": f"{name}.png"})
    job = ft.write_job(root, kfs, cam)
    data = json.loads(job.read_text())
    data["fit"] = {"loo": False}
    (root / "job_no_loo.json").write_text(json.dumps(data))
    data["fit"] = {"loo": "no"}
    (root / "job_bad_loo.json").write_text(json.dumps(data))
    return {"root": root, "job": job, "truth": truth, "mesh": mesh, "camera": cam}


def _truth_fit(truth: Rig, calls: list):
    """A stand-in for the solve: the painting's own rig when given every key, the plain toon when given fewer
    (a leave-one-key-out refit), reporting progress like the real one."""

    def fit(mesh, keys, toon, *, up="Y", settings=None, init=None, name=None, progress=None):
        calls.append([k.name for k in keys])
        for i, k in enumerate(keys):
            if progress:
                progress({"event": "key", "key": k.name, "index": i, "of": len(keys), "warm_start": None})
                progress({"event": "stage", "key": k.name, "level": 0, "edits": 1, "margin": 0.1, "steps": 1,
                          "cost": 0.5, "wrong_px": 10, "seconds": 0.01})
        rig = truth if len(keys) == len(KEY_LIGHTS) else truth.replace(edits=())
        rig = rig.replace(toon=toon, name=name)
        records = tuple(KeyRecord(name=k.name, light=np.asarray(k.light), iterations=1, seconds=0.01) for k in keys)
        return FitOutcome(rig=rig, records=records, gbuffers={})

    return fit


@pytest.fixture(scope="module")
def three(tmp_path_factory):
    """The 3-key job fitted by the stand-in solve through the CLI: with --json (no progress: the refits run
    with none), as printed, with --no-loo, and with the job file's ``"loo": false``; each run's result and
    the solves it asked for."""
    root = tmp_path_factory.mktemp("three")
    job = _three_job(root)
    runs = {}
    with pytest.MonkeyPatch.context() as mp:
        for tag, args in {
            "json": ("--json",),
            "printed": (),
            "no_loo": ("--json", "--no-loo"),
        }.items():
            calls: list = []
            mp.setattr(run_module, "fit_rig", _truth_fit(job["truth"], calls))
            runs[tag] = {"result": run("fit", job["job"], "-o", root / tag, *args), "calls": calls, "out": root / tag}
        calls = []
        mp.setattr(run_module, "fit_rig", _truth_fit(job["truth"], calls))
        runs["job_no_loo"] = {"result": run("fit", root / "job_no_loo.json", "-o", root / "job_no_loo", "--json"),
                              "calls": calls, "out": root / "job_no_loo"}
    return {**job, "runs": runs}


def test_three_keys_summary_carries_leave_one_out_and_stability(three):
    r, calls, out = (three["runs"]["json"][k] for k in ("result", "calls", "out"))
    # every key reaches --min-iou (the painting's own rig); the refits miss it, and the exit code stays 0
    assert r.exit_code == 0, (r.output, r.exception)
    summary = json.loads(r.stdout)
    assert json.loads((out / "summary.json").read_text()) == summary
    names = list(KEY_NAMES)
    assert calls == [names] + [[n for n in names if n != left] for left in names]  # K refits, each without one
    loo = summary["loo"]
    assert [row["key"] for row in loo] == names
    ious = {k["name"]: k["iou"] for k in summary["keys"]}
    assert all(v == 1.0 for v in ious.values())
    mesh, cam = three["mesh"], three["camera"]
    gb = gbuffer(mesh, cam)
    for row in loo:
        assert row["fit_iou"] == ious[row["key"]]
        # the refit (the plain toon here) scored at the left-out key against the painting made with the edit
        L = KEY_LIGHTS[row["key"]]
        plain = render_tones(ft.plain_rig(mesh), gb, L, cam)
        assert row["iou"] == pytest.approx(ft.shadow_iou(plain, ft.painting(three["truth"], mesh, cam, L)), abs=1e-4)
        assert row["iou"] < 0.9 and 0.0 <= row["accuracy"] < 1.0 and row["seconds"] >= 0.0 and row["edits"] == 0
        assert [p["name"] for p in row["paintings"]] == [row["key"]]
    assert neighbour_pairs(np.array(list(KEY_LIGHTS.values()))) == [(0, 1), (1, 2)]
    assert [(s["a"], s["b"]) for s in summary["stability"]] == [("key_a", "key_b"), ("key_b", "key_c")]
    for s in summary["stability"]:
        assert s["lights"] == 17 and s["camera"] == s["a"]
        assert s["plain"] == 0.0 and 0.0 <= s["rig"] <= 1.0
        np.testing.assert_allclose(s["halfway_light"], slerp(KEY_LIGHTS[s["a"]], KEY_LIGHTS[s["b"]], 0.5), atol=5e-5)
    # the report: one strip per neighbouring pair, beside the page and inlined, of the strip's size
    page = (out / "report.html").read_text(encoding="utf-8")
    for s in summary["stability"]:
        path = out / "report" / f"{s['a']}__{s['b']}_between.png"
        with Image.open(path) as im:
            im.load()
            sc = strip_scale(SIZE, SIZE)
            assert im.format == "PNG" and im.size[0] > 7 * SIZE * sc and im.size[1] > 2 * SIZE * sc
        assert base64.b64encode(path.read_bytes()).decode("ascii") in page
        assert f"{s['a']} → {s['b']}" in page
    assert not (out / "report" / "key_a__key_c_between.png").exists()
    assert "Leave one key out" in page and "Between keys" in page


def test_three_keys_prints_the_figures_and_says_when_loo_runs(three):
    r = three["runs"]["printed"]["result"]
    assert r.exit_code == 0, (r.output, r.exception)
    out = r.stdout.splitlines()
    assert [line.split(":")[0] for line in out[:3]] == list(KEY_NAMES)
    assert out[3] == ("between keys (pixels whose tone changes more than once over 17 lights; a key painted at a pair's"
                      " halfway light pins what plays between its keys):")
    assert out[4].split()[:3] == ["key_a", "→", "key_b"] and out[5].split()[:3] == ["key_b", "→", "key_c"]
    assert "plain 0.00 %" in out[4]
    for line, (a, b) in zip(out[4:6], (("key_a", "key_b"), ("key_b", "key_c"))):
        printed = json.loads(line.split("halfway light ")[1].split("  ")[0])  # pasteable as a keyframe's "light"
        np.testing.assert_allclose(printed, slerp(KEY_LIGHTS[a], KEY_LIGHTS[b], 0.5), atol=5e-5)
    i = out.index("leave-one-key-out (refit without the key, scored at its light):")
    assert [line.split()[0] for line in out[i + 1 : i + 4]] == list(KEY_NAMES)
    assert "(fit 1.000)" in out[i + 1]
    assert out[-1].startswith("rig: ")
    # progress on stderr: when each refit starts and ends, and the refits' own lines marked
    err = r.stderr
    assert "leave-one-key-out 1/3: refit without key_a" in err and "leave-one-key-out 3/3: refit without key_c" in err
    assert "[without key_b] key 1/2 key_a" in err and "without key_c: IoU" in err
    assert not any("[without" in line or "refit without key" in line for line in out)  # progress stays off stdout


def test_no_loo_skips_the_refits(three):
    for tag in ("no_loo", "job_no_loo"):  # --no-loo, and the job file's "fit": {"loo": false}
        r, calls, out = (three["runs"][tag][k] for k in ("result", "calls", "out"))
        assert r.exit_code == 0, (tag, r.output, r.exception)
        summary = json.loads(r.stdout)
        assert summary["loo"] is None and len(calls) == 1, tag
        assert [(s["a"], s["b"]) for s in summary["stability"]] == [("key_a", "key_b"), ("key_b", "key_c")]
        page = (out / "report.html").read_text()
        assert "Leave one key out" not in page and "Between keys" in page
        assert "leave-one-key-out" not in r.stderr


def test_run_job_loo_switch_overrides_the_job(three, tmp_path, monkeypatch):
    calls: list = []
    monkeypatch.setattr(run_module, "fit_rig", _truth_fit(three["truth"], calls))
    events: list = []
    summary = run_module.run_job(three["root"] / "job_no_loo.json", tmp_path / "on", loo=True, progress=events.append)
    assert [row["key"] for row in summary["loo"]] == list(KEY_NAMES) and len(calls) == 4
    loo_events = [(e["event"], e["key"]) for e in events if e["event"] in ("loo", "loo_result")]
    assert loo_events == [(kind, k) for k in KEY_NAMES for kind in ("loo", "loo_result")]
    assert {e.get("loo") for e in events if e["event"] == "key"} == {None, *KEY_NAMES}


def test_leave_one_key_out_keeps_going_past_a_refit_that_cannot_be_made(three):
    """The library function on the job's keys: a refit that raises a user error is a row saying why."""
    from shadingrig.fit import leave_one_key_out, load_job
    from shadingrig.fit._run import prepare_keys
    from shadingrig.rigs import ShadingRigError

    job = load_job(three["job"])
    keys, _ = prepare_keys(job, three["mesh"])
    calls: list = []
    plain = _truth_fit(three["truth"], calls)

    def fit(mesh, keys, toon, **kw):
        if "key_b" not in [k.name for k in keys]:
            raise ShadingRigError("nothing to fit without key_b")
        return plain(mesh, keys, toon, **kw)

    events: list = []
    rows = leave_one_key_out(three["mesh"], keys, job.toon, up=job.up, fit=fit, progress=events.append)
    assert [r["key"] for r in rows] == list(KEY_NAMES)
    assert rows[1]["iou"] is None and rows[1]["error"] == "nothing to fit without key_b" and rows[1]["paintings"] == []
    assert rows[0]["iou"] is not None and rows[2]["iou"] is not None and "error" not in rows[0]
    assert [e["event"] for e in events if e["event"].startswith("loo")] == ["loo", "loo_result"] * 3
    assert leave_one_key_out(three["mesh"], keys[:2], job.toon, fit=fit) == []  # two keys: nothing to leave out


def test_a_loo_that_is_not_a_boolean_is_refused_before_any_solve(three, tmp_path, no_solve):
    assert_user_error(run("fit", three["root"] / "job_bad_loo.json", "-o", tmp_path / "out"), "fit.loo")


def test_one_key_has_no_pairs_and_no_loo(loop):
    summary = json.loads(loop["result"].stdout)
    assert summary["stability"] == [] and summary["loo"] is None
    assert "nothing between keys" in (loop["out"] / "report.html").read_text()


@pytest.mark.slow
def test_three_keys_real_fit_end_to_end(three, tmp_path):
    """The real solve on the 3-key job (64², 2 edits): the figures and the refits' scores in the summary."""
    data = json.loads(three["job"].read_text())
    data["fit"] = {"max_edits": 2}
    job = three["root"] / "job_real.json"
    job.write_text(json.dumps(data))
    r = run("fit", job, "-o", tmp_path / "out", "--json", "--min-iou", "0.5")
    assert r.exit_code == 0, (r.output, r.exception)
    summary = json.loads(r.stdout)
    assert [row["key"] for row in summary["loo"]] == list(KEY_NAMES)
    for row in summary["loo"]:
        assert 0.0 <= row["iou"] <= 1.0 and row["seconds"] > 0 and row["edits"] >= 0
    assert [(s["a"], s["b"]) for s in summary["stability"]] == [("key_a", "key_b"), ("key_b", "key_c")]
    for s in summary["stability"]:
        assert s["plain"] == 0.0
        with Image.open(tmp_path / "out" / "report" / f"{s['a']}__{s['b']}_between.png") as im:
            assert im.format == "PNG" and im.size[0] > 7 * SIZE


def test_a_camera_inside_the_mesh_is_warned_about(tmp_path, mesh, stub_fit):
    """A camera inside the mesh sees only back faces; the fit ran silently to IoU 0.77-0.79 (issue 10)."""
    c = np.asarray(mesh.centre, np.float64)
    inside = Camera(position=tuple(c), target=tuple(c + [0.0, 0.0, -1.0]), fov=60.0, width=SIZE, height=SIZE)
    gb = gbuffer(mesh, inside)
    assert gb.mask.mean() > 0.9  # it sees the mesh everywhere: from inside
    ft.write_labels_png(tmp_path / "k.png", np.where(gb.mask, 1, -1))
    job = ft.write_job(tmp_path, [{"name": "k", "light": [float(x) for x in LIGHT], "target": "k.png"}], inside)
    r = run("fit", job, "-o", tmp_path / "out", "--json")
    summary = json.loads(r.stdout)
    (w,) = summary["warnings"]
    assert w.startswith("keyframe k: ") and "face away from its camera" in w and "inside the mesh" in w
    r = run("fit", job, "-o", tmp_path / "out2")
    assert "warning: keyframe k:" in r.stderr and "warning: keyframe k:" in r.stdout


def test_a_camera_outside_gives_no_warning(loop):
    assert json.loads(loop["result"].stdout)["warnings"] == []
