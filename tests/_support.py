"""Helpers the test files share (``tests/`` is put on ``sys.path`` by ``conftest.py``).

The sample rigs of the exporter tests are built here, once: :func:`sample_rig` (random keys over given
lights, every parameter varied, drawn from a seeded generator in the table's order, so a test's rig is
the same on every run), :func:`random_key` and :func:`random_scalars` under it; and the small vector
helpers those tests share (:func:`unit`, :func:`around`), and :func:`bpy_python`.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from shadingrig.rigs import KEY_SCALARS, Edit, Key, Rig, validate_rig

REPO = Path(__file__).resolve().parent.parent
MESHES = REPO / "examples" / "meshes"

Vec3 = tuple[float, float, float]


def load_test_module(name: str):
    """Another test file of this folder as a module (its cases and helpers), e.g. ``load_test_module("test_fit")``."""
    spec = importlib.util.spec_from_file_location(f"_shadingrig_{name}", Path(__file__).with_name(f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def bpy_python() -> str:
    """The bpy venv's python (``SHADINGRIG_BPY_PYTHON``, default ``<repo>/.venv-bpy/bin/python``), or fail
    (CI) / skip (locally) where it is missing."""
    from conftest import missing

    exe = os.environ.get("SHADINGRIG_BPY_PYTHON") or str(REPO / ".venv-bpy" / "bin" / "python")
    if not Path(exe).exists():
        missing(f"the bpy venv's python {exe} is missing: run tests/run.sh, which creates it "
                "(or set SHADINGRIG_BPY_PYTHON)")
    return exe


# ------------------------------------------------------------------ directions
def unit(v: Any) -> Vec3:
    """``v`` scaled to unit length."""
    v = np.asarray(v, dtype=np.float64)
    v = v / np.linalg.norm(v)
    return (float(v[0]), float(v[1]), float(v[2]))


def around(axis: Any, deg: float, az: float) -> Vec3:
    """The direction ``deg`` degrees from ``axis``, at azimuth ``az`` degrees about it."""
    a = np.asarray(unit(axis))
    t = np.cross(a, [0.0, 0.0, 1.0] if abs(a[2]) < 0.9 else [1.0, 0.0, 0.0])
    t /= np.linalg.norm(t)
    b = np.cross(a, t)
    th, ph = np.radians(deg), np.radians(az)
    return unit(np.cos(th) * a + np.sin(th) * (np.cos(ph) * t + np.sin(ph) * b))


LIGHTS = [unit([0.3, 0.8, 0.5]), unit([-0.7, 0.4, 0.4]), unit([0.5, -0.2, 0.8])]
"""Three key lights well apart (the exporter tests' default key set)."""


# ------------------------------------------------------------------ random keys and rigs
SAMPLE_RANGES: dict[str, tuple[float, float]] = {
    "gain": (-1.5, 1.5),
    "size": (0.1, 0.3),
    "rotation": (-90.0, 90.0),
    "bend": (-0.3, 0.3),
    "bulge": (-0.3, 0.3),
    "anisotropy": (0.0, 0.5),
    "sharpness": (0.0, 1.0),
    "radius": (0.6, 1.2),  # in mesh diagonals: random_key's scale
    "normal_smoothing": (0.0, 1.0),
}
"""Where the sample rigs draw a key's scalars: inside MODEL.md's ranges, away from their ends, so every
parameter varies and no edit is degenerate."""


def random_scalars(
    rng: np.random.Generator, ranges: Mapping[str, tuple[float, float]] = SAMPLE_RANGES,
    scale: Mapping[str, float] | None = None,
) -> dict[str, float]:
    """One key's scalar parameters, each ``scale[name] × uniform(ranges[name])`` (scale 1 where not given),
    drawn in the table's order (``KEY_SCALARS``), so one seed gives the same values everywhere."""
    scale = scale or {}
    out = {}
    for name in KEY_SCALARS:
        lo, hi = ranges[name]
        u = rng.uniform(lo, hi)
        out[name] = float(scale[name] * u) if name in scale else float(u)
    return out


def random_key(
    rng: np.random.Generator, light: Sequence[float], *, centre: Sequence[float] = (0.0, 0.0, 0.0),
    reach: float, diagonal: float = 1.0, ranges: Mapping[str, tuple[float, float]] = SAMPLE_RANGES,
    frame: float | None = None,
) -> Key:
    """A key at ``light``: its locator ``reach`` from ``centre`` in a random direction, its scalars
    :func:`random_scalars` (the radius in units of ``diagonal``)."""
    direction = np.asarray(unit(rng.normal(size=3)))
    position = tuple(float(c) for c in np.asarray(centre, dtype=np.float64) + reach * direction)
    return Key(light=tuple(light), position=position, frame=frame,  # type: ignore[arg-type]
               **random_scalars(rng, ranges, {"radius": diagonal}))


def sample_rig(
    edit_lights: Sequence[Sequence[Sequence[float]]],
    *,
    seed: int = 0,
    names: Sequence[str] | None = None,
    centre: Sequence[float] = (0.0, 0.0, 0.0),
    diagonal: float = 1.0,
    reach: float | None = None,
    ranges: Mapping[str, tuple[float, float]] = SAMPLE_RANGES,
    drive: str = "light",
    frames: tuple[float, float] = (1, 10),
    framed: Sequence[int] = (),
    light_projected: Sequence[int] = (),
    pivots: Mapping[int, Sequence[float]] | None = None,
    locked: Sequence[int] = (),
    **rig: Any,
) -> Rig:
    """A valid rig of random keys around a mesh (``centre``, ``diagonal``), checked by ``validate_rig``.

    **Arguments:**

    - ``edit_lights``: one list of key lights per edit; edit ``i`` is named ``names[i]`` (default
      ``"edit i"``) and has a :func:`random_key` at each light, its locator ``reach`` from the centre
      (default ``0.6 × diagonal``).
    - ``drive``, ``frames``, ``framed``: where the rig is driven by frame (and for the edits in ``framed``),
      the keys get frames ``first + step × k`` for ``frames = (first, step)``, ``k`` a shuffled order of
      the keys (exporters must sort them).
    - ``light_projected``, ``pivots``, ``locked``: by edit index, the edits projected from the light,
      with a pivot of their own, locked.
    - ``rig``: the ``Rig``'s other fields (``pivot`` defaults to ``centre``).
    """
    rng = np.random.default_rng(seed)
    reach = 0.6 * diagonal if reach is None else reach
    pivots = pivots or {}
    edits = []
    for i, lights in enumerate(edit_lights):
        order = rng.permutation(len(lights))
        with_frames = drive == "frame" or i in framed
        keys = tuple(
            random_key(rng, L, centre=centre, reach=reach, diagonal=diagonal, ranges=ranges,
                       frame=float(frames[0] + frames[1] * order[j]) if with_frames else None)
            for j, L in enumerate(lights)
        )
        pivot = pivots.get(i)
        edits.append(Edit(
            name=names[i] if names is not None else f"edit {i}",
            keys=keys,
            projection="light" if i in light_projected else "pivot",
            pivot=None if pivot is None else tuple(float(c) for c in pivot),  # type: ignore[arg-type]
            locked=i in locked,
        ))
    rig.setdefault("pivot", tuple(float(c) for c in centre))
    out = Rig(edits=tuple(edits), drive=drive, **rig)  # type: ignore[arg-type]
    validate_rig(out)
    return out
