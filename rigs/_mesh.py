"""Triangle meshes in rig space, and their vertex normals (MODEL.md, "Spaces and inputs").

A :class:`Mesh` is what every later stage sees: float64 vertices, int64
triangles, unit vertex normals, and where it came from (path and SHA-256 of
the file's bytes, so that a rig or a fit can say which mesh it was made on).

Vertex normals follow MODEL.md:

- the file's own, where it gives one (finite, non-zero) for every vertex;
  artists edit normals to shape toon shadows, so they are kept as they are
  (only renormalised);
- otherwise the angle-weighted mean of the unit face normals around each
  vertex *position*: vertices are merged by position first, so the copies
  that a UV seam (or a flat-shaded STL) splits off one position all get the
  same normal, and seams do not show in the shading::

      n(x) = normalize( Σ_{corners c at position x} α_c · n_f(c) )

  with ``α_c`` the corner's interior angle in radians and ``n_f`` the unit
  normal ``normalize((v1 − v0) × (v2 − v0))`` of its face.
"""

from __future__ import annotations

import hashlib
import io
import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
from jaxtyping import Float, Int

from ._errors import ShadingRigError, why_not_a_file
from ._rig import file_sha256

MESH_FORMATS: tuple[str, ...] = ("obj", "ply", "stl", "glb", "gltf")
"""File extensions :func:`load_mesh` reads (through trimesh)."""

_DEGENERATE = 1e-12
"""A face is degenerate where ``|(v1 − v0) × (v2 − v0)| ≤ _DEGENERATE · diagonal²``."""

_MERGE = 1e-9
"""Vertices closer than ``_MERGE · diagonal`` (per coordinate) share a position."""


@dataclass(frozen=True, eq=False, repr=False)
class Mesh:
    """A triangle mesh in rig space (mesh units), ready for the G-buffer.

    **Fields:**

    - ``vertices``: ``(V, 3)`` float64 positions.
    - ``faces``: ``(F, 3)`` int64 vertex indices, counter-clockwise seen from
      outside; no degenerate (zero-area) faces.
    - ``normals``: ``(V, 3)`` float64 unit vertex normals (see the module doc).
    - ``path``: the file it was read from, or a name for meshes built from arrays.
    - ``sha256``: hex digest of the file's bytes (of the arrays' bytes for
      :func:`mesh_from_arrays`).
    - ``normals_from_file``: whether ``normals`` are the file's own.

    Arrays are read-only. Equality is identity (``eq=False``), so a mesh can key
    caches of acceleration structures.
    """

    vertices: Float[np.ndarray, "V 3"]
    faces: Int[np.ndarray, "F 3"]
    normals: Float[np.ndarray, "V 3"]
    path: str
    sha256: str
    normals_from_file: bool = False

    def __repr__(self) -> str:
        return (
            f"Mesh({self.path!r}, {len(self.vertices)} vertices, {len(self.faces)} faces, "
            f"normals {'from file' if self.normals_from_file else 'computed'})"
        )

    @cached_property
    def bounds(self) -> Float[np.ndarray, "2 3"]:
        """``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` of the vertices the faces use, mesh units."""
        used = self.vertices[np.unique(self.faces)]
        b = np.stack([used.min(axis=0), used.max(axis=0)])
        b.setflags(write=False)
        return b

    @property
    def centre(self) -> Float[np.ndarray, "3"]:
        """Bounding-box centre ``(min + max) / 2``, mesh units (the rig's default pivot)."""
        return self.bounds.mean(axis=0)

    @property
    def diagonal(self) -> float:
        """Bounding-box diagonal length ``|max − min|``, mesh units (the default edit radius)."""
        return float(np.linalg.norm(self.bounds[1] - self.bounds[0]))

    @cached_property
    def face_normals(self) -> Float[np.ndarray, "F 3"]:
        """Unit geometric normals ``normalize((v1 − v0) × (v2 − v0))`` of the faces."""
        n = _unit(_face_cross(self.vertices, self.faces))
        n.setflags(write=False)
        return n


