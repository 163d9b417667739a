"""Render-side timings at 512² on spot, in one run: ``python benchmarks/render.py``.

Prints, warm (after a warm-up) and as the median of 5 runs:

- the G-buffer time per backend (``benchmarks/gbuffer.py``'s ``time_gbuffer``
  and camera, camera rays only);
- the time of MODEL.md's field ``S`` for a rig of 8 edits (2 keys each) over
  512² points that all lie on the mesh: through the public
  ``shadingrig.render.shading_field`` (key blend, NumPy in and out) and
  through the jitted core ``shadingrig.render.field`` directly (arrays
  already on the device, ``block_until_ready``);
- the compile time: ``shading_field``'s first call (trace, compile, run; and
  that less the warm time) and the core's ahead-of-time ``lower(...).compile()``;

each also as a ratio against the Mitsuba G-buffer time measured in the same run.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from gbuffer import bench_setup, median_time, time_gbuffer  # benchmarks/gbuffer.py (this script's folder is on sys.path)
from shadingrig.render import BACKENDS, Camera, field, gbuffer, shading_field
from shadingrig.render.internal import rig_axes, rig_edit_params
from shadingrig.rigs import Edit, Key, Rig, light_from_angles

REPEAT = 5
N_EDITS = 8


def surface_points(mesh, n_points: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n_points`` shading points and normals, all on the mesh: the hits of a G-buffer, resampled."""
    side = 1024
    while True:
        cam = Camera.framing(mesh, side, side, direction=(0.4, 0.3, 1.0), margin=0.95)
        gb = gbuffer(mesh, cam, "mitsuba")
        pos, nrm = gb.position[gb.mask], gb.normal[gb.mask]
        if len(pos) >= n_points or side >= 4096:
            break
        side *= 2
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(pos), size=n_points, replace=len(pos) < n_points)
    return np.ascontiguousarray(pos[idx], dtype=np.float64), np.ascontiguousarray(nrm[idx], dtype=np.float64)


def eight_edit_rig(mesh, pos: np.ndarray, nrm: np.ndarray, seed: int = 1) -> Rig:
    """A rig of 8 edits, two keys each, locators just off the surface, every parameter in use."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(mesh.vertices).min(0), np.asarray(mesh.vertices).max(0)
    diag = float(np.linalg.norm(hi - lo))
    lights = (tuple(light_from_angles(-60, 35)), tuple(light_from_angles(40, 50)))
    edits = []
    for i, j in enumerate(rng.choice(len(pos), size=N_EDITS, replace=False)):
        p = pos[j] + 0.05 * diag * nrm[j]
        keys = tuple(
            Key(light=L, position=tuple((p + 0.02 * diag * k * nrm[j]).tolist()),
                gain=float(rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 1.5)), size=float(rng.uniform(0.08, 0.25)),
                rotation=float(rng.uniform(-90, 90)), bend=float(rng.uniform(-0.3, 0.3)),
                bulge=float(rng.uniform(-0.3, 0.3)), anisotropy=float(rng.uniform(0, 0.7)),
                sharpness=float(rng.uniform(0, 1)), radius=float(rng.uniform(0.3, 1.0) * diag),
                normal_smoothing=float(rng.uniform(0, 1)))
            for k, L in enumerate(lights)
        )
        edits.append(Edit(f"edit{i}", keys, projection="light" if i == N_EDITS - 1 else "pivot"))
    return Rig(edits=tuple(edits), pivot=tuple((0.5 * (lo + hi)).tolist()), kappa=10.0)


def main() -> None:
    args, mesh, camera = bench_setup(__doc__)
    n = args.size * args.size
    print(f"render benchmarks, {mesh.path} ({len(mesh.faces)} faces), {args.size}×{args.size}; "
          f"warm, median of {REPEAT}; JAX on {jax.devices()[0].platform} ({jnp.result_type(float)})")

    # ------------------------------------------------- G-buffer (benchmarks/gbuffer.py)
    gb_times = {b: time_gbuffer(mesh, camera, b, repeat=REPEAT) for b in BACKENDS}
    base = gb_times["mitsuba"]
    print(f"G-buffer, camera rays (coverage {gbuffer(mesh, camera, 'mitsuba').coverage:.0%}):")
    for b, t in gb_times.items():
        print(f"  {b:28s} {t:9.4f} s   {t / base:6.2f}× mitsuba G-buffer")

    # ------------------------------------------------- the field S, 8 edits, every point on the mesh
    pos, nrm = surface_points(mesh, n)
    rig = eight_edit_rig(mesh, pos, nrm)
    L = light_from_angles(-20, 40)

    t0 = time.perf_counter()
    s = shading_field(rig, pos, nrm, L)
    first = time.perf_counter() - t0
    assert s.shape == (n,) and np.all(np.isfinite(s))
    t_public = median_time(lambda: shading_field(rig, pos, nrm, L), REPEAT)

    dt = jnp.result_type(float)
    up, fwd = rig_axes(rig)
    args_core = (rig_edit_params(rig, L), jax.device_put(jnp.asarray(pos, dtype=dt)),
                 jax.device_put(jnp.asarray(nrm, dtype=dt)), jnp.asarray(L, dtype=dt), up, fwd)
    t0 = time.perf_counter()
    core = jax.jit(field).lower(*args_core).compile()
    compile_core = time.perf_counter() - t0
    t_core = median_time(lambda: core(*args_core).block_until_ready(), REPEAT)
    assert np.allclose(np.asarray(core(*args_core)), s, atol=1e-5)

    print(f"field S, {N_EDITS} edits × 2 keys, {n} points all on the mesh:")
    rows = [
        ("shading_field (public API)", t_public),
        ("field (jitted core)", t_core),
        ("shading_field 1st call", first),
        ("  of which compile (1st−warm)", first - t_public),
        ("field lower().compile()", compile_core),
    ]
    for label, t in rows:
        print(f"  {label:28s} {t:9.4f} s   {t / base:6.2f}× mitsuba G-buffer")
    print(f"  per point, jitted core       {t_core / n * 1e9:9.1f} ns   ({t_core / N_EDITS / n * 1e9:.1f} ns per edit)")


if __name__ == "__main__":
    main()
