"""Fit problems with known answers, for tests and ``benchmarks/quality.py``.

Two families, as the fitter's goals are stated:

- ``model_case``: targets made by the model itself from a random rig (1–6
  edits, 1–4 keys) on a bundled mesh. Every edit must change at least
  ``min_effect`` of the mesh pixels at its first key (an edit that changes
  nothing is not a target), and edits are placed where the surface is seen.
- ``drawn_case``: shapes drawn in image space over the plain toon template
  (ellipses, crescents, polygons, strokes), which the model did not make.

Both return a ``Case``: the mesh, the keys with their paintings, and (for
model cases) the rig that made them.

Between the keys (issue 9; ``benchmarks/between.py``, ``tests/test_between.py``),
cases painted at a few keys with a known truth at the lights between them,
each a ``BetweenCase`` (the ``Case``, its one camera, the path of light and
``truth_at(t)``):

- ``moving_model_case``: model-made edits that move between two keys;
- ``moving_drawn_case``: shapes drawn in image space that move and resize
  between two keys;
- ``moving_keys_case``: 3–5 model-made keys along a path, the edits moving
  along them (for leave-one-key-out);
- ``suzanne_stroke_case``: one forehead shadow stroke painted at azimuth −60°
  and +60° (issue 9's example).

``held_out_iou`` and ``kept_along`` score a rig on them; ``spoiled`` moves a true rig off a little,
to start a fit near it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from jaxtyping import Float

from shadingrig.render import Camera, Mesh, gbuffer, load_mesh, render_tones
from shadingrig.rigs import KEY_SCALARS, Edit, Key, Pose, Rig, Toon, kappa_for_keys, mesh_from_arrays

from ._fit import KeySpec, Painting

MESHES = ("spot", "suzanne")
FRONT = {"spot": (0.0, 0.0, -1.0), "suzanne": (0.0, 0.0, 1.0)}
"""Where each bundled mesh faces (measured: Spot's head is towards −Z, Suzanne's face towards +Z)."""


@dataclass(frozen=True)
class Case:
    name: str
    mesh: Mesh
    keys: tuple[KeySpec, ...]
    toon: Toon
    truth: Rig | None = None


def _mesh(name: str) -> Mesh:
    from shadingrig.examples import example_path

    return load_mesh(example_path(f"meshes/{name}.obj"))


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _camera(mesh: Mesh, mesh_name: str, size: int, rng: np.random.Generator) -> Camera:
    front = np.asarray(FRONT[mesh_name])
    d = _unit(front + rng.normal(scale=0.45, size=3) * np.array([1.0, 0.5, 1.0]))
    return Camera.framing(mesh, size, size, direction=tuple(d), fov=30)


def _light(camera: Camera, rng: np.random.Generator) -> np.ndarray:
    """A light from the camera's side, 40–110° off the view direction: both tones in view."""
    view = _unit(np.asarray(camera.position) - np.asarray(camera.target))
    while True:
        v = _unit(rng.normal(size=3))
        ang = math.degrees(math.acos(np.clip(v @ view, -1, 1)))
        if 40 <= ang <= 110 and v[1] > -0.3:
            return v


def _random_edit(name: str, mesh: Mesh, gb, plain: np.ndarray, light: np.ndarray, rng: np.random.Generator) -> Key:
    ij = np.argwhere(gb.mask)
    i, j = ij[rng.integers(len(ij))]
    c = gb.position[i, j].astype(np.float64)
    po = np.asarray(mesh.centre)
    u = c - po
    u = _unit(u if np.linalg.norm(u) > 1e-6 else gb.normal[i, j])
    out = float(rng.uniform(0.15, 0.45)) * mesh.diagonal
    pe = po + (np.linalg.norm(c - po) + out) * u + rng.normal(scale=0.03 * mesh.diagonal, size=3)
    sign = 1.0 if plain[i, j] == 0 else -1.0
    return Key(
        light=tuple(float(x) for x in light),
        position=tuple(float(x) for x in pe),
        gain=float(sign * rng.uniform(0.6, 2.0)),
        size=float(rng.uniform(0.06, 0.25)),
        rotation=float(rng.uniform(-90, 90)),
        bend=float(rng.uniform(-0.25, 0.25)),
        bulge=float(rng.uniform(-0.25, 0.25)),
        anisotropy=float(rng.uniform(0.0, 0.6)),
        sharpness=float(rng.uniform(0.0, 0.5)),
        radius=float(mesh.diagonal),
    )  # normal smoothing is not drawn: it starts at the table's default (0.5)


def _perturb(k: Key, light: np.ndarray, diag: float, rng: np.random.Generator) -> Key:
    return k.replace(
        light=tuple(float(x) for x in light),
        position=tuple(float(x) for x in np.asarray(k.position) + rng.normal(scale=0.04 * diag, size=3)),
        gain=float(np.clip(k.gain * rng.uniform(0.8, 1.2), -4, 4)),
        size=float(np.clip(k.size * rng.uniform(0.8, 1.2), 0.03, 1.0)),
        rotation=float(k.rotation + rng.uniform(-15, 15)),
        anisotropy=float(np.clip(k.anisotropy + rng.uniform(-0.1, 0.1), 0.0, 0.9)),
    )


