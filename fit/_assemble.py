"""The output rig: the fitted values stored as they are at every key, with the locked edits kept first.

MODEL.md version 2's linear blend is exact at the keys, so a key's stored values are what the rig plays at
its light, and the values the solve scored are the values written. Rotations are unwrapped from key to key
first (``unwrap_rotations``): seeded at each key on its own, one edit can hold one orientation at two keys
360° apart, and the blend would spin its shape through a whole turn between them.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np
from jaxtyping import Float

from shadingrig.rigs import Edit, Mesh, Rig, Toon

from ._problem import KeySpec
from ._sweep import neighbour_pairs
from ._values import EditValues, rig_edits


def unwrap_rotation(rot: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """The representative of each ``rot`` (± multiples of 360°) nearest to ``ref`` (degrees)."""
    return rot + 360.0 * np.round((ref - rot) / 360.0)


def unwrap_rotations(values: EditValues, lights: Sequence[Float[np.ndarray, " 3"]]) -> EditValues:
    """Rotations unwrapped key to key along the blend's neighbour pairs (breadth first from key 0)."""
    if values.gain.shape[0] < 2:
        return values
    rot = np.array(values.rotation)
    pairs = neighbour_pairs(np.asarray(lights))
    seen, queue = {0}, deque([0])
    while queue:
        k = queue.popleft()
        for a, b in pairs:
            for here, there in ((a, b), (b, a)):
                if here == k and there not in seen:
                    rot[there] = unwrap_rotation(rot[there], rot[k])
                    seen.add(there)
                    queue.append(there)
    return values.replace(rotation=rot)


def build_rig(mesh: Mesh, keys: Sequence[KeySpec], toon: Toon, up: str, names: Sequence[str], values: EditValues,
              locked_edits: Sequence[Edit] = (), name: str | None = None) -> Rig:
    """The output rig: ``locked_edits`` as they were, then one edit per fitted one (``names[i]``, its values
    at key ``k`` stored at key ``k``'s light and frame), about the mesh's centre, linear blend."""
    lights = [np.asarray(k.light, np.float64) for k in keys]
    return Rig(
        edits=tuple(locked_edits) + rig_edits(names, values, lights, [k.frame for k in keys]),
        pivot=tuple(float(x) for x in mesh.centre),
        mesh_path=str(mesh.path) if getattr(mesh, "path", None) else None,
        mesh_sha256=getattr(mesh, "sha256", None),
        up=up,  # type: ignore[arg-type]
        toon=toon,
        interpolation="linear",
        name=name,
    )
