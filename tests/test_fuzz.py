"""Fuzzing the readers (issue 10): any exception that is not the project's own ``ShadingRigError`` fails.

Each example takes a valid file (the bundled rig, a job) and replaces, deletes or
inserts one value at a random JSON path with a random JSON value (huge and tiny
numbers, NaN, long integers, strings with control characters, nested lists and
objects). The readers must accept it or refuse it with a ``ShadingRigError``.
The target reader gets random bytes and damaged PNGs; the exporters (OSL, Maya, USD) random names.

CI runs a fixed number of derandomised examples (``SHADINGRIG_FUZZ_EXAMPLES``,
default 200 per reader) so a run is reproducible; set it higher for a longer
search. Each test prints ``examples run, accepted, refused, foreign``.
"""

from __future__ import annotations

import copy
import io
import json
import os
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis", reason="hypothesis is a test dependency: run tests/run.sh")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from shadingrig.examples import example_path  # noqa: E402
from shadingrig.rigs import Rig, ShadingRigError  # noqa: E402

EXAMPLES = int(os.environ.get("SHADINGRIG_FUZZ_EXAMPLES", "200"))
FUZZ = settings(max_examples=EXAMPLES, derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

RIG = example_path("spot_rig.json")
BASE_RIG = json.loads(RIG.read_text())

scalars = st.one_of(
    st.none(), st.booleans(),
    st.integers(min_value=-(10**20), max_value=10**20), st.sampled_from([10**400, -(10**310), 2**63, 0]),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([1e300, -1e300, 5e-324, 1e-300, 3.5e38]),
    st.text(max_size=40), st.sampled_from(["", "\n", "\x00", "a\nb", "linear", "frame", "Z", "pivot", "light"]),
)
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=5),
                                                       st.dictionaries(st.text(max_size=12), inner, max_size=4)),
                      max_leaves=12)


def paths(data, prefix=()):
    """Every JSON path in ``data`` (the root excluded)."""
    out = []
    if isinstance(data, dict):
        for k, v in data.items():
            out.append(prefix + (k,))
            out += paths(v, prefix + (k,))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            out.append(prefix + (i,))
            out += paths(v, prefix + (i,))
    return out


@st.composite
def mutated(draw, base):
    data = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        ps = paths(data)
        if not ps:
            break
        path = draw(st.sampled_from(ps))
        parent = data
        for p in path[:-1]:
            parent = parent[p]
        op = draw(st.sampled_from(["replace", "delete", "insert", "number", "number"]))
        if op == "number":  # a number nudged or blown up: most such files are still valid
            old = parent[path[-1]]
            if isinstance(old, (int, float)) and not isinstance(old, bool):
                parent[path[-1]] = draw(st.one_of(st.floats(-1e6, 1e6), st.sampled_from([0, -0.0, 1e300, -1e-300, 1e7, 4.0]),
                                                  st.sampled_from([-1, 1]).map(lambda s: s * 1e5)))
            else:
                parent[path[-1]] = draw(values)
        elif op == "replace":
            parent[path[-1]] = draw(values)
        elif op == "delete":
            del parent[path[-1]]
        elif isinstance(parent, dict):
            parent[draw(st.text(max_size=12))] = draw(values)
        else:
            parent.insert(path[-1], draw(values))
    return data


class Tally:
    def __init__(self, name: str):
        self.name, self.run, self.accepted, self.refused, self.foreign = name, 0, 0, 0, []

    def __call__(self, fn, *args, **kw):
        self.run += 1
        try:
            out = fn(*args, **kw)
        except ShadingRigError as e:
            assert str(e) and "\n" not in str(e), repr(str(e))  # one line, as the command line prints it
            self.refused += 1
            return None
        except Exception as e:  # noqa: BLE001 - what this test is for
            self.foreign.append(f"{type(e).__name__}: {e}"[:300])
            raise
        self.accepted += 1
        return out

    def report(self) -> str:
        return f"{self.name}: {self.run} examples run, {self.accepted} accepted, {self.refused} refused, {len(self.foreign)} foreign"