def model_case(seed: int, size: int = 128, edits: int | None = None, keys: int | None = None,
               mesh_name: str | None = None, min_effect: float = 0.005) -> Case:
    """A target made by the model from a random rig (see the module docstring)."""
    rng = np.random.default_rng(seed)
    mesh_name = mesh_name or MESHES[seed % len(MESHES)]
    mesh = _mesh(mesh_name)
    n_edits = int(edits or rng.integers(1, 7))
    n_keys = int(keys or rng.integers(1, 5))
    cam = _camera(mesh, mesh_name, size, rng)
    lights: list[np.ndarray] = []
    while len(lights) < n_keys:
        L = _light(cam, rng)
        if all(L @ o < 0.97 for o in lights):
            lights.append(L)
    gb = gbuffer(mesh, cam)
    pivot = tuple(float(x) for x in mesh.centre)
    toon = Toon()
    empty = Rig(edits=(), pivot=pivot, toon=toon)
    plain0 = render_tones(empty, gb, lights[0], cam)
    edit_list: list[Edit] = []
    tries = 0
    while len(edit_list) < n_edits and tries < 200:
        tries += 1
        k0 = _random_edit(f"e{len(edit_list)}", mesh, gb, plain0, lights[0], rng)
        trial = Rig(edits=tuple(edit_list) + (Edit(f"e{len(edit_list)}", (k0,)),), pivot=pivot, toon=toon)
        before = render_tones(Rig(edits=tuple(edit_list), pivot=pivot, toon=toon), gb, lights[0], cam)
        after = render_tones(trial, gb, lights[0], cam)
        if np.mean(before[gb.mask] != after[gb.mask]) < min_effect:
            continue
        ks = [k0] + [_perturb(k0, L, mesh.diagonal, rng) for L in lights[1:]]
        edit_list.append(Edit(f"e{len(edit_list)}", tuple(ks)))
    truth = Rig(edits=tuple(edit_list), pivot=pivot, toon=toon, kappa=kappa_for_keys(np.asarray(lights)),
                mesh_path=mesh.path, name=f"model_{seed}")
    key_specs = []
    for ki, L in enumerate(lights):
        t = render_tones(truth, gb, L, cam)
        key_specs.append(KeySpec(f"key{ki}", L, (Painting(f"key{ki}", cam, np.where(gb.mask, t, -1).astype(np.int8)),)))
    return Case(f"model_{seed}_{mesh_name}_{len(edit_list)}e_{n_keys}k", mesh, tuple(key_specs), toon, truth)


def _shape_mask(kind: str, h: int, w: int, box: tuple[float, float, float, float], rng: np.random.Generator) -> np.ndarray:
    from PIL import Image, ImageDraw

    x0, y0, x1, y1 = box
    im = Image.new("L", (w, h), 0)
    d = ImageDraw.Draw(im)
    cx, cy = rng.uniform(x0, x1), rng.uniform(y0, y1)
    span = min(x1 - x0, y1 - y0)
    rx, ry = rng.uniform(0.12, 0.3) * span, rng.uniform(0.08, 0.22) * span
    if kind == "ellipse":
        d.ellipse([cx - rx, cy - ry, cx + rx, cy + ry], fill=255)
    elif kind == "crescent":
        d.ellipse([cx - rx, cy - ry, cx + rx, cy + ry], fill=255)
        off = rng.uniform(0.35, 0.6)
        ang = rng.uniform(0, 2 * math.pi)
        ox, oy = off * rx * math.cos(ang), off * ry * math.sin(ang)
        d.ellipse([cx - rx + ox, cy - ry + oy, cx + rx + ox, cy + ry + oy], fill=0)
    elif kind == "polygon":
        n = int(rng.integers(3, 7))
        angs = np.sort(rng.uniform(0, 2 * math.pi, n))
        rad = rng.uniform(0.5, 1.0, n)
        pts = [(cx + rx * r * math.cos(a), cy + ry * 1.3 * r * math.sin(a)) for a, r in zip(angs, rad)]
        d.polygon(pts, fill=255)
    elif kind == "stroke":
        pts = [(cx, cy)]
        ang = rng.uniform(0, 2 * math.pi)
        for _ in range(3):
            ang += rng.uniform(-0.6, 0.6)
            pts.append((pts[-1][0] + 0.25 * span * math.cos(ang), pts[-1][1] + 0.25 * span * math.sin(ang)))
        d.line(pts, fill=255, width=max(3, int(0.07 * span)), joint="curve")
    else:
        raise ValueError(kind)
    return np.asarray(im) > 127


def drawn_case(seed: int, size: int = 128, shapes: int | None = None, mesh_name: str | None = None) -> Case:
    """Shapes drawn in image space over the plain template (one key)."""
    rng = np.random.default_rng(10_000 + seed)
    mesh_name = mesh_name or MESHES[seed % len(MESHES)]
    mesh = _mesh(mesh_name)
    cam = _camera(mesh, mesh_name, size, rng)
    L = _light(cam, rng)
    gb = gbuffer(mesh, cam)
    pivot = tuple(float(x) for x in mesh.centre)
    toon = Toon()
    labels = render_tones(Rig(edits=(), pivot=pivot, toon=toon), gb, L, cam).astype(np.int8)
    ys, xs = np.nonzero(gb.mask)
    box = (xs.min() + 0.15 * np.ptp(xs), ys.min() + 0.15 * np.ptp(ys), xs.max() - 0.15 * np.ptp(xs), ys.max() - 0.15 * np.ptp(ys))
    kinds = ("ellipse", "crescent", "polygon", "stroke")
    n = int(shapes or rng.integers(1, 4))
    names = []
    for s in range(n):
        kind = kinds[(seed + s) % len(kinds)]
        names.append(kind)
        m = _shape_mask(kind, size, size, box, rng) & gb.mask
        # paint the tone the template does not have there (light over shadow, shadow over light)
        majority = np.median(labels[m]) if m.any() else 1
        labels[m] = 1 if majority == 0 else 0
    labels = np.where(gb.mask, labels, -1).astype(np.int8)
    key = KeySpec("key0", L, (Painting("key0", cam, labels),))
    return Case(f"drawn_{seed}_{mesh_name}_{'+'.join(names)}", mesh, (key,), toon, None)


def score(rig: Rig, case: Case) -> list[dict[str, float]]:
    """Metrics of a fitted rig (the hard model, key blend included) at every painting of a case."""
    from ._metrics import key_metrics

    out = []
    for k in case.keys:
        for p in k.paintings:
            gb = gbuffer(p.mesh_or(case.mesh), p.camera)
            t = render_tones(rig, gb, k.light, p.camera)
            care = (p.labels >= 0) & gb.mask
            out.append(key_metrics(t, p.labels, care, gb.mask))
    return out


