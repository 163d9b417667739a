"""Shared fixtures: one per G-buffer backend (Mitsuba-tests style), and the bundled meshes.

The geometry modules are imported under jaxtyping's import hook with beartype,
so every annotated shape and dtype is checked while the tests run.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from jaxtyping import install_import_hook

with install_import_hook(
    ["shadingrig.rigs._mesh", "shadingrig.rigs._camera", "shadingrig.render._gbuffer",
     "shadingrig.render._mitsuba", "shadingrig.render._embree"],
    "beartype.beartype",
):
    from shadingrig.rigs import _camera, _mesh  # noqa: F401
    from shadingrig.render import _embree, _gbuffer, _mitsuba  # noqa: F401

def missing(why: str) -> None:
    """A dependency CI is meant to install is missing: fail in CI (``CI`` set), skip elsewhere."""
    if os.environ.get("CI"):
        pytest.fail(why)
    pytest.skip(why)


MESHES = Path(__file__).resolve().parent.parent / "examples" / "meshes"
sys.path.insert(0, str(Path(__file__).resolve().parent))  # for tests/_support.py


@pytest.fixture(params=["mitsuba", "embree"])
def backend(request) -> str:
    """Each G-buffer backend by name; embree is skipped where embreex does not import."""
    if request.param == "embree" and not _embree.has_embree:
        missing("embreex is not installed: run tests/run.sh, which installs the test dependencies")
    return request.param


@pytest.fixture(scope="session")
def spot():
    return _mesh.load_mesh(MESHES / "spot.obj")


@pytest.fixture(scope="session")
def suzanne():
    return _mesh.load_mesh(MESHES / "suzanne.obj")
