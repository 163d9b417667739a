"""The rig file (MODEL.md version 2, reading version 1): data model, schema, every named error, defaults, save, key interpolation."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from shadingrig.examples import example_path
from shadingrig.rigs import (
    KEY_DEFAULTS,
    KEY_PARAMS,
    VERSION,
    Edit,
    Key,
    Rig,
    RigError,
    ShadingRigError,
    Toon,
    HIGHLIGHT,
    LIT,
    SHADOW,
    band_tones,
    edit_at_frame,
    edit_at_light,
    json_value,
    kappa_for_keys,
    key_weights,
    light_from_angles,
    rig_params,
    rig_schema,
    self_weights,
    toon_from_dict,
)

SUZANNE = example_path("meshes/suzanne.obj")
# suzanne.obj's bounding box (the brief's figures, to two decimals; read exactly from the file below)
SUZANNE_LO = np.array([-3.86125, 0.267311, 3.25233])
SUZANNE_HI = np.array([-1.126875, 2.236061, 4.955455])
SUZANNE_CENTRE = 0.5 * (SUZANNE_LO + SUZANNE_HI)
SUZANNE_DIAG = float(np.linalg.norm(SUZANNE_HI - SUZANNE_LO))


def _key(**kw) -> dict:
    k = {"light": [0.3, 0.8, 0.5], "position": [-2.0, 2.0, 5.5]}
    k.update(kw)
    return k


def _data(*edits: dict, **top) -> dict:
    """A hand-written rig on suzanne: only the required fields unless given."""
    d = {
        "format": "shadingrig.rig",
        "version": 1,
        "mesh": {"path": str(SUZANNE)},
        "edits": list(edits) if edits else [{"name": "e0", "keys": [_key()]}],
    }
    d.update(top)
    return d


def _full_rig() -> Rig:
    """A rig that sets every field, with two- and one-key edits and a fit record."""
    return Rig(
        edits=(
            Edit(
                "cheek",
                (
                    Key(light=(0.0, 0.6, 0.8), position=(-2.0, 2.0, 5.5), gain=0.7, size=0.2, rotation=15.0, bend=0.1,
                        bulge=-0.2, anisotropy=0.3, sharpness=0.4, radius=2.5, normal_smoothing=0.25),
                    Key(light=(0.8, 0.6, 0.0), position=(-2.2, 1.9, 5.4), gain=0.9, size=0.15, rotation=-20.0,
                        radius=2.0),
                ),
            ),
            Edit("brow", (Key(light=(0.0, 1.0, 0.0), position=(-2.5, 2.5, 5.0), gain=-1.5),), projection="light",
                 pivot=(-2.4, 1.2, 4.0), locked=True),
        ),
        pivot=tuple(SUZANNE_CENTRE),
        mesh_path=str(SUZANNE),
        mesh_sha256="ab" * 32,
        toon=Toon(shadow_threshold=0.1, highlight_threshold=0.8, outline_threshold=0.2, cast_shadows=True,
                  base_color=(0.9, 0.5, 0.3), shade_intensity=0.4, highlight_intensity=0.7, outline_color=(0.1, 0.0, 0.2)),
        kappa=12.5,
        interpolation="spherical-gaussian",
        name="suzanne test",
        fit={"iterations": 40, "loss": [0.5, 0.25, 0.125], "nested": {"ok": True, "none": None, "tag": "x"}},
    )


def _problems(data: dict, **kw) -> list[str]:
    with pytest.raises(RigError) as info:
        Rig.from_dict(data, **kw)
    return info.value.problems


# ------------------------------------------------------------------ schema
def test_schema_ships_as_package_data_and_is_a_valid_2020_12_schema():
    schema = rig_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    assert VERSION == 2 and schema["properties"]["version"] == {"enum": [1, VERSION]}
    # it is the file that ships inside the package
    from importlib.resources import files

    assert files("shadingrig.rigs").joinpath("schema/rig.schema.json").is_file()


def test_saved_file_validates_against_the_schema(tmp_path):
    path = _full_rig().save(tmp_path / "rig.json")
    jsonschema.validate(json.loads(path.read_text()), rig_schema())


def test_bundled_example_loads():
    rig = Rig.load(example_path("spot_rig.json"))
    assert [e.name for e in rig.edits] == ["face_light", "belly_shadow", "back_sheen", "neck_crease"]
    assert Path(rig.mesh_path).is_absolute() and Path(rig.mesh_path).exists()


# ------------------------------------------------------------- named errors
def test_bad_size_exact_text():
    edits = [{"name": f"e{i}", "keys": [_key()]} for i in range(3)]
    edits[2]["keys"][0]["size"] = 0
    with pytest.raises(RigError) as info:
        Rig.from_dict(_data(*edits), source="rig.json")
    assert info.value.problems == ["edits[2].keys[0].size must be in (0, 1], got 0"]
    assert str(info.value) == "rig.json: edits[2].keys[0].size must be in (0, 1], got 0"
    assert isinstance(info.value, ShadingRigError) and isinstance(info.value, ValueError)


def test_bad_size_from_file_names_the_file(tmp_path):
    data = _data({"name": "e0", "keys": [_key(size=0)]})
    p = tmp_path / "rig.json"
    p.write_text(json.dumps(data))
    with pytest.raises(RigError, match=r"^.*rig\.json: edits\[0\]\.keys\[0\]\.size must be in \(0, 1\], got 0$"):
        Rig.load(p)


def test_several_problems_reported_at_once():
    data = _data(
        {"name": "a", "keys": [_key(size=1.5, gain=-5, anisotropy=0.99)]},
        {"name": "b", "keys": [_key(bend=2, normal_smoothing=-0.1, radius=0)]},
        toon={"shade_intensity": 2, "base_color": [1.2, 0, 0]},
        interpolation={"sharpness": 0},
    )
    problems = _problems(data, source="r.json")
    expected = [
        "edits[0].keys[0].size must be in (0, 1], got 1.5",
        "edits[0].keys[0].gain must be in [-4, 4], got -5",
        "edits[0].keys[0].anisotropy must be in [0, 0.98], got 0.99",
        "edits[1].keys[0].bend must be in [-1, 1], got 2",
        "edits[1].keys[0].normal_smoothing must be in [0, 1], got -0.1",
        "edits[1].keys[0].radius must be in (0, 1e6], got 0",
        "toon.shade_intensity must be in [0, 1], got 2",
        "toon.base_color[0] must be in [0, 1], got 1.2",
        "interpolation.sharpness must be in (0, 1e4], got 0",
    ]
    assert sorted(problems) == sorted(expected)
    with pytest.raises(RigError, match=r"^r\.json: 9 problems: "):
        Rig.from_dict(data, source="r.json")


def test_model_md_invalid_cases_reported_together():
    data = _data(
        {"name": "a", "keys": [_key(position=list(SUZANNE_CENTRE))]},
        {"name": "b", "keys": [_key(light=[1, 0, 0]), _key(light=[2, 0, 0], position=[-2.0, 2.1, 5.5])]},
        toon={"shadow_threshold": 0.3, "highlight_threshold": 0.3},
    )
    problems = _problems(data)
    assert len(problems) == 3
    assert any(p.startswith("edits[0].keys[0].position is on its pivot") for p in problems)
    assert any(p.startswith("edits[1].keys[1].light is the light of edits[1].keys[0]") for p in problems)
    assert any(p.startswith("toon.highlight_threshold (0.3) must be greater than toon.shadow_threshold (0.3)")
               for p in problems)


def test_locator_on_its_pivot_threshold_is_1e4_of_the_diagonal():
    unit = np.array([1.0, 2.0, 2.0]) / 3.0
    near = SUZANNE_CENTRE + 0.5e-4 * SUZANNE_DIAG * unit
    far = SUZANNE_CENTRE + 2e-4 * SUZANNE_DIAG * unit
    assert _problems(_data({"name": "a", "keys": [_key(position=near.tolist())]}))[0].startswith(
        "edits[0].keys[0].position is on its pivot")
    Rig.from_dict(_data({"name": "a", "keys": [_key(position=far.tolist())]}))
    # the edit's own pivot counts, not the rig's
    own = {"name": "a", "pivot": [0.0, 0.0, 0.0], "keys": [_key(position=[0.0, 0.0, 0.0])]}
    assert _problems(_data(own))[0].startswith("edits[0].keys[0].position is on its pivot")
    ok = {"name": "a", "pivot": [0.0, 0.0, 0.0], "keys": [_key(position=list(SUZANNE_CENTRE))]}
    Rig.from_dict(_data(ok))


@pytest.mark.parametrize("hi, lo", [(0.2, 0.2), (0.1, 0.2), (-1.0, 0.0)])
def test_highlight_at_or_below_shadow_is_invalid(hi, lo):
    problems = _problems(_data(toon={"shadow_threshold": lo, "highlight_threshold": hi}))
    assert len(problems) == 1 and problems[0].startswith("toon.highlight_threshold")


def test_highlight_above_shadow_is_valid():
    rig = Rig.from_dict(_data(toon={"shadow_threshold": 0.2, "highlight_threshold": 0.2001}))
    assert rig.toon.highlight_threshold == 0.2001


def test_two_keys_with_one_light_are_invalid_within_1e6():
    def two(l0, l1):
        return _data({"name": "a", "keys": [_key(light=l0), _key(light=l1, position=[-2.1, 2.0, 5.5])]})

    assert _problems(two([0, 1, 0], [0, 1, 0]))
    assert _problems(two([0, 1, 0], [0, 3, 0]))  # the same after normalisation
    assert _problems(two([0, 1, 0], [5e-7, 1, 0]))
    assert _problems(two([0, 1, 0], {"azimuth": 0, "elevation": 90}))
    Rig.from_dict(two([0, 1, 0], [1e-5, 1, 0]))
    # keys of different edits may share a light
    Rig.from_dict(_data({"name": "a", "keys": [_key()]}, {"name": "b", "keys": [_key()]}))


def test_duplicate_edit_names_are_invalid():
    problems = _problems(_data({"name": "a", "keys": [_key()]}, {"name": "a", "keys": [_key()]}))
    assert problems == ["edits[1].name 'a' is already the name of edits[0]: edit names must be unique"]


@pytest.mark.parametrize("version", [3, 0, "1", None])
def test_unknown_version_refused_by_name(version):
    data = _data(version=version)
    data["edits"][0]["keys"][0]["size"] = 0  # schema problems are not reported for a version we cannot read
    problems = _problems(data, source="future.json")
    assert len(problems) == 1
    assert f"unknown rig version {version!r}" in problems[0]
    assert "reads version 1, 2" in problems[0]


def test_not_a_rig_file():
    assert "is this a shadingrig rig file" in _problems({"format": "something.else", "version": 1, "edits": []})[0]
    assert "a rig file holds a JSON object, got list" in _problems([1, 2, 3])[0]  # type: ignore[arg-type]


def test_rig_that_is_not_json(tmp_path):
    p = tmp_path / "rig.json"
    p.write_text('{"format": "shadingrig.rig", "version": 1,\n  "edits": [}\n')
    with pytest.raises(ShadingRigError) as info:
        Rig.load(p)
    msg = str(info.value)
    assert msg.startswith(f"{p}: not valid JSON at line 2 column")
    assert "\n" not in msg


def test_missing_rig_file(tmp_path):
    with pytest.raises(ShadingRigError, match="no such rig file"):
        Rig.load(tmp_path / "nope.json")


def test_unknown_keys_are_named_with_their_path():
    data = _data({"name": "a", "sise": 3, "keys": [_key(gian=1.0)]}, colour="red")
    data["toon"] = {"shadow_treshold": 0.1}
    problems = _problems(data)
    by_path = {p.split(":")[0]: p for p in problems}
    assert set(by_path) == {"(top level)", "edits[0]", "edits[0].keys[0]", "toon"}
    for path, name in [("(top level)", "colour"), ("edits[0]", "sise"), ("edits[0].keys[0]", "gian"),
                       ("toon", "shadow_treshold")]:
        assert repr(name) in by_path[path]


def test_missing_required_fields_named():
    problems = _problems(_data({"name": "a", "keys": [{"light": [0, 1, 0]}]}))
    assert problems == ["edits[0].keys[0]: 'position' is a required property"]


@pytest.mark.parametrize("text, path", [
    ('{"light": [0, NaN, 1], "position": [0, 0, 1]}', "edits[0].keys[0].light[1]"),
    ('{"light": [0, 1, 1], "position": [0, 0, 1], "size": NaN}', "edits[0].keys[0].size"),
    ('{"light": [0, 1, 1], "position": [Infinity, 0, 1]}', "edits[0].keys[0].position[0]"),
    ('{"light": [0, 1, 1], "position": [0, 0, 1], "gain": -Infinity}', "edits[0].keys[0].gain"),
])
def test_nan_and_infinity_refused(tmp_path, text, path):
    p = tmp_path / "rig.json"
    p.write_text('{"format": "shadingrig.rig", "version": 1, "pivot": [0, 0, 0], "edits": [{"name": "a", "keys": ['
                 + text.replace("}", ', "radius": 1}') + "]}]}")
    with pytest.raises(RigError) as info:
        Rig.load(p)
    assert any(q.startswith(f"{path} must be finite") for q in info.value.problems), info.value.problems


def test_zero_light_is_an_error_naming_the_key_and_the_file():
    data = _data({"name": "a", "keys": [_key(light=[0, 0, 0])]}, {"name": "b", "keys": [_key(light=[0.0, 0.0, 0.0])]})
    with pytest.raises(RigError) as info:
        Rig.from_dict(data, source="z.json")
    assert [p.split(" ")[0] for p in info.value.problems] == ["edits[0].keys[0].light", "edits[1].keys[0].light"]
    assert all("zero length" in p for p in info.value.problems)
    assert str(info.value).startswith("z.json: ")


@pytest.mark.parametrize("light", [[0, 1], [0, 1, 2, 3], {"azimuth": 10}, {"azimuth": 1, "elevation": 2, "x": 0}, "up"])
def test_malformed_light(light):
    problems = _problems(_data({"name": "a", "keys": [_key(light=light)]}))
    assert problems and problems[0].startswith("edits[0].keys[0].light must be [x, y, z] or")


# ------------------------------------------------------------- defaults
def test_defaults_from_the_mesh_and_model_md():
    assert np.allclose(SUZANNE_LO, [-3.86, 0.27, 3.25], atol=0.01) and np.allclose(SUZANNE_HI, [-1.13, 2.24, 4.96], atol=0.01)
    rig = Rig.from_dict(_data())
    assert rig.pivot == pytest.approx(tuple(SUZANNE_CENTRE), abs=1e-12)
    (edit,) = rig.edits
    (key,) = edit.keys
    assert key.radius == pytest.approx(SUZANNE_DIAG, abs=1e-12)
    for name, value in KEY_DEFAULTS.items():
        assert getattr(key, name) == value, name
    assert KEY_DEFAULTS == {"gain": 1.0, "size": 0.1, "rotation": 0.0, "bend": 0.0, "bulge": 0.0,
                            "anisotropy": 0.0, "sharpness": 0.0, "normal_smoothing": 0.5}
    assert edit.projection == "pivot" and edit.pivot is None and not edit.locked
    assert key.frame is None
    assert rig.toon == Toon()
    assert rig.toon == Toon(shadow_threshold=0.0, highlight_threshold=None, outline_threshold=None, cast_shadows=False,
                            base_color=(0.8, 0.8, 0.8), shade_intensity=0.5, highlight_intensity=0.5,
                            outline_color=(0.0, 0.0, 0.0))
    assert rig.kappa == 10.0 and rig.drive == "light" and rig.up == "Y" and rig.up_axis == (0.0, 1.0, 0.0)
    assert rig.fit is None and rig.name is None


def test_defaults_from_given_bounds_need_no_mesh():
    data = _data()
    del data["mesh"]
    bounds = np.array([[0.0, 0.0, 0.0], [2.0, 4.0, 4.0]])
    rig = Rig.from_dict(data, bounds=bounds)
    assert rig.pivot == (1.0, 2.0, 2.0) and rig.edits[0].keys[0].radius == 6.0
    with pytest.raises(RigError, match="pivot defaults to a value taken from the mesh, but the rig names no mesh.path"):
        Rig.from_dict(data)


def test_explicit_fields_need_no_mesh():
    data = _data({"name": "a", "keys": [_key(radius=3.0)]}, pivot=[0.0, 0.0, 0.0], mesh={"path": "missing.obj"})
    rig = Rig.from_dict(data, base_dir="/nowhere")
    assert rig.pivot == (0.0, 0.0, 0.0) and rig.edits[0].keys[0].radius == 3.0
    data["edits"][0]["keys"][0].pop("radius")
    with pytest.raises(RigError, match=r"a key's radius defaults to a value taken from the mesh, but mesh.path .*missing\.obj does not exist"):
        Rig.from_dict(data, base_dir="/nowhere")


def test_saved_file_stores_every_field_explicitly(tmp_path):
    path = Rig.from_dict(_data()).save(tmp_path / "rig.json")
    d = json.loads(path.read_text())
    assert set(d["edits"][0]["keys"][0]) == {"light", *KEY_PARAMS}
    assert set(d["toon"]) == {f.name for f in dataclasses.fields(Toon)}
    assert d["pivot"] == pytest.approx(list(SUZANNE_CENTRE))
    assert d["edits"][0]["keys"][0]["radius"] == pytest.approx(SUZANNE_DIAG)
    # a version 1 file saved again: version 2, its blend named
    assert d["version"] == 2 and d["interpolation"] == {"kind": "spherical-gaussian", "sharpness": 10.0} and d["up"] == "Y"


def test_null_turns_an_optional_threshold_off():
    rig = Rig.from_dict(_data(toon={"shadow_threshold": 0.5, "highlight_threshold": None, "outline_threshold": None}))
    assert rig.toon.highlight_threshold is None and rig.toon.outline_threshold is None
    # τ_h ≤ τ_s is only invalid for a highlight that is on
    assert rig.toon.shadow_threshold == 0.5
    import jax.numpy as jnp

    from shadingrig.render import tones

    s = jnp.linspace(-2.0, 5.0, 71)
    t = np.asarray(tones(s, rig.toon.shadow_threshold, rig.toon.highlight_threshold, jnp.full_like(s, -1.0),
                         rig.toon.outline_threshold))
    assert set(t.tolist()) == {0, 1}  # no highlight, no outline
    on = np.asarray(tones(s, 0.5, 2.0, jnp.full_like(s, -1.0), 0.0))
    assert set(on.tolist()) == {3}


# ------------------------------------------------------------------ lights
def test_lights_stored_unit_length(tmp_path):
    data = _data({"name": "a", "keys": [_key(light=[3, 0, 4]), _key(light=[0, -7, 0], position=[-2.1, 2, 5.5]),
                                        _key(light={"azimuth": 33, "elevation": -20}, position=[-2.2, 2, 5.5])]})
    rig = Rig.from_dict(data)
    lights = np.array([k.light for k in rig.edits[0].keys])
    assert np.allclose(np.linalg.norm(lights, axis=1), 1.0, atol=1e-15)
    assert lights[0] == pytest.approx([0.6, 0.0, 0.8]) and lights[1] == pytest.approx([0.0, -1.0, 0.0])
    saved = json.loads(rig.save(tmp_path / "rig.json").read_text())
    for k, L in zip(saved["edits"][0]["keys"], lights):
        assert isinstance(k["light"], list) and k["light"] == list(L)


def test_unit_lights_round_trip_bit_for_bit(tmp_path):
    rng = np.random.default_rng(7)
    edits = [{"name": f"e{i}", "keys": [_key(light=rng.normal(size=3).tolist())]} for i in range(1000)]
    rig = Rig.from_dict(_data(*edits))
    again = Rig.from_dict(json.loads(rig.dumps()))
    assert [e.keys[0].light for e in again.edits] == [e.keys[0].light for e in rig.edits]
    assert again == rig


def test_azimuth_elevation_y_up():
    def light(az, el):
        return Rig.from_dict(_data({"name": "a", "keys": [_key(light={"azimuth": az, "elevation": el})]})).edits[0].keys[0].light

    assert light(0, 0) == pytest.approx((0.0, 0.0, 1.0), abs=1e-15)
    assert light(90, 0) == pytest.approx((1.0, 0.0, 0.0), abs=1e-15)
    assert light(0, 90) == pytest.approx((0.0, 1.0, 0.0), abs=1e-15)
    az, el = math.radians(40), math.radians(25)
    assert light(40, 25) == pytest.approx((math.cos(el) * math.sin(az), math.sin(el), math.cos(el) * math.cos(az)))


def test_z_up_rig_with_azimuth_elevation_lights(tmp_path):
    az_el = [(0, 0), (90, 0), (0, 90), (40, 25), (-130, -10)]
    keys = [_key(light={"azimuth": a, "elevation": e}, position=[-2.0 - 0.1 * i, 2.0, 5.5]) for i, (a, e) in enumerate(az_el)]
    rig = Rig.from_dict(_data({"name": "a", "keys": keys}, up="Z"))
    assert rig.up == "Z" and rig.up_axis == (0.0, 0.0, 1.0)
    for key, (a, e) in zip(rig.edits[0].keys, az_el):
        a, e = math.radians(a), math.radians(e)
        x, y, z = math.cos(e) * math.sin(a), math.sin(e), math.cos(e) * math.cos(a)  # Y up
        assert key.light == pytest.approx((x, -z, y), abs=1e-15)  # (x, y, z) → (x, −z, y)
        assert key.light == pytest.approx(tuple(light_from_angles(math.degrees(a), math.degrees(e), "Z")), abs=1e-15)
    # the same direction after the Y-up to Z-up conversion: elevation 90 is the up axis
    assert rig.edits[0].keys[2].light == pytest.approx((0.0, 0.0, 1.0), abs=1e-15)
    assert rig.edits[0].keys[0].light == pytest.approx((0.0, -1.0, 0.0), abs=1e-15)
    back = Rig.load(rig.save(tmp_path / "z.json"))
    assert back == rig
    assert json.loads((tmp_path / "z.json").read_text())["up"] == "Z"


def test_bad_up_axis():
    assert _problems(_data(up="X"))[0].startswith("up: 'X' is not one of")


# ------------------------------------------------------------- load and save
def test_round_trip_equal_and_bytes_identical(tmp_path):
    rig = _full_rig()
    p1 = rig.save(tmp_path / "a" / "rig.json")
    r1 = Rig.load(p1)
    assert r1 == rig
    p2 = r1.save(tmp_path / "a" / "again.json")
    assert p1.read_bytes() == p2.read_bytes()
    assert Rig.load(p2) == rig
    # a hand-written rig: load → save → load is equal, and saving again gives the same bytes
    src = tmp_path / "hand.json"
    src.write_text(json.dumps(_data({"name": "a", "keys": [_key(light={"azimuth": 20, "elevation": 30}, size=0.3)]})))
    h1 = Rig.load(src)
    q1 = h1.save(tmp_path / "h1.json")
    h2 = Rig.load(q1)
    assert h2 == h1
    assert h2.save(tmp_path / "h2.json").read_bytes() == q1.read_bytes()


def test_save_is_deterministic(tmp_path):
    a = Rig.from_dict(_data(), source="x").save(tmp_path / "a.json").read_bytes()
    b = Rig.from_dict(_data(), source="y").save(tmp_path / "b.json").read_bytes()
    assert a == b
    assert a.endswith(b"\n") and b"NaN" not in a
    assert _full_rig().dumps() == _full_rig().dumps()


def test_mesh_path_relative_to_the_rig_file(tmp_path, monkeypatch):
    mesh = tmp_path / "assets" / "suzanne.obj"
    mesh.parent.mkdir()
    mesh.write_bytes(SUZANNE.read_bytes())
    rig = Rig.from_dict(_data(mesh={"path": str(mesh)}))
    p = rig.save(tmp_path / "rigs" / "deep" / "rig.json")
    assert json.loads(p.read_text())["mesh"]["path"] == "../../assets/suzanne.obj"
    loaded = Rig.load(p)
    assert Path(loaded.mesh_path).is_absolute() and Path(loaded.mesh_path) == mesh
    # a hand-written relative path is read relative to the rig file, not the working directory
    (tmp_path / "rigs" / "hand.json").write_text(json.dumps(_data(mesh={"path": "../assets/suzanne.obj"})))
    monkeypatch.chdir(tmp_path / "assets")
    hand = Rig.load(tmp_path / "rigs" / "hand.json")
    assert Path(hand.mesh_path) == mesh and hand.pivot == pytest.approx(tuple(SUZANNE_CENTRE))
    # a relative path in memory is relative to the working directory
    saved = hand.replace(mesh_path="suzanne.obj").save(tmp_path / "out" / "rig.json")
    assert json.loads(saved.read_text())["mesh"]["path"] == "../assets/suzanne.obj"


def test_save_leaves_no_temp_file(tmp_path):
    rig = _full_rig()
    rig.save(tmp_path / "rig.json")
    rig.replace(kappa=20.0).save(tmp_path / "rig.json")  # over an existing file
    assert sorted(os.listdir(tmp_path)) == ["rig.json"]
    assert Rig.load(tmp_path / "rig.json").kappa == 20.0


def test_save_refuses_an_invalid_rig_and_keeps_the_old_file(tmp_path):
    rig = _full_rig()
    path = rig.save(tmp_path / "rig.json")
    before = path.read_bytes()
    e0 = rig.edits[0]
    bad = rig.replace(edits=(e0.replace(keys=(e0.keys[0].replace(size=0.0),) + e0.keys[1:]),) + rig.edits[1:])
    with pytest.raises(RigError, match=r"edits\[0\]\.keys\[0\]\.size must be in \(0, 1\], got 0\.0"):
        bad.save(path)
    nan = rig.replace(kappa=float("nan"))
    with pytest.raises(RigError, match="interpolation.sharpness must be finite"):
        nan.save(path)
    dup = rig.replace(edits=(e0.replace(keys=(e0.keys[0], e0.keys[0].replace(position=(-2.0, 2.2, 5.5)))),))
    with pytest.raises(RigError, match=r"edits\[0\]\.keys\[1\]\.light is the light of edits\[0\]\.keys\[0\]"):
        dup.save(path)
    hi = rig.replace(toon=rig.toon.replace(highlight_threshold=0.0))
    with pytest.raises(RigError, match="toon.highlight_threshold"):
        hi.save(path)
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["rig.json"]


def test_save_is_atomic_when_the_write_fails(tmp_path, monkeypatch):
    rig = _full_rig()
    path = rig.save(tmp_path / "rig.json")
    before = path.read_bytes()

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        rig.replace(kappa=30.0).save(path)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["rig.json"]


def test_fit_object_kept_as_it_is(tmp_path):
    fit = {"solver": "lm", "iterations": 12, "scale": 1.5, "flags": [True, False, None],
           "keys": [{"name": "key_left", "iou": 0.97, "nested": {"deep": [[1, 2], [3, 4]]}}], "note": "ünïcode"}
    data = _data(fit=copy.deepcopy(fit))
    src = tmp_path / "hand.json"
    src.write_text(json.dumps(data))
    rig = Rig.load(src)
    assert rig.fit == fit
    out = json.loads(rig.save(tmp_path / "saved.json").read_text(encoding="utf-8"))
    assert out["fit"] == fit
    assert Rig.load(tmp_path / "saved.json").fit == fit
    # fit is free-form: its contents are not validated (NaN-like text, unknown keys and all)
    Rig.from_dict(_data(fit={"anything": {"size": 0, "gain": 99}}))
    assert _problems(_data(fit=[1, 2]))[0].startswith("fit: [1, 2] is not of type 'object'")


def test_fit_record_with_numpy_values_and_non_finite_numbers_is_saved_as_plain_json(tmp_path):
    rig = _full_rig().replace(fit={"iou": np.float32(0.5), "lights": np.eye(2), "pair": (1, 2), "bad": float("nan")})
    out = json.loads(rig.save(tmp_path / "rig.json").read_text(encoding="utf-8"))
    assert out["fit"] == {"iou": 0.5, "lights": [[1.0, 0.0], [0.0, 1.0]], "pair": [1, 2], "bad": None}


def test_json_value_says_what_non_finite_numbers_and_other_objects_become():
    v = {1: (np.int64(3), np.array([np.inf])), "p": Path("a/b.png")}
    assert json_value(v) == {"1": [3, [None]], "p": "a/b.png"}
    assert json_value(v, non_finite="text") == {"1": [3, ["inf"]], "p": "a/b.png"}
    kept = json_value([float("nan")], non_finite="keep")[0]
    assert math.isnan(kept)
    thing = object()
    assert json_value([thing])[0] is thing and json_value([thing], other="text") == [str(thing)]


def test_toon_from_dict_fills_defaults_and_reports_as_the_rig_schema_does():
    assert toon_from_dict({}) == Toon()
    assert toon_from_dict({"highlight_threshold": 0.7}) == Toon(highlight_threshold=0.7)
    with pytest.raises(RigError) as e:
        toon_from_dict({"shade_intensity": 2, "outline_color": [0, 0, 3]}, source="job.json")
    assert str(e.value) == ("job.json: 2 problems: toon.outline_color[2] must be in [0, 1], got 3; "
                            "toon.shade_intensity must be in [0, 1], got 2")
    with pytest.raises(RigError, match=r"^job.json: toon.highlight_threshold \(0.1\) must be greater than toon.shadow"):
        toon_from_dict({"shadow_threshold": 0.2, "highlight_threshold": 0.1}, source="job.json")
    # unchecked (a file already checked whole), it only builds
    assert toon_from_dict({"shadow_threshold": 0.2, "highlight_threshold": 0.1}, check=False).highlight_threshold == 0.1
    assert toon_from_dict({"base_color": None}, check=False) == Toon()


def test_band_tones_are_shadow_at_or_below_the_threshold_and_highlight_above_its_own():
    s = np.array([-1.0, 0.0, 1e-9, 0.7, 0.70001])
    assert band_tones(s, 0.0).tolist() == [SHADOW, SHADOW, LIT, LIT, LIT]
    t = band_tones(s, 0.0, 0.7)
    assert isinstance(t, np.ndarray) and t.tolist() == [SHADOW, SHADOW, LIT, LIT, HIGHLIGHT]
    assert band_tones(np.zeros((2, 3)), -0.5).shape == (2, 3)


def test_immutable():
    rig = _full_rig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        rig.kappa = 3.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        rig.edits[0].name = "x"  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        rig.edits[0].keys[0].size = 0.5  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        rig.toon.shadow_threshold = 0.5  # type: ignore[misc]
    assert isinstance(rig.edits, tuple) and isinstance(rig.edits[0].keys, tuple)
    loaded = Rig.from_dict(_data())
    assert isinstance(loaded.edits, tuple) and isinstance(loaded.edits[0].keys, tuple)
    assert isinstance(loaded.pivot, tuple) and isinstance(loaded.edits[0].keys[0].light, tuple)
    assert all(type(x) is float for x in loaded.edits[0].keys[0].position)
    # replace gives a new object and leaves the old one alone
    r2 = rig.replace(kappa=3.0)
    assert rig.kappa == 12.5 and r2.kappa == 3.0
    k = rig.edits[0].keys[0]
    assert k.replace(size=0.5).size == 0.5 and k.size == 0.2


def test_from_dict_does_not_modify_its_input():
    data = _data({"name": "a", "keys": [_key(light={"azimuth": 10, "elevation": 20})]}, fit={"a": [1]})
    before = copy.deepcopy(data)
    Rig.from_dict(data)
    assert data == before


def test_edit_lookup_by_name():
    rig = _full_rig()
    assert rig.edit("brow").locked
    with pytest.raises(KeyError, match="no edit named 'nope'"):
        rig.edit("nope")


# ------------------------------------------------------- key interpolation
def _sg(kappa: float) -> Rig:
    """A rig that only carries the spherical-Gaussian blend with ``kappa`` (for ``edit_at_light``)."""
    return Rig(edits=(), pivot=(0.0, 0.0, 0.0), kappa=kappa, interpolation="spherical-gaussian")


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


KEY_SETS = {
    "two_orthogonal": _unit([[1, 0, 0], [0, 1, 0]]),
    "three": _unit([[1, 0.2, 0], [0, 1, 0.3], [-0.5, 0.5, 0.7]]),
    "close_10deg": _unit([[0, 1, 0], [math.sin(math.radians(10)), math.cos(math.radians(10)), 0]]),
    "close_1deg": _unit([[0, 1, 0], [math.sin(math.radians(1)), math.cos(math.radians(1)), 0]]),
    "random_6": _unit(np.random.default_rng(3).normal(size=(6, 3))),
    "antipodal": _unit([[0, 0, 1], [0, 0, -1]]),
}


@pytest.mark.parametrize("kappa", [0.1, 10.0, 1e3, 1e4, 1e6])
def test_weights_sum_to_one_and_are_stable(kappa):
    lk = KEY_SETS["random_6"]
    lights = _unit(np.random.default_rng(1).normal(size=(50, 3)))
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        w = key_weights(lk, lights, kappa)
    assert w.shape == (50, 6)
    assert np.all(np.isfinite(w)) and np.all(w >= 0)
    assert np.allclose(w.sum(axis=-1), 1.0, atol=1e-12)


def test_weights_match_model_md_formula():
    lk = KEY_SETS["three"]
    L = _unit([0.3, 0.6, 0.2])
    kappa = 7.0
    e = np.exp(kappa * (lk @ L - 1.0))
    assert key_weights(lk, L, kappa) == pytest.approx(e / e.sum(), rel=1e-12)


def test_large_kappa_no_overflow_at_1e4():
    lk = KEY_SETS["antipodal"]
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        w_self = self_weights(lk, 1e4)
        w_mid = key_weights(lk, _unit([1, 0, 0]), 1e4)  # equidistant: the naive formula gives 0 / 0
        w_near = key_weights(lk, _unit([0.1, 0, 1]), 1e4)
    assert w_self == pytest.approx([1.0, 1.0])
    assert w_mid == pytest.approx([0.5, 0.5])
    assert w_near == pytest.approx([1.0, 0.0])


def test_single_key_used_as_it_is():
    key = Key(light=(0.0, 1.0, 0.0), position=(1.0, 2.0, 3.0), gain=-0.7, size=0.3, rotation=725.0, radius=2.0)
    edit = Edit("one", (key,))
    for L in _unit([[0, 1, 0], [0, -1, 0], [1, 0, 0]]):
        p = edit_at_light(edit, L, _sg(1e4))
        for name in KEY_PARAMS:
            assert np.array_equal(p[name], np.asarray(getattr(key, name))), name


@pytest.mark.parametrize("name", sorted(KEY_SETS))
def test_kappa_for_keys_is_the_smallest_within_one_percent(name):
    lk = KEY_SETS[name]
    kappa = kappa_for_keys(lk)
    assert np.all(self_weights(lk, kappa) >= 0.99)
    assert np.min(self_weights(lk, 0.99 * kappa)) < 0.99
    # and through the blend itself: each key dominates at its own light
    w = key_weights(lk, lk, kappa)
    assert np.all(np.diag(w) >= 0.99)


def test_kappa_for_keys_edge_cases():
    assert kappa_for_keys(_unit([[0, 1, 0]])) == 10.0
    assert kappa_for_keys(np.zeros((0, 3))) == 10.0
    with pytest.raises(ShadingRigError, match="share a light"):
        kappa_for_keys(_unit([[0, 1, 0], [0, 1, 0]]))
    # closer keys need a sharper blend
    assert kappa_for_keys(KEY_SETS["close_1deg"]) > kappa_for_keys(KEY_SETS["close_10deg"]) > kappa_for_keys(KEY_SETS["two_orthogonal"])


def _two_key_edit(k0: dict, k1: dict) -> Edit:
    return Edit("e", (Key(light=(1.0, 0.0, 0.0), **k0), Key(light=(0.0, 1.0, 0.0), **k1)))


def test_blending_is_linear_in_each_parameter():
    rng = np.random.default_rng(11)

    def rand_params():
        d = {name: float(rng.uniform(-1, 1)) for name in KEY_PARAMS if name != "position"}
        d["position"] = tuple(rng.uniform(-1, 1, size=3).tolist())
        return d

    a0, a1, b0, b1 = (rand_params() for _ in range(4))
    L = _unit([0.6, 0.8, 0.1])
    kappa = 4.0
    w = key_weights(_unit([[1, 0, 0], [0, 1, 0]]), L, kappa)
    pa = edit_at_light(_two_key_edit(a0, a1), L, _sg(kappa))
    pb = edit_at_light(_two_key_edit(b0, b1), L, _sg(kappa))
    s, t = 0.3, -1.7
    comb = lambda x, y: tuple(s * np.asarray(x) + t * np.asarray(y)) if isinstance(x, tuple) else s * x + t * y  # noqa: E731
    c0 = {k: comb(a0[k], b0[k]) for k in a0}
    c1 = {k: comb(a1[k], b1[k]) for k in a1}
    pc = edit_at_light(_two_key_edit(c0, c1), L, _sg(kappa))
    for name in KEY_PARAMS:
        expect = w[0] * np.asarray(a0[name]) + w[1] * np.asarray(a1[name])
        assert np.allclose(pa[name], expect, rtol=0, atol=1e-12), name
        assert np.allclose(pc[name], s * pa[name] + t * pb[name], rtol=0, atol=1e-12), name


def test_rotation_blended_as_the_number_stored():
    edit = _two_key_edit({"position": (0.0, 0.0, 1.0), "rotation": 350.0}, {"position": (0.0, 0.0, 1.0), "rotation": 10.0})
    p = edit_at_light(edit, _unit([1, 1, 0]), _sg(10.0))  # equidistant: weights 1/2, 1/2
    assert float(p["rotation"]) == pytest.approx(180.0)


def test_edit_at_light_batched():
    edit = _two_key_edit({"position": (0.0, 0.0, 1.0), "gain": 1.0}, {"position": (0.0, 0.0, 2.0), "gain": -1.0})
    lights = _unit(np.random.default_rng(5).normal(size=(4, 7, 3)))
    p = edit_at_light(edit, lights, _sg(5.0))
    assert p["position"].shape == (4, 7, 3) and p["gain"].shape == (4, 7)


# ------------------------------------------------------------ drive: frame
def _frame_rig(frames=(0.0, 10.0, 20.0), gains=(0.0, 1.0, -1.0)) -> Rig:
    keys = tuple(Key(light=(0.0, 1.0, 0.0), position=(float(i), 0.0, 1.0), gain=g, frame=f)
                 for i, (f, g) in enumerate(zip(frames, gains)))
    return Rig(edits=(Edit("e", keys),), pivot=(0.0, 0.0, 0.0), drive="frame")


def test_frame_drive_linear_between_keys_clamped_outside():
    edit = _frame_rig().edits[0]
    cases = {0.0: 0.0, 5.0: 0.5, 10.0: 1.0, 12.5: 0.5, 15.0: 0.0, 20.0: -1.0, -3.0: 0.0, 99.0: -1.0}
    for f, g in cases.items():
        assert float(edit_at_frame(edit, f)["gain"]) == pytest.approx(g, abs=1e-12), f
    assert edit_at_frame(edit, 2.5)["position"] == pytest.approx([0.25, 0.0, 1.0])
    # keys out of frame order are sorted by frame
    unordered = _frame_rig(frames=(10.0, 0.0, 20.0)).edits[0]
    assert float(edit_at_frame(unordered, 5.0)["gain"]) == pytest.approx(0.5)  # gain 1 at frame 0, 0 at frame 10


def test_frame_drive_ignores_the_light_and_needs_a_frame():
    rig = _frame_rig()
    a = rig_params(rig, _unit([0, 1, 0]), frame=5.0)
    b = rig_params(rig, _unit([1, 0, 0]), frame=5.0)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    with pytest.raises(ShadingRigError, match="driven by frame"):
        rig_params(rig, _unit([0, 1, 0]))
    no_frame = rig.edits[0].replace(keys=(rig.edits[0].keys[0].replace(frame=None),) + rig.edits[0].keys[1:])
    with pytest.raises(ShadingRigError, match="every key needs a frame"):
        edit_at_frame(no_frame, 1.0)


def test_frame_rig_file_checks(tmp_path):
    path = _frame_rig().save(tmp_path / "frame.json")
    rig = Rig.load(path)
    assert rig.drive == "frame" and [k.frame for k in rig.edits[0].keys] == [0.0, 10.0, 20.0]
    assert rig == _frame_rig()
    d = json.loads(path.read_text())
    del d["edits"][0]["keys"][1]["frame"]
    assert _problems(d) == ['edits[0].keys[1].frame is missing: a rig whose drive is "frame" needs a frame on every key']
    d["edits"][0]["keys"][1]["frame"] = 20
    assert _problems(d)[0].startswith("edits[0].keys have repeated frames")


# ------------------------------------------------------------- rig_params
def test_rig_params_shapes_and_values():
    rig = _full_rig()
    L = _unit([0.4, 0.7, 0.2])
    p = rig_params(rig, L)
    E = len(rig.edits)
    assert set(p) == {*KEY_PARAMS, "pivot", "projection"}
    assert p["position"].shape == (E, 3) and p["pivot"].shape == (E, 3)
    for name in set(KEY_PARAMS) - {"position"} | {"projection"}:
        assert p[name].shape == (E,), name
        assert p[name].dtype == np.float64
    assert p["projection"].tolist() == [0.0, 1.0]
    assert p["pivot"][0] == pytest.approx(rig.pivot) and p["pivot"][1] == pytest.approx(rig.edits[1].pivot)
    single = edit_at_light(rig.edits[0], L, rig)
    for name in KEY_PARAMS:
        assert np.allclose(p[name][0], single[name]), name
    assert p["gain"][1] == -1.5  # one key: as it is
    empty = rig_params(rig.replace(edits=()), L)
    assert empty["position"].shape == (0, 3) and empty["pivot"].shape == (0, 3) and empty["gain"].shape == (0,)
