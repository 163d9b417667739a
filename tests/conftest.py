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


_LOADGROUP_LOST = ""


def pytest_collection_finish(session) -> None:
    """On a pytest-xdist worker under ``--dist loadgroup`` (tests/run.sh), check that the groups hold.

    xdist keeps a ``xdist_group`` on one worker by a ``@group`` suffix on each test's node id; with pytest
    9.2.0 the suffix no longer takes (pytest-xdist#1386) and every worker then builds each module fixture
    (a batch of fits, a browser, a fitted case) again, silently: seen as two workers each running
    test_batch.py's batch. pyproject.toml pins the pytest that groups; where it does not, every grouped
    test fails at set-up with the reason (an error raised on a worker would reach the user as xdist's
    INTERNALERROR, without it).
    """
    global _LOADGROUP_LOST
    config = session.config
    if not (hasattr(config, "workerinput") and getattr(config.option, "loadgroup", False)):  # xdist sets it on workers
        return
    lost = [i.nodeid for i in session.items if i.get_closest_marker("xdist_group") and "@" not in i.nodeid]
    if lost:
        _LOADGROUP_LOST = (
            f"pytest-xdist's loadgroup is not grouping ({len(lost)} grouped tests without their @group): pytest "
            f"{pytest.__version__} with it builds module fixtures on every worker; install the pytest pyproject.toml "
            "pins (bash install.sh --no-demo --extras=test)"
        )


def pytest_runtest_setup(item) -> None:
    if _LOADGROUP_LOST and item.get_closest_marker("xdist_group"):
        pytest.fail(_LOADGROUP_LOST, pytrace=False)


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
