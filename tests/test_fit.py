"""The fitter, from the library: bad input refused before any solve, keys that share a light,
``--init`` rigs (locked and free edits), multi-key rigs (the linear blend, one sign per edit,
rotations, the locator shell) and the quality floors on synthetic cases.

Fits here are small (64² on the bundled meshes) so the default run stays short; the
larger quality sweep is marked slow. Each problem shape compiles once per process, and
JAX's persistent cache (``~/.cache/shadingrig/jax``) keeps the compilations across runs.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import shadingrig.fit._run as run_module
from shadingrig.examples import example_path
from shadingrig.fit import fit_rig, run_job
from shadingrig.fit.internal import SHELL_MAX, SHELL_MIN, drawn_case, make_shell, model_case, outer_radius_np, score
from shadingrig.fit._targets import write_labels_png
from shadingrig.render import Camera, gbuffer, load_mesh, render_tones
from shadingrig.rigs import (
    Edit,
    Key,
    Rig,
    ShadingRigError,
    edit_at_light,
    kappa_for_keys,
)

MESH_PATH = example_path("meshes/suzanne.obj")
SIZE = 64


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


LIGHT = unit((-0.7, 0.5, 0.45))
"""From the viewer's left, above and in front: Suzanne's face half lit, half in shadow."""


@pytest.fixture(scope="module")
def mesh():
    return load_mesh(MESH_PATH)


def framing(mesh, direction=(0.0, 0.2, 1.0), size=SIZE) -> Camera:
    return Camera.framing(mesh, size, size, direction=direction)


def plain_rig(mesh) -> Rig:
    return Rig(edits=(), pivot=tuple(float(c) for c in mesh.centre))


def shadow_iou(pred: np.ndarray, target: np.ndarray) -> float:
    """Shadow IoU over the pixels the target cares for (label ≥ 0), computed here, not by the fitter."""
    care = target >= 0
    a, b = (pred == 0) & care, (target == 0) & care
    union = int((a | b).sum())
    return 1.0 if union == 0 else float((a & b).sum()) / union


def write_job(folder: Path, keyframes: list[dict], camera: Camera, *, mesh_path: Path | str = MESH_PATH,
              fit: dict | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    data = {"mesh": str(mesh_path), "camera": camera.to_dict(), "keyframes": keyframes}
    if fit is not None:
        data["fit"] = fit
    path = folder / "job.json"
    path.write_text(json.dumps(data, indent=2))
    return path


def edit_over(name: str, mesh, gb, region: np.ndarray, light: np.ndarray, gain: float, *, size: float = 0.14,
              rotation: float = 25.0, anisotropy: float = 0.3) -> Edit:
    """An edit whose locator sits out from the pivot through the surface point at the middle of ``region``."""
    ij = np.argwhere(region)
    centre = ij.mean(axis=0)
    i, j = ij[np.argmin(((ij - centre) ** 2).sum(axis=1))]
    c = np.asarray(gb.position[i, j], np.float64)
    po = np.asarray(mesh.centre, np.float64)
    u = unit(c - po)
    pe = po + (np.linalg.norm(c - po) + 0.3 * mesh.diagonal) * u
    key = Key(light=tuple(float(x) for x in light), position=tuple(float(x) for x in pe), gain=gain, size=size,
              rotation=rotation, anisotropy=anisotropy, radius=float(mesh.diagonal))
    return Edit(name, (key,))


def changed_fraction(rig: Rig, mesh, cam: Camera, light) -> float:
    gb = gbuffer(mesh, cam)
    a = render_tones(rig, gb, light, cam)
    b = render_tones(rig.replace(edits=()), gb, light, cam)
    return float(np.mean(a[gb.mask] != b[gb.mask]))


def painting(rig: Rig, mesh, cam: Camera, light) -> np.ndarray:
    gb = gbuffer(mesh, cam)
    t = render_tones(rig, gb, light, cam)
    return np.where(gb.mask, t, -1).astype(np.int8)


@pytest.fixture
def no_solve(monkeypatch):
    """Make any solve fail the test: bad input must be refused before ``fit_rig`` is reached."""

    def refuse(*args, **kwargs):
        pytest.fail("fit_rig was called: the input should have been refused before any solve")

    monkeypatch.setattr(run_module, "fit_rig", refuse)


# ------------------------------------------------------------------ bad input
BAD_INPUTS = ["wrong_size", "all_transparent", "painted_off_mesh", "zero_light", "camera_aimed_away", "missing_mesh",
              "missing_target", "not_a_png"]


def make_bad_job(case: str, folder: Path, mesh) -> tuple[Path, list[str]]:
    """A job that is wrong in one way, and the fragments its message must hold (the file, what to do)."""
    cam = framing(mesh)
    gb = gbuffer(mesh, cam)
    target = folder / "paint" / "key0.png"
    target.parent.mkdir(parents=True, exist_ok=True)
    labels = painting(plain_rig(mesh), mesh, cam, LIGHT)
    write_labels_png(target, labels)
    kf = {"name": "key0", "light": [float(x) for x in LIGHT], "target": "paint/key0.png"}
    job_kw: dict = {}
    if case == "wrong_size":
        write_labels_png(target, labels[: SIZE // 2, : SIZE // 2])
        frags = [str(target), "32×32", "64×64", "shadingrig paintover"]
    elif case == "all_transparent":
        Image.new("RGBA", (SIZE, SIZE), (60, 60, 60, 0)).save(target)
        frags = [str(target), "transparent", "paint over the template"]
    elif case == "painted_off_mesh":
        rgba = np.zeros((SIZE, SIZE, 4), np.uint8)
        rgba[~gb.mask] = (40, 40, 40, 255)
        Image.fromarray(rgba, "RGBA").save(target)
        frags = [str(target), "off the mesh", "paint over the template"]
    elif case == "zero_light":
        kf["light"] = [0.0, 0.0, 0.0]
        frags = [str(folder / "job.json"), "keyframes[0].light", "zero length"]
    elif case == "camera_aimed_away":
        pos = np.asarray(cam.position)
        away = pos + (pos - np.asarray(cam.target))
        kf["camera"] = {"target": [float(x) for x in away]}
        frags = [str(folder / "job.json"), "suzanne.obj", "key0", "aim the camera"]
    elif case == "missing_mesh":
        job_kw["mesh_path"] = folder / "nope.obj"
        frags = [str(folder / "nope.obj"), "does not exist", "fix the path"]
    elif case == "missing_target":
        target.unlink()
        frags = [str(target), "does not exist", "paintover"]
    elif case == "not_a_png":
        target.write_text("this is a painting, honest\n")
        frags = [str(target), "save the painting as PNG"]
    else:  # pragma: no cover
        raise AssertionError(case)
    return write_job(folder, [kf], cam, **job_kw), frags


@pytest.mark.parametrize("case", BAD_INPUTS)
def test_bad_input_is_a_named_error_before_any_solve(tmp_path, mesh, no_solve, case):
    job, fragments = make_bad_job(case, tmp_path / "job", mesh)
    out = tmp_path / "out"
    with pytest.raises(ShadingRigError) as info:
        run_job(job, out)
    msg = str(info.value)
    assert "\n" not in msg
    for f in fragments:
        assert f in msg, (f, msg)
    assert not out.exists()  # nothing written


def test_invalid_min_iou_before_any_solve(tmp_path, mesh, no_solve):
    cam = framing(mesh)
    (tmp_path / "key0.png").parent.mkdir(parents=True, exist_ok=True)
    write_labels_png(tmp_path / "key0.png", painting(plain_rig(mesh), mesh, cam, LIGHT))
    job = write_job(tmp_path, [{"name": "key0", "light": list(LIGHT), "target": "key0.png"}], cam)
    for bad in (1.01, -0.1):
        with pytest.raises(ShadingRigError, match="min-iou"):
            run_job(job, tmp_path / "out", min_iou=bad)
    assert not (tmp_path / "out").exists()


def test_missing_init_rig_before_any_solve(tmp_path, mesh, no_solve):
    cam = framing(mesh)
    write_labels_png(tmp_path / "key0.png", painting(plain_rig(mesh), mesh, cam, LIGHT))
    job = write_job(tmp_path, [{"name": "key0", "light": list(LIGHT), "target": "key0.png"}], cam)
    with pytest.raises(ShadingRigError, match="no such rig file"):
        run_job(job, tmp_path / "out", init=tmp_path / "nope.json")


# ------------------------------------------------------------ a hand-made truth rig
@pytest.fixture(scope="module")
def cameras(mesh):
    """Two views of one pose: Suzanne's face (front) and the back of her head."""
    return framing(mesh, (0.0, 0.2, 1.0)), framing(mesh, (0.0, 0.2, -1.0))


