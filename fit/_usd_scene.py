"""One frame of a shot read from a USD stage: the posed mesh, the rig space, the camera and the light, in world space.

A shot exported from Maya, Houdini or Blender holds the character either as a point cache (the mesh's
``points`` time-sampled) or as a UsdSkel skinned mesh (``SkelBindingAPI``, bound to a ``Skeleton``
with a ``SkelAnimation``). :func:`read_usd_frame` reads one time code of it with usd-core (``pxr``):

- the mesh's points at the time code in WORLD space. A point cache: ``points(t)`` times the prim's
  local-to-world ``M(t)``. A skinned mesh: usd-core's own skinning (``UsdSkel.SkinningQuery.
  ComputeSkinnedPoints``, after its blend shapes, ``UsdSkel.BlendShapeQuery.ComputeDeformedPoints``,
  where it has any) gives the points in skeleton space, taken to the world by the skeleton's
  local-to-world; as UsdSkel specifies, the skinned prim's own transform plays no part (a mesh with
  blend shapes and no joint influences stays in its own space, under its own local-to-world).
- its triangles: each polygon of ``faceVertexCounts`` / ``faceVertexIndices`` fanned from its first
  vertex, ``(v0, v_k, v_k+1)``, in the order the polygons are listed; polygons named by ``holeIndices``
  and those of fewer than three vertices are left out; a ``leftHanded`` mesh has each triangle
  reversed, so every triangle is counter-clockwise seen from outside (shadingrig's convention).
- the rig space's local-to-world ``R(t)``: an Xformable prim's (its own local space), or, for a UsdSkel
  joint ``SKELETON:joint/path``, the space of the REST mesh that joint carries: the joint's skinning
  transform (``SkeletonQuery.ComputeSkinningTransforms``: its skeleton-space transform at ``t`` times
  the inverse of its ``bindTransforms`` entry) after the mesh's ``geomBindTransform`` (where the mesh
  is skinned by that skeleton; else the identity), followed by the skeleton prim's local-to-world. In
  UsdSkel's words a point weighted fully to the joint goes ``world = skelLocalToWorld · skinXf ·
  geomBind · p``, so ``R(t) = skelLocalToWorld · skinXf(t) · geomBind`` takes the mesh's rest points
  ``p`` to where the skinned mesh has them: at the bind pose ``R = skelLocalToWorld · geomBind``,
  whatever way the DCC orients its joints (the convention shared with the Blender add-on and the
  Maya exporter; docs/shots.md).
- a camera (``UsdGeom.Camera.GetCamera(t)``, a ``Gf.Camera``) as a shadingrig camera dict in world
  space, and a ``UsdLux.DistantLight``'s direction towards the light.

Conventions. usd-core's ``Gf.Matrix4d`` acts on ROW vectors, ``p' = p M`` (translation in the last
row); this module returns matrices for COLUMN vectors, ``p' = R p`` (translation in the last column),
the transpose, as ``shadingrig.rigs.Pose`` takes them. Lengths are the stage's scene units (its
``metersPerUnit`` is not applied). Time codes are the stage's own (frames for a DCC's export).

Errors a user can cause raise ``ShadingRigError`` with one line naming the file and the prim: a
missing or unreadable file, a missing prim (with up to five prims of the wanted kind whose paths are
nearest), a prim of the wrong type, a time code outside a prim's authored time samples (with the
stage's time code range), a joint the skeleton does not have, a mesh without faces. Opened stages are
kept (four at most) and used again while none of the files they were composed from has changed
(modification time and size).
"""

from __future__ import annotations

import difflib
import math
import os
import re
from collections import OrderedDict
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from jaxtyping import Float, Int

from shadingrig.rigs import ShadingRigError
from shadingrig.rigs.internal import why_not_a_file

__all__ = ["UsdFrame", "read_usd_frame"]