def _unit(v: Float[np.ndarray, "N 3"]) -> Float[np.ndarray, "N 3"]:
    """Rows of ``v`` divided by their length; zero rows stay zero."""
    length = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, length, out=np.zeros_like(v), where=length > 0)


def _face_cross(vertices: Float[np.ndarray, "V 3"], faces: Int[np.ndarray, "F 3"]) -> Float[np.ndarray, "F 3"]:
    """``(v1 − v0) × (v2 − v0)`` per face: twice the area times the unit normal."""
    tri = vertices[faces]
    return np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])


def _bbox_diagonal(vertices: Float[np.ndarray, "V 3"]) -> float:
    return float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0))) if len(vertices) else 0.0


def merge_by_position(vertices: Float[np.ndarray, "V 3"], tolerance: float) -> Int[np.ndarray, "V"]:
    """Label each vertex with the index of its position class.

    Positions are snapped to a grid of ``tolerance`` (mesh units) and compared
    exactly, so copies of one position (UV seams, flat-shaded STL corners) share
    a label.

    **Returns:** ``(V,)`` int64 labels in ``[0, number of distinct positions)``.
    """
    if len(vertices) == 0:
        return np.zeros(0, dtype=np.int64)
    key = np.round(vertices / tolerance) if tolerance > 0 else vertices
    _, inverse = np.unique(key, axis=0, return_inverse=True)
    return inverse.reshape(-1).astype(np.int64)


def angle_weighted_normals(
    vertices: Float[np.ndarray, "V 3"],
    faces: Int[np.ndarray, "F 3"],
    merge_tolerance: float | None = None,
) -> Float[np.ndarray, "V 3"]:
    """Vertex normals as the angle-weighted mean of face normals around each *position*.

    ``n(x) = normalize(Σ_c α_c n_f(c))`` over every face corner ``c`` whose
    vertex lies at position ``x`` (within ``merge_tolerance``, default
    ``1e-9 · diagonal``); ``α_c`` is the corner angle in radians, computed as
    ``atan2(|e1 × e2|, e1 · e2)``. Copies of one position get bit-identical
    normals. A vertex no face uses, or whose weighted sum vanishes, gets the
    normal of the last face that uses its position, else ``(0, 1, 0)``.

    **Arguments:** ``vertices (V, 3)`` float64, ``faces (F, 3)`` int64.

    **Returns:** ``(V, 3)`` float64 unit normals.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if merge_tolerance is None:
        merge_tolerance = _MERGE * _bbox_diagonal(vertices)
    label = merge_by_position(vertices, merge_tolerance)
    n_pos = int(label.max()) + 1 if len(label) else 0
    tri = vertices[faces]  # (F, 3 corners, 3)
    face_n = _unit(_face_cross(vertices, faces))
    acc = np.zeros((n_pos, 3))
    fallback = np.tile(np.array([0.0, 1.0, 0.0]), (n_pos, 1))
    for k in range(3):
        e1 = tri[:, (k + 1) % 3] - tri[:, k]
        e2 = tri[:, (k + 2) % 3] - tri[:, k]
        angle = np.arctan2(np.linalg.norm(np.cross(e1, e2), axis=1), np.einsum("ij,ij->i", e1, e2))
        pos = label[faces[:, k]]
        np.add.at(acc, pos, angle[:, None] * face_n)
        fallback[pos] = face_n
    length = np.linalg.norm(acc, axis=1, keepdims=True)
    ok = length[:, 0] > 1e-12
    per_pos = np.where(ok[:, None], acc / np.where(ok, length[:, 0], 1.0)[:, None], fallback)
    return per_pos[label]


def _build(
    vertices: np.ndarray,
    faces: np.ndarray,
    normals: np.ndarray | None,
    name: str,
    sha256: str,
) -> Mesh:
    """Validate arrays, drop degenerate faces, choose the normals, freeze."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ShadingRigError(f"{name}: vertices must have shape (V, 3), got {vertices.shape}")
    if faces.size == 0:
        raise ShadingRigError(f"{name}: the mesh has no faces (triangles); export it as a triangle mesh")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ShadingRigError(f"{name}: faces must have shape (F, 3) (triangles), got {faces.shape}")
    if not np.issubdtype(faces.dtype, np.integer):
        raise ShadingRigError(f"{name}: faces must be integer vertex indices, got dtype {faces.dtype}")
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ShadingRigError(
            f"{name}: a face refers to vertex {int(faces.max() if faces.max() >= len(vertices) else faces.min())}, "
            f"but there are {len(vertices)} vertices; re-export the mesh"
        )
    if not np.all(np.isfinite(vertices)):
        bad = int(np.argwhere(~np.all(np.isfinite(vertices), axis=1))[0, 0])
        raise ShadingRigError(
            f"{name}: vertex {bad} is not finite ({vertices[bad].tolist()}); fix or remove the NaN/inf vertices"
        )
    diagonal = _bbox_diagonal(vertices[np.unique(faces)])
    area2 = np.linalg.norm(_face_cross(vertices, faces), axis=1)
    good = area2 > _DEGENERATE * diagonal**2
    if not np.any(good):
        raise ShadingRigError(
            f"{name}: all {len(faces)} faces are degenerate (zero area); the mesh has no surface to render"
        )
    faces = faces[good]

    from_file = False
    if normals is not None:
        normals = np.asarray(normals, dtype=np.float64)
        if normals.shape != vertices.shape:
            raise ShadingRigError(f"{name}: normals must have shape {vertices.shape}, got {normals.shape}")
        length = np.linalg.norm(normals, axis=1)
        if np.all(np.isfinite(length)) and np.all(length > 1e-12):
            normals = normals / length[:, None]
            from_file = True
        else:
            normals = None  # not "one for every vertex": compute them all
    if normals is None:
        normals = angle_weighted_normals(vertices, faces, _MERGE * diagonal)

    for a in (vertices, faces, normals):
        a.setflags(write=False)
    return Mesh(vertices=vertices, faces=faces, normals=normals, path=name, sha256=sha256, normals_from_file=from_file)


