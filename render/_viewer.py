"""The interactive viewer (``shadingrig view``): one self-contained HTML page that plays a rig live in WebGL2.

The page holds everything (no network; it opens from disk): the mesh as
base64 binary buffers (float32 positions and MODEL.md normals, uint32
triangles: 36 bytes a triangle before base64, ~3.3 MB for 100k triangles),
the rig's tables as one base64 float32 buffer, the toon block and key
markers as JSON, and the code inline: the GLSL of MODEL.md
(``render/viewer/model.glsl``: the key blend and the nine steps of one
edit), the two passes that use it and the page's JavaScript (plain WebGL2,
no library; ``docs/viewer.md`` says why).

The rig's tables are one RGBA32F texture of 4-float texels (layout in
``model.glsl``): per edit ``[pivot, projection] [key start, key count,
triangle start, triangle count] [blend centre c, segment start] [segment
count]``; per key ``[L_k, frame] [p_k, G] [σ, θ_r, b, g] [α, s, ρ, k_n]
[X_k]``; per triangle of the linear blend ``[i, j, k] [inverse, row-major, 3
texels]``; per boundary segment ``[a, b]``. Keys are stored edit after edit,
by frame within an edit for frame-driven rigs, and the blend plan is
``rigs._blend.blend_plan``'s (through the OSL exporter's ``blend_defaults``,
so the viewer and the OSL shader bake the same plan).

URL parameters of the page (for scripted views and the tests):
``camera`` (a camera's JSON, ``Camera.to_dict``; with ``width`` and
``height`` the canvas gets exactly that size), ``light=x,y,z`` or
``azimuth=…&elevation=…`` (degrees, the rig's up axis), ``frame``,
``mode`` (``rig``, ``plain``, ``edit:NAME``), ``output=tones`` (tone codes
instead of colours), ``locators=1``, ``influence=1``, ``ui=0`` (no panel),
``blend=inline`` (the key blend in the shading pass instead of its own pass).
"""

from __future__ import annotations

import base64
import html
import json
import os
from importlib import resources
from pathlib import Path
import re
from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np
from jaxtyping import Float

from shadingrig.rigs import KEY_SCALARS, Camera, Mesh, Rig, ShadingRigError, check_output_file, load_mesh, write_text_atomic
from shadingrig.rigs.internal import FORWARD_AXES, UP_AXES

from ._clusters import mesh_clusters


@runtime_checkable
class ViewerKeyframe(Protocol):
    """What the page reads of a keyframe (``shadingrig.fit.Keyframe`` is one): its name, light, frame,
    camera and painting."""

    name: str
    light: Any
    frame: float | None
    camera: Camera
    target_path: Any


@runtime_checkable
class ViewerJob(Protocol):
    """What the page reads of a job (``shadingrig.fit.Job`` is one, as ``load_job`` returns it): its
    camera and keyframes. The renderer takes the job loaded; it does not read job files (the fitter does)."""

    camera: Camera
    keyframes: Sequence[ViewerKeyframe]

TEMPLATE_FILES = ("viewer.html", "viewer.js", "model.glsl", "blend.glsl", "blend.frag.glsl", "shade.vert.glsl", "shade.frag.glsl")
"""The page's static parts, package data under ``shadingrig/render/viewer/``."""

TEXEL_SCALARS: tuple[str, ...] = tuple(n for n in KEY_SCALARS if n != "gain")
"""Per-key scalars in the key's third and fourth texels, in the table's order (the gain sits in the second,
beside the position); ``model.glsl`` reads them in this order."""

SAME_LIGHT = 1e-6
"""Key lights closer than this (``1 − L·L'``) are one marker on the light sphere."""


def _template(name: str) -> str:
    return resources.files("shadingrig.render").joinpath("viewer", name).read_text(encoding="utf-8")


def _b64(a: np.ndarray, dtype: str) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype=dtype).tobytes()).decode("ascii")


