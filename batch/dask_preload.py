"""Dask preload: limit a Dask worker to one compute thread before JAX starts.

Use it on the workers of the cluster that ``shadingrig batch --scheduler``
submits to (or start them with ``shadingrig dask-worker``, which does this
for you)::

    dask worker tcp://HOST:8786 --nworkers 8 --nthreads 1 \\
        --preload-nanny shadingrig.batch.dask_preload --preload shadingrig.batch.dask_preload

In the nanny (``--preload-nanny``) it sets the variables of
:func:`shadingrig.batch.worker_env` in the nanny's environment, which
the worker processes it spawns inherit, so they hold from the first line of
each worker (OpenMP/BLAS included). In the worker process (``--preload``) it
sets ``XLA_FLAGS`` before JAX's backend starts, warns when that is too late,
and turns on the persistent compilation cache.

A public module name, unlike its neighbours: users type it in their ``dask worker`` lines.
"""

from __future__ import annotations

import logging
import os

from ._threads import jax_backend_started, limit_threads_in_process, threads_limited

logger = logging.getLogger("shadingrig.batch")

_ok = limit_threads_in_process()


def dask_setup(server) -> None:
    """Called by Dask with the worker or nanny this module preloads into."""
    kind = type(server).__name__
    if kind == "Nanny":
        return
    if not threads_limited() or (jax_backend_started() and not _ok):
        logger.warning(
            "shadingrig: worker %s runs without one-thread limits (OMP_NUM_THREADS=%s, XLA_FLAGS=%r): "
            "start it with `shadingrig dask-worker` or --preload-nanny shadingrig.batch.dask_preload",
            getattr(server, "address", "?"), os.environ.get("OMP_NUM_THREADS"), os.environ.get("XLA_FLAGS", ""),
        )
    from shadingrig.fit import enable_compilation_cache  # JAX loads here, after the limits above

    enable_compilation_cache()
