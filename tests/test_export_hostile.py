"""Hostile names in a rig reach no exporter's code (issue 10).

A rig's and its edits' names are the user's text. Every exporter writes them
as data only (JSON, Python ``repr``, USD's own API) and puts only
``safe_identifier`` forms into code and file names. So:

- the OSL shader of a rig with hostile names is byte for byte the shader of
  the same rig renamed to those identifiers;
- the Maya script compiles, and run against the recording stand-in for
  ``maya.cmds`` makes exactly the calls of the renamed rig, but for the
  ``shadingRigName`` strings, which carry the names as written; nothing else
  happens (no file appears);
- USD and the Blender folder give the names back exactly.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _support import load_test_module

from shadingrig.rigs import Rig, RigError, validate_rig
from shadingrig.rigs.export import IDENTIFIER_MAX, addon_source, export_rig, rig_name, safe_identifier, unique_identifiers


maya_tests = load_test_module("test_export_maya")
SPOT = Path(__file__).resolve().parent.parent / "examples" / "meshes" / "spot.obj"

HOSTILE = [
    'x"""+str(__import__("os").system("touch PWNED"))+"""',
    "x'''+str(__import__('os').system('touch PWNED'))+'''",
    'a #include "/etc/passwd"',
    "b */ #define surface shader",
    "c@d @NAME@ @E@",
    "$HOME ${PATH} `touch PWNED`",
    "</script><script>alert(1)</script>",
    "back\\slash\\n\\",
    "é✓ ünïcödé 名前",
    "x" * 256,
    "// */ /* -- ; \"",
    "quote's \"double\" {braces} [brackets] %s %n ${x}",
]
CONTROL = ["a\nb", "tab\there", "\r\n", "nul\x00", "esc\x1b[31m", "del\x7f"]
"""Names a rig cannot hold (the schema's ``$defs/name``): control characters."""


def renamed(rig: Rig, rig_name_: str | None, names: list[str]) -> Rig:
    return rig.replace(name=rig_name_, edits=tuple(e.replace(name=n) for e, n in zip(rig.edits, names)))


def cases():
    """(rig name, three edit names): every hostile text as the rig's name and as an edit's."""
    out = []
    for i, h in enumerate(HOSTILE):
        out.append((h, [HOSTILE[(i + 1) % len(HOSTILE)], HOSTILE[(i + 2) % len(HOSTILE)], h]))
    return out


CASES = cases()


@pytest.fixture(params=range(len(CASES)), ids=[f"name{i}" for i in range(len(CASES))])
def pair(request):
    """The hostile rig and the same rig renamed to the identifiers the exporters may write."""
    name, names = CASES[request.param]
    base = maya_tests.make_rig("light").replace(mesh_path=str(SPOT))
    hostile = renamed(base, name, names)
    safe = renamed(base, rig_name(hostile), unique_identifiers(names))
    return hostile, safe


@pytest.mark.parametrize("bad", CONTROL)
@pytest.mark.parametrize("where", ["rig", "edit"])
def test_a_name_with_a_control_character_is_refused_by_name(tmp_path, bad, where):
    rig = maya_tests.make_rig("light")
    rig = rig.replace(name=bad) if where == "rig" else renamed(rig, rig.name, [bad, "b", "c"])
    path = tmp_path / "rig.json"
    path.write_text(json.dumps(rig.to_dict()))
    with pytest.raises(RigError, match=r"control character \(U\+00[0-9A-F]{2}\): a name is one line") as e:
        Rig.load(path)
    assert str(path) in str(e.value) and ("edits[0].name" in str(e.value) if where == "edit" else "name " in str(e.value))
    for to in ("osl", "maya"):
        with pytest.raises(RigError, match="control character"):
            export_rig(rig, to, tmp_path / to)
        assert not (tmp_path / to).exists() or not list((tmp_path / to).iterdir())


def test_a_name_past_256_characters_is_refused():
    rig = maya_tests.make_rig("light").replace(name="n" * 257)
    with pytest.raises(RigError, match="257 characters long: names are at most 256"):
        validate_rig(rig)
    validate_rig(rig.replace(name="n" * 256))


def test_identifiers_are_short_ascii_and_distinct():
    for h in HOSTILE:
        s = safe_identifier(h)
        assert len(s) <= IDENTIFIER_MAX and s.isascii() and (s[0].isalpha() or s[0] == "_")
        assert all(c.isalnum() or c == "_" for c in s), s
    long_a, long_b = "x" * 300, "x" * 299 + "y"
    assert safe_identifier(long_a) != safe_identifier(long_b)
    assert safe_identifier(long_a) == safe_identifier(long_a)
    assert unique_identifiers(["a b", "a-b", "a_b"]) == ["a_b", "a_b_2", "a_b_3"]


def test_osl_shader_is_the_renamed_rigs_byte_for_byte(tmp_path, pair):
    hostile, safe = pair
    (a,) = export_rig(hostile, "osl", tmp_path / "hostile")
    (b,) = export_rig(safe, "osl", tmp_path / "safe")
    assert a.name == b.name and len(a.stem) <= IDENTIFIER_MAX + 4
    assert a.read_bytes() == b.read_bytes()


def test_maya_script_runs_only_the_rigs_calls(tmp_path, pair, monkeypatch):
    hostile, safe = pair
    monkeypatch.chdir(tmp_path)
    got = {}
    for tag, rig in (("hostile", hostile), ("safe", safe)):
        script, osl = export_rig(rig, "maya", tmp_path / tag)
        compile(script.read_text(), str(script), "exec")  # a syntax error would be a break-out
        cmds = maya_tests.FakeCmds()
        maya_tests.run_script(script, cmds, monkeypatch)
        got[tag] = (script, cmds)
    assert not list(tmp_path.glob("PWNED*")) and not list(Path(".").glob("PWNED*"))
    (sh, ch), (ss, cs) = got["hostile"], got["safe"]
    assert sh.name == ss.name

    def normal(calls, names):
        out = []
        for name, args, kw in calls:
            if name == "setAttr" and args[0].endswith(".shadingRigName"):
                names.append(args[1])
                args = (args[0], "<name>") + args[2:]
            out.append((name, args, {k: v for k, v in kw.items() if k != "filename"}))
        return out

    hostile_names, safe_names = [], []
    calls_h, calls_s = normal(ch.calls, hostile_names), normal(cs.calls, safe_names)
    # osl paths differ by folder only
    calls_h = [(n, tuple(str(a).replace(str(tmp_path / "hostile"), "<dir>") for a in args), kw) for n, args, kw in calls_h]
    calls_s = [(n, tuple(str(a).replace(str(tmp_path / "safe"), "<dir>") for a in args), kw) for n, args, kw in calls_s]
    assert calls_h == calls_s
    assert hostile_names == [hostile.name] + [e.name for e in hostile.edits]  # the names as written, as data


def test_usd_and_blender_give_the_names_back(tmp_path, pair):
    pytest.importorskip("pxr", reason="usd-core is a test dependency: run tests/run.sh")
    from shadingrig.rigs.export import read_usd_rig

    hostile, _ = pair
    usda = export_rig(hostile, "usd", tmp_path / "usd")[0]  # the .usda, then its OSL shader
    back = read_usd_rig(usda)
    assert back.name == hostile.name and [e.name for e in back.edits] == [e.name for e in hostile.edits]
    assert len(usda.stem) <= IDENTIFIER_MAX

    written = export_rig(hostile, "blender", tmp_path / "blender")
    rig_json = next(p for p in written if p.suffix == ".json")
    data = json.loads(rig_json.read_text(encoding="utf-8"))
    assert data["name"] == hostile.name and [e["name"] for e in data["edits"]] == [e.name for e in hostile.edits]
    addon = next(p for p in written if p.suffix == ".py")
    assert addon.read_text() == addon_source()  # the add-on is the same file for every rig: names are data


@pytest.mark.slow
@pytest.mark.blender
def test_cycles_compiles_and_plays_the_osl_of_a_hostile_rig(tmp_path, spot):
    """The shader of a rig named with every hostile text compiles in Cycles' OSL compiler and renders the model."""
    from shadingrig.render import Camera, gbuffer

    osl_tests = load_test_module("test_export_osl")
    osl_tests.bpy_python()
    base = osl_tests.make_rig(spot.centre, spot.diagonal, seed=3, n_edits=3)
    rig = renamed(base, HOSTILE[0], [HOSTILE[2], HOSTILE[3], HOSTILE[4]])
    osl = export_rig(rig, "osl", tmp_path / "osl")[0]
    cam = Camera.framing(spot, 64, 64, direction=(0.6, 0.3, 1.0))
    light = list(rig.edits[0].keys[0].light)
    osl_tests._render_cycles(tmp_path, spot, cam, [{"osl": str(osl), "oso": str(osl.with_suffix(".oso")), "renders": [
        {"inputs": {"light_dir": light}, "output": "tf", "out": str(tmp_path / "h.exr")}]}])
    agree, _, _ = osl_tests._compare(rig, gbuffer(spot, cam), cam, np.load(tmp_path / "h.exr.npy"), light=light)
    assert agree >= osl_tests.AGREEMENT, agree