def rig_tables(rig: Rig) -> tuple[Float[np.ndarray, "N 4"], dict[str, int]]:
    """The rig's tables as texels (see the module doc), and where each table starts (``edit``, ``key``, ``tri``, ``seg``).

    **Returns:** ``(texels (N, 4) float32, bases)``; raises ``ShadingRigError`` naming the
    edit whose key lights the linear blend cannot place.
    """
    from shadingrig.rigs.export import blend_defaults, ordered_keys, uses_linear_blend

    keys_by_edit = [ordered_keys(rig, e) for e in rig.edits]
    starts, flat = [], []
    for ks in keys_by_edit:
        starts.append(len(flat))
        flat.extend(ks)
    linear = uses_linear_blend(rig)
    plan = blend_defaults(keys_by_edit, starts, [e.name for e in rig.edits]) if linear and rig.edits else None
    n_e, n_k = len(rig.edits), len(flat)
    n_t = len(plan["tri_keys"]) // 3 if plan else 0
    n_s = len(plan["seg_keys"]) // 2 if plan else 0
    edits = np.zeros((n_e, 4, 4))
    for i, (e, ks, k0) in enumerate(zip(rig.edits, keys_by_edit, starts)):
        edits[i, 0] = [*e.pivot_or(rig.pivot), 1.0 if e.projection == "light" else 0.0]
        if plan:
            edits[i, 1] = [k0, len(ks), plan["edit_tri_start"][i], plan["edit_tri_count"][i]]
            edits[i, 2] = [*plan["edit_blend_centre"][3 * i:3 * i + 3], plan["edit_seg_start"][i]]
            edits[i, 3, 0] = plan["edit_seg_count"][i]
        else:  # the spherical-Gaussian blend weighs every key: no triangles, no boundary segments
            edits[i, 1] = [k0, len(ks), 0, 0]
    keys = np.zeros((n_k, 5, 4))
    for j, k in enumerate(flat):
        keys[j, 0] = [*k.light, k.frame if k.frame is not None else 0.0]
        keys[j, 1] = [*k.position, k.gain]
        keys[j, 2:4] = np.reshape([getattr(k, nm) for nm in TEXEL_SCALARS], (2, 4))
        if plan:
            keys[j, 4, :3] = plan["key_point"][3 * j:3 * j + 3]
    tris = np.zeros((n_t, 4, 4))
    segs = np.zeros((n_s, 4))
    if plan:
        for t in range(n_t):
            tris[t, 0, :3] = plan["tri_keys"][3 * t:3 * t + 3]
            inverse = np.zeros(12)
            inverse[:9] = plan["tri_inverse"][9 * t:9 * t + 9]
            tris[t, 1:] = inverse.reshape(3, 4)
        for s in range(n_s):
            segs[s, :2] = plan["seg_keys"][2 * s:2 * s + 2]
    parts = [edits.reshape(-1, 4), keys.reshape(-1, 4), tris.reshape(-1, 4), segs]
    bases = {"edit": 0, "key": 4 * n_e, "tri": 4 * n_e + 5 * n_k, "seg": 4 * n_e + 5 * n_k + 4 * n_t}
    texels = np.concatenate(parts, axis=0).astype(np.float32) if any(len(p) for p in parts) else np.zeros((1, 4), np.float32)
    # a float64 that float32 cannot hold (past ~3.4e38) became inf above, and would be NaN in the shader
    if not np.all(np.isfinite(texels)):
        raise ShadingRigError("the rig has numbers float32 cannot hold: check its positions and radii")
    return texels, bases


def key_markers(rig: Rig, names: dict[tuple[float, float, float], str] | None = None) -> list[dict[str, Any]]:
    """The distinct key lights (frames, for frame-driven rigs) in the order they first appear: the light
    sphere's markers and the play button's stops. ``names`` maps a light to a keyframe's name."""
    out: list[dict[str, Any]] = []
    for e in rig.edits:
        for k in e.keys:
            L = np.asarray(k.light, dtype=np.float64)
            if rig.drive == "frame":
                if any(m["frame"] == k.frame for m in out):
                    continue
            elif any(1.0 - float(L @ np.asarray(m["light"])) < SAME_LIGHT for m in out):
                continue
            name = None
            for light, nm in (names or {}).items():
                if 1.0 - float(L @ np.asarray(light)) < SAME_LIGHT:
                    name = nm
            label = f"frame {k.frame:g}" if rig.drive == "frame" else f"key {len(out)}"
            out.append({"name": name or label, "light": [float(x) for x in L], "frame": k.frame})
    if rig.drive == "frame":
        out.sort(key=lambda m: m["frame"])
    return out


def default_camera(rig: Rig, mesh: Mesh, width: int = 512, height: int = 512) -> Camera:
    """The first view: the whole mesh framed from the front (+Z for Y up, −Y for Z up), as ``shadingrig render``."""
    if rig.up == "Z":
        c = Camera.framing(mesh, width, height, direction=(0.0, -1.0, 0.0))
        return Camera(position=c.position, target=c.target, up=(0.0, 0.0, 1.0), fov=c.fov, width=width, height=height)
    return Camera.framing(mesh, width, height)