def mesh_from_arrays(
    vertices: Float[np.ndarray, "V 3"],
    faces: Int[np.ndarray, "F 3"],
    normals: Float[np.ndarray, "V 3"] | None = None,
    name: str = "<arrays>",
) -> Mesh:
    """A :class:`Mesh` from arrays (tests, the fitter), with :func:`load_mesh`'s rules.

    **Arguments:** ``vertices (V, 3)`` mesh units; ``faces (F, 3)`` integer
    indices; ``normals (V, 3)`` or ``None`` to compute them (angle-weighted,
    merged by position); ``name`` stands in for the path in messages.

    **Returns:** a :class:`Mesh` whose ``sha256`` digests the vertex, face and
    (if given) normal bytes. Raises ``ShadingRigError`` as :func:`load_mesh` does.
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces)
    h = hashlib.sha256(v.tobytes())
    h.update(np.ascontiguousarray(f, dtype=np.int64).tobytes() if np.issubdtype(f.dtype, np.integer) else f.tobytes())
    if normals is not None:
        h.update(np.ascontiguousarray(normals, dtype=np.float64).tobytes())
    return _build(v, f, normals, name, h.hexdigest())


def _cached_normals(geometry) -> np.ndarray | None:
    """The vertex normals trimesh read from the file, without letting it compute any.

    With ``process=False`` trimesh's loaders hand the file's normals to the
    ``Trimesh`` constructor, which keeps them in its cache; asking for
    ``vertex_normals`` when the file had none would compute trimesh's own.
    """
    cache = geometry._cache
    if "vertex_normals" not in cache:
        return None
    n = np.asarray(cache["vertex_normals"], dtype=np.float64)
    return n if n.shape == geometry.vertices.shape else None


def _merge_scene(scene, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Concatenate a trimesh Scene's triangle meshes with their node transforms applied.

    Positions go through the 4×4 world matrix ``M``; normals through the
    inverse transpose of its 3×3 part, renormalised; where ``det M < 0`` the
    winding is reversed so faces keep facing out. Normals are kept only if
    every part has them.
    """
    import trimesh

    vs, fs, ns = [], [], []
    offset = 0
    for node in scene.graph.nodes_geometry:
        matrix, geom_name = scene.graph[node]
        geom = scene.geometry.get(geom_name)
        if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
            continue
        m = np.asarray(matrix, dtype=np.float64)
        v = np.asarray(geom.vertices, dtype=np.float64) @ m[:3, :3].T + m[:3, 3]
        f = np.asarray(geom.faces, dtype=np.int64)
        if np.linalg.det(m[:3, :3]) < 0:
            f = f[:, ::-1]
        n = _cached_normals(geom)
        if n is not None:
            try:
                n = n @ np.linalg.inv(m[:3, :3])  # (M^-T n^T)^T
            except np.linalg.LinAlgError:
                n = None
        vs.append(v)
        fs.append(f + offset)
        ns.append(n)
        offset += len(v)
    if not vs:
        raise ShadingRigError(f"{name}: the file holds no triangle mesh (no faces); export it as a triangle mesh")
    normals = np.concatenate(ns) if all(n is not None for n in ns) else None
    return np.concatenate(vs), np.concatenate(fs), normals