_STAGES_MAX = 4
_STAGES: OrderedDict[str, tuple[Any, tuple[tuple[str, int, int], ...]]] = OrderedDict()
"""Open stages by resolved root path: the stage and (file, mtime_ns, size) of every layer it was composed from."""

_HINTS = 5
_TIME_EPS = 1e-9


@dataclass(frozen=True)
class UsdFrame:
    """One time code of a shot, in world space (the stage's scene units).

    **Fields:**

    - ``vertices``: ``(V, 3)`` float64, the mesh's points at the time code with its local-to-world
      applied (a skinned mesh: skinned by usd-core, then the skeleton's local-to-world).
    - ``faces``: ``(F, 3)`` int64 triangles: polygons fanned from their first vertex in
      ``faceVertexIndices`` order (the same for every time code), counter-clockwise seen from outside.
    - ``normals``: ``(V, 3)`` float64 unit world normals where the mesh authors vertex-interpolated
      normals (``primvars:normals`` before ``normals``) and is not skinned, else ``None``. Normals go
      to the world by the inverse transpose of the local-to-world's 3×3 part.
    - ``rig_to_world``: ``(4, 4)`` float64, the rig-space prim's local-to-world (a joint: its skinning
      transform after the mesh's ``geomBindTransform``, then the skeleton's local-to-world: rig space is
      the mesh's rest-point space) at the time code for COLUMN vectors, ``x_world = R @ [x_rig, 1]``:
      translation in the last column, the transpose of ``Gf.Matrix4d``'s row-vector layout.
    - ``camera``: where a camera prim was given, a shadingrig camera dict in world space:
      ``position``, ``target`` (``position`` + the unit forward, the camera's −Z), ``up`` (its +Y),
      ``projection`` (``"perspective"`` with ``fov``, the vertical field of view in degrees,
      ``2 atan(verticalAperture / (2 focalLength))``; ``"orthographic"`` with ``ortho_height``,
      ``verticalAperture`` in tenths of a scene unit, so ``verticalAperture / 10`` world units),
      ``width`` and ``height`` (pixels, as given). A camera with aperture offsets (lens shift) is refused:
      shadingrig's cameras have none, and reading it without them would misplace every pixel.
    - ``light``: where a light prim was given, the ``(3,)`` unit direction TOWARDS a
      ``UsdLux.DistantLight`` in world space: it shines along its −Z, so this is its +Z axis in world.

    Arrays are read-only.
    """

    vertices: Float[np.ndarray, "V 3"]
    faces: Int[np.ndarray, "F 3"]
    normals: Float[np.ndarray, "V 3"] | None
    rig_to_world: Float[np.ndarray, "4 4"]
    camera: dict[str, Any] | None
    light: Float[np.ndarray, "3"] | None


