"""The test command's run-time type checks (``--jaxtyping-packages`` in pyproject.toml's pytest addopts).

Every library package runs under jaxtyping's import hook with beartype while the tests run, so each
annotation is held to what the functions really take and give; the CLI package is left out (Typer calls
its callbacks its own way). The hook's decorator sits under ``@jax.jit``, so a jitted function is checked
when it is traced and still compiles once per shape.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from _support import LIGHTS, MESHES, sample_rig, unit
from shadingrig.rigs import light_from_angles, load_mesh


def _checked(request) -> bool:
    return bool(request.config.getoption("jaxtyping_packages", None))


def test_the_library_runs_under_the_checks_and_the_cli_does_not(request):
    if not _checked(request):
        pytest.skip("run without --jaxtyping-packages (addopts overridden, e.g. to time the checks)")
    import shadingrig.batch._run
    import shadingrig.fit._solve
    import shadingrig.render._shade
    import shadingrig.rigs._lights
    import shadingrig._cli  # noqa: F401

    for name in ("shadingrig.rigs._lights", "shadingrig.render._shade", "shadingrig.fit._solve", "shadingrig.batch._run"):
        assert type(sys.modules[name].__loader__).__name__ == "_JaxtypingLoader", name
    assert type(sys.modules["shadingrig._cli"].__loader__).__name__ != "_JaxtypingLoader"
    # a call against the annotations fails at the call (unchecked, float("10") would read it)
    from jaxtyping import TypeCheckError

    with pytest.raises(TypeCheckError, match="azimuth"):
        light_from_angles("10", 20.0)  # type: ignore[arg-type]


def test_the_field_compiles_once_per_shape_under_the_checks():
    """``shading_field``'s jitted model is traced (and checked) once for a shape; another light reuses it."""
    from shadingrig.render import shading_field
    from shadingrig.render._shade import _field_jit

    mesh = load_mesh(MESHES / "spot.obj")
    rig = sample_rig([LIGHTS, LIGHTS[:2]], centre=tuple(mesh.vertices.mean(axis=0)), diagonal=mesh.diagonal)
    idx = np.random.default_rng(3).choice(len(mesh.vertices), 200, replace=False)
    p, n = mesh.vertices[idx], mesh.normals[idx]
    start = _field_jit._cache_size()
    first = shading_field(rig, p, n, LIGHTS[0])
    before = _field_jit._cache_size()
    assert before <= start + 1
    again = shading_field(rig, p, n, LIGHTS[0])
    other = shading_field(rig, p, n, unit([0.1, 0.9, 0.3]))
    assert _field_jit._cache_size() == before
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)
