"""Shared fixtures: one per G-buffer backend (Mitsuba-tests style), and the bundled meshes.

Every library package (shadingrig.rigs, .render, .fit, .batch) is imported under jaxtyping's
import hook with beartype (``--jaxtyping-packages`` in pyproject.toml's pytest addopts), so every
annotated type, shape and dtype is checked while the tests run.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from shadingrig.rigs import _mesh
from shadingrig.render import _embree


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
