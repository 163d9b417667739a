"""shadingrig: a differentiable Shading Rig fitter.

Subpackages: ``shadingrig.rigs`` (the rig data model, its JSON schema and the
exporters), ``shadingrig.render`` (meshes, cameras, G-buffers and the model of
MODEL.md in JAX) and ``shadingrig.fit`` (paintovers in, a rig out).
"""

from .rigs import __version__ as __version__
