"""G-buffer ray queries with Mitsuba 3 (the default backend).

The mesh goes to Mitsuba as arrays (``mi.Mesh`` filled through
``mi.traverse``, no file I/O), translated so that its bounding-box centre is
the origin (float32 keeps more precision near zero); the rays are translated
alike. All rays of an image go through ``scene.ray_intersect_preliminary`` in
one vectorised call; shadow rays through ``scene.ray_test``.

Barycentrics: for a hit on triangle ``(v0, v1, v2)``, Mitsuba's
``prim_uv`` is ``(b1, b2)``, the weights of ``v1`` and ``v2``, so
``b0 = 1 − b1 − b2`` (the Embree/OptiX convention). For a mesh without
texture coordinates, ``SurfaceInteraction3f.uv`` is the same pair (checked
by ``tests/test_gbuffer.py`` on one triangle). The preliminary query is
used because it skips the shading frame that the full one computes.

Variant: ``llvm_ad_rgb`` (vectorised, needs the system libLLVM); where it
cannot be set, ``scalar_rgb`` with a warning, tracing ray by ray (slow).
"""

from __future__ import annotations

import warnings
import weakref

import numpy as np
from jaxtyping import Bool, Float

from ._gbuffer import Hits
from shadingrig.rigs import Mesh

VECTOR_VARIANT = "llvm_ad_rgb"
SCALAR_VARIANT = "scalar_rgb"
_chosen: list[str] = []
_scenes: "weakref.WeakKeyDictionary[Mesh, dict[str, object]]" = weakref.WeakKeyDictionary()


def variant() -> str:
    """Select (once) and return the Mitsuba variant the backend uses.

    ``llvm_ad_rgb`` where it can be set, else ``scalar_rgb`` with a
    ``RuntimeWarning`` saying how to get the fast one. Re-selects it if other
    code changed Mitsuba's global variant since.
    """
    import mitsuba as mi

    if not _chosen:
        try:
            mi.set_variant(VECTOR_VARIANT)
            _chosen.append(VECTOR_VARIANT)
        except Exception as e:  # ImportError / RuntimeError / AttributeError when libLLVM is missing
            warnings.warn(
                f"Mitsuba variant {VECTOR_VARIANT} is unavailable ({e}); using {SCALAR_VARIANT}, "
                "which traces ray by ray and is much slower: install libLLVM (Debian: libllvm15) "
                "or use backend='embree'",
                RuntimeWarning,
                stacklevel=3,
            )
            _chosen.append(SCALAR_VARIANT)
    if mi.variant() != _chosen[0]:
        mi.set_variant(_chosen[0])
    return _chosen[0]


def _scene(mesh: Mesh, var: str):
    """The Mitsuba scene of ``mesh`` (centred), built once per mesh and variant."""
    import mitsuba as mi

    per_mesh = _scenes.setdefault(mesh, {})
    if var not in per_mesh:
        m = mi.Mesh("shadingrig", len(mesh.vertices), len(mesh.faces))
        params = mi.traverse(m)
        v = (mesh.vertices - mesh.centre).astype(np.float32).ravel()
        f = mesh.faces.astype(np.uint32).ravel()
        if var == SCALAR_VARIANT:
            params["vertex_positions"], params["faces"] = v, f
        else:
            params["vertex_positions"], params["faces"] = mi.Float(v), mi.UInt32(f)
        params.update()
        per_mesh[var] = mi.load_dict({"type": "scene", "mesh": m})
    return per_mesh[var]


def _rays(mi, origins: np.ndarray, directions: np.ndarray):
    o = np.ascontiguousarray(origins.T, dtype=np.float32)
    d = np.ascontiguousarray(directions.T, dtype=np.float32)
    return mi.Ray3f(mi.Point3f(o[0], o[1], o[2]), mi.Vector3f(d[0], d[1], d[2]))


def trace(mesh: Mesh, origins: Float[np.ndarray, "N 3"], directions: Float[np.ndarray, "N 3"]) -> Hits:
    """First hit of each ray (rig space in, ``Hits`` out); one vectorised Mitsuba call."""
    import drjit as dr
    import mitsuba as mi

    var = variant()
    scene = _scene(mesh, var)
    o = origins - mesh.centre
    n = len(o)
    if var == SCALAR_VARIANT:
        face = np.full(n, -1, dtype=np.int64)
        uv = np.zeros((n, 2))
        for i in range(n):
            pi = scene.ray_intersect_preliminary(mi.Ray3f(mi.Point3f(*o[i]), mi.Vector3f(*directions[i])))
            if pi.is_valid():
                face[i] = pi.prim_index
                uv[i] = pi.prim_uv[0], pi.prim_uv[1]
    else:
        pi = scene.ray_intersect_preliminary(_rays(mi, o, directions), coherent=True)
        valid = pi.is_valid()
        dr.eval(valid, pi.prim_index, pi.prim_uv)
        ok = np.array(valid, dtype=bool)
        # a miss's index and uv are whatever Dr.Jit left there: read only the hits' (casting the rest warns)
        face = np.full(n, -1, np.int64)
        face[ok] = np.asarray(pi.prim_index)[ok]
        uv = np.zeros((n, 2))
        uv[ok] = np.asarray(pi.prim_uv).T[ok]
    hit = face >= 0
    bary = np.zeros((n, 3))
    bary[hit, 1:] = uv[hit]
    bary[hit, 0] = 1.0 - uv[hit].sum(axis=1)
    return Hits(face=face, barycentric=bary)


def occluded(mesh: Mesh, origins: Float[np.ndarray, "N 3"], directions: Float[np.ndarray, "N 3"]) -> Bool[np.ndarray, "N"]:
    """Whether each ray (unbounded) hits the mesh at all: ``scene.ray_test``."""
    import mitsuba as mi

    var = variant()
    scene = _scene(mesh, var)
    o = origins - mesh.centre
    if len(o) == 0:
        return np.zeros(0, dtype=bool)
    if var == SCALAR_VARIANT:
        return np.array(
            [bool(scene.ray_test(mi.Ray3f(mi.Point3f(*a), mi.Vector3f(*b)))) for a, b in zip(o, directions)],
            dtype=bool,
        )
    return np.array(scene.ray_test(_rays(mi, o, directions)), dtype=bool)
