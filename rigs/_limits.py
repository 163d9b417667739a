"""The limits on what shadingrig reads: past them a file or value is refused by name, before any work.

Each limit keeps a number finite in float32 evaluation or a job's memory and time bounded; the rig
schema (``rigs/schema/rig.schema.json``) states the same numbers for rig files.
"""

from __future__ import annotations

COORD_MAX = 1e6
"""Largest |coordinate| (mesh units) of a locator, pivot or camera: squared distances stay finite in float32."""

NAME_MAX = 256
"""Longest rig or edit name (characters)."""

IMAGE_SIDE_MAX = 8192
"""Largest camera or target width and height (pixels)."""

IMAGE_PIXELS_MAX = 8192 * 8192
"""Most pixels in one camera or target image."""

RIG_FILE_MAX = 64 * 2**20
"""Largest rig file (bytes)."""

EDITS_MAX = 1024
"""Most edits in one rig."""

KEYS_MAX = 256
"""Most keys of one edit."""