# ------------------------------------------------------------------ shots: deforming faces (issue 13)
#
# A face deforms from key to key: the jaw opens (the lower part of the head turns about a hinge across
# the head, behind its centre) and the head squashes (shorter along the up axis, wider across, volume
# kept). The truth rig is a model_case's, drawn on the rest mesh; each key's painting is what it plays
# on that key's deformed mesh, and the painting carries that mesh (``Painting.mesh``).


def jaw_open(mesh: Mesh, degrees: float, up: int = 1) -> Float[np.ndarray, "V 3"]:
    """The vertices with the jaw opened by ``degrees``: vertices below the hinge height (a fifth of the
    bounding box below the centre, along axis ``up``) turn about an axis across the head (the first
    horizontal axis) through the hinge, weighted from 0 at the hinge to 1 a tenth of the box lower."""
    v = np.array(mesh.vertices)
    lo, hi = mesh.bounds
    h = float(hi[up] - lo[up])
    hinge = np.array(mesh.centre)
    hinge[up] -= 0.2 * h
    w = np.clip((hinge[up] - v[:, up]) / (0.1 * h), 0.0, 1.0)
    across = 0 if up != 0 else 2  # the axis the jaw turns about
    fwd = 3 - up - across
    a = np.radians(degrees) * w
    dy, df = v[:, up] - hinge[up], v[:, fwd] - hinge[fwd]
    v[:, up] = hinge[up] + np.cos(a) * dy - np.sin(a) * df
    v[:, fwd] = hinge[fwd] + np.sin(a) * dy + np.cos(a) * df
    return v


def squash(vertices: Float[np.ndarray, "V 3"], amount: float, centre: Float[np.ndarray, " 3"], up: int = 1
           ) -> Float[np.ndarray, "V 3"]:
    """Squash and stretch about ``centre``: ``1 − amount`` along axis ``up``, ``1/√(1 − amount)`` across."""
    v = np.asarray(vertices, np.float64) - centre
    scale = np.full(3, 1.0 / math.sqrt(1.0 - amount))
    scale[up] = 1.0 - amount
    return v * scale + centre


def deformed_model_case(seed: int, size: int = 128, edits: int | None = None, keys: int = 3,
                        mesh_name: str | None = None, jaw_deg: tuple[float, float] = (0.0, 14.0),
                        squash_by: tuple[float, float] = (0.0, 0.12)) -> Case:
    """``model_case``'s truth rig, painted over a face that deforms from key to key (jaw and squash drawn
    per key from the ranges; key 0 at the ranges' low ends, the rest pose). Each painting holds its
    deformed mesh (rig space); the case's ``mesh`` is the rest pose, the rig's own."""
    base = model_case(seed, size=size, edits=edits, keys=keys, mesh_name=mesh_name)
    rng = np.random.default_rng(10_000 + seed)
    # the rest mesh with MODEL.md's computed normals, as every deformed frame has them (a file's own normals
    # would not follow the jaw)
    rest = mesh_from_arrays(base.mesh.vertices, base.mesh.faces, name=base.mesh.path)
    out = []
    for i, k in enumerate(base.keys):
        jaw = jaw_deg[0] if i == 0 else float(rng.uniform(*jaw_deg))
        sq = squash_by[0] if i == 0 else float(rng.uniform(*squash_by))
        v = squash(jaw_open(rest, jaw), sq, np.asarray(rest.centre))
        posed = rest if jaw == 0 and sq == 0 else mesh_from_arrays(
            v, rest.faces, name=f"{rest.path} (jaw {jaw:.1f}°, squash {sq:.3f})")
        cam = k.paintings[0].camera
        gb = gbuffer(posed, cam)
        t = render_tones(base.truth, gb, k.light, cam)  # type: ignore[arg-type]
        out.append(KeySpec(k.name, k.light, (Painting(k.name, cam, np.where(gb.mask, t, -1).astype(np.int8), posed),)))
    return Case(base.name.replace("model_", "deformed_", 1), rest, tuple(out), base.toon, base.truth)


def turning_head(count: int, degrees: float = 40.0, up: int = 1) -> list[Pose]:
    """``count`` head poses (``rig_to_world``) turning from ``−degrees`` to ``+degrees`` about the up axis, each
    also moved and scaled a little (translation up to 0.7 units, scale 0.8–1.25): a shot's head."""
    axis = np.zeros(3)
    axis[up] = 1.0
    out = []
    for i in range(count):
        t = 0.0 if count == 1 else i / (count - 1)
        ang = math.radians(-degrees + 2 * degrees * t)
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        rot = np.eye(3) + math.sin(ang) * k + (1 - math.cos(ang)) * k @ k  # Rodrigues
        out.append(Pose(rotation=rot, scale=0.8 + 0.45 * t, translation=np.array([0.7 * t - 0.35, 0.2 * t, 0.5 - 0.4 * t])))
    return out


