"""Piecewise-linear key blend over light direction (MODEL.md version 2, "linear").

Self-contained (``math`` and NumPy only): the Blender add-on ships a copy of
this file's functions, and a test holds the copy to this one.

The key lights ``L_k`` of an edit are taken to the plane ``x·c = 1`` tangent
to the sphere at their mean direction ``c = normalize(Σ L_k)`` by the
azimuthal equidistant map: the point of a direction ``L`` is ::

    x(L) = c + θ (L − (L·c) c) / |L − (L·c) c|,     θ = atan2(|L − (L·c) c|, L·c)

(``x = c`` where ``L = c``): the point's distance from ``c`` is the angle
from ``L`` to ``c``, so along the great circle through two keys symmetric
about ``c`` distances are angles. The keys' points ``X_k = x(L_k)`` are
triangulated (Delaunay, deterministic); the weights at ``L`` are

- inside a triangle ``(i, j, k)``: its barycentric coordinates of ``x(L)``,
  ``(w_i, w_j, w_k) = [X_i X_j X_k]⁻¹ x(L)`` (3 × 3, they sum to 1 because
  every point lies in the plane ``x·c = 1``), the first triangle in the
  list that contains ``x`` (all coordinates ≥ −1e-9);
- outside every triangle: the nearest point of the triangulation's boundary
  segments ``(a, b)``, ``t = clamp((x − X_a)·(X_b − X_a) / |X_b − X_a|², 0, 1)``,
  ``(w_a, w_b) = (1 − t, t)`` (the first of equally near segments).

One key is used as it is. Two keys, and keys that all lie on one great
circle (collinear points), have no triangle: their segments join neighbours
along the line. Every weight is in [0, 1], they sum to 1, ``w_k(L_k) = 1``
exactly (keys reproduced), and between two neighbouring keys the blend is
linear along the line joining them (exactly linear in angle for two keys):
no overshoot, no neighbour beyond them taking part. Key lights more than ``MAX_SPREAD_DEG`` from their mean
direction cannot be placed on one plane and are refused.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

MAX_SPREAD_DEG = 150.0
"""Every key light must be within this angle of the keys' mean direction (``L_k·c ≥ cos 150°``)."""
_INSIDE_TOL = 1e-9
_DEGENERATE = 1e-10


def blend_plan(key_lights):
    """The blend's structure for unit key lights ``(K, 3)``: a dict of plain lists (JSON-ready).

    **Returns:** ``{"centre": c (3), "points": X (K, 3), "triangles": [[i, j, k], ...],
    "inverses": [3 × 3 row-major per triangle], "segments": [[a, b], ...]}``.

    Raises ``ValueError`` (the message says what to do) for keys spread more than
    ``MAX_SPREAD_DEG`` from their mean direction or two keys with one light.
    """
    lk = np.asarray(key_lights, dtype=np.float64).reshape(-1, 3)
    k = len(lk)
    if k == 0:
        raise ValueError("no keys to blend")
    s = lk.sum(axis=0)
    norm = float(np.linalg.norm(s))
    cos_max = math.cos(math.radians(MAX_SPREAD_DEG))
    c = s / norm if norm > 1e-9 else lk[0]
    dots = lk @ c
    if k > 1 and (norm <= 1e-6 or float(np.min(dots)) < cos_max - 1e-12):
        worst = math.degrees(math.acos(max(-1.0, min(1.0, float(np.min(dots))))))
        raise ValueError(
            f"key lights spread {worst:.0f}° from their mean direction: the linear blend needs every key "
            f"within {MAX_SPREAD_DEG:.0f}° of it (keys all round the character: give this edit the keys of one side, "
            f"and another edit the others)"
        )
    pts = plan_point({"centre": c.tolist()}, lk)
    e1, e2 = _plane_basis(c)
    uv = np.stack([(pts - c) @ e1, (pts - c) @ e2], axis=1)
    for i, j in itertools.combinations(range(k), 2):
        if float(np.hypot(*(uv[i] - uv[j]))) < 1e-9:
            raise ValueError(f"keys {i} and {j} share a light: keys that share a light must be one key")
    tris = _delaunay(uv) if k >= 3 else []
    if tris:
        count: dict[tuple[int, int], int] = {}
        for t in tris:
            for a, b in ((t[0], t[1]), (t[1], t[2]), (t[0], t[2])):
                e = (min(a, b), max(a, b))
                count[e] = count.get(e, 0) + 1
        segs = sorted(e for e, n in count.items() if n == 1)
    elif k >= 2:
        # collinear: neighbours along the line's main direction
        d = uv[np.argmax(np.hypot(*(uv - uv[0]).T))] - uv[0]
        order = [int(i) for i in np.argsort(uv @ d, kind="stable")]
        segs = [sorted((order[i], order[i + 1])) for i in range(k - 1)]
    else:
        segs = []
    inverses = [np.linalg.inv(np.stack([pts[i], pts[j], pts[kk]], axis=1)).reshape(-1).tolist() for i, j, kk in tris]
    return {
        "centre": c.tolist(),
        "points": pts.tolist(),
        "triangles": [list(t) for t in tris],
        "inverses": inverses,
        "segments": [list(sg) for sg in segs],
    }


