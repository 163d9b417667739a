"""Batches of fitting jobs: a manifest in, one fit per job, a summary out (docs/batch.md).

``run_batch`` fits every job a manifest (``read_manifest``) lists, on a pool
of local worker processes or on Dask, each into ``DIR/<name>/`` (``rig.json``,
``report.html``, ``report/``, ``summary.json``, ``log.txt`` and, written last,
``done.json`` with the hash of the job's inputs), and writes
``DIR/summary.json``, a ``JobRow`` per job. A rerun skips the jobs whose
``done.json`` matches their inputs. ``run_batch_job`` fits one job, in
whatever process runs it; ``worker_env`` and ``dask_worker_argv`` start
worker processes with one compute thread each. Dask workers preload
``shadingrig.batch.dask_preload``.

The fitter is used through ``shadingrig.fit``'s ``load_job``, ``run_job`` and
``enable_compilation_cache``, imported where a job is first read or fitted:
importing this package, or the Dask preload, does not load JAX, so an
``XLA_FLAGS`` set after it still counts.
"""

from ._dask import DASK_PRELOAD as DASK_PRELOAD, dask_client as dask_client, dask_worker_argv as dask_worker_argv
from ._manifest import BatchEntry as BatchEntry, ManifestError as ManifestError, read_manifest as read_manifest
from ._run import BatchProgress as BatchProgress, run_batch as run_batch
from ._runner import input_hash as input_hash, run_batch_job as run_batch_job
from ._summary import (
    BatchSummary as BatchSummary,
    DoneRecord as DoneRecord,
    JobRow as JobRow,
    JobSpec as JobSpec,
    Status as Status,
)
from ._threads import (
    THREAD_ENV as THREAD_ENV,
    XLA_THREAD_FLAGS as XLA_THREAD_FLAGS,
    default_workers as default_workers,
    limit_threads_in_process as limit_threads_in_process,
    threads_limited as threads_limited,
    worker_env as worker_env,
)
