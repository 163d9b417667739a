"""What the fitter and the tools around it (benchmarks, tests) use of ``render`` beyond its public names.

As with ``equinox.internal`` for optimistix: stable within one shadingrig version only. The fitter
needs the model's batched pieces (``as_params``, ``edit_pushes``, ``soft_tones``); the viewer's browser
tests and benchmark need its page helpers. No module outside ``render`` imports a ``render._module``
(the import contract in pyproject.toml).
"""

from ._clusters import Clusters as Clusters, mesh_clusters as mesh_clusters
from ._embree import has_embree as has_embree
from ._model import as_params as as_params, edit_pushes as edit_pushes, soft_tones as soft_tones
from ._shade import rig_axes as rig_axes, rig_edit_params as rig_edit_params
from ._viewer import CHROMIUM_ARGS as CHROMIUM_ARGS, TEMPLATE_FILES as TEMPLATE_FILES
from ._viewer import chromium_path as chromium_path, file_url as file_url, read_tones as read_tones
