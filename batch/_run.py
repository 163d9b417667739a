"""A whole batch: check the options, plan (what is finished, what to fit), fit on the pool or Dask, summarise.

``DIR/summary.json`` has a row per job (:class:`~shadingrig.batch.JobRow`)
and is rewritten after every job, so a batch still running, or killed,
shows what is done. A failing job never stops the others.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from shadingrig.rigs import ShadingRigError, __version__, check_output_folder, write_text_atomic

from ._dask import dask_client, run_dask
from ._manifest import BatchEntry, read_manifest
from ._pool import run_local
from ._runner import clean_partial, input_hash, now, read_done
from ._summary import BatchSummary, JobRow, JobSpec, batch_summary, failed_row, skipped_row
from ._threads import default_workers

BatchProgress = Callable[[dict[str, Any]], None]
"""Called with a dict per batch event: ``start``, ``job``, ``retry``, ``warning``."""


def _executor(scheduler: str | None, dask: str | None, client: Any, *, workers: int | None, retries: int,
              timeout: float | None, min_iou: float | None) -> str:
    """Check the options of :func:`run_batch`; the executor they name: ``local``, ``dask-local``, the
    scheduler's address, or ``dask-client``. Raises ``ShadingRigError`` naming the option that is wrong."""
    if sum(x is not None for x in (scheduler, dask, client)) > 1:
        raise ShadingRigError("give one of --scheduler and --dask, not both")
    if workers is not None and workers < 1:
        raise ShadingRigError(f"--workers must be at least 1, got {workers}")
    if retries < 0:
        raise ShadingRigError(f"--retries must be 0 or more, got {retries}")
    if dask is not None and dask != "local":
        raise ShadingRigError(f"--dask takes 'local' (a LocalCluster on this machine), got {dask!r}; "
                              "use --scheduler tcp://HOST:PORT for a cluster")
    if timeout is not None and timeout <= 0:
        raise ShadingRigError(f"--timeout must be positive seconds, got {timeout}")
    if min_iou is not None and not 0.0 <= min_iou <= 1.0:
        raise ShadingRigError(f"--min-iou must be in [0, 1], got {min_iou}")
    executor = "local" if scheduler is None and dask is None and client is None else (
        "dask-local" if dask is not None else (scheduler or "dask-client"))
    if timeout is not None and executor != "local":
        raise ShadingRigError("--timeout applies to the local pool only (on Dask, use the cluster's own limits)")
    return executor


@contextlib.contextmanager
def _batch_lock(out: Path) -> Iterator[None]:
    """Hold ``out/.batch/lock`` (one batch at a time per folder); raises ``ShadingRigError`` naming its holder."""
    import fcntl

    d = out / ".batch"
    d.mkdir(parents=True, exist_ok=True)
    fh = open(d / "lock", "a+")
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            who = fh.read().strip()
            raise ShadingRigError(f"another batch is writing to {out} ({who or 'pid unknown'}): wait for it to end "
                                  "or choose another folder") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()} on {socket.gethostname()}\n")
        fh.flush()
        yield
    finally:
        fh.close()


def _plan(entries: Sequence[BatchEntry], out: Path, force: bool,
          min_iou: float | None) -> tuple[dict[str, JobRow], list[JobSpec]]:
    """The rows known before any fit (jobs that do not load: failed; finished with the same inputs:
    skipped, unless ``force``) and the specs of the jobs to fit. Cleans up what killed runs left."""
    rows: dict[str, JobRow] = {}
    specs: list[JobSpec] = []
    for e in entries:
        clean_partial(out, e.name)
        final = out / e.name
        spec: JobSpec = {"name": e.name, "job": str(e.job), "overrides": e.overrides, "out": str(out),
                         "min_iou": min_iou, "attempt": 1}
        try:
            digest = input_hash(e.job, e.overrides, min_iou)
        except ShadingRigError as err:
            rows[e.name] = failed_row(spec, str(err), attempts=0)
            with contextlib.suppress(OSError):
                write_text_atomic(final / "log.txt", f"shadingrig {__version__} batch job {e.name}: {e.job}\n"
                                  f"failed before fitting ({now()}): {err}\n")
            continue
        done = read_done(final)
        if not force and done and done.get("input_hash") == digest and (final / "rig.json").is_file():
            rows[e.name] = skipped_row(e.name, str(e.job), final, done, digest)
            continue
        spec["input_hash"] = digest
        specs.append(spec)
    return rows, specs


