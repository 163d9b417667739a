"""Reading a JSON file a user gives (rig, job, manifest): every way it can fail is one line naming the file."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from ._errors import ShadingRigError, why_not_a_file


ODD_JSON = "nested too deep or a number too long"
"""Why ``json.loads`` raised something other than ``JSONDecodeError`` (``RecursionError``, or ``ValueError`` for
an integer of more than 4300 digits)."""


def read_json_text(path: str | os.PathLike[str], what: str, max_bytes: int | None = None) -> str:
    """The text of the ``what`` file at ``path`` (UTF-8), refusing a missing file, a folder, a link loop,
    one larger than ``max_bytes`` (before reading it) and undecodable bytes."""
    p = Path(path)
    if not p.is_file():
        why = why_not_a_file(p, f"a {what} file")
        raise ShadingRigError(f"{p}: no such {what} file" if why == "does not exist" else f"{p}: {why}: give the {what}'s .json file")
    try:
        size = p.stat().st_size
        if max_bytes is not None and size > max_bytes:
            raise ShadingRigError(f"{p}: {size / 2**20:.0f} MiB, more than the {max_bytes // 2**20} MiB a {what} file may be")
        return p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ShadingRigError(f"{p}: cannot read the {what} file ({e})") from None


def parse_json(text: str, source: str) -> Any:
    """``json.loads`` with its failures as one-line ``ShadingRigError``s naming ``source``."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise ShadingRigError(f"{source}: not valid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    except (RecursionError, ValueError) as e:  # nesting past Python's stack; an integer of > 4300 digits
        raise ShadingRigError(f"{source}: not a JSON file shadingrig reads ({type(e).__name__}: {ODD_JSON})") from None


def read_json(path: str | os.PathLike[str], what: str, max_bytes: int | None = None) -> Any:
    """``read_json_text`` then ``parse_json``."""
    return parse_json(read_json_text(path, what, max_bytes), str(path))