@pytest.fixture(scope="module")
def truth(mesh, cameras) -> Rig:
    """Three edits at LIGHT: a shadow over the lit face and a light in its shadow (seen from the front),
    and a light in the shadow on the back of the head (seen only from behind)."""
    front, back = cameras
    rig = plain_rig(mesh)
    gf, gbk = gbuffer(mesh, front), gbuffer(mesh, back)
    tf = render_tones(rig, gf, LIGHT, front)
    tb = render_tones(rig, gbk, LIGHT, back)
    edits = (
        edit_over("shade_face", mesh, gf, tf == 1, LIGHT, -1.6),
        edit_over("lift_face", mesh, gf, tf == 0, LIGHT, 1.4, size=0.1, rotation=-40.0),
        edit_over("lift_back", mesh, gbk, tb == 0, LIGHT, 1.5, size=0.12, rotation=60.0),
    )
    rig = rig.replace(edits=edits, mesh_path=str(MESH_PATH))
    # each edit is a real part of the target, in the view it was placed from
    for e, cam in zip(edits, (front, front, back)):
        assert changed_fraction(rig.replace(edits=(e,)), mesh, cam, LIGHT) > 0.02, e.name
    return rig


def test_keyframes_that_share_a_light_are_one_key_fitted_to_both_paintings(tmp_path, mesh, cameras, truth, monkeypatch):
    front, back = cameras
    targets = {"front": painting(truth, mesh, front, LIGHT), "back": painting(truth, mesh, back, LIGHT)}
    for name, lab in targets.items():
        write_labels_png(tmp_path / f"{name}.png", lab)
    # the back of the head is shaded by an edit the front view does not show
    assert changed_fraction(truth.replace(edits=truth.edits[2:]), mesh, front, LIGHT) < 0.01
    kfs = [{"name": "front", "light": list(LIGHT), "target": "front.png"},
           {"name": "back", "light": list(LIGHT), "camera": back.to_dict(), "target": "back.png"}]
    job = write_job(tmp_path, kfs, front)

    seen = []
    real = run_module.fit_rig

    def spy(mesh_, keys, *args, **kwargs):
        seen.append(keys)
        return real(mesh_, keys, *args, **kwargs)

    monkeypatch.setattr(run_module, "fit_rig", spy)
    summary = run_job(job, tmp_path / "out")

    assert len(seen) == 1 and len(seen[0]) == 1  # one solve, one key
    assert [p.name for p in seen[0][0].paintings] == ["front", "back"]
    rig = Rig.load(tmp_path / "out" / "rig.json")
    assert rig.edits
    for e in rig.edits:
        assert len(e.keys) == 1
        assert np.allclose(e.keys[0].light, LIGHT, atol=1e-12)
    # both paintings are scored, each under the one key
    assert [r["name"] for r in summary["keys"]] == ["front", "back"]
    assert {r["key"] for r in summary["keys"]} == {"front"}
    assert [r["name"] for r in rig.fit["keys"]] == ["front", "back"]
    for name, cam in (("front", front), ("back", back)):
        got = render_tones(rig, gbuffer(mesh, cam), LIGHT, cam)
        iou = shadow_iou(got, targets[name])
        row = next(r for r in summary["keys"] if r["name"] == name)
        assert row["iou"] == pytest.approx(iou, abs=1e-4)
        assert iou >= 0.90, (name, iou)