class _Tally:
    """The rows so far, ``DIR/summary.json`` rewritten after each, and the events the caller is sent."""

    def __init__(self, entries: Sequence[BatchEntry], rows: dict[str, JobRow], fits: int, emit: BatchProgress, *,
                 manifest: str, out: Path, executor: str, workers: int | None, t0: float):
        self.names = [e.name for e in entries]
        self.rows, self.fits, self.emit, self.t0 = rows, fits, emit, t0
        self.manifest, self.out, self.executor, self.workers = manifest, out, executor, workers
        self.done = len(rows)
        self.failed = sum(not r["ok"] for r in rows.values())

    def write(self, finished: bool) -> BatchSummary:
        jobs = [self.rows[n] for n in self.names if n in self.rows]
        summary = batch_summary(jobs, manifest=self.manifest, out=str(self.out), executor=self.executor,
                                workers=self.workers, total=len(self.names), fits=self.fits,
                                seconds=round(time.perf_counter() - self.t0, 3), finished=finished)
        write_text_atomic(self.out / "summary.json", json.dumps(summary, indent=2) + "\n")
        return summary

    def _job_event(self, row: JobRow) -> None:
        self.emit({"event": "job", "row": row, "done": self.done, "failed": self.failed, "total": len(self.names)})

    def start(self) -> None:
        """The ``start`` event, a ``job`` event per row known before any fit, the first summary."""
        executor, workers = self.executor, self.workers
        self.emit({"event": "start", "total": len(self.names), "to_run": self.fits,
                   "skipped": sum(r["status"] == "skipped" for r in self.rows.values()), "failed": self.failed,
                   "executor": executor,
                   "workers": min(workers, self.fits) if executor == "local" and workers is not None else workers})
        for n in self.names:
            if n in self.rows:
                self._job_event(self.rows[n])
        self.write(False)

    def add(self, row: JobRow) -> None:
        self.rows[row["name"]] = row
        self.done += 1
        self.failed += not row["ok"]
        self.write(False)
        self._job_event(row)

    def retry(self, spec: JobSpec, error: str) -> None:
        self.emit({"event": "retry", "name": spec["name"], "error": error, "attempt": int(spec.get("attempt", 1)) + 1})

    def warn(self, message: str) -> None:
        self.emit({"event": "warning", "message": message})


def _dispatch(specs: list[JobSpec], tally: _Tally, *, client: Any, scheduler: str | None, dask: str | None,
              workers: int, retries: int, timeout: float | None) -> None:
    """Fit ``specs`` where the options say, each row to ``tally`` as it comes."""
    if tally.executor == "local":
        run_local(specs, workers, retries, timeout, tally.out / ".batch", tally.add, tally.retry)
    elif client is not None:
        run_dask(specs, client, tally.add, tally.warn)
    else:
        with dask_client(scheduler, dask, workers, retries) as c:
            run_dask(specs, c, tally.add, tally.warn)


def run_batch(
    manifest: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    dask: str | None = None,
    client: Any = None,
    force: bool = False,
    retries: int = 1,
    timeout: float | None = None,
    min_iou: float | None = None,
    progress: BatchProgress | None = None,
) -> BatchSummary:
    """Fit every job of a manifest into ``DIR/<name>/`` and write ``DIR/summary.json``.

    **Arguments:**

    - ``manifest``: the manifest file (:func:`~shadingrig.batch.read_manifest`).
    - ``out_dir``: the batch folder (created).
    - ``workers``: worker processes of the local pool, or of ``dask="local"``
      (default: the cores).
    - ``scheduler``: ``tcp://HOST:PORT`` of a Dask scheduler to submit to
      (its workers must see ``out_dir`` and the job files at the same paths).
    - ``dask``: ``"local"`` to start a Dask ``LocalCluster`` here.
    - ``client``: a ``distributed.Client`` to submit to.
    - ``force``: refit every job, finished or not.
    - ``retries``: times a job is run again after its worker process died
      (local pool; on Dask, the scheduler's ``allowed-failures``, which
      ``dask="local"`` sets to this).
    - ``timeout``: seconds a job may run on the local pool before its worker is stopped.
    - ``min_iou``: overrides every job's ``fit.min_iou``.
    - ``progress``: called with batch events (:data:`BatchProgress`).

    **Returns:** the :class:`~shadingrig.batch.BatchSummary` written to
    ``DIR/summary.json``: ``ok`` (every job ok), ``counts``, ``jobs`` (a row
    per job, manifest order), ``fits`` (jobs sent to workers), ``seconds``.

    Raises ``ShadingRigError`` for a manifest that cannot be read, options
    that do not go together, a scheduler that cannot be reached.
    """
    t0 = time.perf_counter()
    entries = read_manifest(manifest)
    check_output_folder(out_dir)
    executor = _executor(scheduler, dask, client, workers=workers, retries=retries, timeout=timeout, min_iou=min_iou)
    n_workers = workers or default_workers()
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    with _batch_lock(out):
        rows, specs = _plan(entries, out, force, min_iou)
        tally = _Tally(entries, rows, len(specs), progress or (lambda ev: None), manifest=str(Path(manifest).resolve()),
                       out=out, executor=executor, workers=n_workers if executor in ("local", "dask-local") else None,
                       t0=t0)
        tally.start()
        if specs:
            _dispatch(specs, tally, client=client, scheduler=scheduler, dask=dask, workers=n_workers, retries=retries,
                      timeout=timeout)
            for e in entries:  # what killed attempts left behind
                clean_partial(out, e.name)
        return tally.write(finished=True)
