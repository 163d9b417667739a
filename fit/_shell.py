"""The shell the fitter keeps edit locators in: just outside the mesh, seen from the pivot.

An edit's shape depends on where its locator is as well as on its size: a
locator far off the surface with a tiny size pushes much the same pixels as
a near one with a larger size, and an unconstrained fit drifts to the far,
unreadable end (docs/fitter.md, "Packing and the shell"). The fitter
therefore places every locator at ::

    p_e = p_o + (R(u) + D · h) · u,        h ∈ [SHELL_MIN, SHELL_MAX]

with ``u`` the unit direction from the pivot ``p_o``, ``D`` the mesh's
bounding-box diagonal and ``R(u)`` the *outer radius* of the mesh along
``u``: the largest distance from the pivot of the surface seen within about
one table cell (10°) of ``u``, read from a table over the sphere (18 × 36
cells of 10°, bilinear, smoothed) built from points sampled on the faces. So
a locator sits between ``SHELL_MIN`` and ``SHELL_MAX`` diagonals outside the
mesh, above the surface it pushes; an artist can move it anywhere afterwards
(MODEL.md does not constrain it).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float
from scipy import ndimage

SHELL_MIN = 0.0
"""Closest a fitted locator gets to the mesh's outer surface, in bounding-box diagonals."""
SHELL_MAX = 0.5
"""Farthest a fitted locator gets from the mesh's outer surface, in bounding-box diagonals."""
N_LAT, N_LON = 18, 36
_SAMPLES = 40_000


class Shell(NamedTuple):
    """The outer-radius table (``N_LAT × N_LON``, mesh units) and the mesh's frame for it."""

    table: Float[Array, "18 36"]
    pivot: Float[Array, "3"]
    diagonal: Float[Array, ""]


def _angles(u):
    """Latitude in [−π/2, π/2] (about +Y) and longitude in (−π, π] of unit vectors (NumPy or JAX)."""
    xp = jnp if isinstance(u, jnp.ndarray) else np
    lat = xp.arcsin(xp.clip(u[..., 1], -1.0, 1.0))
    lon = xp.arctan2(u[..., 0], u[..., 2])
    return lat, lon


def _sample_surface(vertices: np.ndarray, faces: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    rng = np.random.default_rng(seed)
    if area.sum() <= 0:
        return vertices
    pick = rng.choice(len(faces), size=count, p=area / area.sum())  # by area: a uniform density over the surface
    r1, r2 = rng.random(count), rng.random(count)
    s = np.sqrt(r1)  # the square root makes the barycentric samples uniform over each triangle
    a, b, c = 1 - s, s * (1 - r2), s * r2
    t = tri[pick]
    # the vertices too: the farthest points are often vertices (a horn's tip), which area sampling can miss
    return np.concatenate([vertices, a[:, None] * t[:, 0] + b[:, None] * t[:, 1] + c[:, None] * t[:, 2]])


def outer_radius_table(vertices: Float[np.ndarray, "V 3"], faces, pivot: Float[np.ndarray, " 3"]) -> Float[np.ndarray, "18 36"]:
    """``R`` per 10° cell: the largest pivot distance of surface points in the cell and its neighbours.

    Empty cells (directions where no surface is seen) take their neighbours' values (grey dilation
    until filled); the table is then max-filtered over 3 × 3 cells and smoothed (Gaussian, σ = 1
    cell), so that ``R`` never falls far inside the mesh between cells.
    """
    pts = _sample_surface(np.asarray(vertices, np.float64), np.asarray(faces), _SAMPLES)
    rel = pts - np.asarray(pivot, np.float64)
    r = np.linalg.norm(rel, axis=1)
    ok = r > 1e-12
    u = rel[ok] / r[ok, None]
    lat, lon = _angles(u)
    i = np.clip(((lat + math.pi / 2) / math.pi * N_LAT).astype(int), 0, N_LAT - 1)
    j = np.clip(((lon + math.pi) / (2 * math.pi) * N_LON).astype(int), 0, N_LON - 1)
    table = np.full((N_LAT, N_LON), -1.0)  # −1: no surface seen in the cell yet (a distance is never negative)
    np.maximum.at(table, (i, j), r[ok])
    while np.any(table < 0):
        grown = ndimage.grey_dilation(table, size=(3, 3), mode="wrap")
        table = np.where(table < 0, grown, table)
        if np.all(grown < 0):
            table[:] = float(r.max()) if len(r) else 1.0
    table = ndimage.maximum_filter(table, size=(3, 3), mode="wrap")
    return ndimage.gaussian_filter(table, sigma=1.0, mode="wrap")


def make_shell(mesh, pivot: Float[np.ndarray, " 3"]) -> Shell:
    """The ``Shell`` of a mesh about ``pivot`` (JAX arrays in the default float dtype)."""
    dt = jnp.result_type(float)
    table = outer_radius_table(mesh.vertices, mesh.faces, pivot)
    return Shell(jnp.asarray(table, dt), jnp.asarray(pivot, dt), jnp.asarray(mesh.diagonal, dt))


def outer_radius(shell: Shell, u: Float[Array, "*batch 3"]) -> Float[Array, "*batch"]:
    """``R(u)``: bilinear in the table at cell centres, longitude wrapping (JAX, differentiable)."""
    lat, lon = _angles(u)
    # − 0.5: the table's values sit at the cells' centres
    fi = (lat + math.pi / 2) / math.pi * N_LAT - 0.5
    fj = (lon + math.pi) / (2 * math.pi) * N_LON - 0.5
    i0 = jnp.floor(fi)
    j0 = jnp.floor(fj)
    ti, tj = fi - i0, fj - j0
    i0 = i0.astype(jnp.int32)
    j0 = j0.astype(jnp.int32)
    ia = jnp.clip(i0, 0, N_LAT - 1)  # latitude stops at the poles, longitude goes round
    ib = jnp.clip(i0 + 1, 0, N_LAT - 1)
    ja = jnp.mod(j0, N_LON)
    jb = jnp.mod(j0 + 1, N_LON)
    t = shell.table
    top = (1 - tj) * t[ia, ja] + tj * t[ia, jb]
    bot = (1 - tj) * t[ib, ja] + tj * t[ib, jb]
    return (1 - ti) * top + ti * bot


def outer_radius_np(shell: Shell, u: Float[np.ndarray, "*batch 3"]) -> Float[np.ndarray, "*batch"]:
    """``R(u)`` for NumPy callers (seeding, packing)."""
    return np.asarray(outer_radius(shell, jnp.asarray(u, shell.table.dtype)), np.float64)
