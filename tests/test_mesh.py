"""load_mesh / mesh_from_arrays: formats, MODEL.md's vertex-normal rule, and every user error."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
import trimesh

from shadingrig.render import Mesh, load_mesh, mesh_from_arrays
from shadingrig.rigs._mesh import angle_weighted_normals, merge_by_position
from shadingrig.rigs import ShadingRigError


MESHES = Path(__file__).resolve().parent.parent / "examples" / "meshes"


def _file_normals(path) -> np.ndarray:
    vn = np.array([[float(x) for x in line.split()[1:4]] for line in open(path) if line.startswith("vn ")])
    return vn / np.linalg.norm(vn, axis=1, keepdims=True)


def _position_groups(mesh: Mesh) -> list[np.ndarray]:
    """Vertex indices of each position that has more than one copy."""
    label = merge_by_position(mesh.vertices, 1e-9 * mesh.diagonal)
    order = np.argsort(label, kind="stable")
    groups = np.split(order, np.flatnonzero(np.diff(label[order])) + 1)
    return [g for g in groups if len(g) > 1]


def _max_angle_deg(n: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((n @ n.T).min(), -1, 1))))


# ---- the bundled meshes ---------------------------------------------------------------


def test_suzanne_keeps_its_own_normals(suzanne):
    assert suzanne.normals_from_file
    assert suzanne.faces.shape == (968, 3)  # 500 OBJ faces, quads triangulated
    assert suzanne.vertices.shape == (507, 3)
    np.testing.assert_allclose(suzanne.normals, _file_normals(MESHES / "suzanne.obj"), atol=1e-12)
    # the artist's normals are not what we would compute: keeping them matters
    computed = angle_weighted_normals(suzanne.vertices, suzanne.faces)
    assert np.degrees(np.arccos(np.clip(np.sum(computed * suzanne.normals, 1), -1, 1))).max() > 30


def test_spot_seam_copies_share_one_normal(spot):
    """Spot's UV seams split vertices; normals are merged by position, so seams do not show."""
    assert not spot.normals_from_file
    assert spot.vertices.shape == (3225, 3) and spot.faces.shape == (5856, 3)
    groups = _position_groups(spot)
    assert len(groups) > 100  # 3,225 vertices at 2,930 positions
    per_split_vertex = trimesh.Trimesh(spot.vertices, spot.faces, process=False).vertex_normals
    worst_split = max(_max_angle_deg(per_split_vertex[g]) for g in groups)
    worst_ours = max(np.abs(spot.normals[g] - spot.normals[g[0]]).max() for g in groups)
    assert worst_split > 30  # measured 67.8 degrees: a visible crease in toon shading
    assert worst_ours < 1e-6  # measured 0 (bit-identical)


def test_computed_normals_are_angle_weighted(spot):
    """Same as trimesh's angle-weighted normals on a copy merged by position."""
    merged = trimesh.Trimesh(spot.vertices, spot.faces, process=False)
    merged.merge_vertices(merge_tex=True, merge_norm=True)
    index = {tuple(v): i for i, v in enumerate(merged.vertices)}
    ref = merged.vertex_normals[[index[tuple(v)] for v in spot.vertices]]
    np.testing.assert_allclose(spot.normals, ref, atol=1e-9)


def test_mesh_fields(spot):
    assert spot.vertices.dtype == np.float64 and spot.faces.dtype == np.int64 and spot.normals.dtype == np.float64
    np.testing.assert_allclose(np.linalg.norm(spot.normals, axis=1), 1, atol=1e-12)
    assert spot.sha256 == hashlib.sha256((MESHES / "spot.obj").read_bytes()).hexdigest()
    assert spot.bounds.shape == (2, 3)
    np.testing.assert_allclose(spot.bounds, [spot.vertices.min(0), spot.vertices.max(0)])
    np.testing.assert_allclose(spot.centre, spot.bounds.mean(0))
    assert spot.diagonal == pytest.approx(np.linalg.norm(np.ptp(spot.vertices, axis=0)))
    with pytest.raises(ValueError):
        spot.vertices[0, 0] = 1.0  # read-only
    assert "spot.obj" in repr(spot)


