"""The one table of an edit key's parameters (rigs/_parameters.py) against what repeats it: the rig schema,
the job schema, the rig's ``Key``, the schema's messages."""

from __future__ import annotations

import dataclasses
import json
from importlib.resources import files
from typing import Any

import pytest

from shadingrig.rigs import KEY_DEFAULTS, KEY_PARAMS, KEY_SCALARS, PARAMETER, PARAMETERS, Key, Parameter, Rig, RigError
from shadingrig.rigs._schema import RANGES


def _rig_schema_key() -> tuple[dict[str, Any], dict[str, Any]]:
    """The rig schema's key properties and its ``$defs``."""
    schema = json.loads(files("shadingrig.rigs").joinpath("schema/rig.schema.json").read_text(encoding="utf-8"))
    return schema["$defs"]["key"]["properties"], schema["$defs"]


def _number_schema(p: Parameter) -> dict[str, Any]:
    """The JSON schema of one number of ``p`` (a point's coordinates: the ``vec3`` its ``$ref`` names)."""
    props, defs = _rig_schema_key()
    prop = props[p.name]
    if p.width == 1:
        return prop
    target = defs[prop["$ref"].removeprefix("#/$defs/")]
    assert target["minItems"] == target["maxItems"] == p.width
    return target["items"]


def test_the_rig_schema_key_properties_are_the_table_in_file_order():
    props, _ = _rig_schema_key()
    assert [n for n in props if n not in ("light", "frame")] == list(KEY_PARAMS)


@pytest.mark.parametrize("p", PARAMETERS, ids=[p.name for p in PARAMETERS])
def test_the_rig_schema_states_each_parameter_as_the_table_does(p: Parameter):
    props, _ = _rig_schema_key()
    num = _number_schema(p)
    assert num["type"] == "number"
    low, high = ("exclusiveMinimum", "minimum"), ("exclusiveMaximum", "maximum")
    assert num[low[0] if p.low_open else low[1]] == p.low and low[1 if p.low_open else 0] not in num
    assert num[high[0] if p.high_open else high[1]] == p.high and high[1 if p.high_open else 0] not in num
    assert props[p.name].get("default") == p.default
    assert props[p.name]["description"] == p.doc


def test_the_job_schema_frees_the_table_parameters():
    job = json.loads(files("shadingrig.fit").joinpath("schema/job.schema.json").read_text(encoding="utf-8"))
    assert job["properties"]["fit"]["properties"]["free"]["items"]["enum"] == list(KEY_PARAMS)


def test_key_fields_and_defaults_are_the_table():
    fields = {f.name: f for f in dataclasses.fields(Key)}
    assert [n for n in fields if n not in ("light", "frame")] == list(KEY_PARAMS)
    for name, default in KEY_DEFAULTS.items():
        assert fields[name].default == default, name
    assert KEY_SCALARS == tuple(n for n in KEY_PARAMS if n != "position")


def test_the_model_edit_params_are_the_table_with_pivot_and_projection():
    from shadingrig.render import EditParams

    assert [f for f in EditParams._fields if f not in ("pivot", "projection")] == list(KEY_PARAMS)


def test_the_table_ranges_hold_its_defaults_and_refuse_their_ends_where_open():
    for p in PARAMETERS:
        if p.default is not None:
            assert p.contains(p.default), p.name
        assert p.contains(p.low) is not p.low_open and p.contains(p.high) is not p.high_open
        assert not p.contains(float("nan"))
    assert PARAMETER["size"].range_text == "(0, 1]" and PARAMETER["rotation"].range_text == "[-1e6, 1e6] (degrees)"


def _key_rig(**key: Any) -> dict[str, Any]:
    return {
        "format": "shadingrig.rig", "version": 2, "pivot": [0, 0, 0],
        "edits": [{"name": "e", "keys": [{"light": [0, 0, 1], "position": [0, 1, 0], "radius": 1, **key}]}],
    }


@pytest.mark.parametrize("p", [p for p in PARAMETERS if p.width == 1], ids=[p.name for p in PARAMETERS if p.width == 1])
def test_an_out_of_range_parameter_is_refused_with_the_table_range(p: Parameter):
    """Just past each end, the schema refuses and its message names the table's range."""
    assert RANGES[p.name] == p.range_text
    for bad in (p.low if p.low_open else p.low - 1.0, p.high + 1.0):
        with pytest.raises(RigError) as e:
            Rig.from_dict(_key_rig(**{p.name: bad}))
        assert e.value.problems == [f"edits[0].keys[0].{p.name} must be in {p.range_text}, got {bad!r}"]


def test_report_headings_and_formats_come_from_the_table():
    from shadingrig.fit._cards import PARAM_COLUMNS

    assert list(PARAM_COLUMNS) == list(KEY_SCALARS)
    assert PARAM_COLUMNS["size"] == ("size (×π rad)", ".3f") and PARAM_COLUMNS["rotation"] == ("rotation (°)", ".1f")
    assert PARAM_COLUMNS["gain"][1] == "+.3f" and PARAM_COLUMNS["normal_smoothing"] == ("normal smoothing", ".2f")
    assert format(-0.25, PARAM_COLUMNS["gain"][1]) == "-0.250" and format(0.25, PARAM_COLUMNS["gain"][1]) == "+0.250"
