"""shadingrig: a differentiable Shading Rig fitter.

Subpackages: ``shadingrig.rigs`` (the rig data model, its parameter table and JSON schema, meshes,
cameras and the exporters; no JAX), ``shadingrig.render`` (G-buffers, the model of MODEL.md in JAX,
the viewer), ``shadingrig.fit`` (paintovers in, a rig out) and ``shadingrig.batch`` (many jobs).
"""

from typing import Any


def __getattr__(name: str) -> Any:
    # ``shadingrig.__version__`` is rigs' (read once from the installed metadata), looked up on first use:
    # importing this top package must not load numpy, so the command line can set OpenBLAS's thread
    # count before numpy reads it (cli/_cli.py).
    if name == "__version__":
        from .rigs import __version__

        return __version__
    raise AttributeError(f"module 'shadingrig' has no attribute {name!r}")