# ------------------------------------------------------------------ --init
def test_init_keeps_locked_edits_bit_for_bit_and_starts_free_edits_from_the_given_values(tmp_path, mesh, cameras, truth):
    front, _ = cameras
    face = truth.replace(edits=truth.edits[:2])  # the two edits the front view shows
    target = painting(face, mesh, front, LIGHT)
    write_labels_png(tmp_path / "key0.png", target)
    job = write_job(tmp_path, [{"name": "key0", "light": list(LIGHT), "target": "key0.png"}], front)
    # odd values in the locked edit, so a refit would show
    locked = face.edits[0]
    locked = locked.replace(locked=True, keys=(locked.keys[0].replace(gain=-1.6180339887498949, bend=0.0123456789),))
    init = face.replace(edits=(locked, face.edits[1]))
    init_path = init.save(tmp_path / "init.json")
    init = Rig.load(init_path)
    assert init.edits[0].locked and not init.edits[1].locked

    summary = run_job(job, tmp_path / "out", init=init_path)
    out = Rig.load(tmp_path / "out" / "rig.json")

    kept = out.edit(locked.name)
    assert kept.locked
    assert kept.keys == init.edit(locked.name).keys  # every field, bit for bit
    assert kept.projection == init.edit(locked.name).projection and kept.pivot == init.edit(locked.name).pivot
    # the free edit started from the given rig: no new edits were seeded, it keeps its name
    assert sorted(e.name for e in out.edits) == sorted(e.name for e in init.edits)
    got = render_tones(out, gbuffer(mesh, front), LIGHT, front)
    assert shadow_iou(got, target) >= 0.99
    assert summary["keys"][0]["iou"] >= 0.99


