"""The typed records of a batch: a job's spec, its summary row, its ``done.json``, the batch summary.

They are ``TypedDict``s, not classes: each is the JSON object it is written
as (``DIR/summary.json``, ``DIR/<name>/done.json``), sent as (a spec to a
local worker over a pipe, a row back; both pickled on Dask) and returned as
(``run_batch``'s summary). Keys keep the order they are built in here, which
is the order in the files.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, NotRequired, TypedDict

from shadingrig.rigs import __version__

Status = Literal["ok", "low_iou", "failed", "skipped"]
"""A job's outcome: fitted and every key at or above ``min_iou``; fitted with a key below it; not fitted;
finished before with the same inputs (the row's ``previous_status`` says how)."""

STATUSES: tuple[Status, ...] = ("ok", "low_iou", "failed", "skipped")


class JobSpec(TypedDict):
    """What a worker needs to fit one job (JSON-ready; paths absolute, as the worker sees them)."""

    name: str
    job: str
    overrides: dict[str, Any]
    out: str
    """The batch folder; the job's output is ``out/name``."""
    min_iou: float | None
    attempt: int
    input_hash: NotRequired[str | None]
    """``None`` or absent: the worker computes it."""


class JobRow(TypedDict):
    """A job's row of ``DIR/summary.json``.

    Every row has the keys without ``NotRequired``. A fitted job's row also has
    ``worker``, ``threads_limited``, ``edits``, ``rig``, ``report``; one that
    failed on a worker ``worker``, ``threads_limited``, ``fit_started``; a
    skipped one ``previous_status`` and ``rig``.
    """

    name: str
    job: str
    status: Status
    previous_status: NotRequired[Status]
    ok: bool
    error: str | None
    iou: dict[str, float]
    """Shadow IoU per keyframe name (empty for a failed job)."""
    seconds: float
    attempts: int
    """Times a worker took the job (0: not sent to a worker)."""
    input_hash: str | None
    out: str
    worker: NotRequired[str]
    """``host:pid`` of the process that fitted it."""
    threads_limited: NotRequired[bool]
    fit_started: NotRequired[bool]
    edits: NotRequired[int]
    rig: NotRequired[str]
    report: NotRequired[str]


class DoneRecord(TypedDict):
    """``DIR/<name>/done.json``, written last into a finished output: what it was fitted from and how it ended."""

    input_hash: str
    status: Status
    error: str | None
    iou: dict[str, float]
    seconds: float
    finished: str
    """ISO 8601 local time with its offset."""
    shadingrig: str
    job: str
    overrides: dict[str, Any]
    worker: str
    attempts: int


class BatchSummary(TypedDict):
    """``DIR/summary.json``: the batch as a whole, then a row per job in manifest order (those done so far)."""

    shadingrig: str
    manifest: str
    out: str
    executor: str
    """``local``, ``dask-local``, the scheduler's address, or ``dask-client``."""
    workers: int | None
    finished: bool
    ok: bool
    """Finished, and every job ``ok`` (or skipped after an ``ok``)."""
    total: int
    counts: dict[str, int]
    """Rows per :data:`Status`."""
    fits: int
    """Jobs sent to workers."""
    seconds: float
    jobs: list[JobRow]


def failed_row(spec: Mapping[str, Any], error: str, *, attempts: int | None = None, worker: str | None = None,
               threads_limited: bool | None = None) -> JobRow:
    """The row of a job (a :class:`JobSpec`, or one with ``input_hash=None``) that failed with ``error``;
    ``attempts`` defaults to the spec's ``attempt``."""
    row: JobRow = {"name": spec["name"], "job": spec["job"], "status": "failed", "ok": False, "error": error, "iou": {},
                   "seconds": 0.0, "attempts": int(spec.get("attempt", 1)) if attempts is None else attempts,
                   "input_hash": spec.get("input_hash"), "out": str(Path(spec["out"]) / spec["name"])}
    if worker is not None:
        row["worker"] = worker
    if threads_limited is not None:
        row["threads_limited"] = threads_limited
    return row


def skipped_row(name: str, job: str, final: Path, done: Mapping[str, Any], digest: str) -> JobRow:
    """The row of a job whose finished output ``final`` has a ``done.json`` with its input hash ``digest``."""
    prev = done.get("status", "ok")
    return {"name": name, "job": job, "status": "skipped", "previous_status": prev, "ok": prev == "ok",
            "error": done.get("error"), "iou": done.get("iou", {}), "seconds": done.get("seconds", 0.0), "attempts": 0,
            "input_hash": digest, "out": str(final), "rig": str(final / "rig.json")}


def batch_summary(jobs: Sequence[JobRow], *, manifest: str, out: str, executor: str, workers: int | None, total: int,
                  fits: int, seconds: float, finished: bool) -> BatchSummary:
    """The summary of a batch with ``jobs`` done of ``total`` (the rest still to come unless ``finished``)."""
    counts = {k: sum(1 for r in jobs if r["status"] == k) for k in STATUSES}
    return {"shadingrig": __version__, "manifest": manifest, "out": out, "executor": executor, "workers": workers,
            "finished": finished, "ok": finished and all(r["ok"] for r in jobs) and len(jobs) == total, "total": total,
            "counts": counts, "fits": fits, "seconds": seconds, "jobs": list(jobs)}
