"""G-buffer ray queries with Embree through trimesh (``embreex``), the second backend.

First hits come from ``RayMeshIntersector.intersects_id(...,
multiple_hits=False, return_locations=True)``; barycentrics from the hit
locations with ``trimesh.triangles.points_to_barycentric`` (weights of
``v0, v1, v2``). Shadow rays use ``intersects_any``. trimesh scales the mesh
to a box of about 100 units inside, for float32 precision.
"""

from __future__ import annotations

import weakref

import numpy as np
from jaxtyping import Bool, Float

from shadingrig.rigs import Mesh, ShadingRigError
from ._gbuffer import Hits

try:
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    has_embree = True
    """Whether embreex imports (trimesh's flag of the same name)."""
except ImportError:  # pragma: no cover - embreex is a dependency
    RayMeshIntersector = None
    has_embree = False

_intersectors: "weakref.WeakKeyDictionary[Mesh, object]" = weakref.WeakKeyDictionary()


def _intersector(mesh: Mesh):
    """trimesh's embree intersector for ``mesh``, built once per mesh."""
    if not has_embree:
        raise ShadingRigError(
            "the 'embree' G-buffer backend needs embreex, which does not import here: "
            "pip install embreex, or use backend='mitsuba'"
        )
    if mesh not in _intersectors:
        import trimesh

        tm = trimesh.Trimesh(vertices=mesh.vertices, faces=mesh.faces, process=False, validate=False)
        _intersectors[mesh] = RayMeshIntersector(tm)
    return _intersectors[mesh]


def trace(mesh: Mesh, origins: Float[np.ndarray, "N 3"], directions: Float[np.ndarray, "N 3"]) -> Hits:
    """First hit of each ray (rig space in, ``Hits`` out)."""
    from trimesh.triangles import points_to_barycentric

    ix = _intersector(mesh)
    tri, ray, loc = ix.intersects_id(origins, directions, multiple_hits=False, return_locations=True)
    n = len(origins)
    face = np.full(n, -1, dtype=np.int64)
    bary = np.zeros((n, 3))
    face[ray] = tri
    if len(tri):
        bary[ray] = points_to_barycentric(mesh.vertices[mesh.faces[tri]], loc)
    return Hits(face=face, barycentric=bary)


def occluded(mesh: Mesh, origins: Float[np.ndarray, "N 3"], directions: Float[np.ndarray, "N 3"]) -> Bool[np.ndarray, "N"]:
    """Whether each ray (unbounded) hits the mesh at all."""
    if len(origins) == 0:
        return np.zeros(0, dtype=bool)
    return np.asarray(_intersector(mesh).intersects_any(origins, directions), dtype=bool)
