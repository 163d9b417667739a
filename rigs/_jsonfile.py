"""JSON files: reading one a user gives (rig, job, manifest), every way it can fail one line naming the file;
and the plain values (``json_value``) that writing one needs."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np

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


def json_value(
    obj: Any,
    *,
    non_finite: Literal["null", "text", "keep"] = "null",
    other: Literal["keep", "text"] = "keep",
) -> Any:
    """A JSON-ready deep copy of ``obj``: mappings to dicts with text keys, tuples, lists and NumPy arrays to
    lists, NumPy scalars to Python numbers, paths to POSIX text.

    **Arguments:**

    - ``non_finite``: what a NaN or ±inf float becomes, since JSON has no such number: ``"null"``
      (``None``: a rig's ``fit`` record), ``"text"`` (``"nan"``, ``"inf"``: a report's cell) or ``"keep"``
      (left for the writer's ``allow_nan=False`` to refuse: a job file).
    - ``other``: what any other object becomes: ``"keep"`` (left as it is) or ``"text"`` (``str(obj)``).
    """

    def plain(v: Any) -> Any:
        if isinstance(v, Mapping):
            return {str(k): plain(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, np.ndarray):
            return plain(v.tolist())
        if isinstance(v, np.generic):
            return plain(v.item())
        if isinstance(v, Path):
            return v.as_posix()
        if isinstance(v, float) and not math.isfinite(v) and non_finite != "keep":
            return None if non_finite == "null" else str(v)
        if other == "text" and not (v is None or isinstance(v, (str, int, float, bool))):
            return str(v)
        return v

    return plain(obj)
