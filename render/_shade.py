"""The public face of the model: a ``Rig`` and NumPy arrays in, the field and tones out.

``shading_field`` evaluates every edit of a rig at one light (MODEL.md's key
interpolation) and returns ``S``; ``render_tones`` turns a G-buffer into
MODEL.md's tone codes; ``tone_rgba`` colours them with the rig's toon block.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Bool, Float, Int

from shadingrig.rigs import OFF, OUTLINE, LightLike, Rig, ShadingRigError, Vector3, normalize_light, rig_params
from shadingrig.rigs.internal import FORWARD_AXES, UP_AXES

from ._model import as_params, field, tones

if TYPE_CHECKING:  # pragma: no cover
    from shadingrig.rigs import Camera
    from ._gbuffer import GBuffer


_field_jit = jax.jit(field)


def rig_axes(rig: Rig) -> tuple[jnp.ndarray, jnp.ndarray]:
    """The rig's up axis ``a`` and its forward fallback, in JAX's float dtype."""
    dt = jnp.result_type(float)
    return jnp.asarray(UP_AXES[rig.up], dtype=dt), jnp.asarray(FORWARD_AXES[rig.up], dtype=dt)


def rig_edit_params(rig: Rig, light: Vector3, frame: float | None = None):
    """Every edit's parameters at ``light`` (or ``frame``) as a stacked ``EditParams``."""
    return as_params(rig_params(rig, np.asarray(light, dtype=np.float64), frame))


def shading_field(
    rig: Rig,
    position: Float[np.ndarray, "*batch 3"],
    normal: Float[np.ndarray, "*batch 3"],
    light: LightLike,
    visible: Bool[np.ndarray, "*batch"] | None = None,
    frame: float | None = None,
) -> Float[np.ndarray, "*batch"]:
    """MODEL.md's field ``S = D + Σ_i B_i`` of ``rig`` at ``light``, for points of any leading shape.

    **Arguments:**

    - ``rig``: the rig; each edit is evaluated at ``light`` by the key blend
      (or at ``frame`` for a rig driven by frame).
    - ``position``, ``normal``: shading points and unit normals, rig space, ``(..., 3)``.
    - ``light``: direction towards the light (normalised here).
    - ``visible``: shadow-ray visibility; used when the rig casts shadows
      (``D = −1`` where occluded).

    **Returns:** ``S`` with the leading shape of ``position`` (NumPy, JAX's float dtype).
    """
    L = normalize_light(light, rig.up)
    p = np.asarray(position)
    n = np.asarray(normal)
    if p.shape != n.shape or p.shape[-1:] != (3,):
        raise ShadingRigError(f"position and normal must both be (..., 3), got {p.shape} and {n.shape}")
    lead = p.shape[:-1]
    dt = jnp.result_type(float)
    up, fwd = rig_axes(rig)
    vis = None
    if rig.toon.cast_shadows and visible is not None:
        vis = jnp.asarray(np.asarray(visible, dtype=bool).reshape(-1))
    s = _field_jit(
        rig_edit_params(rig, L, frame),
        jnp.asarray(p.reshape(-1, 3), dtype=dt),
        jnp.asarray(n.reshape(-1, 3), dtype=dt),
        jnp.asarray(L, dtype=dt),
        up,
        fwd,
        vis,
    )
    return np.asarray(s).reshape(lead)


def view_vectors(camera: "Camera", position: Float[np.ndarray, "*batch 3"]) -> Float[np.ndarray, "*batch 3"]:
    """Unit vectors from each point towards the camera (the view direction for orthographic cameras)."""
    pos = np.asarray(camera.position, dtype=np.float64)
    if camera.projection == "orthographic":
        v = pos - np.asarray(camera.target, dtype=np.float64)
        return np.broadcast_to(v / np.linalg.norm(v), np.shape(position)).copy()
    v = pos - np.asarray(position, dtype=np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def render_field(
    rig: Rig, gbuffer: "GBuffer", light: LightLike, frame: float | None = None
) -> Float[np.ndarray, "H W"]:
    """The field ``S`` over a G-buffer's pixels, NaN off the mesh."""
    if rig.toon.cast_shadows and gbuffer.visible is None:
        raise ShadingRigError("this rig casts shadows: trace the G-buffer with light=... to get shadow-ray visibility")
    s = shading_field(rig, gbuffer.position, gbuffer.normal, light, gbuffer.visible, frame)
    return np.where(gbuffer.mask, s, np.nan)


def render_tones(
    rig: Rig,
    gbuffer: "GBuffer",
    light: LightLike,
    camera: "Camera",
    frame: float | None = None,
) -> Int[np.ndarray, "H W"]:
    """MODEL.md's tone image: −1 off the mesh, 0 shadow, 1 lit, 2 highlight, 3 outline."""
    s = render_field(rig, gbuffer, light, frame)
    t = rig.toon
    ndv = None
    if t.outline_threshold is not None:
        ndv = np.sum(np.asarray(gbuffer.normal, np.float64) * view_vectors(camera, gbuffer.position), axis=-1)
    out = tones(
        jnp.asarray(np.nan_to_num(s, nan=0.0)),
        t.shadow_threshold,
        t.highlight_threshold,
        None if ndv is None else jnp.asarray(ndv),
        t.outline_threshold,
        jnp.asarray(gbuffer.mask),
    )
    return np.asarray(out)


def tone_rgba(rig: Rig, tone_image: Int[np.ndarray, "H W"]) -> np.ndarray:
    """Colour a tone image with the rig's toon block as 8-bit RGBA (alpha 0 off the mesh).

    shadow = base · shade_intensity, lit = base,
    highlight = base + (1 − base) · highlight_intensity, outline = outline_color;
    display (sRGB) values used as they are.
    """
    t = rig.toon
    base = np.asarray(t.base_color, dtype=np.float64)
    palette = np.stack(  # one row a tone code, SHADOW to OUTLINE, so the codes index it
        [
            base * t.shade_intensity,
            base,
            base + (1.0 - base) * t.highlight_intensity,
            np.asarray(t.outline_color, dtype=np.float64),
        ]
    )
    tone_image = np.asarray(tone_image)
    rgb = palette[np.clip(tone_image, 0, OUTLINE)]
    alpha = (tone_image != OFF).astype(np.float64)
    rgba = np.concatenate([rgb, alpha[..., None]], axis=-1)
    rgba[tone_image == OFF] = 0.0
    return np.round(np.clip(rgba, 0.0, 1.0) * 255.0).astype(np.uint8)
