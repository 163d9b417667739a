"""Helpers the test files share (``tests/`` is put on ``sys.path`` by ``conftest.py``)."""

from __future__ import annotations

import importlib.util
from pathlib import Path


def load_test_module(name: str):
    """Another test file of this folder as a module (its cases and helpers), e.g. ``load_test_module("test_fit")``."""
    spec = importlib.util.spec_from_file_location(f"_shadingrig_{name}", Path(__file__).with_name(f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