def read_usd_frame(
    usd_path: Path,
    mesh_prim: str,
    rig_space_prim: str,
    time: float | int,
    *,
    camera_prim: str | None = None,
    light_prim: str | None = None,
    width: int = 512,
    height: int = 512,
) -> UsdFrame:
    """Read the mesh, the rig space, and optionally a camera and a light, at one time code of a USD stage.

    **Arguments:**

    - ``usd_path``: the stage's root layer (``.usd``, ``.usda``, ``.usdc``, ``.usdz``).
    - ``mesh_prim``: the ``UsdGeom.Mesh`` prim path, a point cache or a UsdSkel skinned mesh.
    - ``rig_space_prim``: an Xformable prim path (``/Char/Head``), or a skeleton joint,
      ``SKELETON_PRIM_PATH:joint/path`` (``/Char/Skel:root/neck/head``, the joint's full path as the
      skeleton's ``joints`` lists it): rig space is then the rest space of ``mesh_prim`` carried by
      that joint (the module doc).
    - ``time``: the time code (the stage's units, frames for a DCC export).
    - ``camera_prim``: a ``UsdGeom.Camera`` prim path, or ``None``.
    - ``light_prim``: a ``UsdLux.DistantLight`` prim path, or ``None``.
    - ``width``, ``height``: the camera dict's image size in pixels.

    **Returns:** a :class:`UsdFrame` (see its fields for the conventions).

    Raises ``ShadingRigError`` (one line, naming the file and the prim) where the file is missing or
    unreadable, a prim is missing or of the wrong type, the time code lies outside a prim's authored
    time samples, the joint is not in the skeleton, or the mesh has no faces. usd-core's own errors are
    turned into that one line.
    """
    shown = str(usd_path)
    try:
        from pxr import Tf
    except ImportError:  # pragma: no cover - usd-core is a test dependency
        raise ShadingRigError(f"{shown}: reading a USD shot needs usd-core: pip install 'shadingrig[usd]'") from None

    if isinstance(time, bool) or not math.isfinite(float(time)):
        raise ShadingRigError(f"{shown}: time code {time!r} is not a finite number: give the frame to read")
    t = float(time)
    try:
        stage = _open_stage(Path(usd_path))
        xf = _XformAt(t)
        vertices, faces, normals = _read_mesh(stage, shown, mesh_prim, t, xf)
        rig_to_world = _read_rig_space(stage, shown, rig_space_prim, t, xf, stage.GetPrimAtPath(mesh_prim))
        camera = None if camera_prim is None else _read_camera(stage, shown, camera_prim, t, xf, width, height)
        light = None if light_prim is None else _read_light(stage, shown, light_prim, t, xf)
    except Tf.ErrorException as e:
        raise ShadingRigError(f"{shown}: usd-core could not read the stage ({_tf_message(e)}); check the file in usdview") from None
    return UsdFrame(
        vertices=_frozen(vertices),
        faces=_frozen(faces),
        normals=None if normals is None else _frozen(normals),
        rig_to_world=_frozen(rig_to_world),
        camera=camera,
        light=None if light is None else _frozen(light),
    )


# ---- the stage --------------------------------------------------------------------------------


def _open_stage(path: Path) -> Any:
    """The stage whose root layer is ``path``, opened once and kept while its files are unchanged."""
    from pxr import Tf, Usd

    shown = str(path)
    if not path.is_file():
        raise ShadingRigError(f"{shown}: the USD file {why_not_a_file(path, 'a USD file')}; check the path")
    if not os.access(path, os.R_OK):
        raise ShadingRigError(f"{shown}: the USD file cannot be read (permission denied); make it readable")
    key = str(path.resolve())
    kept = _STAGES.get(key)
    if kept is not None and _stamps(f for f, _, _ in kept[1]) == kept[1]:
        _STAGES.move_to_end(key)
        return kept[0]
    try:
        stage = Usd.Stage.Open(key, Usd.Stage.LoadAll)
        if stage is None:
            raise ShadingRigError(f"{shown}: usd-core cannot open this file as a USD stage; check it is a USD file (usdcat {shown})")
        files = []
        for layer in stage.GetUsedLayers():
            real = layer.realPath
            if real and not layer.anonymous:
                if not layer.dirty:
                    layer.Reload()  # a layer another stage of this process had open may predate the file's changes
                files.append(real)
    except Tf.ErrorException as e:
        raise ShadingRigError(f"{shown}: usd-core cannot read this USD file ({_tf_message(e)}); check it opens in usdview") from None
    _STAGES[key] = (stage, _stamps(sorted(set(files))))
    _STAGES.move_to_end(key)
    while len(_STAGES) > _STAGES_MAX:
        _STAGES.popitem(last=False)
    return stage


def _stamps(files: Iterable[str]) -> tuple[tuple[str, int, int], ...]:
    """(file, mtime_ns, size) of each file; (file, -1, -1) where it cannot be read."""
    out = []
    for f in files:
        try:
            st = os.stat(f)
            out.append((f, st.st_mtime_ns, st.st_size))
        except OSError:
            out.append((f, -1, -1))
    return tuple(out)


