"""The G-buffer: what a camera sees of a mesh, per pixel, before any shading.

Stages, each handing a frozen value to the next (PyTorch3D's ``Fragments``):

    Camera.rays()  →  backend.trace → Hits (face id, barycentrics)
                   →  surface_at(mesh, hits) → position p, shading normal n
                   →  backend.occluded(shadow rays) → visible          (with a light)
                   →  GBuffer

Only the ray queries differ between backends ("mitsuba", the default, and
"embree"); every quantity derived from a hit is computed here, in float64,
from the hit's triangle ``(v0, v1, v2)`` and barycentrics ``(b0, b1, b2)``::

    p = b0 v0 + b1 v1 + b2 v2
    n = normalize(b0 n0 + b1 n1 + b2 n2)          (MODEL.md's shading normal)

so that both backends agree wherever they hit the same point. A shading
normal that faces away from the camera is kept as it is.

The light-visibility ray starts at ``p + ε g`` with ``ε = 1e-4 · diagonal``
and ``g`` the unit geometric normal turned towards the camera (the side of
the surface that is seen), and goes towards the unit light ``L``; the pixel is
visible where nothing is hit. Dr.Jit cannot run inside JAX, so everything
here is NumPy; the G-buffer is traced before any solve.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

import numpy as np
from jaxtyping import Bool, Float, Int

from shadingrig.rigs import Camera, Mesh, ShadingRigError, normalize_light

BACKENDS: dict[str, str] = {"mitsuba": "._mitsuba", "embree": "._embree"}
"""Backend name → module (imported on first use) with ``trace`` and ``occluded``."""

SHADOW_OFFSET = 1e-4
"""Shadow-ray origins are lifted off the surface by this fraction of the bounding-box diagonal."""


@dataclass(frozen=True)
class Hits:
    """First hits of a batch of rays: the hand-off from a backend to :func:`surface_at`.

    **Fields:** ``face (N,)`` int64 triangle index, −1 where the ray missed;
    ``barycentric (N, 3)`` float64 weights ``(b0, b1, b2)`` of the triangle's
    vertices ``faces[face]`` (zero where missed).
    """

    face: Int[np.ndarray, "N"]
    barycentric: Float[np.ndarray, "N 3"]

    @property
    def mask(self) -> Bool[np.ndarray, "N"]:
        """Rays that hit the mesh."""
        return self.face >= 0


@dataclass(frozen=True, repr=False)
class GBuffer:
    """Per-pixel geometry of one camera's view of a mesh (rig space, NumPy).

    **Fields** (``H = height``, ``W = width``; row 0 is the top of the image):

    - ``position (H, W, 3)`` float32: surface point ``p``, mesh units; 0 off the mesh.
    - ``normal (H, W, 3)`` float32: unit smooth shading normal ``n`` (vertex
      normals interpolated barycentrically, renormalised; back-facing ones kept);
      0 off the mesh.
    - ``view (H, W, 3)`` float32: unit vector from ``p`` towards the camera
      (``−ray direction``); 0 off the mesh.
    - ``mask (H, W)`` bool: the pixel's ray hits the mesh.
    - ``face (H, W)`` int32: triangle hit, −1 off the mesh.
    - ``barycentric (H, W, 3)`` float32: ``(b0, b1, b2)`` of the hit; 0 off the mesh.
    - ``visible (H, W)`` bool or ``None``: with a light, the shadow ray towards
      ``L`` escapes (False off the mesh); ``None`` without a light.
    - ``light (3,)`` float64 or ``None``: the unit light used for ``visible``.
    - ``width``, ``height``: pixels. ``backend``: the backend that traced it.
    """

    position: Float[np.ndarray, "H W 3"]
    normal: Float[np.ndarray, "H W 3"]
    view: Float[np.ndarray, "H W 3"]
    mask: Bool[np.ndarray, "H W"]
    face: Int[np.ndarray, "H W"]
    barycentric: Float[np.ndarray, "H W 3"]
    visible: Bool[np.ndarray, "H W"] | None
    light: Float[np.ndarray, "3"] | None
    width: int
    height: int
    backend: str

    @property
    def coverage(self) -> float:
        """Fraction of the pixels that are on the mesh, in [0, 1]."""
        return float(self.mask.mean())

    def __repr__(self) -> str:
        vis = "" if self.visible is None else f", visible {self.visible[self.mask].mean() if self.mask.any() else 0:.1%} of hits"
        return f"GBuffer({self.width}×{self.height}, {self.backend}, coverage {self.coverage:.1%}{vis})"


def _backend(name: str):
    if not isinstance(name, str) or name not in BACKENDS:
        raise ShadingRigError(f"unknown G-buffer backend {name!r}; use one of {', '.join(map(repr, BACKENDS))}")
    return importlib.import_module(BACKENDS[name], __package__)


def surface_at(mesh: Mesh, hits: Hits) -> tuple[Float[np.ndarray, "N 3"], Float[np.ndarray, "N 3"]]:
    """Position and shading normal at each hit, from its triangle and barycentrics.

    ``p = Σ_k b_k v_k``, ``n = normalize(Σ_k b_k n_k)`` over the hit triangle's
    vertices; where the interpolated normal vanishes (opposed vertex normals),
    the face's geometric normal. Missed rays get zeros.

    **Returns:** ``(position, normal)``, each ``(N, 3)`` float64.
    """
    hit = hits.mask
    face = mesh.faces[hits.face[hit]]  # (M, 3)
    b = hits.barycentric[hit][:, :, None]  # (M, 3, 1)
    p = np.zeros((len(hits.face), 3))
    n = np.zeros((len(hits.face), 3))
    p[hit] = (b * mesh.vertices[face]).sum(axis=1)
    ni = (b * mesh.normals[face]).sum(axis=1)
    length = np.linalg.norm(ni, axis=1, keepdims=True)
    fallback = mesh.face_normals[hits.face[hit]]
    n[hit] = np.where(length > 1e-12, ni / np.maximum(length, 1e-300), fallback)
    return p, n


def shadow_rays(
    mesh: Mesh, hits: Hits, position: Float[np.ndarray, "N 3"], directions: Float[np.ndarray, "N 3"], light: Float[np.ndarray, "3"]
) -> tuple[Float[np.ndarray, "M 3"], Float[np.ndarray, "M 3"]]:
    """Shadow-ray origins and directions for the hits (see the module doc).

    ``o = p + ε g``, ``g`` the hit face's unit geometric normal, flipped to
    face the camera (``g · d < 0`` for the camera ray ``d``); ``ε = 1e-4 ·
    diagonal``. Direction: ``L`` for every ray.

    **Returns:** ``(origins, directions)``, ``(M, 3)`` for the ``M`` hits.
    """
    hit = hits.mask
    g = mesh.face_normals[hits.face[hit]]
    g = np.where((np.einsum("ij,ij->i", g, directions[hit]) > 0)[:, None], -g, g)
    origins = position[hit] + SHADOW_OFFSET * mesh.diagonal * g
    return origins, np.broadcast_to(light, origins.shape).copy()


def gbuffer(mesh: Mesh, camera: Camera, backend: str = "mitsuba", light: Any = None) -> GBuffer:
    """Trace one ray per pixel of ``camera`` against ``mesh``: the G-buffer.

    **Arguments:**

    - ``mesh``: a :class:`Mesh` (rig space).
    - ``camera``: a :class:`Camera`; its ``width × height`` sets the image.
    - ``backend``: ``"mitsuba"`` (Dr.Jit LLVM, default) or ``"embree"``
      (trimesh + embreex). Both give the same G-buffer up to float32 ray
      precision at silhouettes.
    - ``light``: ``None``, or a light towards which to test visibility, as
      ``[x, y, z]`` (normalised here) or ``{"azimuth": deg, "elevation": deg}`` (Y up).

    **Returns:** a :class:`GBuffer`. A view that misses the mesh is not an
    error here (``coverage == 0``). Raises ``ShadingRigError`` for an unknown
    backend or a bad light.
    """
    impl = _backend(backend)
    L = None if light is None else normalize_light(light, where="light")
    origins, directions = camera.rays()
    h, w = camera.height, camera.width
    o = origins.reshape(-1, 3)
    d = directions.reshape(-1, 3)
    hits = impl.trace(mesh, o, d)
    p, n = surface_at(mesh, hits)
    mask = hits.mask
    view = np.where(mask[:, None], -d, 0.0)
    visible = None
    if L is not None:
        so, sd = shadow_rays(mesh, hits, p, d, L)
        visible = np.zeros(len(mask), dtype=bool)
        visible[mask] = ~impl.occluded(mesh, so, sd)
        visible = visible.reshape(h, w)

    def img(a: np.ndarray, dtype) -> np.ndarray:
        out = np.ascontiguousarray(a.reshape(h, w, *a.shape[1:]), dtype=dtype)
        out.setflags(write=False)
        return out

    bary = np.where(mask[:, None], hits.barycentric, 0.0)
    if visible is not None:
        visible.setflags(write=False)
    return GBuffer(
        position=img(p, np.float32),
        normal=img(n, np.float32),
        view=img(view, np.float32),
        mask=img(mask, bool),
        face=img(np.where(mask, hits.face, -1), np.int32),
        barycentric=img(bary, np.float32),
        visible=visible,
        light=L,
        width=w,
        height=h,
        backend=backend,
    )
