"""The installed shadingrig's version, read once from the package metadata (``pyproject.toml``'s ``version``).

The one place the version is written is ``pyproject.toml``; everything that
records or prints a version (rig files' fit record, batch summaries, error
messages, ``shadingrig --version``) reads :data:`__version__` from here.
"""

from __future__ import annotations

from importlib import metadata


def _installed_version() -> str:
    try:
        return metadata.version("shadingrig")
    except metadata.PackageNotFoundError:  # a source tree used without `pip install -e .`
        return "0+unknown"


__version__: str = _installed_version()
