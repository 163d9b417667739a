"""The forward direction: meshes, cameras, G-buffers and the Shading Rig model in JAX."""

from ._model import EditParams as EditParams, edit_push as edit_push, field as field, tones as tones
from ._shade import (
    render_field as render_field,
    render_tones as render_tones,
    shading_field as shading_field,
    tone_rgba as tone_rgba,
)
from shadingrig.rigs import Camera as Camera, MESH_FORMATS as MESH_FORMATS, Mesh as Mesh, load_mesh as load_mesh, mesh_from_arrays as mesh_from_arrays
from ._gbuffer import GBuffer as GBuffer, Hits as Hits, gbuffer as gbuffer, BACKENDS as BACKENDS
from ._viewer import view_rig as view_rig, viewer_html as viewer_html