def write_case_job(root: Path, case: Case, poses: Sequence[Pose] | None = None, *, fit: Mapping[str, Any] | None = None,
                   parent: str | None = None, name: str | None = None) -> Path:
    """``root/job.json`` of a case's paintings (targets ``root/paint/<key>.png``), as a TD would give it.

    Without ``poses``: rig space, each painting's posed mesh (``Painting.mesh``) written as
    ``root/pose/<key>.obj`` and named by its keyframe. With ``poses`` (one ``rig_to_world`` per key): a shot in
    world space: every key's light, camera and mesh (posed, or the rest mesh where the painting has none)
    placed in the world by its pose, the mesh written as ``root/pose/<key>.obj``. Either way the job's own
    mesh is the case's (rest pose, rig space)."""
    import trimesh

    from ._targets import write_labels_png

    root.mkdir(parents=True, exist_ok=True)
    keyframes = []
    for i, k in enumerate(case.keys):
        for p in k.paintings:
            write_labels_png(root / "paint" / f"{p.name}.png", p.labels)
            kf: dict[str, Any] = {"name": p.name, "light": [float(x) for x in k.light], "camera": p.camera.to_dict(),
                                  "target": f"paint/{p.name}.png"}
            posed = p.mesh
            if poses is not None:
                pose = poses[i]
                kf.update(light=[float(x) for x in pose.direction_to_world(k.light)],
                          camera=pose.camera_to_world(p.camera).to_dict(), space="world", rig_to_world=pose.to_json())
                rest = posed if posed is not None else case.mesh
                posed = mesh_from_arrays(pose.point_to_world(rest.vertices), rest.faces,
                                         pose.direction_to_world(rest.normals) if rest.normals_from_file else None,
                                         name=rest.path)
            if posed is not None:  # with the mesh's own normals where it has them, as a DCC exports a frame
                (root / "pose").mkdir(exist_ok=True)
                normals = posed.normals if posed.normals_from_file else None
                trimesh.Trimesh(posed.vertices, posed.faces, vertex_normals=normals, process=False).export(
                    root / "pose" / f"{p.name}.obj", include_normals=normals is not None)
                kf["mesh"] = f"pose/{p.name}.obj"
            keyframes.append(kf)
    data: dict[str, Any] = {"name": name or case.name, "mesh": str(Path(case.mesh.path).resolve()), "camera": keyframes[0]["camera"],
                            "keyframes": keyframes, "fit": dict(fit or {})}
    if parent is not None:
        data["parent"] = parent
    path = root / "job.json"
    path.write_text(json.dumps(data, indent=2))
    return path


def write_case_stage(root: Path, case: Case, poses: Sequence[Pose], *, fit: Mapping[str, Any] | None = None,
                     parent: str | None = None, mesh_file: bool = False, name: str | None = None) -> Path:
    """``root/shot.usda`` and ``root/job.json`` of a case as a USD shot: key ``i`` is time code ``i + 1``.

    The stage: ``/Char/Head`` an Xform whose time-sampled transform is key ``i``'s pose; ``/Char/Head/Body``
    the case's mesh, its points time-sampled in the head's space (each painting's posed mesh, or the rest
    mesh); ``/World/Cam`` a camera and ``/World/Key`` a DistantLight, time-sampled to each key's camera and
    light in the world (the mesh's own normals, where it has them, as vertex normals). The job names them all
    as prims (``"scene"``, ``{"prim": …}``) and, unless ``mesh_file``, no mesh file: the rig's mesh is then the
    stage's at the first key (float32 points); with it, the case's mesh file, which a rigid frame snaps to."""
    from pxr import Gf, Usd, UsdGeom, UsdLux, Vt

    from ._targets import write_labels_png

    root.mkdir(parents=True, exist_ok=True)
    stage = Usd.Stage.CreateNew(str(root / "shot.usda"))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    head = UsdGeom.Xform.Define(stage, "/Char/Head").AddTransformOp()
    body = UsdGeom.Mesh.Define(stage, "/Char/Head/Body")
    body.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(case.mesh.faces)))
    body.CreateFaceVertexIndicesAttr(Vt.IntArray([int(i) for i in case.mesh.faces.ravel()]))
    cam = UsdGeom.Camera.Define(stage, "/World/Cam")
    cam_op = cam.AddTransformOp()
    light_op = UsdLux.DistantLight.Define(stage, "/World/Key").AddTransformOp()
    keyframes = []
    for i, k in enumerate(case.keys):
        t, pose, painting = float(i + 1), poses[i], k.paintings[0]
        head.Set(Gf.Matrix4d(pose.matrix.T.tolist()), t)  # USD's matrices are for row vectors
        posed = painting.mesh or case.mesh
        body.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(np.asarray(posed.vertices, np.float32)), t)
        if posed.normals_from_file:
            body.GetNormalsAttr().Set(Vt.Vec3fArray.FromNumpy(np.asarray(posed.normals, np.float32)), t)
            body.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
        c = pose.camera_to_world(painting.camera)
        r_, u_, f_ = c.frame()
        m = np.eye(4)
        m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = r_, u_, -f_, c.position  # a USD camera looks down its −Z
        cam_op.Set(Gf.Matrix4d(m.T.tolist()), t)
        aperture = 20.955
        cam.GetVerticalApertureAttr().Set(aperture, t)
        cam.GetHorizontalApertureAttr().Set(aperture * c.width / c.height, t)
        cam.GetFocalLengthAttr().Set(aperture / (2 * math.tan(math.radians(float(c.fov)) / 2)), t)
        z = pose.direction_to_world(k.light)
        x = np.cross(np.eye(3)[np.argmin(np.abs(z))], z)
        x /= np.linalg.norm(x)
        lm = np.eye(4)
        lm[:3, 0], lm[:3, 1], lm[:3, 2] = x, np.cross(z, x), z  # the light shines along its −Z
        light_op.Set(Gf.Matrix4d(lm.T.tolist()), t)
        write_labels_png(root / "paint" / f"{painting.name}.png", painting.labels)
        keyframes.append({"name": painting.name, "frame": t, "light": {"prim": "/World/Key"},
                          "target": f"paint/{painting.name}.png"})
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(len(case.keys))
    stage.GetRootLayer().Save()
    size = case.keys[0].paintings[0].camera
    data: dict[str, Any] = {"name": name or case.name, "scene": {"usd": "shot.usda", "mesh": "/Char/Head/Body",
                                                         "rig_space": "/Char/Head"},
                            "camera": {"prim": "/World/Cam", "width": size.width, "height": size.height},
                            "keyframes": keyframes, "fit": dict(fit or {})}
    if parent is not None:
        data["parent"] = parent
    if mesh_file:
        data["mesh"] = str(Path(case.mesh.path).resolve())
    path = root / "job.json"
    path.write_text(json.dumps(data, indent=2))
    return path


