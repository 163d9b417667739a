"""Edit names a TD can read (``fit._names``) and the report's edit cards, through ``run_job`` with a stand-in solve.

The naming rule is checked on directions in both up conventions; the job flow uses the 3-key Suzanne job of
``test_fit_cli`` (64²) with a solve that returns a known rig of two edits called ``edit_00``/``edit_01``, so that
no test here waits for a real fit.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from _support import load_test_module

import shadingrig.fit._run as run_module
from shadingrig.fit import FitOptions, load_job
from shadingrig.fit._names import LEAN, auto_name, character_axes, name_edits, place_words
from shadingrig.render import gbuffer, render_tones
from shadingrig.rigs import Edit, Key, Rig, ShadingRigError

pytestmark = pytest.mark.xdist_group("edit_names")  # module fixtures: one worker runs this file

fc = load_test_module("test_fit_cli")
ft = fc.ft


# ------------------------------------------------------------------ the rule


@pytest.mark.parametrize(
    "up, direction, words",
    [
        ("Y", (0, 1, 1), ("upper", "front")),
        ("Y", (1, 0, 0), ("left",)),  # +X is a Y-up character's own left (it faces +Z)
        ("Y", (-1, -1, -1), ("lower", "right", "back")),
        ("Y", (0.3, 1, 0), ("upper",)),  # 16.7° towards +X: under 22.5°, not said
        ("Z", (0, -1, 0), ("front",)),  # a Z-up character faces -Y (Blender)
        ("Z", (1, 0, 1), ("upper", "left")),
        ("Z", (0, 1, -1), ("lower", "back")),
    ],
)
def test_place_words_read_the_direction_in_the_characters_frame(up, direction, words):
    assert place_words(np.asarray(direction, float), up) == words


def test_the_lean_threshold_is_22_5_degrees_and_left_is_up_cross_front():
    for up in ("Y", "Z"):
        u, left, f = character_axes(up)
        assert np.allclose(left, [1, 0, 0]) and np.allclose(np.cross(u, f), left)
        just_over = math.cos(math.radians(22.4)) * f + math.sin(math.radians(22.4)) * u
        just_under = math.cos(math.radians(22.6)) * f + math.sin(math.radians(22.6)) * u
        assert place_words(just_over, up) == ("front",)
        assert place_words(just_under, up) == ("upper", "front")
    assert LEAN == pytest.approx(math.sin(math.radians(22.5)))


def _edit(name: str, position, gain: float = -1.0) -> Edit:
    return Edit(name=name, keys=(Key(light=(0.0, 0.0, 1.0), position=tuple(map(float, position)), gain=gain),))


def test_names_are_unique_kept_names_go_first_and_the_names_map_renames():
    rig = Rig(edits=(_edit("edit_00", (1, 1, 2)), _edit("brow", (0, 0, 3)), _edit("edit_01", (1.1, 1, 2)),
                     _edit("edit_02", (0, 0, 2), gain=0.8)), pivot=(0.0, 0.0, 0.0))
    assert auto_name(rig.edits[0], rig) == "shadow_upper_left_front"
    named, mapping, warnings = name_edits(rig, keep=["brow"])
    assert [e.name for e in named.edits] == ["shadow_upper_left_front", "brow", "shadow_upper_left_front_2", "light_front"]
    assert mapping["edit_01"] == "shadow_upper_left_front_2" and warnings == []
    # an auto name that a kept edit already has is numbered
    clash = rig.replace(edits=(_edit("light_front", (0, 0, -3)),) + rig.edits[3:])
    assert [e.name for e in name_edits(clash, keep=["light_front"])[0].edits] == ["light_front", "light_front_2"]
    # highlight: an edit that adds light and makes the highlight band
    assert name_edits(rig, keep=["brow"], highlights=["edit_02"])[0].edits[3].name == "highlight_front"
    # the names map: by the name the fit gives; an unknown entry and a taken name are warnings
    named, _, warnings = name_edits(rig, keep=["brow"], names={"shadow_upper_left_front_2": "cheek",
                                                                 "nope": "x", "light_front": "brow"})
    assert [e.name for e in named.edits] == ["shadow_upper_left_front", "brow", "cheek", "light_front"]
    assert len(warnings) == 2 and "'nope'" in warnings[0] and "another edit has that name" in warnings[1]
    # a rerun from the renamed rig: the entry is already satisfied, no warning
    again, _, warnings = name_edits(named, keep=[e.name for e in named.edits], names={"shadow_upper_left_front_2": "cheek"})
    assert again.edits == named.edits and warnings == []


def test_the_job_names_map_is_checked_when_the_job_is_read(tmp_path):
    o = FitOptions.from_dict({"names": {"shadow_front": "brow_shadow"}})
    assert o.names == (("shadow_front", "brow_shadow"),) and FitOptions.from_dict(o.to_dict()) == o
    for bad, words in (({"a": "x", "b": "x"}, "two edits cannot both be called 'x'"),
                       ({"a": "two\nlines"}, "one line of 1 to 256"), (["a"], "object")):
        with pytest.raises(ShadingRigError, match=re.escape(words)):
            FitOptions.from_dict({"names": bad})
    job = ft.write_job(tmp_path, [{"name": "k", "light": [0, 0, 1], "target": "k.png"}], ft.framing(ft.load_mesh(ft.MESH_PATH)),
                       fit={"names": {"a": 3}})
    with pytest.raises(ShadingRigError, match="names"):
        load_job(job)


# ------------------------------------------------------------------ through run_job


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """The 3-key job, "fitted" to a known rig of a shadow edit on the face and a light edit on the shadowed side."""
    root = tmp_path_factory.mktemp("names")
    job = fc._three_job(root)
    mesh, cam = job["mesh"], job["camera"]
    gb = gbuffer(mesh, cam)
    L = fc.KEY_LIGHTS["key_a"]
    dark = render_tones(ft.plain_rig(mesh), gb, L, cam) == 0
    light = ft.edit_over("edit_01", mesh, gb, dark, L, 1.5)
    light = light.replace(keys=tuple(light.keys[0].replace(light=tuple(map(float, l))) for l in fc.KEY_LIGHTS.values()))
    truth = job["truth"].replace(edits=(job["truth"].edits[0].replace(name="edit_00"), light))
    runs = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(run_module, "fit_rig", fc._truth_fit(truth, []))
        runs["auto"] = run_module.run_job(job["job"], root / "auto", loo=False)
        data = json.loads(job["job"].read_text())
        data["fit"] = {"loo": False, "names": {"shadow_front": "face_shadow", "not_an_edit": "x"}}
        renamed = root / "renamed.json"
        renamed.write_text(json.dumps(data))
        runs["renamed"] = run_module.run_job(renamed, root / "renamed")
        # --init from the renamed rig: the stand-in returns the init rig's edits as they are (names from the file)
        init = Rig.load(root / "renamed" / "rig.json")
        mp.setattr(run_module, "fit_rig", fc._truth_fit(init, []))
        runs["init"] = run_module.run_job(job["job"], root / "init", loo=False, init=init)
    return {**job, "truth": truth, "runs": runs, "root": root}


def test_fitted_edits_get_tone_and_place_names(fitted):
    s = fitted["runs"]["auto"]
    rig = Rig.load(s["rig"])
    names = [e.name for e in rig.edits]
    assert names == [c["name"] for c in s["edit_cards"]]
    assert names[0].startswith("shadow_") and names[1].startswith("light_")
    for e, c in zip(rig.edits, s["edit_cards"]):  # the name is the rule's, read back from the saved rig
        assert e.name == auto_name(e, rig)
        assert e.name == "_".join([c["tone"]] + c["place"].split())
    # the face shadow serves the painted-darker region of every key; the light edit nothing that was painted
    shadow = s["edit_cards"][0]["serves"]
    assert sorted(r["painting"] for r in shadow) == ["key_a", "key_b", "key_c"]
    assert all(r["painted"] == "darker" and r["share"] >= 0.1 for r in shadow)
    assert s["edit_cards"][1]["serves"] == []
    assert re.search(r"^shadow_front$", names[0]), names  # the face seen from the front: no other word


def test_the_report_has_one_card_per_edit(fitted):
    s = fitted["runs"]["auto"]
    out = fitted["root"] / "auto"
    page = (out / "report.html").read_text()
    for c in s["edit_cards"]:
        assert (out / "report" / f"edit_{c['name']}.png").is_file()
        assert f'id="edit_{c["name"]}"' in page and f'<a href="#edit_{c["name"]}">' in page
    assert page.count('<section class="edit"') == 2
    assert "Adds shadow, on the front of the character" in page and "Adds light" in page
    assert "key_a: region 1 (painted darker" in page
    rig = Rig.load(s["rig"])
    for k in rig.edits[0].keys:  # its values at each key
        assert f"{k.gain:+.3f}" in page and f"{k.rotation:.1f}" in page


def test_the_job_names_map_renames_and_an_init_rig_keeps_its_names(fitted):
    s = fitted["runs"]["renamed"]
    names = [e.name for e in Rig.load(s["rig"]).edits]
    auto = [c["name"] for c in fitted["runs"]["auto"]["edit_cards"]]
    assert names == ["face_shadow", auto[1]]
    assert any("'not_an_edit'" in w for w in s["warnings"])
    page = (fitted["root"] / "renamed" / "report.html").read_text()
    assert "renamed by the job&#x27;s names; the fit called it shadow_front" in page
    s = fitted["runs"]["init"]
    assert [e.name for e in Rig.load(s["rig"]).edits] == names
    assert "its name from the --init rig" in (fitted["root"] / "init" / "report.html").read_text()


# ------------------------------------------------------------------ --lock NAME


def _refuse(*args, **kwargs):
    pytest.fail("fit_rig was called: the input should have been refused before any solve")


def test_lock_by_name_locks_the_init_rigs_edit(fitted, tmp_path, monkeypatch):
    init_path = fitted["root"] / "renamed" / "rig.json"
    init = Rig.load(init_path)
    assert [e.locked for e in init.edits] == [False, False]
    calls = []

    def stand_in(mesh, keys, toon, *, init=None, name=None, **kw):  # what the solve does with locked edits: keeps them
        calls.append(init)
        return fc._truth_fit(init, [])(mesh, keys, toon, name=name, **kw)

    monkeypatch.setattr(run_module, "fit_rig", stand_in)
    out = tmp_path / "out"
    r = fc.run("fit", fitted["job"], "-o", out, "--init", init_path, "--lock", "face_shadow", "--quiet", "--min-iou", "0",
               "--no-loo")
    assert r.exit_code == 0, (r.output, r.exception)
    assert [(e.name, e.locked) for e in calls[-1].edits] == [("face_shadow", True), (init.edits[1].name, False)]
    saved = json.loads((out / "rig.json").read_text())["edits"]
    assert [(e["name"], e.get("locked")) for e in saved] == [("face_shadow", True), (init.edits[1].name, None)]
    # the job's fit.lock does the same
    data = json.loads(fitted["job"].read_text())
    data["fit"] = {"loo": False, "lock": [init.edits[1].name]}
    job = fitted["job"].with_name("job_lock.json")
    job.write_text(json.dumps(data))
    r = fc.run("fit", job, "-o", tmp_path / "out2", "--init", init_path, "--lock", "face_shadow", "--quiet", "--min-iou", "0")
    assert r.exit_code == 0, (r.output, r.exception)
    assert [e.locked for e in calls[-1].edits] == [True, True]


def test_lock_of_a_name_the_init_rig_has_not_is_one_line_before_any_solve(fitted, tmp_path, monkeypatch):
    monkeypatch.setattr(run_module, "fit_rig", _refuse)
    init_path = fitted["root"] / "renamed" / "rig.json"
    r = fc.run("fit", fitted["job"], "-o", tmp_path / "a", "--init", init_path, "--lock", "nope")
    fc.assert_user_error(r, "--lock nope", "has no edit called that", "face_shadow")
    r = fc.run("fit", fitted["job"], "-o", tmp_path / "b", "--lock", "face_shadow")
    fc.assert_user_error(r, "--lock face_shadow", "give --init RIG")
    data = json.loads(fitted["job"].read_text())
    data["fit"] = {"lock": "face_shadow"}
    job = fitted["job"].with_name("job_bad_lock.json")
    job.write_text(json.dumps(data))
    fc.assert_user_error(fc.run("fit", job, "-o", tmp_path / "c", "--init", init_path), "lock")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


# ------------------------------------------------------------------ the artist's limits


def test_the_parameter_maps_keep_the_artists_ranges():
    import jax.numpy as jnp

    from shadingrig.fit._params import Scale, anchor_frames, from_raw, position_from_raw, to_raw
    from shadingrig.fit.internal import make_shell, outer_radius_np

    mesh = ft.load_mesh(ft.MESH_PATH)
    pivot = np.asarray(mesh.centre, float)
    scale = Scale(jnp.asarray(pivot), jnp.asarray(mesh.diagonal), make_shell(mesh, pivot),
                  gain_min=0.2, gain_max=1.5, size_min=0.02, size_max=0.1, shell_min=0.05, shell_max=0.1)
    raw = np.linspace(-30.0, 30.0, 61)
    for name, (lo, hi) in (("gain", (0.2, 1.5)), ("size", (0.02, 0.1))):
        v = np.asarray(from_raw(name, jnp.asarray(raw), scale))
        assert v.min() >= lo - 1e-6 and v.max() <= hi + 1e-6 and v.max() - v.min() > 0.9 * (hi - lo)
        inside = np.linspace(lo, hi, 7)[1:-1]
        np.testing.assert_allclose(np.asarray(from_raw(name, jnp.asarray(to_raw(name, inside, scale)), scale)), inside, rtol=1e-4)
    anchors = anchor_frames(np.array([[0.0, 0.3, 1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.2]]))
    for a in anchors:
        for h in (-30.0, 0.0, 30.0):
            p = np.asarray(position_from_raw(jnp.asarray([0.1, -0.2, h]), jnp.asarray(a), scale))
            v = p - pivot
            u = v / np.linalg.norm(v)
            height = (np.linalg.norm(v) - float(outer_radius_np(scale.shell, u[None])[0])) / mesh.diagonal
            assert 0.05 - 1e-4 <= height <= 0.1 + 1e-4
    default = Scale(jnp.asarray(pivot), jnp.asarray(mesh.diagonal), make_shell(mesh, pivot))
    assert float(from_raw("gain", jnp.asarray(30.0), default)) == pytest.approx(3.0)  # the fitter's own, unchanged


def test_limit_options_reach_the_solve_and_the_rig_records_them(fitted, tmp_path, monkeypatch):
    seen = []

    def stand_in(mesh, keys, toon, *, settings=None, **kw):
        seen.append(settings)
        return fc._truth_fit(fitted["truth"], [])(mesh, keys, toon, settings=settings, **kw)

    monkeypatch.setattr(run_module, "fit_rig", stand_in)
    out = tmp_path / "out"
    r = fc.run("fit", fitted["job"], "-o", out, "--gain-range", "0:1.5", "--size-range", "0.02:0.1",
               "--locator-distance", "0.01:0.2", "--one-edit-per-region", "--quiet", "--min-iou", "0", "--no-loo")
    assert r.exit_code == 0, (r.output, r.exception)
    s = seen[-1]
    assert (s.gain_range, s.size_range, s.shell_range, s.reseed_rounds) == ((0.0, 1.5), (0.02, 0.1), (0.01, 0.2), 0)
    recorded = json.loads((out / "rig.json").read_text())["fit"]["settings"]
    assert (recorded["gain_range"], recorded["size_range"], recorded["locator_distance"]) == ([0, 1.5], [0.02, 0.1], [0.01, 0.2])
    # the job's fit block says the same; the command line's option wins over it
    data = json.loads(fitted["job"].read_text())
    data["fit"] = {"loo": False, "gain_range": [0.5, 2.0], "size_range": [0.05, 0.5]}
    job = fitted["job"].with_name("job_limits.json")
    job.write_text(json.dumps(data))
    r = fc.run("fit", job, "-o", tmp_path / "j", "--size-range", "0.1:0.2", "--quiet", "--min-iou", "0")
    assert r.exit_code == 0, (r.output, r.exception)
    assert (seen[-1].gain_range, seen[-1].size_range, seen[-1].reseed_rounds) == ((0.5, 2.0), (0.1, 0.2), 3)


@pytest.mark.parametrize("args, words", [
    (("--gain-range", "2:1"), "--gain-range must be [min, max] of |gain|"),
    (("--gain-range", "0:5"), "max ≤ 4"),
    (("--size-range", "0:0.3"), "0 < min"),
    (("--locator-distance", "0.1"), "--locator-distance must be MIN:MAX"),
    (("--size-range", "a:b"), "two numbers"),
])
def test_bad_limits_are_one_line_before_any_solve(fitted, tmp_path, monkeypatch, args, words):
    monkeypatch.setattr(run_module, "fit_rig", _refuse)
    fc.assert_user_error(fc.run("fit", fitted["job"], "-o", tmp_path / "o", *args), words)
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_a_real_fit_keeps_the_artists_limits(tmp_path):
    """Suzanne at 64², one key, a dark ellipse painted over the lit face (``test_fit_cli``'s loop), fitted as it is
    and within limits that the plain fit's edit is outside: the limited fit's every key keeps them."""
    from shadingrig.fit.internal import make_shell, outer_radius_np
    from shadingrig.render import Camera, load_mesh

    mesh = load_mesh(ft.MESH_PATH)
    cam = Camera.framing(mesh, ft.SIZE, ft.SIZE, direction=(0.0, 0.2, 1.0))
    job = ft.write_job(tmp_path, [{"name": "key0", "light": [float(x) for x in ft.LIGHT]}], cam)
    assert fc.run("paintover", job, "-o", tmp_path / "paint").exit_code == 0
    fc.paint_ellipse(tmp_path / "paint" / "key0.png", tmp_path / "paint" / "key0.png")
    pivot = np.asarray(mesh.centre, float)
    shell = make_shell(mesh, pivot)

    def worst(rig_path):
        """The largest |gain|, size and locator distance (diagonals) over every edit's keys."""
        out = np.zeros(3)
        for e in Rig.load(rig_path).edits:
            for k in e.keys:
                v = np.asarray(k.position) - pivot
                h = (np.linalg.norm(v) - float(outer_radius_np(shell, (v / np.linalg.norm(v))[None])[0])) / mesh.diagonal
                out = np.maximum(out, [abs(k.gain), k.size, h])
        return out

    limits = np.array([1.5, 0.1, 0.1])
    r = fc.run("fit", tmp_path / "paint" / "job.json", "-o", tmp_path / "plain", "--quiet", "--min-iou", "0")
    assert r.exit_code == 0, (r.output, r.exception)
    assert np.any(worst(tmp_path / "plain" / "rig.json") > limits + 1e-3)  # the limits below bite
    r = fc.run("fit", tmp_path / "paint" / "job.json", "-o", tmp_path / "limited", "--quiet", "--min-iou", "0",
               "--gain-range", "0:1.5", "--size-range", "0.02:0.1", "--locator-distance", "0:0.1")
    assert r.exit_code == 0, (r.output, r.exception)
    assert Rig.load(tmp_path / "limited" / "rig.json").edits
    assert np.all(worst(tmp_path / "limited" / "rig.json") <= limits + 1e-4)


def test_fit_prints_each_edit_with_what_it_does_and_serves(fitted, tmp_path, monkeypatch):
    monkeypatch.setattr(run_module, "fit_rig", fc._truth_fit(fitted["truth"], []))
    r = fc.run("fit", fitted["job"], "-o", tmp_path / "out", "--min-iou", "0", "--no-loo")
    assert r.exit_code == 0, (r.output, r.exception)
    cards = fitted["runs"]["auto"]["edit_cards"]
    lines = r.stdout.splitlines()
    at = lines.index(f"edits ({len(cards)}; see the report's cards):")
    assert lines[at + 1].startswith(f"  {cards[0]['name']}: adds shadow; serves key_a region 1 (")
    assert lines[at + 2] == f"  {cards[1]['name']}: adds light; serves no painted region"


def test_the_jobs_units_reach_the_rig_and_a_bad_unit_is_refused(fitted, tmp_path, monkeypatch):
    from shadingrig.rigs import UNITS

    schema = json.loads((run_module.Path(run_module.__file__).parent / "schema" / "job.schema.json").read_text())
    assert schema["properties"]["units"]["enum"] == list(UNITS)  # one list of units for jobs and rigs
    monkeypatch.setattr(run_module, "fit_rig", fc._truth_fit(fitted["truth"], []))
    data = json.loads(fitted["job"].read_text())
    data["units"] = "cm"
    job = fitted["job"].with_name("job_cm.json")
    job.write_text(json.dumps(data))
    assert load_job(job).units == "cm"
    r = fc.run("fit", job, "-o", tmp_path / "cm", "--quiet", "--min-iou", "0", "--no-loo")
    assert r.exit_code == 0, (r.output, r.exception)
    rig = Rig.load(tmp_path / "cm" / "rig.json")
    assert rig.units == "cm" and rig.meters_per_unit == pytest.approx(0.01)
    data["units"] = "furlong"
    job.write_text(json.dumps(data))
    with pytest.raises(ShadingRigError, match="units"):
        load_job(job)