def _tf_message(e: Exception) -> str:
    """usd-core's first error message in one short line (its C++ function and source line left out)."""
    text = str(e)
    msgs = []
    for chunk in re.split(r"\n\s*Error in ", text):
        head, sep, rest = chunk.partition(" : '")
        if sep and rest.rstrip().endswith("'"):
            msgs.append(rest.rstrip()[:-1])
    msg = msgs[0] if msgs else text
    msg = " ".join(msg.split())
    return msg if len(msg) <= 200 else msg[:197] + "..."


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


class _XformAt:
    """``UsdGeom.XformCache`` at one time code: local-to-world matrices (row-vector ``Gf``) as numpy."""

    def __init__(self, t: float):
        from pxr import UsdGeom

        self.cache = UsdGeom.XformCache(t)

    def __call__(self, prim: Any) -> np.ndarray:
        return np.array(self.cache.GetLocalToWorldTransform(prim), dtype=np.float64)


# ---- prims ------------------------------------------------------------------------------------


def _prim(stage: Any, shown: str, path: str, role: str, kind: str, is_kind: Callable[[Any], bool]) -> Any:
    """The prim at ``path``, checked to be a valid absolute prim path, present, and of ``kind``."""
    from pxr import Sdf

    if not isinstance(path, str) or not Sdf.Path.IsValidPathString(path) or not path.startswith("/") or not Sdf.Path(path).IsPrimPath():
        raise ShadingRigError(f"{shown}: the {role} {path!r} is not an absolute prim path; give one like /Char/Head")
    prim = stage.GetPrimAtPath(path)
    if not prim or not prim.IsValid():
        hints = _nearest(path, [str(p.GetPath()) for p in stage.Traverse() if is_kind(p)])
        where = f"; {kind} prims there: {', '.join(hints)}" if hints else f"; the file has no {kind} prim"
        raise ShadingRigError(f"{shown}: no prim {path} (the {role}){where}")
    if not prim.IsActive():
        raise ShadingRigError(f"{shown}: the {role} {path} is deactivated; activate it or give another prim")
    if not is_kind(prim):
        type_name = prim.GetTypeName() or "typeless prim"
        hints = _nearest(path, [str(p.GetPath()) for p in stage.Traverse() if is_kind(p)])
        where = f" ({kind} prims there: {', '.join(hints)})" if hints else ""
        raise ShadingRigError(f"{shown}: the {role} {path} is a {type_name}, not a {kind}: give the path of a {kind} prim{where}")
    return prim


def _nearest(wanted: str, candidates: list[str]) -> list[str]:
    """Up to five of ``candidates`` nearest ``wanted`` by difflib's ratio."""
    return difflib.get_close_matches(wanted, candidates, n=_HINTS, cutoff=0.0)


def _is_mesh(p: Any) -> bool:
    from pxr import UsdGeom

    return p.IsA(UsdGeom.Mesh)


def _is_xformable(p: Any) -> bool:
    from pxr import UsdGeom

    return p.IsA(UsdGeom.Xformable)


def _is_camera(p: Any) -> bool:
    from pxr import UsdGeom

    return p.IsA(UsdGeom.Camera)


def _is_skeleton(p: Any) -> bool:
    from pxr import UsdSkel

    return p.IsA(UsdSkel.Skeleton)


def _is_distant_light(p: Any) -> bool:
    from pxr import UsdLux

    return p.IsA(UsdLux.DistantLight)


# ---- time samples -----------------------------------------------------------------------------


def _prim_times(prim: Any) -> list[float]:
    """Authored time samples of ``prim``'s attributes and of its ancestors' transforms."""
    from pxr import UsdGeom

    times: list[float] = []
    for a in prim.GetAttributes():
        times.extend(a.GetTimeSamples())
    p = prim.GetParent()
    while p and not p.IsPseudoRoot():
        if p.IsA(UsdGeom.Xformable):
            times.extend(UsdGeom.Xformable(p).GetTimeSamples())
        p = p.GetParent()
    return times