# ------------------------------------------------------------------ between the keys (issue 9)
#
# Cases whose paintings are given at a few keys only, with a known truth at lights *between* the
# keys: what a rig should play there. Lights between two keys ``A`` and ``B`` are ``slerp(A, B, t)``
# (``fit._sweep.slerp``): ``t = 0`` is ``A``, ``t = 1`` is ``B``.


@dataclass(frozen=True)
class BetweenCase:
    """A fit case (paintings at its keys only) and the truth between its keys.

    - ``case``: what the fitter gets (``case.truth`` is the rig that painted the keys, or None).
    - ``camera``: the one camera of every painting.
    - ``ends``: the lights ``A`` (``t = 0``) and ``B`` (``t = 1``) of the path between the keys;
      ``light(t) = slerp(A, B, t)``.
    - ``key_t``: where each key sits on the path (``(0.0, 1.0)`` for two keys).
    - ``truth_at``: ``t ↦`` the truth's tone image at ``light(t)`` (−1 off the mesh); at a key's
      ``t`` it is that key's painting.
    - ``shape``: for a shape painted in one place at every key (``suzanne_stroke_case``), its pixels
      (``fit._sweep.region_kept`` measures how much of it a rig keeps along the sweep); else None.
    """

    case: Case
    camera: Camera
    ends: tuple[np.ndarray, np.ndarray]
    key_t: tuple[float, ...]
    truth_at: Callable[[float], np.ndarray]
    shape: np.ndarray | None = None

    @property
    def name(self) -> str:
        return self.case.name

    def light(self, t: float) -> np.ndarray:
        from ._sweep import slerp

        return slerp(self.ends[0], self.ends[1], float(t))


def _rotate(v: np.ndarray, axis: np.ndarray, deg: float) -> np.ndarray:
    """``v`` turned by ``deg`` about the unit ``axis`` (Rodrigues)."""
    a = math.radians(deg)
    return v * math.cos(a) + np.cross(axis, v) * math.sin(a) + axis * (axis @ v) * (1.0 - math.cos(a))