def load_mesh(path: str | os.PathLike) -> Mesh:
    """Read a triangle mesh (OBJ, PLY, STL, GLB/GLTF) into rig space, through trimesh.

    The file is read with ``process=False`` (trimesh neither merges vertices
    nor recomputes normals); polygons are triangulated by the loader; a scene
    (glTF, multi-object OBJ) is merged into one mesh with each node's transform
    applied. Degenerate faces are dropped; normals follow MODEL.md (the
    file's own if it gives one for every vertex, else angle-weighted around
    each position).

    **Arguments:** ``path`` to the mesh file.

    **Returns:** a :class:`Mesh` with ``sha256`` of the file's bytes.

    Raises ``ShadingRigError`` naming the file when it is missing, not a
    format listed in ``MESH_FORMATS``, unreadable, has no faces, has NaN/inf
    vertices, or only degenerate faces.
    """
    p = Path(path)
    name = str(path)
    if not p.is_file():
        raise ShadingRigError(f"{name}: the mesh file {why_not_a_file(p, 'a mesh file')}; check the path")
    ext = p.suffix.lower().lstrip(".")
    if ext not in MESH_FORMATS:
        raise ShadingRigError(
            f"{name}: unknown mesh format {p.suffix or '(no extension)'!r}; "
            f"use one of {', '.join('.' + e for e in MESH_FORMATS)}"
        )
    sha = file_sha256(p)
    import trimesh

    try:
        if ext == "obj":
            # OBJ is text: read it as UTF-8, else Latin-1 (every byte is a character), so a comment in another
            # encoding is no error and trimesh never guesses the encoding (its guess needs charset_normalizer)
            raw = p.read_bytes()
            try:
                raw.decode("utf-8")
            except UnicodeDecodeError:
                raw = raw.decode("latin-1").encode("utf-8")
            loaded = trimesh.load(io.BytesIO(raw), file_type=ext, process=False,
                                  resolver=trimesh.resolvers.FilePathResolver(str(p)))
        else:
            loaded = trimesh.load(str(p), file_type=ext, process=False)
    except ShadingRigError:
        raise
    except Exception as e:  # trimesh raises many types on a bad file
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ShadingRigError(f"{name}: cannot read the file as {ext.upper()} ({msg}); re-export it") from None
    if isinstance(loaded, trimesh.Trimesh):
        vertices, faces, normals = loaded.vertices, loaded.faces, _cached_normals(loaded)
    elif isinstance(loaded, trimesh.Scene):
        vertices, faces, normals = _merge_scene(loaded, name)
    else:
        raise ShadingRigError(
            f"{name}: the file holds a {type(loaded).__name__} with no faces, not a triangle mesh; "
            "export faces, not points or lines"
        )
    return _build(np.asarray(vertices), np.asarray(faces), normals, name, sha)
