"""Batches on Dask: a client (a ``LocalCluster`` here, or a scheduler's), the jobs as tasks, the worker command.

Every job is one task, :func:`~shadingrig.batch.run_batch_job`, the function
the local pool runs. The workers must import shadingrig and see the batch
folder and the job files at the same paths; ``shadingrig dask-worker``
starts them with the thread limits (:data:`DASK_PRELOAD`).
"""

from __future__ import annotations

import contextlib
import os
import sys
import uuid
from collections.abc import Callable, Iterator
from typing import Any

from shadingrig.rigs import ShadingRigError

from ._runner import run_batch_job
from ._summary import JobRow, JobSpec, failed_row
from ._threads import default_workers, threads_limited, worker_env

DASK_PRELOAD = "shadingrig.batch.dask_preload"
"""The module Dask workers preload (``--preload``, ``--preload-nanny``) for the thread limits."""


def dask_worker_argv(scheduler: str, extra: list[str] | tuple[str, ...] = ()) -> list[str]:
    """The command ``shadingrig dask-worker SCHEDULER [EXTRA...]`` runs: ``dask worker`` with this Python.

    One thread per worker process (``--nthreads 1``), one process per core
    (``--nworkers``), and ``--preload shadingrig.batch.dask_preload``, unless
    ``extra`` gives its own; ``extra`` is passed on to ``dask worker`` as is.
    """
    def given(opt: str) -> bool:
        return any(a == opt or a.startswith(opt + "=") for a in extra)

    argv = [sys.executable, "-m", "distributed.cli.dask_worker", scheduler]
    if not given("--nthreads"):
        argv += ["--nthreads", "1"]
    if not given("--nworkers"):
        argv += ["--nworkers", str(default_workers())]
    if DASK_PRELOAD not in extra:
        argv += ["--preload", DASK_PRELOAD]
    return argv + list(extra)


@contextlib.contextmanager
def _local_cluster(workers: int, retries: int) -> Iterator[Any]:
    """A ``LocalCluster`` of ``workers`` one-thread processes, spawned with the thread limits."""
    import dask as dask_mod
    from distributed import Client, LocalCluster

    pre = dict(dask_mod.config.get("distributed.nanny.pre-spawn-environ", {}) or {})
    pre.update(worker_env({}))
    with dask_mod.config.set({"distributed.nanny.pre-spawn-environ": pre,
                              "distributed.scheduler.allowed-failures": int(retries)}):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, worker_dashboard_address=None, silence_logs=50)
    try:
        with Client(cluster) as client:
            yield client
    finally:
        cluster.close()


@contextlib.contextmanager
def _scheduler_client(scheduler: str) -> Iterator[Any]:
    """A client of the scheduler at ``scheduler`` once a first worker is connected (a minute at most)."""
    from distributed import Client

    try:
        client = Client(scheduler, timeout=30)
    except (OSError, TimeoutError, ValueError) as e:
        raise ShadingRigError(f"cannot reach the Dask scheduler at {scheduler}: {e}") from None
    try:
        try:
            client.wait_for_workers(1, timeout=60)
        except (TimeoutError, OSError):
            raise ShadingRigError(f"no Dask worker is connected to {scheduler}: start workers with "
                                  f"`shadingrig dask-worker {scheduler}`") from None
        yield client
    finally:
        client.close()


@contextlib.contextmanager
def dask_client(scheduler: str | None, dask: str | None, workers: int | None = None, retries: int = 1) -> Iterator[Any]:
    """A ``distributed.Client`` for a batch: of the scheduler at ``scheduler``, or with ``dask="local"`` of a
    ``LocalCluster`` here (``workers`` processes, default the cores; ``retries`` its allowed-failures).

    Raises ``ShadingRigError`` without dask.distributed, for another ``dask``, for a scheduler that cannot be
    reached or has no worker.
    """
    try:
        import distributed  # noqa: F401
    except ImportError as e:
        raise ShadingRigError(f"the Dask path needs dask.distributed ({e}): pip install 'shadingrig[dask]'") from None
    if dask is None:
        if scheduler is None:
            raise ShadingRigError("a Dask client needs a scheduler (tcp://HOST:PORT) or dask='local'")
        with _scheduler_client(scheduler) as client:
            yield client
        return
    if dask != "local":
        raise ShadingRigError(f"--dask takes 'local' (a LocalCluster on this machine), got {dask!r}; "
                              "use --scheduler tcp://HOST:PORT for a cluster")
    with _local_cluster(workers or default_workers(), retries) as client:
        yield client


def _worker_thread_report() -> dict[str, Any]:
    """Run on each worker: whether its thread limits hold."""
    return {"threads_limited": threads_limited(), "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
            "XLA_FLAGS": os.environ.get("XLA_FLAGS", "")}


def _warn_unlimited(client: Any, warn: Callable[[str], None]) -> int:
    """Warn about each worker without the thread limits; returns the workers."""
    try:
        report = client.run(_worker_thread_report)
    except Exception:  # pragma: no cover - a worker that cannot run it
        report = {}
    for addr, r in sorted(report.items()):
        if not r.get("threads_limited"):
            warn(f"Dask worker {addr} has no one-thread limits (OMP_NUM_THREADS={r.get('OMP_NUM_THREADS')}, "
                 f"XLA_FLAGS={r.get('XLA_FLAGS')!r}): start workers with `shadingrig dask-worker` "
                 "(docs/batch.md)")
    return len(report)


def run_dask(specs: list[JobSpec], client: Any, on_result: Callable[[JobRow], None], warn: Callable[[str], None]) -> int:
    """Fit ``specs`` as tasks of ``client``, each row to ``on_result`` as it comes; returns the workers.

    A task that raised, or whose worker died on every attempt the scheduler allows, is a failed row.
    """
    from distributed import as_completed

    n_workers = _warn_unlimited(client, warn)
    futures = {client.submit(run_batch_job, s, key=f"shadingrig-{s['name']}-{uuid.uuid4().hex[:8]}", pure=False): s
               for s in specs}
    for fut in as_completed(list(futures)):
        spec = futures[fut]
        try:
            row = fut.result()
        except Exception as e:
            kind = type(e).__name__
            if kind == "KilledWorker":
                error = ("the Dask worker process died while fitting this job, on every attempt the scheduler "
                         f"allows (distributed.scheduler.allowed-failures): {e}")
            else:
                error = f"{kind} on the Dask worker: {e}"
            row = failed_row(spec, error)
        on_result(row)
    return n_workers