def _check_time(stage: Any, shown: str, what: str, times: list[float], t: float) -> None:
    """``t`` must lie within ``[min(times), max(times)]`` where any are authored."""
    if not times:
        return
    lo, hi = min(times), max(times)
    if lo - _TIME_EPS <= t <= hi + _TIME_EPS:
        return
    if stage.HasAuthoredTimeCodeRange():
        stage_range = f"the stage's range is {stage.GetStartTimeCode():g} to {stage.GetEndTimeCode():g}"
    else:
        stage_range = "the stage authors no start and end time codes"
    raise ShadingRigError(
        f"{shown}: time code {t:g} is outside the time samples of {what} ({lo:g} to {hi:g}; {stage_range}): give a time code from {lo:g} to {hi:g}"
    )


# ---- the mesh ---------------------------------------------------------------------------------


def _read_mesh(stage: Any, shown: str, path: str, t: float, xf: _XformAt) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(world vertices, triangles, world normals or None) of the mesh prim at ``t``."""
    from pxr import UsdGeom

    prim = _prim(stage, shown, path, "mesh prim", "Mesh", _is_mesh)
    mesh = UsdGeom.Mesh(prim)
    skinning = _skinning(prim)
    times = _prim_times(prim)
    if skinning is not None:
        skel_query, skinning_query = skinning
        skel_prim = skel_query.GetPrim()
        times = list(skinning_query.GetTimeSamples()) + list(mesh.GetPointsAttr().GetTimeSamples()) + _prim_times(skel_prim)
        anim = skel_query.GetAnimQuery()
        if anim:
            times += list(anim.GetJointTransformTimeSamples()) + list(anim.GetBlendShapeWeightTimeSamples())
    _check_time(stage, shown, f"the mesh {path}" + (" and its skeleton" if skinning is not None else ""), times, t)

    points = mesh.GetPointsAttr().Get(t)
    if points is None or len(points) == 0:
        raise ShadingRigError(f"{shown}: the mesh {path} has no points at time code {t:g}; export its points")
    n_points = len(points)
    faces = _triangles(mesh, shown, path, t, n_points)

    if skinning is None:
        m = xf(prim)
        local = np.array(points, dtype=np.float64)
        vertices = local @ m[:3, :3] + m[3, :3]
        normals = _world_normals(mesh, t, n_points, m)
    else:
        posed = _skinned_points(prim, points, skinning, shown, path, t)
        # Skinned points are in skeleton space; blend shapes alone leave them in the mesh's own space.
        s = xf(skinning[0].GetPrim() if skinning[1].HasJointInfluences() else prim)
        vertices = posed @ s[:3, :3] + s[3, :3]
        normals = None  # usd-core's Python API does not skin normals (SkinningQuery.ComputeSkinnedNormals is not wrapped)
    if not np.all(np.isfinite(vertices)):
        raise ShadingRigError(f"{shown}: the mesh {path} has NaN or infinite points at time code {t:g}; fix the export")
    return vertices, faces, normals


def _skinning(prim: Any) -> tuple[Any, Any] | None:
    """(SkeletonQuery, SkinningQuery) where ``prim`` is skinned under a SkelRoot, else ``None``."""
    from pxr import Usd, UsdSkel

    root = prim
    while root and not root.IsPseudoRoot() and not root.IsA(UsdSkel.Root):
        root = root.GetParent()
    if not root or root.IsPseudoRoot():
        return None  # UsdSkel skins only below a SkelRoot: elsewhere the mesh is drawn at rest
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(root), Usd.PrimDefaultPredicate)
    skinning_query = cache.GetSkinningQuery(prim)
    if not skinning_query or not (skinning_query.HasJointInfluences() or skinning_query.HasBlendShapes()):
        return None
    skel = UsdSkel.BindingAPI(prim).GetInheritedSkeleton()
    if not skel:
        return None
    skel_query = cache.GetSkelQuery(skel)
    if not skel_query:
        return None
    return skel_query, skinning_query


def _skinned_points(prim: Any, points: Any, skinning: tuple[Any, Any], shown: str, path: str, t: float) -> np.ndarray:
    """``points`` posed at ``t`` by usd-core: blend shapes (where any), then joint skinning (to skeleton space)."""
    from pxr import UsdSkel, Vt

    skel_query, skinning_query = skinning
    pts = Vt.Vec3fArray(points)
    anim = skel_query.GetAnimQuery()
    if skinning_query.HasBlendShapes() and anim:
        weights = anim.ComputeBlendShapeWeights(t)
        mapper = skinning_query.GetBlendShapeMapper()
        if mapper and not mapper.IsNull():
            weights = mapper.Remap(weights)
        query = UsdSkel.BlendShapeQuery(UsdSkel.BindingAPI(prim))
        sub_weights, shape_indices, sub_indices = query.ComputeSubShapeWeights(Vt.FloatArray(weights))
        if not query.ComputeDeformedPoints(sub_weights, shape_indices, sub_indices, query.ComputeBlendShapePointIndices(),
                                           query.ComputeSubShapePointOffsets(), pts):
            raise ShadingRigError(f"{shown}: the blend shapes of the mesh {path} do not match its points; re-export the character")
    if skinning_query.HasJointInfluences():
        xforms = skel_query.ComputeSkinningTransforms(t)
        if not skinning_query.ComputeSkinnedPoints(xforms, pts, t):
            raise ShadingRigError(
                f"{shown}: usd-core cannot skin the mesh {path} (its joint influences do not match its points or its skeleton); "
                "re-export the character"
            )
    return np.array(pts, dtype=np.float64)


def _triangles(mesh: Any, shown: str, path: str, t: float, n_points: int) -> np.ndarray:
    """Fan triangles of the mesh's polygons (the same at every time code), counter-clockwise seen from outside."""
    from pxr import UsdGeom

    def topology(attr: Any) -> np.ndarray:
        samples = attr.GetTimeSamples()
        value = attr.Get(t)
        if samples:
            first = attr.Get(samples[0])
            if value is not None and first is not None and not np.array_equal(np.asarray(value), np.asarray(first)):
                raise ShadingRigError(
                    f"{shown}: the mesh {path} changes its polygons over time ({attr.GetName()} at {t:g} differs from {samples[0]:g}); "
                    "export it with a fixed topology"
                )
        return np.zeros(0, dtype=np.int64) if value is None else np.asarray(value, dtype=np.int64)

    counts = topology(mesh.GetFaceVertexCountsAttr())
    indices = topology(mesh.GetFaceVertexIndicesAttr())
    if counts.sum() != len(indices) or np.any(counts < 0):
        raise ShadingRigError(
            f"{shown}: the mesh {path} is malformed (faceVertexCounts add up to {int(counts.sum())}, "
            f"faceVertexIndices has {len(indices)}); re-export it"
        )
    if len(indices) and (indices.min() < 0 or indices.max() >= n_points):
        raise ShadingRigError(
            f"{shown}: the mesh {path} names vertex {int(indices.max()) if indices.max() >= n_points else int(indices.min())} "
            f"but has {n_points} points at time code {t:g}; re-export it"
        )
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    keep = counts >= 3
    holes = mesh.GetHoleIndicesAttr().Get(t)
    if holes is not None and len(holes):
        h = np.asarray(holes, dtype=np.int64)
        keep[h[(h >= 0) & (h < len(counts))]] = False
    counts, starts = counts[keep], starts[keep]
    if len(counts) == 0:
        raise ShadingRigError(f"{shown}: the mesh {path} has no faces (no polygon of three or more vertices); give a surface mesh")
    per_face = counts - 2
    face_of = np.repeat(np.arange(len(counts)), per_face)
    k = np.arange(len(face_of)) - np.repeat(np.cumsum(per_face) - per_face, per_face) + 1
    s = starts[face_of]
    tris = np.stack([indices[s], indices[s + k], indices[s + k + 1]], axis=1)
    if mesh.GetOrientationAttr().Get(t) == UsdGeom.Tokens.leftHanded:
        tris = tris[:, [0, 2, 1]]
    return tris.astype(np.int64)


