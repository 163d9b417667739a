"""The local pool: long-lived worker processes on this machine, one thread each, fed one job at a time.

Each worker is ``python -m shadingrig.batch._pool_worker`` started with
:func:`~shadingrig.batch.worker_env`; a thread here per worker writes it a
job, waits for its answer (or its death, or ``timeout``) and puts the
outcome on one queue, which :func:`run_local` turns into rows and retries.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import select
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from ._summary import JobRow, JobSpec, failed_row
from ._threads import worker_env

WORKER_MODULE = "shadingrig.batch._pool_worker"
"""What each worker process runs (``python -m``)."""

_READY_S = 300
"""Seconds a new worker process may take to say it is ready (its imports)."""


class _Slot:
    """One worker process of the local pool and the thread that feeds it."""

    def __init__(self, index: int, pool: "_LocalPool"):
        self.index = index
        self.pool = pool
        self.proc: subprocess.Popen | None = None
        self.buf = b""
        self.log_path = pool.log_dir / f"worker-{index}.log"
        self.thread = threading.Thread(target=self.loop, name=f"shadingrig-batch-{index}", daemon=True)

    def start_process(self) -> None:
        self.pool.log_dir.mkdir(parents=True, exist_ok=True)
        errlog = open(self.log_path, "ab")
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", WORKER_MODULE],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=errlog,
                env=self.pool.env, start_new_session=True,
            )
        finally:
            errlog.close()
        self.buf = b""
        self.pool.started += 1

    def readline(self, deadline: float | None) -> bytes | None:
        """The next line from the worker; ``None`` at end of file; raises ``TimeoutError`` past ``deadline``."""
        assert self.proc is not None and self.proc.stdout is not None
        fd = self.proc.stdout.fileno()
        while b"\n" not in self.buf:
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            ready, _, _ = select.select([fd], [], [], wait)
            if not ready:
                raise TimeoutError
            chunk = os.read(fd, 65536)
            if not chunk:
                return None
            self.buf += chunk
        line, _, self.buf = self.buf.partition(b"\n")
        return line

    def log_tail(self, n: int = 3) -> str:
        try:
            lines = [ln for ln in self.log_path.read_text(encoding="utf-8", errors="replace").splitlines() if ln.strip()]
        except OSError:
            return ""
        return " | ".join(lines[-n:])

    def stop_process(self, kill: bool = False) -> None:
        p, self.proc = self.proc, None
        if p is None:
            return
        with contextlib.suppress(Exception):
            if kill:
                p.kill()
            else:
                assert p.stdin is not None
                p.stdin.write(b'{"stop": true}\n')
                p.stdin.close()
            p.wait(timeout=10)
        if p.poll() is None:
            p.kill()
            p.wait()

    def fit(self, spec: JobSpec) -> JobRow:
        """Send ``spec`` to the worker (started if need be) and wait for its row; raises what went wrong."""
        if self.proc is None or self.proc.poll() is not None:
            self.start_process()
            if self.readline(time.monotonic() + _READY_S) is None:
                raise EOFError
        assert self.proc is not None and self.proc.stdin is not None
        self.proc.stdin.write((json.dumps({"id": spec["name"], "spec": spec}) + "\n").encode())
        self.proc.stdin.flush()
        deadline = None if self.pool.timeout is None else time.monotonic() + self.pool.timeout
        while True:
            line = self.readline(deadline)
            if line is None:
                raise EOFError
            msg = json.loads(line)
            if msg.get("id") == spec["name"] and "result" in msg:
                return msg["result"]

    def loop(self) -> None:
        pool = self.pool
        while True:
            spec = pool.tasks.get()
            if spec is None:
                break
            try:
                pool.results.put(("done", spec, self.fit(spec)))
            except TimeoutError:
                self.stop_process(kill=True)
                pool.results.put(("timeout", spec, None))
            except (EOFError, BrokenPipeError, OSError, ValueError):
                rc = None
                if self.proc is not None:
                    with contextlib.suppress(Exception):
                        rc = self.proc.wait(timeout=30)
                tail = self.log_tail()
                self.stop_process(kill=True)
                pool.results.put(("died", spec, {"returncode": rc, "log": tail}))
        self.stop_process()


class _LocalPool:
    """``workers`` long-lived worker processes (:data:`WORKER_MODULE`) with thread limits."""

    def __init__(self, workers: int, log_dir: Path, timeout: float | None):
        self.env = worker_env()
        self.log_dir = log_dir
        self.timeout = timeout
        self.tasks: queue.Queue = queue.Queue()
        self.results: queue.Queue = queue.Queue()
        self.started = 0
        self.slots = [_Slot(i, self) for i in range(workers)]
        for s in self.slots:
            s.thread.start()

    def close(self, kill: bool = False) -> None:
        if kill:
            for s in self.slots:
                s.stop_process(kill=True)
        for _ in self.slots:
            self.tasks.put(None)
        for s in self.slots:
            s.thread.join(timeout=30)


def _died_message(info: Mapping[str, Any] | None, attempts: int) -> str:
    """Why a job failed whose worker died (``info``: its return code and the end of its log)."""
    rc = (info or {}).get("returncode")
    if rc is None:
        how = "was lost"
    elif rc < 0:
        import signal

        try:
            sig = signal.Signals(-rc).name
        except ValueError:
            sig = f"signal {-rc}"
        how = f"was killed by {sig}" + (" (out of memory, or killed from outside)" if sig == "SIGKILL" else "")
    else:
        how = f"exited with code {rc}"
    tail = (info or {}).get("log")
    times = "" if attempts <= 1 else f" ({attempts} attempts)"
    return f"the worker process {how} while fitting this job{times}" + (f"; its log ends: {tail}" if tail else "")


def run_local(specs: list[JobSpec], workers: int, retries: int, timeout: float | None, log_dir: Path,
              on_result: Callable[[JobRow], None], on_retry: Callable[[JobSpec, str], None]) -> int:
    """Fit ``specs`` on ``min(workers, len(specs))`` local worker processes (their stderr in ``log_dir``).

    Each row goes to ``on_result`` as it comes. A job whose worker died runs
    again on a fresh one up to ``retries`` times (``on_retry`` is told); one
    past ``timeout`` seconds is failed. Returns the worker processes started.
    """
    pool = _LocalPool(min(workers, len(specs)), log_dir, timeout)
    try:
        for s in specs:
            pool.tasks.put(s)
        remaining = len(specs)
        while remaining:
            kind, spec, payload = pool.results.get()
            if kind == "done":
                on_result(payload)
                remaining -= 1
                continue
            attempts = int(spec.get("attempt", 1))
            if kind == "timeout":
                error = f"timed out after {timeout:g} s (--timeout); the worker was stopped"
            else:
                error = _died_message(payload, attempts)
            if kind == "died" and attempts <= retries:
                on_retry(spec, error)
                pool.tasks.put(dict(spec, attempt=attempts + 1))
                continue
            on_result(failed_row(spec, error, attempts=attempts))
            remaining -= 1
    except BaseException:
        pool.close(kill=True)
        raise
    pool.close()
    return pool.started
