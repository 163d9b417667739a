"""The manifest of a batch: the job files to fit, each with its output folder's name and its overrides.

A manifest is a JSON list or JSON lines, each entry a path or an object
(paths relative to the manifest)::

    ["a/job.json", {"job": "a/job.json", "name": "a_tight", "overrides": {"fit": {"max_edits": 4}}}]
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shadingrig.rigs import ProblemsError, ShadingRigError
from shadingrig.rigs.internal import ODD_JSON

_NAME_OK = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-")
_KEYS = {"job", "name", "overrides"}


class ManifestError(ProblemsError):
    """A manifest that cannot be read; ``problems`` lists every problem, each with its entry (``line 4: ...``)."""


@dataclass(frozen=True)
class BatchEntry:
    """One job of a manifest: its ``name`` (the output folder), the job file (absolute), overrides."""

    name: str
    job: Path
    overrides: dict[str, Any] = field(default_factory=dict)


def _default_name(job: Path) -> str:
    """The job file's stem; for ``job.json`` (what ``shadingrig paintover`` writes) its folder's name."""
    return job.parent.name if job.stem == "job" and job.parent.name else job.stem


def _read_text(p: Path) -> str:
    try:
        return p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ShadingRigError(f"{p}: no such manifest") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ShadingRigError(f"{p}: cannot read the manifest ({e})") from None


def _json_lines(text: str, problems: list[str]) -> list[tuple[str, Any]]:
    """The entries of JSON lines, each with ``line N``; a line that does not parse goes to ``problems``."""
    items: list[tuple[str, Any]] = []
    for n, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        try:
            items.append((f"line {n}", json.loads(s)))
        except (RecursionError, ValueError) as e:
            if not isinstance(e, json.JSONDecodeError):
                problems.append(f"line {n}: {ODD_JSON}")
                continue
            problems.append(f"line {n}: not valid JSON ({e.msg} at column {e.colno}): "
                            "give a JSON list of jobs, or one job (a path or an object) per line")
    return items


def _items(text: str, source: Path, problems: list[str]) -> list[tuple[str, Any]]:
    """The manifest's entries, each with where it is (``[i]`` in a list, ``line N`` in JSON lines)."""
    try:
        whole = json.loads(text)
    except (RecursionError, ValueError) as e:
        if not isinstance(e, json.JSONDecodeError):
            raise ShadingRigError(f"{source}: not a manifest shadingrig reads ({type(e).__name__}: {ODD_JSON})") from None
        return _json_lines(text, problems)
    if isinstance(whole, list):
        return [(f"[{i}]", v) for i, v in enumerate(whole)]
    return [("line 1", whole)]


def _entry(where: str, item: Any, base: Path, seen: Mapping[str, str]) -> BatchEntry | str:
    """The entry ``item`` (at ``where``; paths relative to ``base``), or the problem with it."""
    if isinstance(item, str):
        item = {"job": item}
    if not isinstance(item, Mapping):
        return f"{where}: an entry is a job path or an object with \"job\", got {type(item).__name__}"
    unknown = sorted(set(item) - _KEYS)
    if unknown:
        return (f"{where}: unknown key{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))} "
                "(an entry has \"job\", \"name\" and \"overrides\")")
    job = item.get("job")
    if not isinstance(job, str) or not job:
        return f"{where}: \"job\" must be the path of a job file, relative to the manifest"
    overrides = item.get("overrides", {})
    if not isinstance(overrides, Mapping):
        return f"{where}: \"overrides\" must be an object merged over the job file, got {type(overrides).__name__}"
    job_path = (base / job).resolve()
    name = item.get("name", _default_name(job_path))
    if not isinstance(name, str) or not name or name.startswith(".") or not set(name) <= _NAME_OK:
        return f"{where}: name {name!r} cannot name a folder: use letters, digits, '.', '_', '-' (not starting with '.')"
    if name in seen:
        return f"{where}: name {name!r} is already the name of {seen[name]}: give each entry its own \"name\""
    return BatchEntry(name=name, job=job_path, overrides=json.loads(json.dumps(overrides)))


def read_manifest(path: str | os.PathLike[str]) -> list[BatchEntry]:
    """Read a manifest: a JSON list, or JSON lines (blank lines and lines starting with ``#`` skipped).

    Each entry is a job path or ``{"job": PATH, "name": NAME, "overrides": {...}}``
    (``name`` and ``overrides`` optional). Paths are relative to the manifest.
    The default name is the job file's stem, or its folder's name for a file
    named ``job.json``. Names must be unique and made of letters, digits,
    ``.``, ``_``, ``-`` (not starting with ``.``): each names a folder.

    Raises ``ManifestError`` listing every problem. Job files are not read
    here: a missing one fails its job, not the batch.
    """
    p = Path(path)
    text = _read_text(p)
    base = p.resolve().parent
    problems: list[str] = []
    entries: list[BatchEntry] = []
    seen: dict[str, str] = {}
    for where, item in _items(text, p, problems):
        entry = _entry(where, item, base, seen)
        if isinstance(entry, str):
            problems.append(entry)
            continue
        seen[entry.name] = where
        entries.append(entry)
    if problems:
        raise ManifestError(str(p), problems)
    if not entries:
        raise ManifestError(str(p), ["lists no jobs"])
    return entries
