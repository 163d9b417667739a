"""Batches of fit jobs: a manifest in; one output folder per job and a summary out.

A manifest lists job files, as a JSON list or as JSON lines, each entry a
path or an object (paths relative to the manifest)::

    ["a/job.json", {"job": "a/job.json", "name": "a_tight", "overrides": {"fit": {"max_edits": 4}}}]

Each job is fitted by :func:`run_batch_job` (the same function on the local
pool and on Dask) into ``DIR/<name>/``: ``rig.json``, ``report.html``,
``report/``, ``summary.json``, ``log.txt`` (the fit's progress lines) and,
written last and atomically, ``done.json`` with the hash of the job's inputs
(the job file, its overrides, the mesh, the targets, ``min_iou`` and the
shadingrig version). A job is fitted in a hidden sibling folder
``DIR/.<name>.partial-*`` that is renamed into place once complete, so a
killed batch never leaves a half-written rig; a rerun skips the jobs whose
``done.json`` matches their inputs and fits the rest.

``DIR/summary.json`` has a row per job: ``status`` (``ok``; ``low_iou`` when
the fit finished with a key below ``min_iou``; ``failed`` with ``error``; or
``skipped`` with the earlier run's ``previous_status``), IoU per keyframe,
seconds, attempts. A failing job never stops the others.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import json
import os
import queue
import select
import shutil
import socket
import subprocess
import sys
import threading
import time
import traceback
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shadingrig import __version__

from ..rigs._atomic import check_output_folder, write_text_atomic
from ..rigs._jsonfile import ODD_JSON
from ..rigs._errors import ShadingRigError
from ._worker import limit_threads_in_process, threads_limited, worker_env

BatchProgress = Callable[[dict[str, Any]], None]
"""Called with a dict per batch event: ``start``, ``job``, ``retry``, ``warning``."""

KILL_HOOK_ENV = "SHADINGRIG_TEST_KILL_WORKER"
"""Test hook, a comma-separated list of ``NAME`` or ``NAME:MARKER``: the worker fitting job NAME kills
itself (SIGKILL) after the fit's first stage (with MARKER: only while the file MARKER does not exist, which
it then creates, so the job dies once)."""

_NAME_OK = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-")


class ManifestError(ShadingRigError):
    """A manifest that cannot be read; ``problems`` lists every problem, each with its entry."""

    def __init__(self, source: str, problems: Sequence[str]):
        self.source = source
        self.problems = list(problems)
        if len(self.problems) == 1:
            msg = f"{source}: {self.problems[0]}"
        else:
            msg = f"{source}: {len(self.problems)} problems: " + "; ".join(self.problems)
        super().__init__(msg)


@dataclass(frozen=True)
class BatchEntry:
    """One job of a manifest: its ``name`` (the output folder), the job file (absolute), overrides."""

    name: str
    job: Path
    overrides: dict[str, Any] = field(default_factory=dict)


# ----------------------------------------------------------------------------- manifest


def _default_name(job: Path) -> str:
    """The job file's stem; for ``job.json`` (what ``shadingrig paintover`` writes) its folder's name."""
    return job.parent.name if job.stem == "job" and job.parent.name else job.stem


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
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ShadingRigError(f"{p}: no such manifest") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ShadingRigError(f"{p}: cannot read the manifest ({e})") from None
    base = p.resolve().parent
    items: list[tuple[str, Any]] = []
    problems: list[str] = []
    try:
        whole = json.loads(text)
    except (RecursionError, ValueError) as e:
        if not isinstance(e, json.JSONDecodeError):
            raise ShadingRigError(f"{p}: not a manifest shadingrig reads ({type(e).__name__}: {ODD_JSON})") from None
        whole = None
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
    else:
        if isinstance(whole, list):
            items = [(f"[{i}]", v) for i, v in enumerate(whole)]
        else:
            items = [("line 1", whole)]
    entries: list[BatchEntry] = []
    seen: dict[str, str] = {}
    for where, item in items:
        if isinstance(item, str):
            item = {"job": item}
        if not isinstance(item, Mapping):
            problems.append(f"{where}: an entry is a job path or an object with \"job\", got {type(item).__name__}")
            continue
        unknown = sorted(set(item) - {"job", "name", "overrides"})
        if unknown:
            problems.append(f"{where}: unknown key{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))} "
                            "(an entry has \"job\", \"name\" and \"overrides\")")
            continue
        job = item.get("job")
        if not isinstance(job, str) or not job:
            problems.append(f"{where}: \"job\" must be the path of a job file, relative to the manifest")
            continue
        overrides = item.get("overrides", {})
        if not isinstance(overrides, Mapping):
            problems.append(f"{where}: \"overrides\" must be an object merged over the job file, got {type(overrides).__name__}")
            continue
        job_path = (base / job).resolve()
        name = item.get("name", _default_name(job_path))
        if not isinstance(name, str) or not name or name.startswith(".") or not set(name) <= _NAME_OK:
            problems.append(f"{where}: name {name!r} cannot name a folder: use letters, digits, '.', '_', '-' "
                            "(not starting with '.')")
            continue
        if name in seen:
            problems.append(f"{where}: name {name!r} is already the name of {seen[name]}: give each entry its own \"name\"")
            continue
        seen[name] = where
        entries.append(BatchEntry(name=name, job=job_path, overrides=json.loads(json.dumps(overrides))))
    if problems:
        raise ManifestError(str(p), problems)
    if not entries:
        raise ManifestError(str(p), ["lists no jobs"])
    return entries


# ----------------------------------------------------------------------------- input hash

_FILE_HASHES: dict[tuple[str, int, int], str] = {}


def _file_digest(path: Path) -> str:
    st = path.stat()
    key = (str(path), st.st_size, st.st_mtime_ns)
    digest = _FILE_HASHES.get(key)
    if digest is None:
        h = hashlib.sha256()
        with open(path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        digest = _FILE_HASHES[key] = h.hexdigest()
    return digest


def input_hash(job_path: str | os.PathLike[str], overrides: Mapping[str, Any] | None = None,
               min_iou: float | None = None) -> str:
    """SHA-256 of what a job's fit depends on: shadingrig's version, the job file, its overrides, its mesh
    and its targets (their bytes), and ``min_iou``. Raises ``ShadingRigError`` for a job that does not load."""
    from ._job import load_job

    job = load_job(job_path, overrides)
    h = hashlib.sha256()

    def feed(tag: str, value: str) -> None:
        h.update(f"{tag}\0{value}\n".encode())

    feed("shadingrig", __version__)
    feed("job", _file_digest(Path(job.path)))
    feed("overrides", json.dumps(overrides or {}, sort_keys=True, separators=(",", ":")))
    feed("min_iou", repr(None if min_iou is None else float(min_iou)))
    feed("mesh", _file_digest(Path(job.mesh_path)))
    for kf in job.keyframes:
        feed(f"target {kf.name}", _file_digest(Path(kf.target_path)) if kf.target_path else "-")
    return h.hexdigest()


# ----------------------------------------------------------------------------- one job


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).astimezone().isoformat(timespec="seconds")


def _progress_line(ev: Mapping[str, Any]) -> str | None:
    from ._loo import loo_prefix, loo_progress_line

    pre = loo_prefix(ev)
    if ev.get("event") == "key":
        warm = f", warm start from {ev['warm_start']}" if ev.get("warm_start") else ""
        return f"{pre}key {ev['index'] + 1}/{ev['of']} {ev['key']}{warm}"
    if ev.get("event") == "stage":
        return (f"{pre}  {ev['key']}: level {ev['level']} edits {ev['edits']} margin {ev['margin']:.3g} "
                f"steps {ev['steps']} cost {ev['cost']:.3g} ({ev['seconds']:.2f} s)")
    return loo_progress_line(ev)


def _kill_hook(name: str) -> Callable[[], None] | None:
    marker = None
    for item in os.environ.get(KILL_HOOK_ENV, "").split(","):
        target, _, m = item.strip().partition(":")
        if target == name:
            marker = m
            break
    if marker is None:
        return None

    def hook() -> None:
        if marker:
            m = Path(marker)
            if m.exists():
                return
            m.write_text(f"{os.getpid()}\n")
        import signal

        os.kill(os.getpid(), signal.SIGKILL)

    return hook


def _clean_partial(out: Path, name: str) -> None:
    """Remove what a killed run of job ``name`` left in ``out``; put back an output it was replacing."""
    for p in out.glob(f".{name}.partial-*"):
        shutil.rmtree(p, ignore_errors=True)
    for p in sorted(out.glob(f".{name}.old-*")):
        final = out / name
        if not final.exists():
            os.rename(p, final)
        else:
            shutil.rmtree(p, ignore_errors=True)


def _install(staging: Path, final: Path) -> None:
    """Rename the finished ``staging`` folder to ``final``, replacing what was there."""
    old = None
    if final.exists():
        old = final.with_name(f".{final.name}.old-{uuid.uuid4().hex[:8]}")
        os.rename(final, old)
    os.rename(staging, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def failed_result(spec: Mapping[str, Any], error: str, **extra: Any) -> dict[str, Any]:
    """The result row of a job that failed with ``error``."""
    row = {"name": spec["name"], "job": spec["job"], "status": "failed", "ok": False, "error": error, "iou": {},
           "seconds": 0.0, "attempts": int(spec.get("attempt", 1)), "input_hash": spec.get("input_hash"),
           "out": str(Path(spec["out"]) / spec["name"])}
    row.update(extra)
    return row


def run_batch_job(spec: Mapping[str, Any]) -> dict[str, Any]:
    """Fit one job of a batch into ``OUT/<name>/``; never raises for the job's own failures.

    **Arguments:** ``spec``, a JSON-ready dict: ``name``, ``job`` (absolute
    path), ``overrides``, ``out`` (the batch folder, absolute; on a cluster a
    path the worker sees), ``min_iou`` (or ``None``), ``input_hash`` (or
    ``None``: computed here), ``attempt``.

    The fit runs in ``OUT/.<name>.partial-*``; its progress lines go to
    ``log.txt`` there. A finished fit's folder is renamed to ``OUT/<name>``
    and ``done.json`` is written into it last. A failed job's log replaces
    ``OUT/<name>/log.txt``, and an earlier finished output stays.

    **Returns:** the job's summary row (see the module docstring), with
    ``worker`` (host:pid) and ``threads_limited``.
    """
    t0 = time.perf_counter()
    limited = limit_threads_in_process()
    name = spec["name"]
    out = Path(spec["out"])
    final = out / name
    staging = out / f".{name}.partial-{uuid.uuid4().hex[:8]}"
    staging.mkdir(parents=True)
    log = open(staging / "log.txt", "w", encoding="utf-8", buffering=1)
    row = failed_result(spec, "", worker=_worker_id(), threads_limited=limited)
    fit_started = False

    def say(line: str) -> None:
        log.write(line + "\n")

    say(f"shadingrig {__version__} batch job {name}: {spec['job']}")
    if spec.get("overrides"):
        say(f"overrides: {json.dumps(spec['overrides'], sort_keys=True)}")
    say(f"worker {row['worker']} attempt {row['attempts']} started {_now()} threads limited: {limited}")
    hook = _kill_hook(name)

    def progress(ev: dict[str, Any]) -> None:
        nonlocal fit_started
        fit_started = True
        line = _progress_line(ev)
        if line is not None:
            say(line)
        if hook is not None and ev.get("event") == "stage":
            log.flush()
            hook()

    try:
        from ._run import run_job

        digest = spec.get("input_hash") or input_hash(spec["job"], spec.get("overrides"), spec.get("min_iou"))
        row["input_hash"] = digest
        summary = run_job(spec["job"], staging, overrides=spec.get("overrides") or None, min_iou=spec.get("min_iou"),
                          progress=progress)
        iou = {k["name"]: k["iou"] for k in summary["keys"]}
        status = "ok" if summary["ok"] else "low_iou"
        seconds = round(time.perf_counter() - t0, 3)
        for k in summary["keys"]:
            say(f"{k['name']}: IoU {k['iou']:.4f} accuracy {k['accuracy']:.4f} {'ok' if k['ok'] else 'below min_iou'}")
        error = None
        if status == "low_iou":
            low = ", ".join(f"{k['name']} {k['iou']:.3f}" for k in summary["keys"] if not k["ok"])
            error = f"fitted, but shadow IoU is below min_iou: {low}"
        say(f"{status} in {seconds:.2f} s, finished {_now()}")
        log.close()
        # the folder's summary names the final paths, not the staging folder
        summary = dict(summary, rig=str(final / "rig.json"), report=str(final / "report.html"))
        write_text_atomic(staging / "summary.json", json.dumps(summary, indent=2) + "\n")
        _install(staging, final)
        row.update(status=status, ok=status == "ok", error=error, iou=iou, seconds=seconds, edits=summary["edits"],
                   rig=str(final / "rig.json"), report=str(final / "report.html"))
        done = {"input_hash": digest, "status": status, "error": error, "iou": iou, "seconds": seconds, "finished": _now(),
                "shadingrig": __version__, "job": spec["job"], "overrides": spec.get("overrides") or {},
                "worker": row["worker"], "attempts": row["attempts"]}
        write_text_atomic(final / "done.json", json.dumps(done, indent=2) + "\n")  # LAST: marks the output finished
        return row
    except ShadingRigError as e:
        row["error"] = str(e)
        say(f"failed: {e}")
    except Exception as e:  # a solver failure, a bug: recorded, the batch goes on
        row["error"] = f"{type(e).__name__}: {e}"
        say(f"failed: {row['error']}")
        say(traceback.format_exc().rstrip())
    row["seconds"] = round(time.perf_counter() - t0, 3)
    row["fit_started"] = fit_started
    with contextlib.suppress(Exception):
        say(f"finished {_now()}")
        log.close()
        final.mkdir(parents=True, exist_ok=True)
        os.replace(staging / "log.txt", final / "log.txt")
    shutil.rmtree(staging, ignore_errors=True)
    return row


# ----------------------------------------------------------------------------- the local pool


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
                [sys.executable, "-m", "shadingrig.fit._worker"],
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

    def loop(self) -> None:
        pool = self.pool
        while True:
            spec = pool.tasks.get()
            if spec is None:
                break
            try:
                if self.proc is None or self.proc.poll() is not None:
                    self.start_process()
                    line = self.readline(time.monotonic() + 300)
                    if line is None:
                        raise EOFError
                assert self.proc is not None and self.proc.stdin is not None
                self.proc.stdin.write((json.dumps({"id": spec["name"], "spec": spec}) + "\n").encode())
                self.proc.stdin.flush()
                deadline = None if pool.timeout is None else time.monotonic() + pool.timeout
                while True:
                    line = self.readline(deadline)
                    if line is None:
                        raise EOFError
                    msg = json.loads(line)
                    if msg.get("id") == spec["name"] and "result" in msg:
                        pool.results.put(("done", spec, msg["result"]))
                        break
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
    """``workers`` long-lived worker processes (``python -m shadingrig.fit._worker``) with thread limits."""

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


def _run_local(specs: list[dict[str, Any]], workers: int, retries: int, timeout: float | None, log_dir: Path,
               on_result: Callable[[dict[str, Any]], None], on_retry: Callable[[dict[str, Any], str], None]) -> int:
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
            on_result(failed_result(spec, error, attempts=attempts))
            remaining -= 1
    except BaseException:
        pool.close(kill=True)
        raise
    pool.close()
    return pool.started


# ----------------------------------------------------------------------------- Dask


@contextlib.contextmanager
def _dask_client(scheduler: str | None, dask: str | None, workers: int, retries: int) -> Iterator[Any]:
    try:
        import dask as dask_mod
        from distributed import Client, LocalCluster
    except ImportError as e:
        raise ShadingRigError(f"the Dask path needs dask.distributed ({e}): pip install 'shadingrig[dask]'") from None
    if dask is not None:
        if dask != "local":
            raise ShadingRigError(f"--dask takes 'local' (a LocalCluster on this machine), got {dask!r}; "
                                  "use --scheduler tcp://HOST:PORT for a cluster")
        env = worker_env({})
        pre = dict(dask_mod.config.get("distributed.nanny.pre-spawn-environ", {}) or {})
        pre.update(env)
        with dask_mod.config.set({"distributed.nanny.pre-spawn-environ": pre,
                                  "distributed.scheduler.allowed-failures": int(retries)}):
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None, worker_dashboard_address=None, silence_logs=50)
        try:
            with Client(cluster) as client:
                yield client
        finally:
            cluster.close()
        return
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


def _worker_thread_report() -> dict[str, Any]:
    return {"threads_limited": threads_limited(), "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
            "XLA_FLAGS": os.environ.get("XLA_FLAGS", "")}


def _run_dask(specs: list[dict[str, Any]], client: Any, on_result: Callable[[dict[str, Any]], None],
              warn: Callable[[str], None]) -> int:
    from distributed import as_completed

    try:
        report = client.run(_worker_thread_report)
    except Exception:  # pragma: no cover - a worker that cannot run it
        report = {}
    for addr, r in sorted(report.items()):
        if not r.get("threads_limited"):
            warn(f"Dask worker {addr} has no one-thread limits (OMP_NUM_THREADS={r.get('OMP_NUM_THREADS')}, "
                 f"XLA_FLAGS={r.get('XLA_FLAGS')!r}): start workers with `shadingrig dask-worker` "
                 "(docs/batch.md)")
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
            row = failed_result(spec, error)
        on_result(row)
    return len(report)


# ----------------------------------------------------------------------------- the batch


@contextlib.contextmanager
def _batch_lock(out: Path) -> Iterator[None]:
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


def _read_done(final: Path) -> dict[str, Any] | None:
    try:
        done = json.loads((final / "done.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return done if isinstance(done, dict) else None


def default_workers() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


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
) -> dict[str, Any]:
    """Fit every job of a manifest into ``DIR/<name>/`` and write ``DIR/summary.json``.

    **Arguments:**

    - ``manifest``: the manifest file (:func:`read_manifest`).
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

    **Returns:** the summary written to ``DIR/summary.json``: ``ok`` (every
    job ok), ``counts``, ``jobs`` (a row per job, manifest order), ``fits``
    (jobs sent to workers), ``seconds``.

    Raises ``ShadingRigError`` for a manifest that cannot be read, options
    that do not go together, a scheduler that cannot be reached.
    """
    t0 = time.perf_counter()
    entries = read_manifest(manifest)
    check_output_folder(out_dir)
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
    n_workers = workers or default_workers()
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    emit = progress or (lambda ev: None)

    with _batch_lock(out):
        rows: dict[str, dict[str, Any]] = {}
        specs: list[dict[str, Any]] = []
        for e in entries:
            _clean_partial(out, e.name)
            final = out / e.name
            base = {"name": e.name, "job": str(e.job), "overrides": e.overrides, "out": str(out),
                    "min_iou": min_iou, "attempt": 1}
            try:
                digest = input_hash(e.job, e.overrides, min_iou)
            except ShadingRigError as err:
                rows[e.name] = failed_result(dict(base, input_hash=None), str(err), attempts=0)
                with contextlib.suppress(OSError):
                    write_text_atomic(final / "log.txt", f"shadingrig {__version__} batch job {e.name}: {e.job}\n"
                                      f"failed before fitting ({_now()}): {err}\n")
                continue
            done = _read_done(final)
            if not force and done and done.get("input_hash") == digest and (final / "rig.json").is_file():
                prev = done.get("status", "ok")
                rows[e.name] = {"name": e.name, "job": str(e.job), "status": "skipped", "previous_status": prev,
                                "ok": prev == "ok", "error": done.get("error"), "iou": done.get("iou", {}),
                                "seconds": done.get("seconds", 0.0), "attempts": 0, "input_hash": digest,
                                "out": str(final), "rig": str(final / "rig.json")}
                continue
            specs.append(dict(base, input_hash=digest))

        total = len(entries)
        state = {"done": 0, "failed": 0}
        summary: dict[str, Any] = {}

        def snapshot(finished: bool) -> dict[str, Any]:
            jobs = [rows[e.name] for e in entries if e.name in rows]
            counts = {k: sum(1 for r in jobs if r["status"] == k) for k in ("ok", "low_iou", "failed", "skipped")}
            summary.clear()
            summary.update({
                "shadingrig": __version__, "manifest": str(Path(manifest).resolve()), "out": str(out),
                "executor": executor, "workers": n_workers if executor in ("local", "dask-local") else None,
                "finished": finished, "ok": finished and all(r["ok"] for r in jobs) and len(jobs) == total,
                "total": total, "counts": counts, "fits": len(specs), "seconds": round(time.perf_counter() - t0, 3),
                "jobs": jobs,
            })
            write_text_atomic(out / "summary.json", json.dumps(summary, indent=2) + "\n")
            return summary

        for r in rows.values():
            state["done"] += 1
            state["failed"] += not r["ok"]
        emit({"event": "start", "total": total, "to_run": len(specs), "skipped": sum(r["status"] == "skipped" for r in rows.values()),
              "failed": state["failed"], "executor": executor,
              "workers": min(n_workers, len(specs)) if executor == "local" else (n_workers if executor == "dask-local" else None)})
        for e in entries:
            if e.name in rows:
                r = rows[e.name]
                emit({"event": "job", "row": r, "done": state["done"], "failed": state["failed"], "total": total})
        snapshot(False)

        def on_result(row: dict[str, Any]) -> None:
            rows[row["name"]] = row
            state["done"] += 1
            state["failed"] += not row["ok"]
            snapshot(False)
            emit({"event": "job", "row": row, "done": state["done"], "failed": state["failed"], "total": total})

        def on_retry(spec: dict[str, Any], error: str) -> None:
            emit({"event": "retry", "name": spec["name"], "error": error, "attempt": int(spec.get("attempt", 1)) + 1})

        def warn(msg: str) -> None:
            emit({"event": "warning", "message": msg})

        if specs:
            if executor == "local":
                _run_local(specs, n_workers, retries, timeout, out / ".batch", on_result, on_retry)
            elif client is not None:
                _run_dask(specs, client, on_result, warn)
            else:
                with _dask_client(scheduler, dask, n_workers, retries) as c:
                    _run_dask(specs, c, on_result, warn)
            for e in entries:  # what killed attempts left behind
                _clean_partial(out, e.name)
        return snapshot(True)


# ----------------------------------------------------------------------------- presentation


def job_row_text(row: Mapping[str, Any]) -> tuple[str, str, str, str, str]:
    """A summary row as the table's cells: name, status, IoU per key, time, error."""
    status = row["status"]
    if status == "skipped":
        status = f"skipped ({row.get('previous_status', 'ok')})"
    iou = "  ".join(f"{k} {v:.3f}" for k, v in (row.get("iou") or {}).items()) or "-"
    secs = f"{float(row.get('seconds') or 0):.1f} s"
    if row.get("attempts", 1) > 1:
        secs += f" ({row['attempts']} tries)"
    return row["name"], status, iou, secs, row.get("error") or ""


def format_table(summary: Mapping[str, Any], width: int = 100) -> str:
    """The batch summary as a plain-text table, one row per job, and a totals line."""
    head = ("job", "status", "IoU per key", "time", "error")
    rows = [job_row_text(r) for r in summary["jobs"]]
    widths = [max(len(head[i]), *(len(r[i]) for r in rows)) if rows else len(head[i]) for i in range(4)]
    lines = []
    for cells in (head, *rows):
        text = "  ".join(c.ljust(widths[i]) for i, c in enumerate(cells[:4]))
        err = cells[4]
        room = max(20, width - len(text) - 2)
        if len(err) > room:
            err = err[: room - 1] + "…"
        lines.append((text + "  " + err).rstrip())
    c = summary["counts"]
    lines.append(f"{summary['total']} job{'s' if summary['total'] != 1 else ''}: {c['ok']} ok, {c['low_iou']} below min IoU, {c['failed']} failed, "
                 f"{c['skipped']} skipped; {summary['fits']} fitted in {summary['seconds']:.1f} s "
                 f"({summary['executor']}) → {summary['out']}/summary.json")
    return "\n".join(lines)
