"""Thread limits of the processes that fit batch jobs: one compute thread each (OpenMP, BLAS, XLA).

A fit is one busy thread of XLA; several of them side by side only scale
when each process keeps to one thread. The limits are environment variables
that must be set *before* the libraries that read them load (OpenMP and
OpenBLAS read theirs when numpy loads; XLA reads ``XLA_FLAGS`` when JAX's
CPU backend starts): :func:`worker_env` is the environment a worker process
is started with, by the local pool, by ``shadingrig dask-worker`` and (via
Dask's ``distributed.nanny.pre-spawn-environ``) by ``--dask local``.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping

XLA_THREAD_FLAGS = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
"""XLA flags for one compute thread per process (checked against jaxlib 0.10: the first is XLA's flag,
the second token is the spelling from JAX issue #1539, which XLA's parser accepts and ignores)."""

THREAD_ENV: dict[str, str] = {
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
}
"""Thread counts of OpenMP and the BLAS libraries numpy may load."""


def worker_env(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """``base`` (default ``os.environ``) with the thread limits of a worker process.

    The ``*_NUM_THREADS`` variables are set to 1; :data:`XLA_THREAD_FLAGS` is
    appended to ``XLA_FLAGS`` unless it already sets ``xla_cpu_multi_thread_eigen``.
    """
    env = dict(os.environ if base is None else base)
    env.update(THREAD_ENV)
    flags = env.get("XLA_FLAGS", "")
    if "xla_cpu_multi_thread_eigen" not in flags:
        env["XLA_FLAGS"] = f"{flags} {XLA_THREAD_FLAGS}".strip()
    return env


def threads_limited(environ: Mapping[str, str] | None = None) -> bool:
    """Whether ``environ`` (default ``os.environ``) holds the worker thread limits."""
    env = os.environ if environ is None else environ
    return all(env.get(k) == v for k, v in THREAD_ENV.items()) and "xla_cpu_multi_thread_eigen=false" in env.get("XLA_FLAGS", "")


def jax_backend_started() -> bool:
    """Whether this process has started a JAX backend (after which ``XLA_FLAGS`` no longer matters)."""
    if "jax" not in sys.modules:
        return False
    try:
        from jax._src import xla_bridge

        return bool(getattr(xla_bridge, "_backends", {}))
    except Exception:  # pragma: no cover - private API moved
        return True


def limit_threads_in_process() -> bool:
    """Set the thread limits in this process's environment where they can still take effect.

    ``XLA_FLAGS`` counts while no JAX backend has started; the
    ``*_NUM_THREADS`` variables only for libraries not loaded yet (numpy
    reads them when it loads). Returns :func:`threads_limited` afterwards
    (``False`` when the JAX backend had started without the flags).
    """
    started = jax_backend_started()
    before = os.environ.get("XLA_FLAGS", "")
    for k, v in worker_env().items():
        if k in THREAD_ENV or k == "XLA_FLAGS":
            os.environ[k] = v
    if started and "xla_cpu_multi_thread_eigen=false" not in before:
        return False
    return threads_limited()


def default_workers() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)