def _world_normals(mesh: Any, t: float, n_points: int, m: np.ndarray) -> np.ndarray | None:
    """Unit world normals where the mesh authors vertex (or varying) normals, else ``None``."""
    from pxr import UsdGeom

    primvar = UsdGeom.PrimvarsAPI(mesh.GetPrim()).GetPrimvar("normals")
    if primvar and primvar.HasAuthoredValue():
        interpolation = primvar.GetInterpolation()
        values = primvar.ComputeFlattened(t)
    else:
        attr = mesh.GetNormalsAttr()
        if not attr.HasAuthoredValue():
            return None
        interpolation = mesh.GetNormalsInterpolation()
        values = attr.Get(t)
    if interpolation not in (UsdGeom.Tokens.vertex, UsdGeom.Tokens.varying) or values is None or len(values) != n_points:
        return None
    local = np.array(values, dtype=np.float64)
    try:
        inverse_transpose = np.linalg.inv(m[:3, :3]).T
    except np.linalg.LinAlgError:
        return None
    world = local @ inverse_transpose
    length = np.linalg.norm(world, axis=1, keepdims=True)
    if not np.all(np.isfinite(world)) or np.any(length < 1e-12):
        return None
    return world / length


# ---- rig space, camera, light -----------------------------------------------------------------