# ---- other formats: round trips through trimesh's exporters ---------------------------


@pytest.mark.parametrize("fmt", ["ply", "glb"])
def test_round_trip_keeps_normals(tmp_path, suzanne, fmt):
    tm = trimesh.Trimesh(suzanne.vertices, suzanne.faces, vertex_normals=suzanne.normals, process=False)
    path = tmp_path / f"suzanne.{fmt}"
    tm.export(path)
    m = load_mesh(path)
    assert m.normals_from_file
    # compare per face corner: loaders may reorder vertices, never faces
    np.testing.assert_allclose(m.vertices[m.faces], suzanne.vertices[suzanne.faces], atol=1e-6)
    np.testing.assert_allclose(m.normals[m.faces], suzanne.normals[suzanne.faces], atol=1e-6)


@pytest.mark.parametrize("name", ["spot", "suzanne"])
def test_round_trip_stl_merges_by_position(tmp_path, request, name):
    """STL is a triangle soup without normals: merged by position, it shades smooth."""
    mesh = request.getfixturevalue(name)
    path = tmp_path / f"{name}.stl"
    trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(path)
    m = load_mesh(path)
    assert not m.normals_from_file and len(m.vertices) == 3 * len(mesh.faces)
    expected = angle_weighted_normals(mesh.vertices, mesh.faces)
    np.testing.assert_allclose(m.normals[m.faces], expected[mesh.faces], atol=1e-5)


def test_glb_scene_applies_node_transforms(tmp_path, spot):
    rot = trimesh.transformations.rotation_matrix(0.7, [0, 1, 0])
    rot[:3, 3] = [1.0, 2.0, 3.0]
    scene = trimesh.Scene()
    scene.add_geometry(trimesh.Trimesh(spot.vertices, spot.faces, vertex_normals=spot.normals, process=False), transform=rot)
    path = tmp_path / "moved.glb"
    scene.export(path)
    m = load_mesh(path)
    assert m.normals_from_file
    np.testing.assert_allclose(m.vertices[m.faces], spot.vertices[spot.faces] @ rot[:3, :3].T + rot[:3, 3], atol=1e-5)
    np.testing.assert_allclose(m.normals[m.faces], spot.normals[spot.faces] @ rot[:3, :3].T, atol=1e-6)

    scene.add_geometry(trimesh.creation.box(extents=(0.5, 0.5, 0.5)))  # a second node
    scene.export(path)
    assert len(load_mesh(path).faces) == len(spot.faces) + 12


def test_multiple_objects_in_obj_are_merged(tmp_path):
    path = tmp_path / "two.obj"
    path.write_text(
        "o a\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
        "o b\nv 0 0 1\nv 1 0 1\nv 0 1 1\nf 4 5 6\n"
    )
    m = load_mesh(path)
    assert len(m.faces) == 2
    np.testing.assert_allclose(m.normals, np.tile([0, 0, 1.0], (6, 1)))


# ---- errors ---------------------------------------------------------------------------


def _raises(path, *words):
    with pytest.raises(ShadingRigError) as e:
        load_mesh(path)
    msg = str(e.value)
    assert str(path) in msg and "\n" not in msg
    for w in words:
        assert w in msg
    return msg


def test_missing_file(tmp_path):
    _raises(tmp_path / "nope.obj", "does not exist")
    _raises(tmp_path, "is a folder, not a mesh file")


def test_unknown_format(tmp_path):
    p = tmp_path / "mesh.xyz"
    p.write_text("0 0 0\n")
    _raises(p, "unknown mesh format", ".obj", ".glb")
    q = tmp_path / "mesh"
    q.write_text("v 0 0 0\n")
    _raises(q, "no extension")


@pytest.mark.parametrize("ext", ["glb", "ply", "stl"])
def test_unreadable_file(tmp_path, ext):
    p = tmp_path / f"broken.{ext}"
    p.write_bytes(b"\x00\x01garbage, not a mesh\xff" * 3)
    _raises(p)