def _perpendicular(u: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A random unit vector perpendicular to the unit ``u``."""
    while True:
        w = rng.normal(size=3)
        w = w - (w @ u) * u
        if np.linalg.norm(w) > 1e-3:
            return _unit(w)


def _view_ok(camera: Camera, v: np.ndarray) -> bool:
    """``_light``'s rule: 40–110° off the view direction and not from far below."""
    view = _unit(np.asarray(camera.position) - np.asarray(camera.target))
    ang = math.degrees(math.acos(np.clip(v @ view, -1, 1)))
    return 40 <= ang <= 110 and bool(v[1] > -0.3)


def _light_path(camera: Camera, rng: np.random.Generator, lo_deg: float, hi_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Two lights from the camera's side (``_light``'s rule) ``lo_deg``–``hi_deg`` apart, every light of
    the great circle between them from the camera's side too."""
    from ._sweep import slerp

    while True:
        a = _light(camera, rng)
        ang = float(rng.uniform(lo_deg, hi_deg))
        b = _unit(_rotate(a, _perpendicular(a, rng), ang))
        if all(_view_ok(camera, L) for L in slerp(a, b, np.linspace(0.0, 1.0, 9))):
            return a, b


def _moved_key(k: Key, light: np.ndarray, pivot: np.ndarray, swing_deg: float, rng: np.random.Generator) -> Key:
    """``k`` at another light, its locator swung ``swing_deg`` about ``pivot`` (a random axis, distance
    within ±3 %), size and gain ×0.85–1.15 (gain keeps its sign), rotation ±15°, anisotropy ±0.08."""
    v = np.asarray(k.position, np.float64) - pivot
    r = float(np.linalg.norm(v))
    u = v / r
    u2 = _unit(_rotate(u, _perpendicular(u, rng), swing_deg))
    r2 = r * float(rng.uniform(0.97, 1.03))
    return k.replace(
        light=tuple(float(x) for x in light),
        position=tuple(float(x) for x in pivot + r2 * u2),
        gain=float(np.clip(k.gain * rng.uniform(0.85, 1.15), -4, 4)),
        size=float(np.clip(k.size * rng.uniform(0.85, 1.15), 0.03, 1.0)),
        rotation=float(k.rotation + rng.uniform(-15, 15)),
        anisotropy=float(np.clip(k.anisotropy + rng.uniform(-0.08, 0.08), 0.0, 0.9)),
    )


def key_between(k0: Key, k1: Key, t: float, pivot, light=None) -> Key:
    """The edit's parameters a fraction ``t`` of the way from key ``k0`` to key ``k1``: every parameter
    linear in ``t``; the locator about ``pivot``, its distance linear and its direction by slerp (a
    locator swung round the head moves along its shell at a steady angle)."""
    from ._sweep import slerp

    po = np.asarray(pivot, np.float64)
    v0, v1 = np.asarray(k0.position) - po, np.asarray(k1.position) - po
    r0, r1 = float(np.linalg.norm(v0)), float(np.linalg.norm(v1))
    pos = po + ((1.0 - t) * r0 + t * r1) * slerp(v0 / r0, v1 / r1, t)
    lin = {n: (1.0 - t) * getattr(k0, n) + t * getattr(k1, n) for n in KEY_SCALARS}
    L = k0.light if light is None else tuple(float(x) for x in light)
    return k0.replace(light=tuple(float(x) for x in L), position=tuple(float(x) for x in pos), **{n: float(v) for n, v in lin.items()})


def _one_key_rig(edits: Sequence[Edit], t: float, light, pivot, toon: Toon, key_t: Sequence[float]) -> Rig:
    """The truth as a one-key rig at ``t``: each edit's parameters linear in ``t`` between the keys on either side."""
    kt = list(key_t)
    j = int(np.clip(np.searchsorted(kt, t, side="right") - 1, 0, len(kt) - 2))
    f = float(np.clip((t - kt[j]) / (kt[j + 1] - kt[j]), 0.0, 1.0))
    return Rig(edits=tuple(Edit(e.name, (key_between(e.keys[j], e.keys[j + 1], f, pivot, light),)) for e in edits),
               pivot=tuple(pivot), toon=toon)


def _effect(edits: Sequence[Edit], new: Edit, gb, cam: Camera, pivot, toon: Toon, lights: Sequence[np.ndarray]) -> float:
    """The smallest, over ``lights`` (one per key of ``new``), fraction of mesh pixels that ``new`` changes."""
    out = 1.0
    for ki, L in enumerate(lights):
        before = Rig(edits=tuple(Edit(e.name, (e.keys[ki],)) for e in edits), pivot=pivot, toon=toon)
        after = before.replace(edits=before.edits + (Edit(new.name, (new.keys[ki],)),))
        a, b = render_tones(before, gb, L, cam), render_tones(after, gb, L, cam)
        out = min(out, float(np.mean(a[gb.mask] != b[gb.mask])))
    return out


def _moving_model(seed: int, size: int, n_keys: int, edits: int | None, mesh_name: str | None, min_effect: float,
                  spread: tuple[float, float], swing: tuple[float, float], off_path_deg: float, tag: str,
                  label: int | None = None) -> BetweenCase:
    """A model-made rig whose edits move along a path of key lights (see ``moving_model_case``)."""
    from ._sweep import slerp

    rng = np.random.default_rng(seed)
    mesh_name = mesh_name or MESHES[seed % len(MESHES)]
    mesh = _mesh(mesh_name)
    n_edits = int(edits or rng.integers(1, 5))
    cam = _camera(mesh, mesh_name, size, rng)
    a, b = _light_path(cam, rng, *spread)
    # where the keys sit on the path: the ends and, between them, evenly spaced ± a fifth of a gap
    gap = 1.0 / (n_keys - 1)
    key_t = [0.0] + [k * gap + float(rng.uniform(-0.2, 0.2)) * gap for k in range(1, n_keys - 1)] + [1.0]
    axis = _unit(np.cross(a, b))
    lights = []
    for k, t in enumerate(key_t):
        L = slerp(a, b, t)
        if 0 < k < n_keys - 1 and off_path_deg > 0:  # off the great circle, so that keys make triangles
            L = _unit(_rotate(L, _unit(np.cross(axis, L)), float(rng.choice([-1, 1]) * rng.uniform(0.5, 1.0) * off_path_deg)))
        lights.append(L)
    gb = gbuffer(mesh, cam)
    po = np.asarray(mesh.centre, np.float64)
    pivot = tuple(float(x) for x in po)
    toon = Toon()
    plain0 = render_tones(Rig(edits=(), pivot=pivot, toon=toon), gb, lights[0], cam)
    edit_list: list[Edit] = []
    tries = 0
    while len(edit_list) < n_edits and tries < 200:
        tries += 1
        name = f"e{len(edit_list)}"
        k0 = _random_edit(name, mesh, gb, plain0, lights[0], rng)
        total = float(rng.uniform(*swing))
        end = _moved_key(k0, lights[-1], po, total, rng)
        ks = [k0] + [key_between(k0, end, t, po, L) for t, L in zip(key_t[1:-1], lights[1:-1])] + [end]
        new = Edit(name, tuple(ks))
        if _effect(edit_list, new, gb, cam, pivot, toon, lights) < min_effect:
            continue
        edit_list.append(new)
    truth = Rig(edits=tuple(edit_list), pivot=pivot, toon=toon, interpolation="linear",
                kappa=kappa_for_keys(np.asarray(lights)), mesh_path=mesh.path, name=f"{tag}_{seed if label is None else label}")
    key_specs = []
    for ki, L in enumerate(lights):
        t = render_tones(truth, gb, L, cam)
        key_specs.append(KeySpec(f"key{ki}", L, (Painting(f"key{ki}", cam, np.where(gb.mask, t, -1).astype(np.int8)),)))
    case = Case(f"{tag}_{seed if label is None else label}_{mesh_name}_{len(edit_list)}e_{n_keys}k", mesh, tuple(key_specs), toon, truth)

    def truth_at(t: float) -> np.ndarray:
        rig = _one_key_rig(edit_list, float(t), slerp(a, b, float(t)), pivot, toon, key_t)
        return np.where(gb.mask, render_tones(rig, gb, slerp(a, b, float(t)), cam), -1).astype(np.int8)

    return BetweenCase(case, cam, (a, b), tuple(float(t) for t in key_t), truth_at)


def moving_model_case(seed: int, size: int = 128, edits: int | None = None, mesh_name: str | None = None,
                      min_effect: float = 0.005) -> BetweenCase:
    """A model-made rig on a bundled mesh whose edits *move* between two keys.

    Key lights 40–80° apart, both (and every light between them) from the camera's side. Each edit
    (1–4) is ``model_case``'s random edit at the first key; at the second its locator is swung
    8–20° about the pivot (distance within ±3 %), size and gain drift by ×0.85–1.15 (the gain keeps
    its sign), rotation by ±15°, anisotropy by ±0.08. Every edit changes at least ``min_effect`` of
    the mesh pixels at both keys. The truth at ``t`` between the keys is the one-key rig whose
    parameters are linear in ``t`` (``key_between``) under ``light(t)``; the paintings are the truth
    rig at the two keys (its linear blend plays each key exactly at its own light).
    """
    return _moving_model(seed, size, 2, edits, mesh_name, min_effect, (40.0, 80.0), (8.0, 20.0), 0.0, "moving")


def moving_keys_case(seed: int, size: int = 128, keys: int | None = None, edits: int | None = None,
                     mesh_name: str | None = None, min_effect: float = 0.005) -> BetweenCase:
    """3–5 model-made keys along a path of light, the edits moving along the keys, for leave-one-key-out.

    The path's ends are 70–100° apart (every key then lies within 50° of the keys' mean direction,
    as MODEL.md's linear blend needs); the keys in between sit near even steps along it (± a fifth of
    a step) and 2.5–5° off the great circle, to either side at random (so that they make
    triangles, not one line). Each edit's locator swings 12–30° about the pivot from the first key
    to the last, its other parameters drifting as in ``moving_model_case``; at every key in between
    the parameters are linear in the key's place along the path. ``truth_at(t)`` is the same linear
    in-between at ``light(t)`` on the great circle (the keys between the ends lie a little off it).
    """
    rng = np.random.default_rng(50_000 + seed)
    n = int(keys or rng.integers(3, 6))
    return _moving_model(20_000 + seed, size, n, edits, mesh_name or MESHES[seed % len(MESHES)], min_effect,
                         (70.0, 100.0), (12.0, 30.0), 5.0, "keys", label=seed)


def _shape_centre(box: tuple[float, float, float, float], seed: int) -> tuple[float, float]:
    """The centre ``_shape_mask`` draws first (``cx``, then ``cy``, uniform in ``box``) for a generator seeded ``seed``."""
    g = np.random.default_rng(seed)
    x0, y0, x1, y1 = box
    cx = g.uniform(x0, x1)
    cy = g.uniform(y0, y1)
    return float(cx), float(cy)


def _box_at(box, centre, shift, scale: float, t: float) -> tuple[float, float, float, float]:
    """``box`` scaled by ``1 + t (scale − 1)`` about ``centre`` and moved by ``t · shift``: a shape drawn in
    it (same generator seed) has its centre at ``centre + t · shift`` and its size times that factor."""
    f = 1.0 + t * (scale - 1.0)
    cx, cy = centre
    x0, y0, x1, y1 = box
    dx, dy = t * shift[0], t * shift[1]
    return (cx + (x0 - cx) * f + dx, cy + (y0 - cy) * f + dy, cx + (x1 - cx) * f + dx, cy + (y1 - cy) * f + dy)


def moving_drawn_case(seed: int, size: int = 128, shapes: int | None = None, mesh_name: str | None = None) -> BetweenCase:
    """Shapes drawn in image space (``_shape_mask``: ellipse, crescent, polygon, stroke) that move and
    resize between two keys 40–80° apart.

    Each shape (1–2) is drawn at the first key as ``drawn_case`` draws it; at ``t`` it is the same
    shape (same generator) with its centre moved by ``t`` times a shift of 6–15 % of the mesh's extent
    in the image and its size times ``1 + t (f − 1)``, ``f`` in 0.75–1.3: centre and size linear in
    ``t``. It paints ``drawn_case``'s tone, the one the plain template does not have under most of the
    shape; a shape is kept only where that tone is the same at both keys (it is then the same painted
    tone at every ``t``), it covers at least 0.5 % of the mesh and changes at least half its pixels at
    both keys. ``truth_at(t)``: the shapes at ``t`` painted over the plain toon at ``light(t)``.
    """
    rng = np.random.default_rng(30_000 + seed)
    mesh_name = mesh_name or MESHES[seed % len(MESHES)]
    mesh = _mesh(mesh_name)
    cam = _camera(mesh, mesh_name, size, rng)
    a, b = _light_path(cam, rng, 40.0, 80.0)
    gb = gbuffer(mesh, cam)
    pivot = tuple(float(x) for x in mesh.centre)
    toon = Toon()
    plain = Rig(edits=(), pivot=pivot, toon=toon)

    def template(t: float) -> np.ndarray:
        from ._sweep import slerp

        return render_tones(plain, gb, slerp(a, b, float(t)), cam).astype(np.int8)

    ys, xs = np.nonzero(gb.mask)
    ext = float(min(np.ptp(xs), np.ptp(ys)))
    box = (xs.min() + 0.15 * np.ptp(xs), ys.min() + 0.15 * np.ptp(ys), xs.max() - 0.15 * np.ptp(xs), ys.max() - 0.15 * np.ptp(ys))
    kinds = ("ellipse", "crescent", "polygon", "stroke")
    n = int(shapes or rng.integers(1, 3))
    t0, t1 = template(0.0), template(1.0)
    n_mesh = int(gb.mask.sum())
    drawn: list[tuple[str, int, tuple[float, float], tuple[float, float], float, int]] = []
    tries = 0
    while len(drawn) < n and tries < 100:
        tries += 1
        kind = kinds[(seed + len(drawn)) % len(kinds)]
        g = int(rng.integers(2**31))
        centre = _shape_centre(box, g)
        ang = float(rng.uniform(0, 2 * math.pi))
        dist = float(rng.uniform(0.06, 0.15)) * ext
        shift = (dist * math.cos(ang), dist * math.sin(ang))
        scale = float(rng.uniform(0.75, 1.3))
        m0 = _shape_mask(kind, size, size, box, np.random.default_rng(g)) & gb.mask
        m1 = _shape_mask(kind, size, size, _box_at(box, centre, shift, scale, 1.0), np.random.default_rng(g)) & gb.mask
        if min(m0.sum(), m1.sum()) < 0.005 * n_mesh:
            continue
        tone0 = 1 if np.median(t0[m0]) == 0 else 0
        tone1 = 1 if np.median(t1[m1]) == 0 else 0
        if tone0 != tone1 or np.mean(t0[m0] != tone0) < 0.5 or np.mean(t1[m1] != tone1) < 0.5:
            continue
        drawn.append((kind, g, centre, shift, scale, tone0))

    def truth_at(t: float) -> np.ndarray:
        labels = template(t)
        for kind, g, centre, shift, scale, tone in drawn:
            m = _shape_mask(kind, size, size, _box_at(box, centre, shift, scale, float(t)), np.random.default_rng(g)) & gb.mask
            labels[m] = tone
        return np.where(gb.mask, labels, -1).astype(np.int8)

    keys = tuple(KeySpec(f"key{i}", L, (Painting(f"key{i}", cam, truth_at(float(i))),)) for i, L in enumerate((a, b)))
    names = "+".join(d[0] for d in drawn)
    case = Case(f"movingdrawn_{seed}_{mesh_name}_{names}", mesh, keys, toon, None)
    return BetweenCase(case, cam, (a, b), (0.0, 1.0), truth_at)


STROKE_LIGHTS = ((-60.0, 30.0), (60.0, 30.0))
"""``suzanne_stroke_case``'s key lights, (azimuth, elevation) in degrees."""


def suzanne_stroke(size: int = 128) -> tuple[Mesh, Camera, np.ndarray]:
    """Suzanne, a camera in front of her (a little above), and a shadow stroke across her forehead
    (a polyline of five points placed relative to the mesh's extent in the image, 6 % of it thick)."""
    from PIL import Image, ImageDraw

    mesh = _mesh("suzanne")
    cam = Camera.framing(mesh, size, size, direction=(0.0, 0.15, 1.0), fov=30)
    gb = gbuffer(mesh, cam)
    ys, xs = np.nonzero(gb.mask)
    x0, y0, w, h = xs.min(), ys.min(), np.ptp(xs), np.ptp(ys)
    pts = [(x0 + w * fx, y0 + h * fy) for fx, fy in ((0.36, 0.16), (0.44, 0.11), (0.52, 0.10), (0.60, 0.12), (0.66, 0.17))]
    im = Image.new("L", (size, size), 0)
    ImageDraw.Draw(im).line(pts, fill=255, width=max(3, int(round(0.06 * w))), joint="curve")
    return mesh, cam, (np.asarray(im) > 127) & gb.mask


def suzanne_stroke_case(size: int = 128) -> BetweenCase:
    """Issue 9's example: Suzanne, the same forehead shadow stroke (image space, one camera) painted at
    azimuth −60° and +60°, elevation 30°, over the plain toon. The truth between the keys is the same
    stroke over the plain toon at ``light(t)``; ``shape`` is the stroke's pixels."""
    from shadingrig.rigs import light_from_angles

    mesh, cam, stroke = suzanne_stroke(size)
    gb = gbuffer(mesh, cam)
    toon = Toon()
    plain = Rig(edits=(), pivot=tuple(float(x) for x in mesh.centre), toon=toon)
    a, b = (np.asarray(light_from_angles(az, el), np.float64) for az, el in STROKE_LIGHTS)

    def truth_at(t: float) -> np.ndarray:
        from ._sweep import slerp

        labels = render_tones(plain, gb, slerp(a, b, float(t)), cam).astype(np.int8)
        labels[stroke] = 0
        return np.where(gb.mask, labels, -1).astype(np.int8)

    keys = tuple(KeySpec(f"az{int(az):+d}", L, (Painting(f"az{int(az):+d}", cam, truth_at(float(i))),))
                 for i, ((az, _), L) in enumerate(zip(STROKE_LIGHTS, (a, b))))
    case = Case("suzanne_stroke", mesh, keys, toon, None)
    return BetweenCase(case, cam, (a, b), (0.0, 1.0), truth_at, stroke)


def spoiled(rig: Rig, degrees: float, size_factor: float, rotation_deg: float, seed: int = 1) -> Rig:
    """``rig`` moved off a little, alike at every key: each edit's locators turned ``degrees`` about one
    axis through the pivot (random per edit, perpendicular to its first key's locator, which so moves
    ``degrees``; the other keys' by at most that), its sizes times ``size_factor`` (kept in (0, 1]) and
    its rotations plus ``rotation_deg``; every distance from the pivot and every other parameter kept.

    A fit started from ``spoiled(case.truth, ...)`` shows how much of the in-between the keys pin down:
    a rig the keys cannot tell from the truth is as good a fit of them, whatever it plays between them
    (``benchmarks/between_ceiling.py``; docs/fitter.md, "What limits the look between keys today").
    """
    rng = np.random.default_rng(seed)
    po = np.asarray(rig.pivot, np.float64)
    edits = []
    for e in rig.edits:
        axis = _perpendicular(_unit(np.asarray(e.keys[0].position, np.float64) - po), rng)
        edits.append(e.replace(keys=tuple(
            k.replace(position=tuple(float(x) for x in po + _rotate(np.asarray(k.position, np.float64) - po, axis, degrees)),
                      size=float(np.clip(k.size * size_factor, 1e-3, 1.0)), rotation=float(k.rotation + rotation_deg))
            for k in e.keys)))
    return rig.replace(edits=tuple(edits))


def held_out_iou(rig: Rig, bc: BetweenCase, ts: Sequence[float] = (0.25, 0.5, 0.75)) -> list[float]:
    """The rig's shadow IoU against ``bc``'s truth at ``light(t)`` for each ``t`` (over the mesh)."""
    from ._metrics import shadow_iou

    gb = gbuffer(bc.case.mesh, bc.camera)
    return [shadow_iou(render_tones(rig, gb, bc.light(t), bc.camera), bc.truth_at(t), gb.mask) for t in ts]


def kept_along(rig: Rig, bc: BetweenCase, count: int = 17) -> np.ndarray:
    """For a case with a ``shape``: the fraction of its pixels in shadow at each of ``count`` lights from
    key to key (``slerp``, the keys included)."""
    from ._sweep import region_kept, sweep_ts

    if bc.shape is None:
        raise ValueError(f"{bc.name} has no shape painted in one place")
    gb = gbuffer(bc.case.mesh, bc.camera)
    tones = np.asarray([render_tones(rig, gb, bc.light(t), bc.camera) for t in sweep_ts(count, include_ends=True)])
    return region_kept(tones, bc.shape)
