"""G-buffer time at 512² on spot, per backend, warm: ``python benchmarks/gbuffer.py``.

Each backend traces once to warm up (Mitsuba compiles its kernels, both build
their acceleration structure, cached per mesh), then the median of 3 runs is
printed in seconds and as a ratio against Mitsuba measured in the same run;
once without a light (camera rays only) and once with one (plus shadow rays).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from shadingrig.render import BACKENDS, Camera, Mesh, gbuffer, load_mesh

SPOT = Path(__file__).resolve().parent.parent / "examples" / "meshes" / "spot.obj"


def median_time(fn, repeat: int = 3) -> float:
    """Median wall time in seconds of ``repeat`` calls of ``fn``, after one warm-up call (compiles, caches)."""
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def time_gbuffer(mesh, camera, backend: str, light=None, repeat: int = 3) -> float:
    """Median wall time in seconds of ``repeat`` warm ``gbuffer`` calls."""
    return median_time(lambda: gbuffer(mesh, camera, backend, light=light), repeat)


def bench_setup(doc: str) -> tuple[argparse.Namespace, Mesh, Camera]:
    """The command line both render benchmarks take (``--size``, ``--mesh``), the mesh and the camera they time."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--size", type=int, default=512, help="image width and height in pixels (default 512)")
    parser.add_argument("--mesh", type=Path, default=SPOT, help="mesh file (default: the bundled spot.obj)")
    args = parser.parse_args()
    mesh = load_mesh(args.mesh)
    return args, mesh, Camera.framing(mesh, args.size, args.size, direction=(0.4, 0.3, 1.0), margin=0.8)


def main() -> None:
    args, mesh, camera = bench_setup(__doc__)
    print(f"G-buffer, {mesh.path} ({len(mesh.faces)} faces), {args.size}×{args.size}, "
          f"coverage {gbuffer(mesh, camera, 'embree').coverage:.0%}; warm, median of 3")
    for label, light in (("camera rays", None), ("+ shadow rays", [-0.5, 0.6, 0.4])):
        base = None
        for backend in BACKENDS:
            t = time_gbuffer(mesh, camera, backend, light)
            base = base or t
            print(f"  {label:14s} {backend:8s} {t:8.4f} s   {t / base:5.2f}× mitsuba")


if __name__ == "__main__":
    main()
