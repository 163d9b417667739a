"""The command line as people expect it (issue 11): ``-h``, an example at the end of every help, flags as
flags, choices as choices, defaults and required options marked, commands in the loop's order; ``render``
from a job's camera, ``--plain``, ``--sweep`` and several ``--light``s on one contact sheet;
``shadingrig examples`` lists and copies out the bundled meshes with a starter job.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import typer
from PIL import Image
from _support import load_test_module
from typer.testing import CliRunner

from shadingrig._cli import app
from shadingrig.examples import example_path
from shadingrig.rigs import Rig, light_from_angles

RIG = example_path("spot_rig.json")
CAMERA = example_path("spot_camera.json")
runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


one_error_line = load_test_module("test_cli").assert_user_error
"""Exit 2 and one line on stderr, ``shadingrig: error: ...``, holding each fragment (test_cli's helper)."""


def _commands() -> list[list[str]]:
    """Every command and sub-command, as argument lists."""
    top = typer.main.get_command(app)
    out = []
    for name, cmd in top.commands.items():
        out.append([name])
        for sub in getattr(cmd, "commands", {}):
            out.append([name, sub])
    return out


COMMANDS = _commands()


def _entry_point() -> list[str]:
    """The installed ``shadingrig`` script beside this Python (what a user types), else ``python -m shadingrig``."""
    script = Path(sys.executable).with_name("shadingrig")
    if script.is_file():
        return [str(script)]
    found = shutil.which("shadingrig")
    return [found] if found else [sys.executable, "-m", "shadingrig"]


# ------------------------------------------------------------------------------------- help
def test_every_command_is_covered():
    assert {"examples", "paintover", "fit", "render", "export", "demo", "batch"} <= {c[0] for c in COMMANDS}
    assert ["examples", "copy"] in COMMANDS and ["examples", "list"] in COMMANDS


@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_dash_h_is_help_and_it_ends_with_an_example(command):
    short, long = run(*command, "-h"), run(*command, "--help")
    assert short.exit_code == 0 and long.exit_code == 0, (short.output, long.output)
    assert short.stdout == long.stdout
    text = short.stdout
    assert "Usage: shadingrig " + " ".join(command) in " ".join(text.split())
    tail = [line.strip() for line in text.splitlines() if line.strip()]
    assert tail[-2] == "Example:" and tail[-1].startswith("shadingrig "), tail[-3:]
    assert "<bool>" not in text  # flags show as flags
    assert re.search(r"--help\s+-h\s+Show this message", text)


def test_the_installed_entry_point_takes_dash_h():
    for args in (["-h"], ["fit", "-h"]):
        p = subprocess.run([*_entry_point(), *args], capture_output=True, text=True, timeout=120)
        assert p.returncode == 0, p.stderr
        assert "Usage: shadingrig" in p.stdout and "<bool>" not in p.stdout


def _option_row(text: str, option: str) -> str:
    """The help's table row that starts with ``option``."""
    rows = [line for line in text.splitlines() if re.search(rf"[│*]\s+{re.escape(option)}\b", line)]
    assert rows, (option, text)
    return rows[0]


def test_flags_choices_defaults_and_required_options():
    fit = run("fit", "-h").stdout
    assert re.search(r"--quiet\s+No progress output", fit)  # no type column for a flag
    assert re.search(r"\*\s+--out\s+-o\s+<path>", fit) and "[required]" in fit
    export = run("export", "-h").stdout
    assert "blender|usd|osl|maya" in _option_row(export, "--to") and _option_row(export, "--to").lstrip("│ ").startswith("*")
    render = run("render", "-h").stdout
    assert "mitsuba|embree" in _option_row(render, "--backend") and "[default: mitsuba]" in " ".join(render.split())
    assert "AZ0:AZ1:N" in _option_row(render, "--sweep") and "X,Y,Z" in _option_row(render, "--light")
    assert "[default: the job's fit.min_iou, 0.9]" in " ".join(fit.replace("│", " ").split())  # in words, no (...)
    demo = " ".join(run("demo", "-h").stdout.split())
    assert "[default: shadingrig-demo]" in demo and "[default: fit]" in demo


def test_commands_are_listed_in_the_order_of_the_loop():
    text = run("-h").stdout
    rows = [m.group(1) for m in re.finditer(r"^│ ([a-z][a-z-]+)\s{2,}", text, re.M)]
    loop = [n for n in rows if n in ("examples", "paintover", "fit", "render", "export")]
    assert loop == ["examples", "paintover", "fit", "render", "export"], rows
    assert rows.index("export") < rows.index("batch")


# ----------------------------------------------------------------------------------- render
def _rgba(path: Path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGBA"))


def test_render_takes_the_camera_of_a_job_file(tmp_path):
    job = tmp_path / "job.json"
    job.write_text(json.dumps({"mesh": "spot.obj", "camera": json.loads(CAMERA.read_text()), "keyframes": []}))
    a, b = tmp_path / "from_job.png", tmp_path / "from_camera.png"
    for cam, out in ((job, a), (CAMERA, b)):
        r = run("render", RIG, "-o", out, "--camera", cam, "--size", "40x40", "--azimuth", "-110", "--elevation", "30")
        assert r.exit_code == 0, (r.output, r.exception)
    assert np.array_equal(_rgba(a), _rgba(b))
    no_camera = tmp_path / "no_camera.json"
    no_camera.write_text(json.dumps({"mesh": "spot.obj", "keyframes": []}))
    one_error_line(run("render", RIG, "-o", tmp_path / "x.png", "--camera", no_camera, "--light", "0,1,0"),
                   "no_camera.json", "a job file without a camera")


def test_render_plain_is_the_rig_without_its_edits(tmp_path):
    rig = Rig.load(RIG)
    bare = rig.replace(edits=()).save(tmp_path / "bare.json")
    a, b, c = tmp_path / "plain.png", tmp_path / "bare.png", tmp_path / "rig.png"
    common = ["--camera", CAMERA, "--size", "48x48", "--light", "-0.7,0.4,-0.3"]
    assert run("render", RIG, "-o", a, "--plain", *common).exit_code == 0
    assert run("render", bare, "-o", b, *common).exit_code == 0
    assert run("render", RIG, "-o", c, *common).exit_code == 0
    assert np.array_equal(_rgba(a), _rgba(b))
    assert not np.array_equal(_rgba(a), _rgba(c))  # the example's edits show at this light


def test_render_sweep_is_one_contact_sheet_of_the_single_renders(tmp_path):
    sheet = tmp_path / "sheet.png"
    r = run("render", RIG, "-o", sheet, "--camera", CAMERA, "--size", "32x32", "--sweep", "-90:90:3", "--elevation", "20")
    assert r.exit_code == 0, (r.output, r.exception)
    assert r.stdout.splitlines() == [str(sheet)]
    s = _rgba(sheet)
    assert s.shape == (32 + 14, 3 * 32, 4) and (s[..., 3] == 255).all()
    for i, az in enumerate((-90, 0, 90)):
        one = tmp_path / f"az{az}.png"
        L = ",".join(repr(float(x)) for x in light_from_angles(az, 20, Rig.load(RIG).up))
        assert run("render", RIG, "-o", one, "--camera", CAMERA, "--size", "32x32", "--light", L).exit_code == 0
        tile = Image.new("RGBA", (32, 32), (235, 235, 235, 255))
        tile.alpha_composite(Image.open(one).convert("RGBA"))
        assert np.array_equal(s[:32, 32 * i:32 * (i + 1)], np.asarray(tile)), az
    assert (s[32:, :, :3] < 100).any()  # captions under the tiles


def test_render_several_lights_and_bad_sweeps(tmp_path):
    sheet = tmp_path / "two.png"
    r = run("render", RIG, "-o", sheet, "--camera", CAMERA, "--size", "24x24", "--light", "0,1,0", "--light", "1,0,0")
    assert r.exit_code == 0, (r.output, r.exception)
    assert _rgba(sheet).shape == (24 + 14, 48, 4)
    base = ["render", RIG, "-o", tmp_path / "x.png", "--camera", CAMERA, "--size", "24x24"]
    one_error_line(run(*base, "--sweep", "0:90"), "--sweep must be AZ0:AZ1:N")
    one_error_line(run(*base, "--sweep", "0:90:1"), "--sweep's count must be 2 to 64")
    one_error_line(run(*base, "--sweep", "0:90:3", "--azimuth", "10"), "not both")
    one_error_line(run(*base, "--sweep", "0:90:3", "--field", tmp_path / "f.npy"), "--field writes one light's field")
    assert not (tmp_path / "x.png").exists()


# --------------------------------------------------------------------------------- examples
def test_examples_lists_the_bundled_meshes():
    r = run("examples")
    assert r.exit_code == 0, r.output
    assert r.stdout == run("examples", "list").stdout
    names = [line.split()[0] for line in r.stdout.splitlines()[:-1]]
    assert names == ["suzanne", "spot"]
    for name in names:
        assert str(example_path(f"meshes/{name}.obj")) in r.stdout
    assert "shadingrig examples copy suzanne -o DIR" in r.stdout


def test_examples_copy_writes_the_mesh_and_a_starter_job_the_loop_reads(tmp_path):
    from shadingrig.fit import load_job

    out = tmp_path / "shot"
    r = run("examples", "copy", "suzanne", "-o", out)
    assert r.exit_code == 0, (r.output, r.exception)
    assert r.stdout.splitlines() == [str(out / "suzanne.obj"), str(out / "job.json")]
    assert (out / "suzanne.obj").read_bytes() == example_path("meshes/suzanne.obj").read_bytes()
    job = load_job(out / "job.json", require_targets=False)
    assert job.name == "suzanne" and job.mesh_path == (out / "suzanne.obj").resolve()
    assert [k.name for k in job.keyframes] == ["key_left", "key_right"]
    np.testing.assert_allclose(job.keyframes[0].light, light_from_angles(-60, 30, "Y"), atol=1e-12)
    one_error_line(run("examples", "copy", "suzanne", "-o", out), "suzanne.obj exists already", "--force")
    assert run("examples", "copy", "suzanne", "-o", out, "--force").exit_code == 0
    one_error_line(run("examples", "copy", "teapot", "-o", tmp_path / "t"), "no bundled example 'teapot'", "suzanne, spot")


def test_the_starter_job_makes_templates_that_see_the_mesh(tmp_path):
    out = tmp_path / "shot"
    assert run("examples", "copy", "spot", "-o", out).exit_code == 0
    r = run("paintover", out / "job.json", "-o", out / "paint", "--backend", "embree")
    assert r.exit_code == 0, (r.output, r.exception)
    for key in ("key_left", "key_right"):
        alpha = _rgba(out / "paint" / f"{key}.png")[..., 3]
        assert alpha.shape == (256, 256) and 0.1 < (alpha == 255).mean() < 0.9  # the mesh framed, not cut off
    assert json.loads((out / "paint" / "job.json").read_text())["name"] == "spot"