def test_locked_multi_key_edit_renders_in_the_output_as_the_fit_saw_it(tmp_path, mesh, cameras, truth):
    """A locked edit keyed at two lights, from a version 1 (spherical-Gaussian) rig: the fit solves around it
    as the output rig (linear blend) plays it, keeps its keys bit for bit, and at the keyframe's light (one of
    its keys) the output plays that key exactly."""
    front, _ = cameras
    base = truth.edits[0]
    k0 = base.keys[0]
    other = unit(LIGHT + np.array([0.0, 0.0, 0.6]))
    k1 = k0.replace(light=tuple(float(x) for x in other), gain=-0.6, size=0.2,
                    position=tuple(float(x) for x in np.asarray(k0.position) + 0.05 * mesh.diagonal))
    lights = np.asarray([k0.light, k1.light])
    locked = base.replace(keys=(k0, k1), locked=True)
    init = truth.replace(edits=(locked, truth.edits[1]), kappa=kappa_for_keys(lights), interpolation="spherical-gaussian")
    target = painting(init.replace(interpolation="linear"), mesh, front, LIGHT)
    write_labels_png(tmp_path / "key0.png", target)
    job = write_job(tmp_path, [{"name": "key0", "light": list(LIGHT), "target": "key0.png"}], front)
    init_path = init.save(tmp_path / "init.json")

    summary = run_job(job, tmp_path / "out", init=init_path)
    out = Rig.load(tmp_path / "out" / "rig.json")
    assert out.interpolation == "linear"
    assert out.edit(locked.name).keys == Rig.load(init_path).edit(locked.name).keys
    assert summary["keys"][0]["iou"] >= 0.99, summary["keys"][0]
    rendered = edit_at_light(out.edit(locked.name), LIGHT, out)
    for name in rendered:
        want = np.asarray(getattr(k0, name), np.float64)
        assert np.allclose(rendered[name], want, rtol=1e-9, atol=1e-12), (name, rendered[name], want)