def plan_point(plan, light):
    """``x(L)`` for unit lights ``(*batch, 3)`` (see the module docstring)."""
    c = np.asarray(plan["centre"], dtype=np.float64)
    L = np.asarray(light, dtype=np.float64)
    d = L @ c
    tang = L - d[..., None] * c
    s = np.linalg.norm(tang, axis=-1)
    theta = np.arctan2(s, d)
    return c + (theta / np.maximum(s, 1e-12))[..., None] * tang


def plan_weights(plan, light):
    """Weights ``(*batch, K)`` of the keys at unit lights ``(*batch, 3)``."""
    pts = np.asarray(plan["points"], dtype=np.float64)
    k = len(pts)
    L = np.asarray(light, dtype=np.float64)
    batch = L.shape[:-1]
    flat = L.reshape(-1, 3)
    out = np.zeros((len(flat), k))
    if k == 1:
        out[:, 0] = 1.0
        return out.reshape(batch + (k,))
    xs = plan_point(plan, flat)
    tris = plan["triangles"]
    invs = [np.asarray(m, dtype=np.float64).reshape(3, 3) for m in plan["inverses"]]
    segs = plan["segments"]
    for n, x in enumerate(xs):
        done = False
        for t, m in zip(tris, invs):
            b = m @ x
            if float(np.min(b)) >= -_INSIDE_TOL:
                b = np.clip(b, 0.0, None)
                out[n, t] = b / float(np.sum(b))
                done = True
                break
        if done:
            continue
        best = None
        for a, bb in segs:
            pa, pb = pts[a], pts[bb]
            ab = pb - pa
            tt = min(1.0, max(0.0, float((x - pa) @ ab) / float(ab @ ab)))
            dist = float(np.sum((x - (pa + tt * ab)) ** 2))
            if best is None or dist < best[0] - 1e-15:
                best = (dist, a, bb, tt)
        _, a, bb, tt = best  # type: ignore[misc]
        out[n, a] += 1.0 - tt
        out[n, bb] += tt
    return out.reshape(batch + (k,))


def blend_positions(positions, pivot, weights):
    """Locators blended about their pivot: distance and direction separately.

    ``p(L) = p_o + (Σ w_k r_k) · normalize(Σ w_k u_k)`` with ``r_k = |p_k − p_o|``
    and ``u_k = (p_k − p_o) / r_k``: a locator moving round the head stays on
    its shell instead of cutting the chord. Where ``|Σ w_k u_k| < 1e-6``
    (opposite locators) the Cartesian mean ``Σ w_k p_k`` is used.

    **Arguments:** ``positions (K, 3)``, ``pivot (3,)``, ``weights (*batch, K)``.
    **Returns:** ``(*batch, 3)``.
    """
    p = np.asarray(positions, dtype=np.float64)
    po = np.asarray(pivot, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    rel = p - po
    r = np.linalg.norm(rel, axis=-1)
    u = rel / np.maximum(r, 1e-300)[:, None]
    su = w @ u
    nu = np.linalg.norm(su, axis=-1, keepdims=True)
    polar = po + (w @ r)[..., None] * su / np.maximum(nu, 1e-300)
    return np.where(nu > 1e-6, polar, w @ p)


def _plane_basis(c):
    a = np.zeros(3)
    a[int(np.argmin(np.abs(c)))] = 1.0
    e1 = np.cross(a, c)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(c, e1)


def _orient(a, b, c) -> float:
    return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))


def _in_circle(a, b, c, d) -> float:
    """> 0 when ``d`` is strictly inside the circle through ``a, b, c`` (counter-clockwise)."""
    m = np.array([[p[0] - d[0], p[1] - d[1], (p[0] - d[0]) ** 2 + (p[1] - d[1]) ** 2] for p in (a, b, c)])
    return float(np.linalg.det(m))


def _overlap(t1, t2) -> bool:
    """Whether two triangles' interiors intersect (separating axis test, a small tolerance)."""
    for tri in (t1, t2):
        for i in range(3):
            p, q = tri[i], tri[(i + 1) % 3]
            nrm = np.array([q[1] - p[1], p[0] - q[0]])
            s = float(np.linalg.norm(nrm))
            if s == 0.0:
                continue
            nrm = nrm / s
            a = [float(v @ nrm) for v in t1]
            b = [float(v @ nrm) for v in t2]
            if max(a) <= min(b) + 1e-9 or max(b) <= min(a) + 1e-9:
                return False
    return True


def _delaunay(uv):
    """Delaunay triangles of 2-D points, deterministic: triples in index order, each kept when its
    circumcircle holds no other point (relative tolerance) and it overlaps no triangle kept before
    (cocircular points: the first triangles in index order win). Collinear points: no triangle."""
    k = len(uv)
    scale = max(1e-12, float(np.max(np.abs(uv - uv.mean(axis=0)))))
    tris: list[list[int]] = []
    for i, j, m in itertools.combinations(range(k), 3):
        a, b, c = uv[i], uv[j], uv[m]
        o = _orient(a, b, c)
        if abs(o) <= _DEGENERATE * scale * scale:
            continue
        if o < 0:
            b, c = c, b
        tol = 1e-9 * scale ** 4
        if any(_in_circle(a, b, c, uv[n]) > tol for n in range(k) if n not in (i, j, m)):
            continue
        tri = [uv[i], uv[j], uv[m]]
        if any(_overlap(tri, [uv[x] for x in t]) for t in tris):
            continue
        tris.append([i, j, m])
    return tris
