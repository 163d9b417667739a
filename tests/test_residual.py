"""The fitter's edit-by-edit Jacobian against float64, at the pixel counts the fitter uses."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from shadingrig.fit.internal import DEFAULT_FREE, N_LAT, N_LON, EditValues, Scale, Shell, anchor_frames, pack, unpack_one
from shadingrig.render import EditParams, edit_push
from shadingrig.rigs import KEY_PARAMS


def _jacobian(dtype, p, n, params):
    free = DEFAULT_FREE
    # a shell of outer radius 1.2 + a little latitude dependence, so that R(u) has a derivative
    table = 1.2 + 0.1 * np.sin(np.linspace(-1.5, 1.5, N_LAT))[:, None] * np.ones((1, N_LON))
    shell = Shell(jnp.asarray(table, dtype), jnp.zeros(3, dtype), jnp.asarray(2.5, dtype))
    scale = Scale(jnp.asarray([0.0, 0.0, 0.0], dtype), jnp.asarray(2.5, dtype), shell)
    anchor_np = anchor_frames(np.asarray([[0.2, 0.3, 1.0]]))
    raw = jnp.asarray(pack(EditValues(**{k: np.asarray([params[k]], np.float64) for k in KEY_PARAMS}), free, scale, anchor_np)[0],
                      dtype)
    anchor = jnp.asarray(anchor_np[0], dtype)
    fixed = EditParams(**{k: jnp.asarray(params[k], dtype) for k in EditParams._fields})
    args = [jnp.asarray(a, dtype) for a in (p, n, [0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])]
    f = lambda r: edit_push(unpack_one(r, fixed, anchor, free, scale), *args, 0.3)
    return np.asarray(jax.jit(jax.jacfwd(f))(raw), dtype=np.float64)


def test_float32_jacobian_over_every_free_parameter_matches_float64():
    """jacfwd over all free raw parameters (tangents that miss the normal weight included) at 8k points.

    Guards the normal weight's form: ``jnp.maximum(x, 0)`` under ``vmap(jvp)`` gave wrong float32
    tangents from about 3.5k points up on jaxlib 0.10.2 (found by benchmarks/fit.py); ``jax.nn.relu`` does not.
    """
    rng = np.random.default_rng(11)
    n_pts = 8192
    p = rng.normal(size=(n_pts, 3)) * 0.6 + np.array([0.0, 0.0, 0.6])
    n = rng.normal(size=(n_pts, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    params = dict(position=np.array([0.3, 0.4, 2.0]), pivot=np.zeros(3), gain=1.3, size=0.3, rotation=20.0, bend=0.1,
                  bulge=-0.1, anisotropy=0.3, sharpness=0.4, radius=2.6, normal_smoothing=0.4, projection=0.0)
    j32 = _jacobian(jnp.float32, p, n, params)
    with jax.enable_x64(True):
        j64 = _jacobian(jnp.float64, p, n, params)
    assert np.linalg.norm(j32 - j64) / np.linalg.norm(j64) < 1e-3
