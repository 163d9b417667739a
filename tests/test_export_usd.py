"""The USD exporter: the stage's layout, and the rig read back from it evaluates identically."""

from __future__ import annotations

import math

import numpy as np
import pytest

pxr = pytest.importorskip("pxr", reason="usd-core is needed for the USD exporter (pip install 'shadingrig[usd]')")
from pxr import Usd, UsdGeom  # noqa: E402

from shadingrig.rigs import Edit, Key, Rig, Toon, edit_at_frame, kappa_for_keys, validate_rig  # noqa: E402
from shadingrig.rigs.export import export_rig  # noqa: E402
from shadingrig.rigs.export._usd import read_usd_rig  # noqa: E402

from pathlib import Path  # noqa: E402

MESHES = Path(__file__).resolve().parent.parent / "examples" / "meshes"


def unit(v) -> tuple[float, float, float]:
    v = np.asarray(v, dtype=np.float64)
    v = v / np.linalg.norm(v)
    return (float(v[0]), float(v[1]), float(v[2]))


LIGHTS = [unit([0.3, 0.8, 0.5]), unit([-0.7, 0.4, 0.4]), unit([0.5, -0.2, 0.8])]
NAMES = ["edit 0", "edit-0", "9 lives", "cheek.L"]  # "edit 0" and "edit-0" both become edit_0


def make_rig(mesh, drive: str, seed: int = 0, up: str = "Y", interpolation: str = "linear") -> Rig:
    rng = np.random.default_rng(seed)
    edits = []
    for i, name in enumerate(NAMES):
        keys = []
        frames = rng.permutation(len(LIGHTS))
        for j, L in enumerate(LIGHTS):
            keys.append(
                Key(
                    light=L,
                    position=tuple(float(c) for c in mesh.centre + 0.6 * mesh.diagonal * np.asarray(unit(rng.normal(size=3)))),
                    gain=float(rng.uniform(-1.5, 1.5)),
                    size=float(rng.uniform(0.1, 0.3)),
                    rotation=float(rng.uniform(-90, 90)),
                    bend=float(rng.uniform(-0.3, 0.3)),
                    bulge=float(rng.uniform(-0.3, 0.3)),
                    anisotropy=float(rng.uniform(0.0, 0.5)),
                    sharpness=float(rng.uniform(0.0, 1.0)),
                    radius=float(mesh.diagonal * rng.uniform(0.6, 1.2)),
                    normal_smoothing=float(rng.uniform(0.0, 1.0)),
                    frame=float(3 + 7 * frames[j]) if (drive == "frame" or i == 1) else None,
                )
            )
        edits.append(
            Edit(
                name=name,
                keys=tuple(keys),
                projection="light" if i == 3 else "pivot",
                pivot=tuple(float(c) for c in mesh.centre + 0.05) if i == 2 else None,
                locked=i == 0,
            )
        )
    rig = Rig(
        edits=tuple(edits),
        pivot=tuple(float(c) for c in mesh.centre),
        mesh_path=str(MESHES / "spot.obj"),
        mesh_sha256="ab" * 32,
        up=up,  # type: ignore[arg-type]
        toon=Toon(highlight_threshold=0.6, outline_threshold=None, base_color=(0.9, 0.7, 0.5), cast_shadows=True),
        kappa=kappa_for_keys(np.asarray(LIGHTS)) if interpolation == "spherical-gaussian" else 10.0,
        interpolation=interpolation,  # type: ignore[arg-type]
        drive=drive,  # type: ignore[arg-type]
        name="spot rig",
        fit={"iou": [0.97, 0.98], "note": "seeded"},
    )
    validate_rig(rig)
    return rig


