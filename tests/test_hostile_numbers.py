"""Numbers no float32 evaluation can carry are refused by name; huge but meaningful ones work (issue 10).

Rule: every number is finite after every conversion (normalising, float32);
coordinates and scalars are bounded (the rig schema's ranges); a rig that
loads can be saved, rendered and exported. Through the real command line.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _support import load_test_module

from shadingrig.examples import example_path
from shadingrig.rigs import Rig


cli = load_test_module("test_cli")
RIG, CAMERA = example_path("spot_rig.json"), example_path("spot_camera.json")


def _with(change) -> dict:
    """The example rig (its mesh path made absolute) changed by ``change``."""
    data = json.loads(RIG.read_text())
    data["mesh"]["path"] = str(RIG.parent / data["mesh"]["path"])
    change(data)
    return data


def rig_file(folder: Path, change) -> Path:
    data = _with(change)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "rig.json"
    path.write_text(json.dumps(data))
    return path


def render_field(rig: Path, folder: Path, *extra: str) -> np.ndarray:
    out, fld = folder / "look.png", folder / "look.npy"
    r = cli.run("render", rig, "-o", out, "--camera", CAMERA, "--size", "48x48", "--light", cli.LIGHT, "--field", fld, *extra)
    assert r.exit_code == 0, (r.output, r.exception)
    return np.load(fld)


def test_a_huge_light_vector_is_a_direction_and_the_rig_plays(tmp_path):
    """``[-0.7, 1e300, -0.3]`` overflowed while normalising (a NaN light, the edit silently dropped)."""

    def huge(d):
        d["edits"][0]["keys"][0]["light"] = [-0.7e300, 0.4e300, -0.3e300]
        d["edits"][1]["keys"][0]["light"] = [-0.7, 1e300, -0.3]

    path = rig_file(tmp_path, huge)
    rig = Rig.load(path)
    lights = np.asarray([k.light for e in rig.edits for k in e.keys])
    assert np.all(np.isfinite(lights)) and np.allclose(np.linalg.norm(lights, axis=1), 1.0)
    np.testing.assert_allclose(rig.edits[0].keys[0].light, np.asarray([-0.7, 0.4, -0.3]) / np.linalg.norm([-0.7, 0.4, -0.3]))
    np.testing.assert_allclose(rig.edits[1].keys[0].light, [0.0, 1.0, 0.0], atol=1e-300)

    # the same rig with the directions written plainly renders the same field
    plain = rig_file(tmp_path / "plain", lambda d: (d["edits"][0]["keys"][0].update(light=[-0.7, 0.4, -0.3]),
                                                   d["edits"][1]["keys"][0].update(light=[0.0, 1.0, 0.0])))
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    s, ref = render_field(path, tmp_path / "a"), render_field(plain, tmp_path / "b")
    on = ~np.isnan(ref)
    assert on.any() and np.array_equal(np.isnan(s), ~on)
    np.testing.assert_allclose(s[on], ref[on], atol=1e-5)

    # saved again it loads to the same rig; every exporter takes it
    again = tmp_path / "again.json"
    rig.save(again)
    assert Rig.load(again) == rig
    for to in ("osl", "usd", "maya", "blender"):
        r = cli.run("export", path, "--to", to, "-o", tmp_path / f"ex_{to}")
        assert r.exit_code == 0, (to, r.output, r.exception)
        assert "nan" not in "".join(p.read_text(errors="ignore").lower() for p in (tmp_path / f"ex_{to}").iterdir()
                                    if p.suffix in (".osl", ".usda", ".py", ".json") and p.name != "shadingrig_blender.py"), to


OUT_OF_RANGE = {
    "position": (lambda d: d["edits"][0]["keys"][0].update(position=[1e300] * 3),
                 "edits[0].keys[0].position[0] must be in [-1e6, 1e6] (mesh units)"),
    "pivot": (lambda d: d.update(pivot=[0.0, -2e6, 0.0]), "pivot[1] must be in [-1e6, 1e6] (mesh units)"),
    "edit_pivot": (lambda d: d["edits"][1].update(pivot=[3e38, 0.0, 0.0]), "edits[1].pivot[0] must be in [-1e6, 1e6]"),
    "rotation": (lambda d: d["edits"][0]["keys"][0].update(rotation=1e300), "edits[0].keys[0].rotation must be in [-1e6, 1e6]"),
    "radius": (lambda d: d["edits"][0]["keys"][0].update(radius=1e40), "edits[0].keys[0].radius must be in (0, 1e6]"),
    "kappa": (lambda d: d["interpolation"].update(sharpness=1e300), "interpolation.sharpness must be in (0, 1e4]"),
    "frame": (lambda d: (d.update(drive="frame"), [k.update(frame=float(i)) for e in d["edits"] for i, k in enumerate(e["keys"])],
                         d["edits"][0]["keys"][0].update(frame=1e300)), "edits[0].keys[0].frame must be in [-1e7, 1e7]"),
}


@pytest.mark.parametrize("case", OUT_OF_RANGE)
def test_numbers_past_what_float32_carries_are_refused_by_name(tmp_path, case):
    change, fragment = OUT_OF_RANGE[case]
    path = rig_file(tmp_path, change)
    r = cli.run("render", path, "-o", tmp_path / "look.png", "--camera", CAMERA, "--size", "32x32", "--light", cli.LIGHT)
    cli.assert_user_error(r, str(path), fragment)
    assert not (tmp_path / "look.png").exists()


# ------------------------------------------------------------------ sizes and odd JSON
def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "rig.json"
    p.write_text(text)
    return p


ODD_FILES = {
    "deep": (lambda: "[" * 100_000 + "]" * 100_000, "nested too deep or a number too long"),
    "long_int": (lambda: '{"format": "shadingrig.rig", "version": 2, "edits": [], "pivot": [' + "9" * 5001 + ", 0, 0]}",
                 "nested too deep or a number too long"),
    "huge_int": (lambda: json.dumps({**json.loads(RIG.read_text()), "pivot": [10**400, 0, 0]}), "pivot[0] is an integer of 401 digits"),
    "huge_int_light": (lambda: json.dumps(_with(lambda d: d["edits"][0]["keys"][0].update(light=[10**400, 0.4, -0.3]))),
                       "edits[0].keys[0].light[0] is an integer of 401 digits"),
    "too_many_edits": (lambda: json.dumps({"format": "shadingrig.rig", "version": 2, "pivot": [0, 0, 0],
                                           "edits": [{"name": f"e{i}", "keys": []} for i in range(1025)]}),
                       "1025 edits, more than the 1024 a rig may hold"),
    "too_many_keys": (lambda: json.dumps({"format": "shadingrig.rig", "version": 2, "pivot": [0, 0, 0],
                                          "edits": [{"name": "e", "keys": [{}] * 257}]}),
                      "edits[0].keys: 257 keys, more than the 256"),
}


@pytest.mark.parametrize("case", ODD_FILES)
def test_odd_rig_files_are_one_line_refusals(tmp_path, case):
    make, fragment = ODD_FILES[case]
    path = _write(tmp_path, make())
    r = cli.run("render", path, "-o", tmp_path / "look.png", "--camera", CAMERA, "--size", "32x32", "--light", cli.LIGHT)
    cli.assert_user_error(r, str(path), fragment)


def test_a_rig_file_past_64_mib_is_refused_before_it_is_read(tmp_path):
    path = tmp_path / "big.json"
    with open(path, "wb") as fh:
        fh.truncate(64 * 2**20 + 1)
    r = cli.run("render", path, "-o", tmp_path / "look.png", "--camera", CAMERA, "--size", "32x32", "--light", cli.LIGHT)
    cli.assert_user_error(r, str(path), "64 MiB")
    r = cli.run("render", tmp_path, "-o", tmp_path / "look.png", "--camera", CAMERA, "--size", "32x32", "--light", cli.LIGHT)
    cli.assert_user_error(r, "is a folder, not a rig file")


@pytest.mark.parametrize("size, fragment", [("100000x64", "width is 100000 pixels: at most 8192"),
                                            ("8192x8192", None), ("8193x10", "at most 8192")])
def test_camera_sizes_are_bounded(size, fragment):
    from shadingrig.render import Camera
    from shadingrig.rigs import ShadingRigError

    w, h = (int(x) for x in size.split("x"))
    d = {"position": [0, 0, 5], "target": [0, 0, 0], "fov": 30, "width": w, "height": h}
    if fragment is None:
        assert Camera.from_dict(d).width == w
    else:
        with pytest.raises(ShadingRigError, match=fragment):
            Camera.from_dict(d)
    for bad, frag in (({"position": [1e308] * 3}, r"camera.position must be within ±1e\+06"),
                      ({"width": float("inf")}, "positive whole number"), ({"width": float("nan")}, "positive whole number")):
        with pytest.raises(ShadingRigError, match=frag):
            Camera.from_dict({**d, "width": 64, "height": 64, **bad})


def test_render_frame_nan_is_refused_before_any_work(tmp_path):
    """``render --frame nan`` on a frame-driven rig raised IndexError."""

    def by_frame(d):
        d["drive"] = "frame"
        for e in d["edits"]:
            for i, k in enumerate(e["keys"]):
                k["frame"] = float(1 + 10 * i)

    path = rig_file(tmp_path, by_frame)
    for bad in ("nan", "inf"):
        r = cli.run("render", path, "-o", tmp_path / "look.png", "--camera", CAMERA, "--size", "32x32", "--light", cli.LIGHT, "--frame", bad)
        cli.assert_user_error(r, "--frame must be a finite number")
    assert not (tmp_path / "look.png").exists()


# ------------------------------------------------------------------ output paths
@pytest.mark.parametrize("where", ["folder_for_file", "under_a_file"])
def test_render_output_that_cannot_be_written_is_refused_before_any_work(tmp_path, where):
    a_file = tmp_path / "taken"
    a_file.write_text("x")
    out = tmp_path if where == "folder_for_file" else a_file / "look.png"
    r = cli.run("render", RIG, "-o", out, "--camera", CAMERA, "--size", "32x32", "--light", cli.LIGHT)
    msg = cli.assert_user_error(r, str(out))
    assert ("is a folder" in msg) if where == "folder_for_file" else ("is a file" in msg)


@pytest.mark.parametrize("command", ["fit", "paintover", "export", "batch"])
@pytest.mark.parametrize("where", ["a_file", "under_a_file"])
def test_output_folders_that_cannot_be_made_are_refused_before_any_work(tmp_path, monkeypatch, command, where):
    import shadingrig.fit._run as run_module

    def no_solve(*a, **k):
        pytest.fail("the solve ran: the output folder should have been refused first")

    monkeypatch.setattr(run_module, "fit_rig", no_solve)
    a_file = tmp_path / "taken"
    a_file.write_text("x")
    out = a_file if where == "a_file" else a_file / "deeper" / "out"
    from shadingrig.fit._targets import write_labels_png

    cam = json.loads(CAMERA.read_text())
    write_labels_png(tmp_path / "k.png", np.ones((cam["height"], cam["width"]), np.int32))
    job = tmp_path / "job.json"
    job.write_text(json.dumps({"mesh": str(RIG.parent / "meshes" / "spot.obj"), "camera": cam,
                               "keyframes": [{"name": "k", "light": [0.3, 0.8, 0.5], "target": "k.png"}]}))
    manifest = tmp_path / "m.json"
    manifest.write_text(json.dumps([str(job)]))
    args = {"fit": ("fit", job), "paintover": ("paintover", job), "export": ("export", RIG, "--to", "osl"),
            "batch": ("batch", manifest)}[command]
    r = cli.run(*args, "-o", out)
    msg = cli.assert_user_error(r, str(out))
    assert "is a file" in msg


@pytest.mark.parametrize("case", ["deep", "long_int", "huge_int_camera", "huge_int_fov"])
def test_odd_job_files_are_one_line_refusals(tmp_path, case):
    cam = json.loads(CAMERA.read_text())
    job = {"mesh": str(RIG.parent / "meshes" / "spot.obj"), "camera": cam, "keyframes": [{"name": "k", "light": [0, 1, 0]}]}
    text, fragment = {
        "deep": ("[" * 100_000 + "]" * 100_000, "nested too deep or a number too long"),
        "long_int": (json.dumps(job).replace('"light": [0, 1, 0]', '"light": [' + "9" * 5001 + ", 1, 0]"),
                     "nested too deep or a number too long"),
        "huge_int_camera": (json.dumps({**job, "camera": {**cam, "position": [10**400, 0, 0]}}), "camera.position"),
        "huge_int_fov": (json.dumps({**job, "camera": {**cam, "fov": 10**400}}), "camera.fov"),
    }[case]
    path = tmp_path / "job.json"
    path.write_text(text)
    cli.assert_user_error(cli.run("paintover", path, "-o", tmp_path / "out"), str(path), fragment)
    manifest = tmp_path / "m.json"
    manifest.write_text("[" * 100_000 + "]" * 100_000)
    cli.assert_user_error(cli.run("batch", manifest, "-o", tmp_path / "b"), str(manifest), "nested too deep")


def test_a_read_only_output_folder_is_refused_before_any_work(tmp_path, monkeypatch):
    """As root (where these tests run) no folder is read-only, so the permission is what the check is told."""
    import os as os_module

    locked = tmp_path / "locked"
    locked.mkdir()
    real = os_module.access
    monkeypatch.setattr(os_module, "access", lambda p, mode: False if Path(p) == locked else real(p, mode))
    r = cli.run("export", RIG, "--to", "osl", "-o", locked / "out")
    cli.assert_user_error(r, str(locked / "out"), f"{locked} is not writable")
    r = cli.run("render", RIG, "-o", locked / "look.png", "--camera", CAMERA, "--size", "32x32", "--light", cli.LIGHT)
    cli.assert_user_error(r, "is not writable")


def test_a_job_light_of_1e300_is_a_direction(tmp_path):
    """It ran the whole solve, then failed with "light has zero length" and no JSON path."""
    from shadingrig.fit.internal import job_from_dict

    job = job_from_dict({"mesh": str(RIG.parent / "meshes" / "spot.obj"), "camera": json.loads(CAMERA.read_text()),
                         "keyframes": [{"name": "k", "light": [-0.81, 1e300, -0.35]}]}, tmp_path, require_targets=False)
    L = np.asarray(job.keyframes[0].light)
    assert np.all(np.isfinite(L)) and np.allclose(L, [0.0, 1.0, 0.0], atol=1e-12)


def test_the_rig_schema_states_the_limits_of_rigs_limits():
    from shadingrig.rigs import rig_schema
    from shadingrig.rigs._limits import COORD_MAX, EDITS_MAX, KEYS_MAX, NAME_MAX

    s = rig_schema()
    assert s["$defs"]["vec3"]["items"]["maximum"] == COORD_MAX == -s["$defs"]["vec3"]["items"]["minimum"]
    assert s["properties"]["edits"]["maxItems"] == EDITS_MAX
    assert s["$defs"]["edit"]["properties"]["keys"]["maxItems"] == KEYS_MAX
    assert s["$defs"]["name"]["maxLength"] == NAME_MAX