UNSHADEABLE_OBJS: dict[str, tuple[str, str]] = {
    "points": ("v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no faces"),
    "empty": ("# nothing\n", "no faces"),
    "nan": ("v 0 0 0\nv 1 0 0\nv 0 nan 0\nv 1 1 0\nf 1 2 4\nf 1 4 3\n", "not finite"),
    "inf": ("v 0 0 0\nv 1 0 0\nv 0 inf 0\nf 1 2 3\n", "not finite"),
    "flat": ("v 0 0 0\nv 1 1 1\nv 2 2 2\nv 3 0 0\nf 1 2 3\nf 1 1 4\n", "degenerate"),
}
"""OBJ files with nothing to shade (no faces, non-finite vertices, only degenerate faces) and a word of the message."""


@pytest.mark.parametrize("name", UNSHADEABLE_OBJS)
def test_a_mesh_with_nothing_to_shade_is_refused_by_name(tmp_path, name):
    text, word = UNSHADEABLE_OBJS[name]
    p = tmp_path / f"{name}.obj"
    p.write_text(text)
    _raises(p, word)


def test_degenerate_faces_among_good_ones_are_dropped(tmp_path):
    p = tmp_path / "some.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\nf 2 2 3\n")
    m = load_mesh(p)
    np.testing.assert_array_equal(m.faces, [[0, 1, 2]])
    assert np.all(np.isfinite(m.normals))
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1)


# ---- mesh_from_arrays -------------------------------------------------------------------


def test_mesh_from_arrays():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    m = mesh_from_arrays(v, f, name="tetra")
    assert m.path == "tetra" and not m.normals_from_file and len(m.sha256) == 64
    # outward normals at the corner at the origin: towards −(1, 1, 1)
    np.testing.assert_allclose(m.normals[0], -np.ones(3) / np.sqrt(3), atol=1e-12)
    given = mesh_from_arrays(v, f, normals=2 * np.tile([0.0, 0.0, 1.0], (4, 1)))
    assert given.normals_from_file
    np.testing.assert_allclose(given.normals, np.tile([0.0, 0.0, 1.0], (4, 1)))
    # a zero normal means the normals are not given for every vertex: computed instead
    partial = mesh_from_arrays(v, f, normals=np.array([[0, 0, 1.0], [0, 0, 0], [0, 0, 1], [0, 0, 1]]))
    assert not partial.normals_from_file
    assert mesh_from_arrays(v, f).sha256 == m.sha256


def test_mesh_from_arrays_errors():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=np.float64)
    with pytest.raises(ShadingRigError, match="refers to vertex 3"):
        mesh_from_arrays(v, np.array([[0, 1, 3]]), name="bad")
    with pytest.raises(ShadingRigError, match="bad: .*not finite"):
        mesh_from_arrays(np.array([[0, 0, 0], [1, 0, 0], [0, np.inf, 0]]), np.array([[0, 1, 2]]), name="bad")
    with pytest.raises(ShadingRigError, match="no faces"):
        mesh_from_arrays(v, np.zeros((0, 3), dtype=np.int64), name="bad")


def test_an_obj_in_latin_1_or_utf_8_reads_alike(tmp_path, spot):
    """A valid OBJ with one Latin-1 comment was refused with "No module named 'charset_normalizer'"."""
    src = (MESHES / "spot.obj").read_bytes()
    for name, head in (("latin1.obj", "# café crème\n".encode("latin-1")), ("utf8.obj", "# café ✓\n".encode("utf-8"))):
        (tmp_path / name).write_bytes(head + src)
        m = load_mesh(tmp_path / name)
        assert np.array_equal(m.vertices, spot.vertices) and np.array_equal(m.faces, spot.faces), name


def test_a_garbage_obj_is_a_named_error(tmp_path):
    p = tmp_path / "garbage.obj"
    p.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    with pytest.raises(ShadingRigError, match=str(p)):
        load_mesh(p)