def _job_camera(job: ViewerJob) -> Camera:
    """The view the page opens with: the job's camera, or, for a shot given in world space (its ``camera`` is
    in the world), the first keyframe's, which the job has taken into rig space."""
    if getattr(job, "space", "rig") == "world" and job.keyframes:
        return job.keyframes[0].camera
    return job.camera


def _keyframes(job: ViewerJob) -> list[dict[str, Any]]:
    out = []
    for kf in job.keyframes:
        image = None
        if kf.target_path is not None and Path(kf.target_path).is_file():
            image = "data:image/png;base64," + base64.b64encode(Path(kf.target_path).read_bytes()).decode("ascii")
        if image is None:
            continue
        out.append({"name": kf.name, "light": [float(x) for x in kf.light], "frame": kf.frame,
                    "camera": kf.camera.to_dict(), "image": image})
    return out


def viewer_data(rig: Rig, mesh: Mesh, camera: Camera | None = None, job: ViewerJob | None = None) -> dict[str, Any]:
    """Everything the page reads (its ``#sr-data`` JSON): the rig's tables, toon block, markers and the mesh."""
    texels, bases = rig_tables(rig)
    names = {tuple(float(x) for x in kf.light): kf.name for kf in job.keyframes} if job else None
    markers = key_markers(rig, names)
    if job is not None and rig.drive == "light":  # the job's keyframes are stops too, even where no edit keys them
        for kf in job.keyframes:
            if not any(1.0 - float(np.asarray(kf.light) @ np.asarray(m["light"])) < SAME_LIGHT for m in markers):
                markers.append({"name": kf.name, "light": [float(x) for x in kf.light], "frame": kf.frame})
    frames = None
    if rig.drive == "frame":
        fs = [float(k.frame) for e in rig.edits for k in e.keys if k.frame is not None]
        frames = [min(fs), max(fs)] if fs else [0.0, 1.0]
    cam = camera or (_job_camera(job) if job is not None else default_camera(rig, mesh))
    clusters = mesh_clusters(mesh.vertices, mesh.faces, mesh.normals)
    if markers:
        light = markers[0]["light"]
    else:
        light = [0.5, 0.6, 0.62] if rig.up == "Y" else [0.5, -0.62, 0.6]
    return {
        "name": rig.name,
        "up": rig.up,
        "upAxis": list(UP_AXES[rig.up]),
        "fwdAxis": list(FORWARD_AXES[rig.up]),
        "drive": rig.drive,
        "interpolation": rig.interpolation,
        "kappa": float(rig.kappa),
        "toon": rig.toon.to_dict(),
        "edits": [{"name": e.name, "keys": len(e.keys)} for e in rig.edits],
        "tables": _b64(texels, "<f4"),
        "bases": bases,
        "keyLights": markers,
        "frames": frames,
        "light": [float(x) for x in light],
        "camera": cam.to_dict(),
        "keyframes": _keyframes(job) if job is not None else None,
        "mesh": {
            "vertices": _b64(mesh.vertices, "<f4"),
            "normals": _b64(mesh.normals, "<f4"),
            "faces": _b64(np.asarray(mesh.faces)[clusters.order], "<u4"),  # cluster after cluster
            "vertices_count": int(len(mesh.vertices)),
            "faces_count": int(len(mesh.faces)),
            "centre": [float(x) for x in mesh.centre],
            "diagonal": float(mesh.diagonal),
            # render/_clusters.py: per cluster (first triangle, count) and (centre, radius, normal axis, phi)
            "clusters": {"count": int(len(clusters.ranges)), "ranges": _b64(clusters.ranges, "<u4"),
                         "bounds": _b64(clusters.bounds, "<f4")},
        },
    }


_PLACEHOLDER = re.compile(r"\{\{[A-Z]+\}\}")
"""A placeholder of the page template (``{{TITLE}}``)."""


def _script_safe(text: str) -> str:
    """Text that cannot close its ``<script>`` element early."""
    return text.replace("</", "<\\/")