def _read_rig_space(stage: Any, shown: str, spec: str, t: float, xf: _XformAt, mesh_prim: Any) -> np.ndarray:
    """The rig space's local-to-world at ``t``, for column vectors (translation in the last column).

    A prim: its local-to-world. A joint: ``skelLocalToWorld · skinXf · geomBind`` (column vectors), the
    joint's skinning transform after ``mesh_prim``'s geomBindTransform (the identity where the mesh is not
    skinned by that skeleton), so rig space is the mesh's rest-point space carried by the joint.
    """
    from pxr import UsdSkel

    if not isinstance(spec, str):
        raise ShadingRigError(f"{shown}: the rig space {spec!r} must be a prim path or SKELETON_PRIM_PATH:joint/path")
    if ":" not in spec:
        prim = _prim(stage, shown, spec, "rig space prim", "Xformable", _is_xformable)
        _check_time(stage, shown, f"the rig space prim {spec}", _prim_times(prim), t)
        return xf(prim).T.copy()
    skel_path, joint = spec.split(":", 1)
    skel_prim = _prim(stage, shown, skel_path, "rig space skeleton", "Skeleton", _is_skeleton)
    skel_query = UsdSkel.Cache().GetSkelQuery(UsdSkel.Skeleton(skel_prim))
    joints = [str(j) for j in skel_query.GetJointOrder()] if skel_query else []
    if joint not in joints:
        leaf = [j for j in joints if j.rsplit("/", 1)[-1] == joint.rsplit("/", 1)[-1]]
        hints = leaf[:_HINTS] or _nearest(joint, joints)
        known = f"; joints like it: {', '.join(hints)}" if hints else "; it has no joints"
        raise ShadingRigError(
            f"{shown}: the skeleton {skel_path} has no joint {joint!r} (the rig space {spec}){known}; give the joint's full path"
        )
    times = _prim_times(skel_prim)
    anim = skel_query.GetAnimQuery()
    if anim:
        times += list(anim.GetJointTransformTimeSamples())
    _check_time(stage, shown, f"the skeleton {skel_path} (joint {joint})", times, t)
    skin = np.array(skel_query.ComputeSkinningTransforms(t)[joints.index(joint)], dtype=np.float64)
    # Row vectors (Gf): p_world = p · geomBind · skinXf · skelLocalToWorld.
    return (_geom_bind(mesh_prim, skel_prim, t) @ skin @ xf(skel_prim)).T.copy()


