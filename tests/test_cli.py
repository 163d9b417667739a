"""The command line: every command's help, render's image and field, user mistakes as one line and exit 2, the demo."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import typer
from PIL import Image
from typer.testing import CliRunner

from shadingrig import __version__
from shadingrig._cli import app
from shadingrig.examples import example_path
from shadingrig.rigs import Rig, light_from_angles

RIG = example_path("spot_rig.json")
CAMERA = example_path("spot_camera.json")
LIGHT = "-0.7,0.4,-0.3"

runner = CliRunner()


def run(*args: str):
    return runner.invoke(app, [str(a) for a in args])


def assert_user_error(result, *fragments: str) -> str:
    """Exit code 2 and exactly one line on stderr, "shadingrig: error: ...", no traceback."""
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    err = result.stderr
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("shadingrig: error: "), err
    assert "Traceback" not in result.output
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    return lines[0]


def _palette(rig: Rig) -> dict[str, tuple[int, int, int]]:
    t = rig.toon
    base = np.asarray(t.base_color)
    cols = {"shadow": base * t.shade_intensity, "lit": base, "highlight": base + (1 - base) * t.highlight_intensity,
            "outline": np.asarray(t.outline_color)}
    return {k: tuple(int(x) for x in np.round(np.clip(v, 0, 1) * 255)) for k, v in cols.items()}


def _mask(size=(64, 64), backend="mitsuba") -> np.ndarray:
    """The mesh's pixels as the G-buffer sees them, through the library."""
    from shadingrig._commands import load_camera
    from shadingrig.render import gbuffer, load_mesh

    rig = Rig.load(RIG)
    return np.asarray(gbuffer(load_mesh(rig.mesh_path), load_camera(CAMERA).with_size(*size), backend=backend).mask)


def _rgba(path: Path) -> np.ndarray:
    im = Image.open(path)
    assert im.mode == "RGBA"
    return np.asarray(im)


# ------------------------------------------------------------------- help
def _command_names() -> list[str]:
    return sorted(typer.main.get_command(app).commands)


def test_every_expected_command_is_registered():
    assert {"render", "demo", "paintover", "fit", "export"} <= set(_command_names())


@pytest.mark.parametrize("name", _command_names())
def test_every_command_has_help(name):
    result = run(name, "--help")
    assert result.exit_code == 0, result.output
    assert "Usage:" in result.stdout and name in result.stdout


def test_top_level_help_lists_every_command():
    result = run("--help")
    assert result.exit_code == 0
    for name in _command_names():
        assert name in result.stdout


def test_version_in_process():
    result = run("--version")
    assert result.exit_code == 0 and result.stdout.strip() == f"shadingrig {__version__}"


def test_python_m_shadingrig_help_and_version():
    help_ = subprocess.run([sys.executable, "-m", "shadingrig", "--help"], capture_output=True, text=True, timeout=60)
    assert help_.returncode == 0, help_.stderr
    for name in _command_names():
        assert name in help_.stdout
    version = subprocess.run([sys.executable, "-m", "shadingrig", "--version"], capture_output=True, text=True, timeout=60)
    assert version.returncode == 0, version.stderr
    assert version.stdout.strip() == f"shadingrig {__version__}"