def test_init_edits_added_by_the_fit_get_names_of_their_own(tmp_path, mesh, cameras):
    """Refitting a fitter-made rig (edits ``edit_00``, ``edit_01``) with ``edit_00`` locked, to a painting that
    needs more edits than it has: the edits the fit adds must not take a name the rig already has."""
    front, _ = cameras
    gb = gbuffer(mesh, front)
    t = render_tones(plain_rig(mesh), gb, LIGHT, front)
    rows = np.arange(SIZE)[:, None] * np.ones((1, SIZE))
    lit, dark = t == 1, t == 0
    given = (edit_over("edit_00", mesh, gb, lit & (rows < 0.45 * SIZE), LIGHT, -1.6, size=0.08),
             edit_over("edit_01", mesh, gb, dark & (rows < 0.45 * SIZE), LIGHT, 1.5, size=0.08))
    more = (edit_over("x1", mesh, gb, lit & (rows > 0.6 * SIZE), LIGHT, -1.6, size=0.08, rotation=70.0),
            edit_over("x2", mesh, gb, dark & (rows > 0.6 * SIZE), LIGHT, 1.6, size=0.08, rotation=-30.0))
    target_rig = plain_rig(mesh).replace(edits=given + more, mesh_path=str(MESH_PATH))
    for e in more:  # the painting asks for more than the given rig's edits
        assert changed_fraction(target_rig.replace(edits=(e,)), mesh, front, LIGHT) > 0.02, e.name
    write_labels_png(tmp_path / "key0.png", painting(target_rig, mesh, front, LIGHT))
    job = write_job(tmp_path, [{"name": "key0", "light": list(LIGHT), "target": "key0.png"}], front)
    init_path = target_rig.replace(edits=(given[0].replace(locked=True), given[1])).save(tmp_path / "init.json")

    run_job(job, tmp_path / "out", init=init_path)
    out = Rig.load(tmp_path / "out" / "rig.json")
    names = [e.name for e in out.edits]
    assert len(set(names)) == len(names), names
    assert out.edit("edit_00").keys == Rig.load(init_path).edit("edit_00").keys


# -------------------------------------------------------------- multi-key rigs
def check_multi_key_rig(rig: Rig, lights: np.ndarray, mesh) -> None:
    """What the fitter promises of a rig made from keys at ``lights`` (in order): MODEL.md version 2's
    linear blend, one key per light, one gain sign per edit, rotations unwrapped between neighbouring keys,
    locators in the shell just outside the mesh."""
    from shadingrig.fit.internal import neighbour_pairs

    assert rig.interpolation == "linear"
    assert len({e.name for e in rig.edits}) == len(rig.edits)
    shell = make_shell(mesh, np.asarray(rig.pivot))
    pairs = neighbour_pairs(lights) if len(lights) > 1 else []
    for e in rig.edits:
        assert len(e.keys) == len(lights), e.name
        assert np.allclose([k.light for k in e.keys], lights, atol=1e-12), e.name
        signs = {np.sign(k.gain) for k in e.keys}
        assert len(signs) == 1, (e.name, [k.gain for k in e.keys])
        for a, b in pairs:
            assert abs(e.keys[a].rotation - e.keys[b].rotation) <= 180.0, (e.name, a, b)
        for k in e.keys:
            rel = np.asarray(k.position) - np.asarray(rig.pivot)
            h = (np.linalg.norm(rel) - float(outer_radius_np(shell, rel / np.linalg.norm(rel)))) / mesh.diagonal
            assert SHELL_MIN - 1e-3 <= h <= SHELL_MAX + 1e-3, (e.name, h)