def _geom_bind(mesh_prim: Any, skel_prim: Any, t: float) -> np.ndarray:
    """``mesh_prim``'s geomBindTransform (row vectors; authored on it or inherited, as usd-core's SkinningQuery
    resolves it) where usd-core skins it with joints of ``skel_prim``; else the identity."""
    skinning = None if mesh_prim is None else _skinning(mesh_prim)
    if skinning is None:
        return np.eye(4)
    skel_query, skinning_query = skinning
    if not skinning_query.HasJointInfluences() or skel_query.GetPrim().GetPath() != skel_prim.GetPath():
        return np.eye(4)
    return np.array(skinning_query.GetGeomBindTransform(t), dtype=np.float64)


def _read_camera(stage: Any, shown: str, path: str, t: float, xf: _XformAt, width: int, height: int) -> dict[str, Any]:
    """The camera at ``t`` as a shadingrig camera dict in world space."""
    from pxr import Gf, UsdGeom

    prim = _prim(stage, shown, path, "camera prim", "Camera", _is_camera)
    _check_time(stage, shown, f"the camera {path}", _prim_times(prim), t)
    cam = UsdGeom.Camera(prim).GetCamera(t)
    m = np.array(cam.transform, dtype=np.float64)
    position = m[3, :3]
    forward = -m[2, :3]
    up = m[1, :3]
    nf, nu = np.linalg.norm(forward), np.linalg.norm(up)
    if not (np.isfinite(nf) and np.isfinite(nu) and nf > 1e-12 and nu > 1e-12):
        raise ShadingRigError(f"{shown}: the camera {path} has a degenerate transform (zero scale) at time code {t:g}; fix its transform")
    forward, up = forward / nf, up / nu
    d: dict[str, Any] = {
        "position": [float(x) for x in position],
        "target": [float(x) for x in position + forward],
        "up": [float(x) for x in up],
        "width": width,
        "height": height,
    }
    shift = (float(cam.horizontalApertureOffset), float(cam.verticalApertureOffset))
    if any(x != 0.0 for x in shift):  # nan included: refused, not read as no shift
        raise ShadingRigError(
            f"{shown}: the camera {path} has a lens shift (horizontalApertureOffset {shift[0]:g}, verticalApertureOffset "
            f"{shift[1]:g}), which shadingrig's cameras do not have: its pixels would not line up with paintings rendered "
            "through it; paint from a camera with both offsets 0"
        )
    aperture = float(cam.verticalAperture)
    if cam.projection == Gf.Camera.Orthographic:
        if not (math.isfinite(aperture) and aperture > 0):
            raise ShadingRigError(f"{shown}: the camera {path} has verticalAperture {aperture:g}; give it a positive aperture")
        d["projection"] = "orthographic"
        d["ortho_height"] = aperture * Gf.Camera.APERTURE_UNIT
    else:
        focal = float(cam.focalLength)
        if not (math.isfinite(aperture) and aperture > 0 and math.isfinite(focal) and focal > 0):
            raise ShadingRigError(
                f"{shown}: the camera {path} has focalLength {focal:g} and verticalAperture {aperture:g}; both must be positive"
            )
        d["projection"] = "perspective"
        d["fov"] = math.degrees(2.0 * math.atan(aperture / (2.0 * focal)))
    return d


def _read_light(stage: Any, shown: str, path: str, t: float, xf: _XformAt) -> np.ndarray:
    """The unit direction towards the distant light at ``t``, world space: its +Z axis."""
    prim = _prim(stage, shown, path, "light prim", "DistantLight", _is_distant_light)
    _check_time(stage, shown, f"the light {path}", _prim_times(prim), t)
    z = xf(prim)[2, :3]
    n = np.linalg.norm(z)
    if not (np.isfinite(n) and n > 1e-12):
        raise ShadingRigError(f"{shown}: the light {path} has a degenerate transform (zero scale) at time code {t:g}; fix its transform")
    return z / n
