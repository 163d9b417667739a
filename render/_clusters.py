"""Triangle clusters of a mesh, for the viewer's per-frame culling of edits.

The viewer shades every pixel with every edit unless told which edits can
reach it: software GL (SwiftShader) pays for a branch that no pixel takes,
and a GPU for one that a few pixels of a warp take. So the page draws the
mesh cluster by cluster, each with the list of edits whose push can be
non-zero on it, found in JavaScript once a frame from the bounds written
here (``viewer.js``: ``reaches``, ``cullDraws``).

Clusters are the leaves of a median split (k-d tree) of the triangles'
centroids, each split across the widest extent, until a leaf holds at most
``max_triangles``; the triangles are reordered leaf after leaf, so each
cluster is one range of the index buffer. Per cluster the bounds are

- a sphere (``centre``, ``radius``, rig units) holding its vertices, so every
  point of its triangles;
- a cone of its vertex normals: unit ``axis`` and half-angle ``phi``
  (radians) with ``n · axis ≥ cos phi`` for every vertex normal, so for every
  interpolated normal too (the cone is convex while ``phi < π/2``); a cluster
  whose normals spread wider gets ``phi = π`` (no bound).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from jaxtyping import Float, Int

MAX_CLUSTERS = 256
"""About how many clusters a mesh gets (fewer for small meshes: ``MIN_TRIANGLES`` a cluster)."""
MIN_TRIANGLES = 24
"""The smallest cluster size worth a draw call of its own."""


@dataclass(frozen=True)
class Clusters:
    """``order``: the triangles in cluster order (indices into the mesh's faces); ``ranges[c] = (first,
    count)``: cluster ``c``'s triangles in that order; ``bounds[c] = (centre xyz, radius, axis xyz, phi)``."""

    order: Int[np.ndarray, " F"]
    ranges: Int[np.ndarray, "C 2"]
    bounds: Float[np.ndarray, "C 8"]


def cluster_size(triangles: int) -> int:
    """The largest cluster: ``max(MIN_TRIANGLES, ⌈triangles / MAX_CLUSTERS⌉)``."""
    return max(MIN_TRIANGLES, -(-int(triangles) // MAX_CLUSTERS))


def _leaves(centroids: np.ndarray, idx: np.ndarray, most: int) -> list[np.ndarray]:
    out, todo = [], [idx]
    while todo:
        part = todo.pop()
        if len(part) <= most:
            out.append(part)
            continue
        c = centroids[part]
        axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
        part = part[np.argsort(c[:, axis], kind="stable")]
        half = len(part) // 2
        todo += [part[half:], part[:half]]  # the lower half is split first: leaves stay in spatial order
    return out


def mesh_clusters(vertices: Float[np.ndarray, "V 3"], faces: Int[np.ndarray, "F 3"],
                  normals: Float[np.ndarray, "V 3"], max_triangles: int | None = None) -> Clusters:
    """Split the mesh's triangles into clusters with their bounds (see the module docstring)."""
    v = np.asarray(vertices, np.float64)
    n = np.asarray(normals, np.float64)
    f = np.asarray(faces, np.int64)
    most = cluster_size(len(f)) if max_triangles is None else int(max_triangles)
    leaves = _leaves(v[f].mean(axis=1), np.arange(len(f)), most) if len(f) else []
    ranges, bounds, first = [], [], 0
    for part in leaves:
        vs = np.unique(f[part])
        p = v[vs]
        centre = 0.5 * (p.min(axis=0) + p.max(axis=0))
        radius = float(np.sqrt(((p - centre) ** 2).sum(axis=1).max()))
        nn = n[vs] / np.maximum(np.linalg.norm(n[vs], axis=1, keepdims=True), 1e-30)
        mean = nn.mean(axis=0)
        length = float(np.linalg.norm(mean))
        axis = mean / length if length > 1e-6 else np.array([0.0, 0.0, 1.0])
        phi = float(np.arccos(np.clip(nn @ axis, -1.0, 1.0)).max()) if length > 1e-6 else math.pi
        phi = phi if phi < 0.5 * math.pi - 1e-3 else math.pi
        ranges.append((first, len(part)))
        bounds.append((*centre, radius * (1.0 + 1e-5) + 1e-7, *axis, phi))
        first += len(part)
    order = np.concatenate(leaves) if leaves else np.zeros(0, np.int64)
    return Clusters(order.astype(np.int64), np.asarray(ranges, np.int64).reshape(-1, 2),
                    np.asarray(bounds, np.float64).reshape(-1, 8))