def viewer_html(rig: Rig, mesh: Mesh, *, camera: Camera | None = None, job: ViewerJob | None = None,
                title: str | None = None) -> str:
    """The viewer page as text (see the module doc): ``rig`` live on ``mesh``.

    **Arguments:** ``camera``, the first view (default: the job's camera, else
    ``default_camera``); ``job``, whose keyframes' paintings are shown over the
    view at their key's camera and light; ``title``, the page's (default the rig's name).
    """
    name = title or rig.name or (Path(rig.mesh_path).stem if rig.mesh_path else "rig")
    data = json.dumps(viewer_data(rig, mesh, camera, job), allow_nan=False, separators=(",", ":")).replace("<", "\\u003c")
    drive = "frame" if rig.drive == "frame" else f"light, {rig.interpolation} blend"
    info = (f"{len(rig.edits)} edit(s), {sum(len(e.keys) for e in rig.edits)} key(s), driven by {drive}; "
            f"{len(mesh.faces)} triangles")
    subs = {
        "{{TITLE}}": html.escape(f"shadingrig view: {name}"),
        "{{INFO}}": html.escape(info),
        "{{DATA}}": data,
        "{{MODEL}}": _script_safe(_template("model.glsl")),
        "{{BLENDLIB}}": _script_safe(_template("blend.glsl")),
        "{{BLEND}}": _script_safe(_template("blend.frag.glsl")),
        "{{VERT}}": _script_safe(_template("shade.vert.glsl")),
        "{{FRAG}}": _script_safe(_template("shade.frag.glsl")),
        "{{SCRIPT}}": _script_safe(_template("viewer.js")),
    }
    # One pass over the template only: what is put in (a rig's name in the title, the data) is never
    # searched for placeholders again, so a name that reads "{{SCRIPT}}" stays text.
    return _PLACEHOLDER.sub(lambda m: subs[m.group(0)], _template("viewer.html"))


def view_rig(rig_path: str | os.PathLike[str], out: str | os.PathLike[str] | None = None, *,
             job: ViewerJob | None = None) -> Path:
    """``shadingrig view``: write the viewer page of the rig file (default ``<rig>.html`` beside it).

    ``job``: a job as ``shadingrig.fit.load_job`` returns it (``require_targets=False``), whose
    keyframes' paintings the page shows over their views. Errors a user can cause (the rig, its mesh, the job, the output place) are
    ``ShadingRigError`` with the messages ``shadingrig render`` gives.
    """
    rig_path = Path(rig_path)
    target = Path(out) if out is not None else rig_path.with_suffix(".html")
    check_output_file(target)
    rig = Rig.load(rig_path)
    if rig.mesh_path is None:
        raise ShadingRigError(f"{rig_path}: the rig names no mesh.path to view")
    mesh = load_mesh(rig.mesh_path)
    return write_text_atomic(target, viewer_html(rig, mesh, job=job, title=rig.name or rig_path.stem))


def file_url(path: str | os.PathLike[str], query: dict[str, Any] | None = None) -> str:
    """``file://`` URL of a page with URL parameters (``camera`` as JSON)."""
    from urllib.parse import urlencode

    url = Path(path).resolve().as_uri()
    if query:
        q = {k: (json.dumps(v, separators=(",", ":")) if isinstance(v, dict) else
                 ",".join(repr(float(x)) for x in v) if isinstance(v, (list, tuple, np.ndarray)) else v)
             for k, v in query.items()}
        url += "?" + urlencode(q)
    return url


CHROMIUM_ARGS: tuple[str, ...] = ("--use-angle=swiftshader", "--enable-unsafe-swiftshader")
"""Headless Chromium's flags for WebGL2 on SwiftShader (software GL), as the tests and the benchmark run it."""


def chromium_path() -> str | None:
    """The system Chromium (``$SHADINGRIG_CHROMIUM``, else ``chromium`` or ``chromium-browser`` on the PATH), or None."""
    import shutil

    env = os.environ.get("SHADINGRIG_CHROMIUM")
    if env:
        return env if Path(env).is_file() else None
    return shutil.which("chromium") or shutil.which("chromium-browser")


def read_tones(page: Any) -> np.ndarray:
    """The tone image (−1 off the mesh, 0–3 MODEL.md's codes, row 0 at the top) of an open viewer page
    (a Playwright page), at its canvas's size."""
    r = page.evaluate("shadingrig.readTones()")
    raw = np.frombuffer(base64.b64decode(r["tones"]), dtype=np.uint8)
    return raw.reshape(r["height"], r["width"]).astype(np.int32) - 1