def _close(a, b, path="") -> None:
    """Nested equality of to_dict() values, floats to 1e-12 relative."""
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _close(x, y, f"{path}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert a == pytest.approx(b, rel=1e-12, abs=1e-15), path
    else:
        assert a == b, path


@pytest.mark.parametrize("drive, interpolation", [("light", "linear"), ("light", "spherical-gaussian"),
                                                   ("frame", "linear")])
def test_usd_round_trip_evaluates_identically(tmp_path, spot, drive, interpolation):
    from shadingrig.render import shading_field

    rig = make_rig(spot, drive, interpolation=interpolation)
    (path,) = export_rig(rig, "usd", tmp_path / "out")
    assert path.name == "spot_rig.usda"
    back = read_usd_rig(path)
    _close(rig.to_dict(), back.to_dict())
    assert back.mesh_path == rig.mesh_path
    assert back.interpolation == interpolation and back == rig.replace(mesh_path=back.mesh_path)

    rng = np.random.default_rng(7)
    idx = rng.choice(len(spot.vertices), 400, replace=False)
    p = spot.vertices[idx] + 0.01 * rng.normal(size=(400, 3))
    n = spot.normals[idx]
    lights = [LIGHTS[0], unit([0.0, 1.0, 0.6]), unit([-0.5, 0.1, 0.9]), unit(rng.normal(size=3)), unit([0.0, -1.0, -0.3])]
    frames = [None] if drive == "light" else [0.0, 3.0, 6.2, 10.0, 13.5, 17.0, 30.0]
    for L in lights:
        for f in frames:
            a = shading_field(rig, p, n, L, frame=f)
            b = shading_field(back, p, n, L, frame=f)
            np.testing.assert_array_equal(a, b)
            assert np.ptp(a) > 0.5  # a field with structure, not a constant


@pytest.mark.parametrize("drive", ["light", "frame"])
def test_usd_stage_layout(tmp_path, spot, drive):
    rig = make_rig(spot, drive, up="Z")
    (path,) = export_rig(rig, "usd", tmp_path)
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    root = stage.GetDefaultPrim()
    assert root.GetPath() == "/spot_rig" and root.GetTypeName() == "Xform"
    assert root.GetAttribute("shadingRig:up").Get() == "Z"
    assert tuple(root.GetAttribute("shadingRig:pivot").Get()) == pytest.approx(rig.pivot)
    assert root.GetAttribute("shadingRig:toon:highlightThreshold").Get() == 0.6
    assert not root.GetAttribute("shadingRig:toon:outlineThreshold").HasAuthoredValue()  # null = off
    assert root.GetAttribute("shadingRig:interpolation").Get() == "linear"
    assert root.GetAttribute("shadingRig:version").Get() == 2
    assert not root.HasAttribute("shadingRig:kappa")  # κ belongs to the spherical-Gaussian blend only
    sg = Usd.Stage.Open(str(export_rig(make_rig(spot, drive, interpolation="spherical-gaussian"), "usd", tmp_path / "sg")[0]))
    sg_root = sg.GetDefaultPrim()
    assert sg_root.GetAttribute("shadingRig:interpolation").Get() == "spherical-gaussian"
    assert sg_root.GetAttribute("shadingRig:kappa").Get() == kappa_for_keys(np.asarray(LIGHTS))

    mesh = UsdGeom.Mesh(root.GetChild("Mesh"))
    assert len(mesh.GetPointsAttr().Get()) == len(spot.vertices)
    assert list(mesh.GetFaceVertexCountsAttr().Get()) == [3] * len(spot.faces)
    assert np.array_equal(np.asarray(mesh.GetFaceVertexIndicesAttr().Get()), spot.faces.reshape(-1))
    assert mesh.GetNormalsInterpolation() == UsdGeom.Tokens.vertex
    np.testing.assert_allclose(np.asarray(mesh.GetNormalsAttr().Get()), spot.normals, atol=1e-6)
    assert mesh.GetSubdivisionSchemeAttr().Get() == UsdGeom.Tokens.none

    edits = root.GetChild("Edits").GetChildren()
    assert [e.GetName() for e in edits] == ["edit_0", "edit_0_2", "_9_lives", "cheek_L"]
    assert [e.GetAttribute("shadingRig:name").Get() for e in edits] == NAMES
    for prim, e in zip(edits, rig.edits):
        assert prim.GetTypeName() == "Xform"
        op = UsdGeom.Xform(prim).GetOrderedXformOps()[0]
        assert op.GetOpName() == "xformOp:translate"
        assert prim.GetAttribute("shadingRig:projection").Get() == e.projection
        if drive == "light":
            assert tuple(op.Get()) == e.keys[0].position
            assert list(prim.GetAttribute("shadingRig:gain").Get()) == [k.gain for k in e.keys]
            assert list(prim.GetAttribute("shadingRig:normalSmoothing").Get()) == [k.normal_smoothing for k in e.keys]
            assert [tuple(v) for v in prim.GetAttribute("shadingRig:keyLights").Get()] == [k.light for k in e.keys]
            assert [tuple(v) for v in prim.GetAttribute("shadingRig:keyPositions").Get()] == [k.position for k in e.keys]
        else:
            assert sorted(op.GetTimeSamples()) == sorted(k.frame for k in e.keys)
            # USD's linear time-sample interpolation is the rig's frame blend
            for f in [0.0, 4.5, 9.9, 12.0, 16.9, 40.0]:
                want = edit_at_frame(e, f)
                np.testing.assert_allclose(op.Get(Usd.TimeCode(f)), want["position"], rtol=1e-12)
                for attr, name in [("gain", "gain"), ("normalSmoothing", "normal_smoothing"), ("size", "size")]:
                    got = prim.GetAttribute(f"shadingRig:{attr}").Get(Usd.TimeCode(f))
                    assert got == pytest.approx(float(want[name]), rel=1e-12), (attr, f)
    assert edits[0].GetAttribute("shadingRig:locked").Get() is True
    assert edits[2].HasAttribute("shadingRig:pivot") and not edits[0].HasAttribute("shadingRig:pivot")


def test_usd_from_the_version_1_exporter_reads_as_spherical_gaussian(tmp_path, spot):
    """A stage written before MODEL.md version 2 (version 1, no interpolation attribute) plays its κ blend."""
    rig = make_rig(spot, "light", interpolation="spherical-gaussian")
    (path,) = export_rig(rig, "usd", tmp_path)
    stage = Usd.Stage.Open(str(path))
    root = stage.GetDefaultPrim()
    root.RemoveProperty("shadingRig:interpolation")
    root.GetAttribute("shadingRig:version").Set(1)
    old = tmp_path / "old.usda"
    stage.GetRootLayer().Export(str(old))
    assert "shadingRig:interpolation" not in old.read_text()
    back = read_usd_rig(old)
    assert back.interpolation == "spherical-gaussian" and back.kappa == rig.kappa
    _close(rig.to_dict(), back.to_dict())
    # without its κ too (a hand-made stage): MODEL.md's default 10
    root.RemoveProperty("shadingRig:kappa")
    stage.GetRootLayer().Export(str(old))
    assert read_usd_rig(old).kappa == 10.0
    # a version 1 stage cannot say "linear"; an unknown kind or version is refused by name
    root.CreateAttribute("shadingRig:interpolation", pxr.Sdf.ValueTypeNames.Token, custom=True).Set("linear")
    stage.GetRootLayer().Export(str(old))
    with pytest.raises(Exception, match="version 2 rule"):
        read_usd_rig(old)
    root.GetAttribute("shadingRig:interpolation").Set("cubic")
    root.GetAttribute("shadingRig:version").Set(2)
    stage.GetRootLayer().Export(str(old))
    with pytest.raises(Exception, match="'cubic' is unknown"):
        read_usd_rig(old)
    root.GetAttribute("shadingRig:version").Set(3)
    stage.GetRootLayer().Export(str(old))
    with pytest.raises(Exception, match="version 3 is not supported"):
        read_usd_rig(old)


def test_usd_linear_rig_with_keys_too_far_apart_is_refused(tmp_path, spot):
    rig = make_rig(spot, "light", interpolation="spherical-gaussian")
    e0 = rig.edits[0]
    wide = (unit([1.0, 0.0, 0.0]), unit([-1.0, 0.0, 0.0]))  # opposite: no mean direction to blend about
    e0 = e0.replace(keys=tuple(k.replace(light=L) for k, L in zip(e0.keys, wide)))
    (path,) = export_rig(rig.replace(edits=(e0,)), "usd", tmp_path)  # fine under the spherical-Gaussian blend
    assert read_usd_rig(path).interpolation == "spherical-gaussian"
    stage = Usd.Stage.Open(str(path))
    stage.GetDefaultPrim().GetAttribute("shadingRig:interpolation").Set("linear")
    stage.GetRootLayer().Save()
    with pytest.raises(Exception, match=r"edits\[0\]\.keys: key lights spread \d+° from their mean direction"):
        read_usd_rig(path)


def test_usd_without_mesh_and_errors(tmp_path):
    rig = Rig(
        edits=(Edit("e", (Key(light=(0.0, 1.0, 0.0), position=(0.0, 0.0, 2.0)),)),),
        pivot=(0.0, 0.0, 0.0),
    )
    (path,) = export_rig(rig, "usd", tmp_path)
    assert path.name == "rig.usda"
    stage = Usd.Stage.Open(str(path))
    assert not stage.GetPrimAtPath("/rig/Mesh")
    back = read_usd_rig(path)
    _close(rig.to_dict(), back.to_dict())
    with pytest.raises(Exception, match="unknown option"):
        export_rig(rig, "usd", tmp_path, colour="red")
    other = tmp_path / "other.usda"
    s = Usd.Stage.CreateNew(str(other))
    s.SetDefaultPrim(UsdGeom.Xform.Define(s, "/x").GetPrim())
    s.Save()
    with pytest.raises(Exception, match="not a Shading Rig stage"):
        read_usd_rig(other)
    assert math.isfinite(rig.kappa)