def test_rig_reader_raises_only_its_own_error(tmp_path):
    tally = Tally("Rig.from_dict")

    @FUZZ
    @given(mutated(BASE_RIG))
    def one(data):
        rig = tally(Rig.from_dict, data, base_dir=RIG.parent, source="fuzz.json")
        if rig is not None:  # a rig that loads can be saved and loaded again
            path = tmp_path / "again.json"
            rig.save(path)
            assert Rig.load(path) == rig.replace(mesh_path=rig.mesh_path)
            for e in rig.edits:
                for k in e.keys:
                    assert np.all(np.isfinite(k.light)) and np.all(np.isfinite(k.position))

    one()
    print(tally.report())
    assert not tally.foreign, tally.foreign


def _job_base(tmp_path: Path) -> dict:
    from shadingrig.fit._targets import write_labels_png

    cam = {"position": [0, 0.3, 4], "target": [0, 0.3, 0], "fov": 30, "width": 16, "height": 16}
    write_labels_png(tmp_path / "k.png", np.ones((16, 16), np.int32))
    return {"mesh": str(RIG.parent / "meshes" / "spot.obj"), "name": "fuzz", "camera": cam,
            "toon": {"shadow_threshold": 0.0}, "targets": {"tones": 2},
            "keyframes": [{"name": "k", "light": [0.3, 0.8, 0.5], "target": "k.png"},
                          {"name": "k2", "light": {"azimuth": 30, "elevation": 20}, "target": "k.png", "frame": 3}],
            "fit": {"max_edits": 2, "free": ["position", "gain"], "min_iou": 0.5, "seed": 1}}


def test_job_reader_raises_only_its_own_error(tmp_path):
    from shadingrig.fit.internal import job_from_dict

    base = _job_base(tmp_path)
    tally = Tally("job_from_dict")

    @FUZZ
    @given(mutated(base))
    def one(data):
        tally(job_from_dict, data, tmp_path)

    one()
    print(tally.report())
    assert not tally.foreign, tally.foreign


def test_target_reader_raises_only_its_own_error(tmp_path):
    from PIL import Image

    from shadingrig.fit import read_target

    good = io.BytesIO()
    Image.new("RGBA", (16, 16), (77, 77, 77, 255)).save(good, format="PNG")
    good = good.getvalue()
    tally = Tally("read_target")

    @FUZZ
    @given(st.one_of(st.binary(max_size=200),
                     st.tuples(st.integers(0, len(good) - 1), st.binary(min_size=1, max_size=8)).map(
                         lambda t: good[: t[0]] + t[1] + good[t[0] + len(t[1]):]),
                     st.integers(0, len(good)).map(lambda n: good[:n])),
           st.sampled_from([2, 3]))
    def one(blob, tones):
        p = tmp_path / "t.png"
        p.write_bytes(blob)
        tally(read_target, p, 16, 16, tones)

    one()
    print(tally.report())
    assert not tally.foreign, tally.foreign


def test_exporters_raise_only_their_own_error_on_any_names(tmp_path):
    """Random names (any text) for a rig and its edits: export to OSL, Maya and USD succeeds or is refused by
    name, and what is written compiles (the Maya script) and reads back (USD)."""
    pytest.importorskip("pxr", reason="usd-core is a test dependency: run tests/run.sh")
    from shadingrig.rigs.export import export_rig
    from shadingrig.rigs.export._usd import read_usd_rig

    base = Rig.load(RIG)
    tally = Tally("exporters")
    n = [0]

    printable = st.text(st.characters(blacklist_categories=("Cs", "Cc")), min_size=1, max_size=300)
    names_ = st.one_of(printable, printable, st.text(max_size=300))  # mostly names a rig may hold, some it may not

    @settings(max_examples=max(20, EXAMPLES // 4), derandomize=True, deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
    @given(st.one_of(st.none(), names_), st.lists(names_, min_size=len(base.edits), max_size=len(base.edits), unique=True))
    def one(name, names):
        rig = base.replace(name=name, edits=tuple(e.replace(name=x) for e, x in zip(base.edits, names)))
        n[0] += 1
        out = tmp_path / f"e{n[0]}"
        for to in ("osl", "maya", "usd"):
            written = tally(export_rig, rig, to, out / to)
            if written is None:
                continue
            if to == "maya":
                compile(written[0].read_text(), str(written[0]), "exec")
            if to == "usd":
                back = read_usd_rig(written[0])
                assert [e.name for e in back.edits] == list(names) and back.name == name

    one()
    print(tally.report())
    assert not tally.foreign, tally.foreign