# ------------------------------------------------------------------ quality
QUICK_SEEDS = range(3)
QUICK_SIZE = 64
SWEEP_MODEL, SWEEP_DRAWN, SWEEP_SIZE = range(4), range(2), 128
SWEEP_FLOOR = {"model": 0.83, "drawn": 0.88}
"""The slow sweep: one test per case at 128² (pytest-xdist spreads them), each held to the worst-case floor.

The floors are regressions guards at what today's rig solve reaches, not goals: measured 2026-12-16 (CI run of
tests/run.sh), model cases 0..3 min key IoU 0.953, 0.974, 0.847, 0.987 and drawn 0..1 0.997, 0.969. Before the
rig solve (feda408) the model floor was 0.90 on the worst and 0.95 on the median of 12 cases: the rig solve
lost key quality (issue 9's notes). benchmarks/quality.py measures the full set."""


def fit_case(case):
    out = fit_rig(case.mesh, case.keys, case.toon)
    return out, [m["iou"] for m in score(out.rig, case)]


@pytest.fixture(scope="module")
def quick_model():
    """Model-made cases, seeds 0..2 at 64² (1-6 edits, 1-4 keys, both meshes, as ``model_case`` draws them)."""
    out = {}
    for seed in QUICK_SEEDS:
        case = model_case(seed, size=QUICK_SIZE)
        out[seed] = (case, *fit_case(case))
    return out


def floors_report(results) -> str:
    return "; ".join(f"{c.name}: min IoU {min(ious):.4f}" for c, _, ious in results)


@pytest.mark.xdist_group("quick_model")  # one worker fits the quick cases once
def test_quick_model_cases_clear_the_floors(quick_model):
    worst = [min(ious) for _, _, ious in quick_model.values()]
    msg = floors_report(quick_model.values())
    assert float(np.median(worst)) >= 0.95, msg
    assert min(worst) >= 0.90, msg


def test_quick_drawn_cases_clear_the_floor():
    results = []
    for seed in QUICK_SEEDS:
        case = drawn_case(seed, size=QUICK_SIZE)
        results.append((case, *fit_case(case)))
    assert min(min(ious) for _, _, ious in results) >= 0.88, floors_report(results)


@pytest.mark.xdist_group("quick_model")  # one worker fits the quick cases once
def test_multi_key_fits_follow_the_model(quick_model):
    multi = [(c, out) for c, out, _ in quick_model.values() if len(c.keys) >= 2]
    assert multi, "the quick set has no multi-key case"
    for case, out in multi:
        check_multi_key_rig(out.rig, np.asarray([k.light for k in case.keys]), case.mesh)


@pytest.mark.xdist_group("quick_model")  # one worker fits the quick cases once
def test_a_multi_key_fit_ends_with_the_polish_and_its_record_says_what_that_stage_scored_against(quick_model):
    from shadingrig.fit.internal import RigSolver

    for case, out, _ in quick_model.values():
        stages = out.records[0].stages
        if len(case.keys) < 2:
            assert all(st["in_between"] == "painted" for st in stages)  # no in-between rows to hold
            continue
        assert stages[-1]["in_between"] == "held" and stages[-1]["level"] == stages[-2]["level"]
        assert all(st["in_between"] == "painted" for st in stages[:-1])
        assert RigSolver(case.mesh, case.keys, case.toon).held is False


@pytest.mark.slow
@pytest.mark.parametrize("kind, seed", [("model", s) for s in SWEEP_MODEL] + [("drawn", s) for s in SWEEP_DRAWN])
def test_quality_sweep_case_clears_its_floor(kind, seed):
    case = (model_case if kind == "model" else drawn_case)(seed, size=SWEEP_SIZE)
    out, ious = fit_case(case)
    if kind == "model" and len(case.keys) >= 2:
        check_multi_key_rig(out.rig, np.asarray([k.light for k in case.keys]), case.mesh)
    assert min(ious) >= SWEEP_FLOOR[kind], floors_report([(case, out, ious)])