@pytest.mark.parametrize("given", [None, "2"])
def test_the_command_runs_openblas_on_one_thread_unless_the_user_chose(given):
    """The command sets OPENBLAS_NUM_THREADS before numpy loads (where OpenBLAS reads it), keeping a user's value."""
    import os

    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if given is not None:
        env["OPENBLAS_NUM_THREADS"] = given
    # the thread count OpenBLAS itself reports (numpy's bundled scipy-openblas, as pinned), and the variable
    code = (
        "import ctypes, glob, os, shadingrig._cli, numpy\n"
        "libs = glob.glob(os.path.join(os.path.dirname(numpy.__file__), '..', 'numpy.libs', '*openblas*'))\n"
        "print(ctypes.CDLL(libs[0]).scipy_openblas_get_num_threads64_(), os.environ['OPENBLAS_NUM_THREADS'])\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == [given or "1", given or "1"]


def test_python_m_shadingrig_user_error_is_one_line(tmp_path):
    p = subprocess.run([sys.executable, "-m", "shadingrig", "render", str(tmp_path / "nope.json"), "-o",
                        str(tmp_path / "x.png"), "--light", "0,1,0"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert p.stderr.splitlines() == [f"shadingrig: error: {tmp_path / 'nope.json'}: no such rig file"]
    assert "Traceback" not in p.stderr


# ----------------------------------------------------------------- render
def test_render_png_alpha_and_colours_and_field(tmp_path):
    out, fld = tmp_path / "spot.png", tmp_path / "spot.npy"
    result = run("render", RIG, "-o", out, "--camera", CAMERA, "--size", "64x64", "--light", LIGHT, "--field", fld)
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines() == [str(out), str(fld)]
    rgba = _rgba(out)
    assert rgba.shape == (64, 64, 4) and rgba.dtype == np.uint8
    mask = _mask()
    assert 0.05 < mask.mean() < 0.95
    alpha = rgba[..., 3]
    assert set(np.unique(alpha).tolist()) == {0, 255}
    assert np.array_equal(alpha == 255, mask)  # alpha 0 exactly off the mesh, 255 on it
    assert np.all(rgba[~mask] == 0)
    rig = Rig.load(RIG)
    pal = _palette(rig)
    colours = {tuple(c) for c in rgba[mask][:, :3].tolist()}
    assert colours <= {pal["shadow"], pal["lit"], pal["highlight"]}  # no outline: the rig turns it off
    assert {pal["shadow"], pal["lit"], pal["highlight"]} == colours  # this light shows all three bands
    # the field: float32, NaN exactly off the mesh, and the PNG's tones are its bands
    s = np.load(fld)
    assert s.dtype == np.float32 and s.shape == (64, 64)
    assert np.array_equal(np.isnan(s), ~mask)
    t = rig.toon
    rgb = rgba[..., :3]
    shadow = mask & (s <= t.shadow_threshold)
    high = mask & (s > t.highlight_threshold)
    lit = mask & ~shadow & ~high
    for region, name in ((shadow, "shadow"), (lit, "lit"), (high, "highlight")):
        assert region.any(), name
        assert np.all(rgb[region] == pal[name]), name


def test_render_embree_backend_agrees_on_the_mask(tmp_path, backend):
    out = tmp_path / f"{backend}.png"
    result = run("render", RIG, "-o", out, "--camera", CAMERA, "--size", "48x40", "--light", LIGHT, "--backend", backend)
    assert result.exit_code == 0, result.output
    rgba = _rgba(out)
    assert rgba.shape == (40, 48, 4)
    assert np.array_equal(rgba[..., 3] == 255, _mask((48, 40), backend))


def test_render_azimuth_elevation_same_as_the_vector(tmp_path):
    a, b = tmp_path / "angles.png", tmp_path / "vector.png"
    r1 = run("render", RIG, "-o", a, "--camera", CAMERA, "--size", "48x48", "--azimuth", "-110", "--elevation", "30")
    L = light_from_angles(-110, 30, "Y")
    r2 = run("render", RIG, "-o", b, "--camera", CAMERA, "--size", "48x48", "--light", ",".join(repr(float(x)) for x in L))
    assert r1.exit_code == 0 and r2.exit_code == 0, (r1.output, r2.output)
    assert np.array_equal(_rgba(a), _rgba(b))


def test_render_azimuth_elevation_follow_the_rigs_up_axis(tmp_path):
    data = json.loads(RIG.read_text())
    data["up"] = "Z"
    data["mesh"]["path"] = str(example_path("meshes/spot.obj"))
    zrig = tmp_path / "zrig.json"
    zrig.write_text(json.dumps(data))
    az, el = "-110", "30"
    a, b, c = tmp_path / "angles.png", tmp_path / "z_vector.png", tmp_path / "y_vector.png"
    assert run("render", zrig, "-o", a, "--camera", CAMERA, "--size", "48x48", "--azimuth", az, "--elevation", el).exit_code == 0
    Lz, Ly = light_from_angles(-110, 30, "Z"), light_from_angles(-110, 30, "Y")
    assert run("render", zrig, "-o", b, "--camera", CAMERA, "--size", "48x48", "--light", ",".join(map(repr, Lz.tolist()))).exit_code == 0
    assert run("render", zrig, "-o", c, "--camera", CAMERA, "--size", "48x48", "--light", ",".join(map(repr, Ly.tolist()))).exit_code == 0
    assert np.array_equal(_rgba(a), _rgba(b))
    assert not np.array_equal(_rgba(a), _rgba(c))


def test_render_without_camera_frames_the_mesh(tmp_path):
    out = tmp_path / "framed.png"
    result = run("render", RIG, "-o", out, "--size", "40x30", "--light", LIGHT)
    assert result.exit_code == 0, result.output
    rgba = _rgba(out)
    assert rgba.shape == (30, 40, 4) and (rgba[..., 3] == 255).any() and (rgba[..., 3] == 0).any()


# ------------------------------------------------------------ user mistakes
def _bad_size_rig(tmp_path: Path) -> Path:
    data = json.loads(RIG.read_text())
    data["mesh"]["path"] = str(example_path("meshes/spot.obj"))
    data["edits"][2]["keys"][0]["size"] = 0
    p = tmp_path / "bad_rig.json"
    p.write_text(json.dumps(data))
    return p


def test_both_light_and_azimuth_is_exit_2(tmp_path):
    result = run("render", RIG, "-o", tmp_path / "x.png", "--light", LIGHT, "--azimuth", "10", "--elevation", "20")
    assert_user_error(result, "not both")
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize(
    "case",
    ["missing_rig", "invalid_rig", "not_json_rig", "bad_light_text", "short_light", "zero_light", "nan_light",
     "no_light", "bad_size", "zero_size", "size_missing_height", "unknown_backend", "missing_camera", "bad_camera_json",
     "camera_not_a_camera", "frame_rig_without_frame", "export_to_nonsense", "export_missing_rig", "fit_missing_job",
     "paintover_missing_job"],
)
def test_user_mistakes_are_one_line_and_exit_2(tmp_path, case):
    out = tmp_path / "x.png"
    render = ["render", RIG, "-o", out, "--camera", CAMERA, "--size", "32x32"]
    if case == "missing_rig":
        r = run("render", tmp_path / "nope.json", "-o", out, "--light", LIGHT)
        assert_user_error(r, "nope.json", "no such rig file")
    elif case == "invalid_rig":
        r = run("render", _bad_size_rig(tmp_path), "-o", out, "--light", LIGHT)
        assert_user_error(r, "bad_rig.json", "edits[2].keys[0].size must be in (0, 1], got 0")
    elif case == "not_json_rig":
        bad = tmp_path / "bad.json"
        bad.write_text("{ not json")
        assert_user_error(run("render", bad, "-o", out, "--light", LIGHT), "not valid JSON at line 1")
    elif case == "bad_light_text":
        assert_user_error(run(*render, "--light", "up,left,1"), "--light must be three numbers")
    elif case == "short_light":
        assert_user_error(run(*render, "--light", "1,2"), "--light must be three numbers")
    elif case == "zero_light":
        assert_user_error(run(*render, "--light", "0,0,0"), "--light has zero length")
    elif case == "nan_light":
        assert_user_error(run(*render, "--light", "nan,1,0"), "--light must be finite")
    elif case == "no_light":
        assert_user_error(run(*render), "give the light as --light")
    elif case == "bad_size":
        assert_user_error(run("render", RIG, "-o", out, "--light", LIGHT, "--size", "big"), "--size must be WIDTHxHEIGHT")
    elif case == "zero_size":
        assert_user_error(run("render", RIG, "-o", out, "--light", LIGHT, "--size", "0x64"), "--size must be positive")
    elif case == "size_missing_height":
        assert_user_error(run("render", RIG, "-o", out, "--light", LIGHT, "--size", "64x"), "--size")
    elif case == "unknown_backend":
        assert_user_error(run(*render, "--light", LIGHT, "--backend", "povray"), "unknown G-buffer backend 'povray'")
    elif case == "missing_camera":
        r = run("render", RIG, "-o", out, "--light", LIGHT, "--camera", tmp_path / "nocam.json")
        assert_user_error(r, "nocam.json", "no such camera file")
    elif case == "bad_camera_json":
        cam = tmp_path / "cam.json"
        cam.write_text('{"position": [0, 0, 5], "target": ')
        assert_user_error(run("render", RIG, "-o", out, "--light", LIGHT, "--camera", cam), "cam.json", "cannot read the camera JSON")
    elif case == "camera_not_a_camera":
        cam = tmp_path / "cam.json"
        cam.write_text(json.dumps({"position": [0, 0, 5], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 30,
                                   "width": 32, "height": 32, "zoom": 2}))
        assert_user_error(run("render", RIG, "-o", out, "--light", LIGHT, "--camera", cam), "cam.json", "'zoom'")
    elif case == "frame_rig_without_frame":
        data = json.loads(RIG.read_text())
        data["mesh"]["path"] = str(example_path("meshes/spot.obj"))
        data["drive"] = "frame"
        for i, e in enumerate(data["edits"]):
            for j, k in enumerate(e["keys"]):
                k["frame"] = 10 * j
        p = tmp_path / "frame_rig.json"
        p.write_text(json.dumps(data))
        assert_user_error(run(*render[:1], p, *render[2:], "--light", LIGHT), "--frame")
    elif case == "export_to_nonsense":
        assert_user_error(run("export", RIG, "--to", "nonsense", "-o", tmp_path / "ex"), "unknown export target 'nonsense'")
    elif case == "export_missing_rig":
        assert_user_error(run("export", tmp_path / "nope.json", "--to", "osl", "-o", tmp_path / "ex"), "no such rig file")
    elif case == "fit_missing_job":
        assert_user_error(run("fit", tmp_path / "job.json", "-o", tmp_path / "fit"), "job.json")
    elif case == "paintover_missing_job":
        assert_user_error(run("paintover", tmp_path / "job.json", "-o", tmp_path / "paint"), "job.json")
    else:  # pragma: no cover
        raise AssertionError(case)
    assert not out.exists()


# ------------------------------------------------------------------- demo
def test_demo_no_fit_writes_the_example_images(tmp_path):
    out = tmp_path / "demo"
    result = run("demo", "--no-fit", "-o", out, "--quiet")
    assert result.exit_code == 0, result.output
    ex = out / "example"
    names = sorted(p.name for p in ex.iterdir())
    lights = ("key_front", "key_left", "key_top")
    assert names == sorted([f"{n}_{kind}.png" for n in lights for kind in ("plain", "rig")] + ["rig.json", "spot.obj"])
    assert not (out / "fit").exists() and not (out / "paint").exists()
    rig = Rig.load(ex / "rig.json")
    assert Path(rig.mesh_path) == (ex / "spot.obj").resolve()
    assert json.loads((ex / "rig.json").read_text())["mesh"]["path"] == "spot.obj"
    pal = _palette(rig)
    for n in lights:
        plain, rigged = _rgba(ex / f"{n}_plain.png"), _rgba(ex / f"{n}_rig.png")
        assert plain.shape == rigged.shape == (256, 256, 4)
        assert np.array_equal(plain[..., 3], rigged[..., 3])
        assert 0.1 < (rigged[..., 3] == 255).mean() < 0.9
        assert {tuple(c) for c in rigged[rigged[..., 3] == 255][:, :3].tolist()} <= {pal["shadow"], pal["lit"], pal["highlight"]}
        assert not np.array_equal(plain, rigged)  # the edits change the shading
    # the demo's image is what `render` makes of the same rig, camera and light
    again = tmp_path / "again.png"
    assert run("render", ex / "rig.json", "-o", again, "--camera", CAMERA, "--light", LIGHT).exit_code == 0
    assert np.array_equal(_rgba(again), _rgba(ex / "key_left_rig.png"))


@pytest.mark.slow
def test_demo_with_fit(tmp_path):
    out = tmp_path / "demo"
    result = run("demo", "-o", out, "--quiet")
    assert result.exit_code == 0, result.output
    for p in ("fit/rig.json", "fit/report.html", "paint/job.json", "fit/key_left_fitted.png"):
        assert (out / p).is_file(), p
    fitted = Rig.load(out / "fit" / "rig.json")
    assert fitted.edits and fitted.fit is not None
