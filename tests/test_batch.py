"""``shadingrig batch``: manifests, the local pool, Dask (LocalCluster and a scheduler/worker pair on loopback),
reruns that fit nothing, a worker killed mid-job, thread limits in every worker.

The jobs are small (48×48 camera on Suzanne, one keyframe, at most 2 edits, no re-seeding rounds), and
one JAX compilation cache is shared by the whole session and every worker.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageDraw
from typer.testing import CliRunner

from shadingrig._batch_progress import format_table
from shadingrig._cli import app
from shadingrig.batch import (
    DASK_PRELOAD,
    XLA_THREAD_FLAGS,
    JobRow,
    ManifestError,
    dask_worker_argv,
    read_manifest,
    run_batch,
    threads_limited,
    worker_env,
)
from shadingrig.fit import write_paintover
from shadingrig.fit.internal import job_from_dict
from shadingrig.rigs import ProblemsError, Rig, ShadingRigError

pytestmark = pytest.mark.xdist_group("batch")  # module fixtures: one worker runs this file

MESH = Path(__file__).resolve().parent.parent / "examples" / "meshes" / "suzanne.obj"
LIGHTS = {"j0": [0.5, 0.5, 0.7], "j1": [-0.5, 0.4, 0.7], "j2": [0.2, 0.8, 0.5], "j3": [0.7, -0.2, 0.6]}
SIZE = 48
runner = CliRunner()


def _paint(png: Path, i: int) -> None:
    """Paint a shadow ellipse over a template, inside the mesh's alpha."""
    im = Image.open(png).convert("RGBA")
    alpha = np.asarray(im)[..., 3].copy()
    s = SIZE / 64
    ImageDraw.Draw(im).ellipse([(20 + 3 * i) * s, 22 * s, (36 + 3 * i) * s, 34 * s], fill=(77, 77, 77, 255))
    out = np.asarray(im).copy()
    out[..., 3] = alpha
    Image.fromarray(out).save(png)


@pytest.fixture(scope="session")
def jobs(tmp_path_factory) -> Path:
    """Four small jobs (``jobs/jN/job.json``) and a broken one whose target has the wrong size."""
    root = tmp_path_factory.mktemp("jobs")
    camera = {"position": [-2.494, 1.252, 11.76], "target": [-2.494, 1.252, 4.104], "up": [0, 1, 0], "fov": 30,
              "width": SIZE, "height": SIZE}
    for i, (name, light) in enumerate(LIGHTS.items()):
        data = {"mesh": str(MESH), "name": name, "camera": camera, "keyframes": [{"name": "k", "light": light}],
                "fit": {"max_edits": 2, "min_iou": 0.5, "reseed_rounds": 0}}
        written = write_paintover(job_from_dict(data, root / name, name=name, require_targets=False), root / name)
        _paint(written[0], i)
    bad = root / "bad_target"
    bad.mkdir()
    job = json.loads((root / "j0" / "job.json").read_text())
    job["mesh"] = str(MESH)
    job["name"] = "bad_target"
    (bad / "job.json").write_text(json.dumps(job))
    Image.new("RGBA", (SIZE // 2, SIZE // 2), (77, 77, 77, 255)).save(bad / "k.png")
    return root


def _manifest(path: Path, lines: list) -> Path:
    path.write_text("".join(json.dumps(x) + "\n" for x in lines))
    return path


MAIN = ["jobs/j0/job.json", {"job": "jobs/j1/job.json", "name": "j1_tight", "overrides": {"fit": {"max_edits": 1}}},
        "jobs/j2/job.json", "jobs/bad_target/job.json"]


def _setup_manifest(jobs: Path, folder: Path, lines: list) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    link = folder / "jobs"
    if not link.exists():
        link.symlink_to(jobs, target_is_directory=True)
    return _manifest(folder / "manifest.jsonl", lines)


def _by_name(summary: dict) -> dict:
    return {r["name"]: r for r in summary["jobs"]}


def _check_main_batch(out: Path, summary: dict) -> None:
    rows = _by_name(summary)
    assert list(rows) == ["j0", "j1_tight", "j2", "bad_target"]
    assert not summary["ok"] and summary["finished"] and summary["fits"] == 4
    for name in ("j0", "j1_tight", "j2"):
        row = rows[name]
        assert row["status"] == "ok", row
        assert row["threads_limited"] is True, row
        assert set(row["iou"]) == {"k"} and 0.5 <= row["iou"]["k"] <= 1.0
        rig = Rig.load(out / name / "rig.json")
        assert rig.mesh_path is not None and Path(rig.mesh_path).samefile(MESH)
        assert (out / name / "report.html").is_file()
        log = (out / name / "log.txt").read_text()
        assert "key 1/1 k" in log and "level 2" in log and "ok in" in log, log
        done = json.loads((out / name / "done.json").read_text())
        assert done["input_hash"] == row["input_hash"] and done["status"] == "ok"
        job_summary = json.loads((out / name / "summary.json").read_text())
        assert job_summary["rig"] == str(out / name / "rig.json")
    assert len(Rig.load(out / "j1_tight" / "rig.json").edits) <= 1  # the override reached the fit
    bad = rows["bad_target"]
    assert bad["status"] == "failed" and not bad["ok"]
    assert "24" in bad["error"] and "48" in bad["error"], bad["error"]  # the target's size and the camera's
    assert not (out / "bad_target" / "rig.json").exists() and not (out / "bad_target" / "done.json").exists()
    assert "failed:" in (out / "bad_target" / "log.txt").read_text()
    assert not list(out.glob(".*.partial-*")) and not list(out.glob(".*.old-*"))
    fields = list(JobRow.__annotations__)
    for row in summary["jobs"]:
        assert [k for k in fields if k in row] == list(row), row  # a JobRow's keys, in the order it declares them
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["counts"] == summary["counts"] == {"ok": 3, "low_iou": 0, "failed": 1, "skipped": 0}


@pytest.fixture(scope="module")
def local_batch(jobs, tmp_path_factory):
    """The main manifest run by the command line on the local pool with 2 workers (not a TTY)."""
    folder = tmp_path_factory.mktemp("local")
    manifest = _setup_manifest(jobs, folder, MAIN)
    out = folder / "out"
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "shadingrig", "batch", str(manifest), "-o", str(out), "--workers", "2"],
                          capture_output=True, text=True, timeout=300)
    return folder, manifest, out, proc, time.perf_counter() - t0


# ----------------------------------------------------------------------------- no fitting


def test_manifest_forms_and_names(tmp_path):
    (tmp_path / "a").mkdir()
    lst = tmp_path / "list.json"
    lst.write_text(json.dumps(["a/job.json", "b.json", {"job": "a/job.json", "name": "a_tight", "overrides": {"fit": {"max_edits": 4}}}]))
    entries = read_manifest(lst)
    assert [e.name for e in entries] == ["a", "b", "a_tight"]
    assert entries[0].job == (tmp_path / "a" / "job.json").resolve()
    assert entries[2].overrides == {"fit": {"max_edits": 4}} and entries[0].overrides == {}
    jl = tmp_path / "m.jsonl"
    jl.write_text('# comment\n"a/job.json"\n\n{"job": "b.json", "name": "bee"}\n')
    assert [(e.name, e.job.name) for e in read_manifest(jl)] == [("a", "job.json"), ("bee", "b.json")]


def test_manifest_problems_all_at_once(tmp_path):
    m = tmp_path / "m.jsonl"
    m.write_text('"a.json"\n"a.json"\n{"job": "x.json", "overide": {}}\n{"job": "y.json", "name": "../up"}\nnot json\n3\n')
    with pytest.raises(ManifestError) as e:
        read_manifest(m)
    assert isinstance(e.value, ProblemsError) and e.value.source == str(m)  # the house's one many-problems error
    msg = str(e.value)
    assert len(e.value.problems) == 5, e.value.problems
    for frag in ("line 2: name 'a' is already the name of line 1", "unknown key 'overide'", "'../up' cannot name a folder",
                 "line 5: not valid JSON", "line 6: an entry is a job path"):
        assert frag in msg, (frag, msg)
    (tmp_path / "empty.json").write_text("[]")
    with pytest.raises(ShadingRigError, match="lists no jobs"):
        read_manifest(tmp_path / "empty.json")


def test_cli_user_errors_are_one_line(tmp_path):
    for args, frag in ((["batch", str(tmp_path / "nope.json"), "-o", str(tmp_path / "o")], "no such manifest"),
                       (["batch", str(tmp_path / "m.json"), "-o", str(tmp_path / "o"), "--dask", "remote"], "--dask takes 'local'"),
                       (["batch", str(tmp_path / "m.json"), "-o", str(tmp_path / "o"), "--workers", "0"], "--workers must be"),
                       (["batch", str(tmp_path / "m.json"), "-o", str(tmp_path / "o"), "--dask", "local", "--timeout", "5"],
                        "--timeout applies to the local pool")):
        (tmp_path / "m.json").write_text('["x/job.json"]')
        r = runner.invoke(app, args)
        assert r.exit_code == 2, (args, r.output)
        lines = r.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith("shadingrig: error: ") and frag in lines[0], r.stderr
    for cmd in ("batch", "dask-worker"):
        r = runner.invoke(app, [cmd, "--help"])
        assert r.exit_code == 0 and "Usage" in r.output


def test_job_that_does_not_load_fails_without_a_worker(tmp_path):
    m = _manifest(tmp_path / "m.jsonl", [{"job": "missing/job.json", "name": "gone"}])
    summary = run_batch(m, tmp_path / "out", workers=2)
    row = summary["jobs"][0]
    assert row["status"] == "failed" and "no such job file" in row["error"]
    assert summary["fits"] == 0 and not summary["ok"]
    assert "no such job file" in (tmp_path / "out" / "gone" / "log.txt").read_text()
    assert not (tmp_path / "out" / ".batch" / "worker-0.log").exists()  # no worker was started


def test_worker_env_and_dask_worker_command():
    env = worker_env({"XLA_FLAGS": "--xla_dump_to=/tmp/x", "PATH": "/bin"})
    assert env["OMP_NUM_THREADS"] == env["OPENBLAS_NUM_THREADS"] == env["MKL_NUM_THREADS"] == "1"
    assert env["XLA_FLAGS"] == f"--xla_dump_to=/tmp/x {XLA_THREAD_FLAGS}" and env["PATH"] == "/bin"
    assert threads_limited(env) and not threads_limited({"OMP_NUM_THREADS": "1"})
    assert worker_env({"XLA_FLAGS": "--xla_cpu_multi_thread_eigen=true"})["XLA_FLAGS"] == "--xla_cpu_multi_thread_eigen=true"
    argv = dask_worker_argv("tcp://127.0.0.1:8786", [])
    assert argv[:4] == [sys.executable, "-m", "distributed.cli.dask_worker", "tcp://127.0.0.1:8786"]
    assert argv[argv.index("--nthreads") + 1] == "1" and "--nworkers" in argv
    assert argv[argv.index("--preload") + 1] == DASK_PRELOAD == "shadingrig.batch.dask_preload"  # the name docs/batch.md gives
    mine = dask_worker_argv("tcp://h:1", ["--nworkers", "3", "--nthreads=2"])
    assert mine.count("--nworkers") == 1 and "--nthreads" not in mine and mine[-3:] == ["--nworkers", "3", "--nthreads=2"]


def test_progress_and_table_render():
    from shadingrig._batch_progress import batch_progress, print_table

    rows = [{"name": "a", "status": "ok", "ok": True, "iou": {"k": 0.93}, "seconds": 3.2, "attempts": 1, "error": None},
            {"name": "b", "status": "failed", "ok": False, "iou": {}, "seconds": 0.1, "attempts": 2, "error": "boom " * 40},
            {"name": "c", "status": "skipped", "previous_status": "ok", "ok": True, "iou": {"k": 0.9}, "seconds": 1.0,
             "attempts": 0, "error": None}]
    summary = {"jobs": rows, "counts": {"ok": 1, "low_iou": 0, "failed": 1, "skipped": 1}, "total": 3, "fits": 2,
               "seconds": 4.0, "executor": "local", "out": "/o"}
    events = [{"event": "start", "total": 3, "to_run": 2, "skipped": 1, "failed": 0, "executor": "local", "workers": 2},
              {"event": "job", "row": rows[2], "done": 1, "failed": 0, "total": 3},
              {"event": "retry", "name": "b", "error": "the worker process was killed", "attempt": 2},
              {"event": "job", "row": rows[0], "done": 2, "failed": 0, "total": 3},
              {"event": "job", "row": rows[1], "done": 3, "failed": 1, "total": 3}]

    class Tty(io.StringIO):
        def isatty(self):
            return True

    for stream in (io.StringIO(), Tty()):
        with batch_progress(stream=stream) as cb:
            for ev in events:
                cb(ev)
        print_table(summary, stream=stream)
        text = stream.getvalue()
        assert "b" in text and "failed" in text and "skipped (ok)" in text
    plain = io.StringIO()
    with batch_progress(stream=plain) as cb:
        for ev in events:
            cb(ev)
    assert "[3/3] b: failed" in plain.getvalue() and "attempt 2" in plain.getvalue()
    table = format_table(summary)
    assert table.splitlines()[0].split() == ["job", "status", "IoU", "per", "key", "time", "error"]
    assert "…" in table and "k 0.930" in table


# ----------------------------------------------------------------------------- the local pool


def test_local_pool_fits_the_good_jobs_and_records_the_broken_one(local_batch):
    folder, manifest, out, proc, seconds = local_batch
    assert proc.returncode == 1, proc.stderr  # one job failed
    summary = json.loads((out / "summary.json").read_text())
    _check_main_batch(out, summary)
    assert len({r["worker"] for r in summary["jobs"] if r.get("worker")}) >= 1
    table = proc.stdout.splitlines()
    assert table[0].split()[:2] == ["job", "status"] and len(table) == 6
    assert any(line.startswith("bad_target") and "failed" in line for line in table)
    assert "batch: 4 jobs, 4 to fit, 0 already done (local, 2 workers)" in proc.stderr
    assert sum(line.startswith("[") for line in proc.stderr.splitlines()) == 4  # a plain line per job, no bar


def test_rerun_fits_nothing_that_is_finished_and_redoes_what_changed(local_batch, jobs):
    folder, manifest, out, proc, _ = local_batch
    good = ("j0", "j1_tight", "j2")
    stamps = {n: ((out / n / "rig.json").stat().st_mtime_ns, (out / n / "done.json").stat().st_mtime_ns) for n in good}
    summary = run_batch(manifest, out, workers=2)
    rows = _by_name(summary)
    assert [rows[n]["status"] for n in good] == ["skipped"] * 3
    assert all(rows[n]["previous_status"] == "ok" and rows[n]["iou"]["k"] > 0.5 for n in good)
    assert summary["fits"] == 1  # the broken job only, which fails again before any solving
    assert rows["bad_target"]["status"] == "failed" and rows["bad_target"]["fit_started"] is False
    assert {n: ((out / n / "rig.json").stat().st_mtime_ns, (out / n / "done.json").stat().st_mtime_ns) for n in good} == stamps

    # a repainted target is a new input: that job is fitted again (a copy of one job, in a folder of its own)
    other = folder / "changed"
    (other / "j1").mkdir(parents=True)
    for f in (jobs / "j1").iterdir():
        (other / "j1" / f.name).write_bytes(f.read_bytes())
    job = json.loads((other / "j1" / "job.json").read_text())
    job["mesh"] = str(MESH)
    (other / "j1" / "job.json").write_text(json.dumps(job))
    manifest2 = _manifest(other / "m.json", [{"job": "j1/job.json", "name": "j1", "overrides": {"fit": {"max_edits": 1}}}])
    out2 = other / "out"
    assert run_batch(manifest2, out2, workers=1)["counts"]["ok"] == 1
    stamp = (out2 / "j1" / "rig.json").stat().st_mtime_ns
    again = run_batch(manifest2, out2, workers=1)
    assert again["fits"] == 0 and again["jobs"][0]["status"] == "skipped" and again["ok"]
    _paint(other / "j1" / "k.png", 3)
    repainted = run_batch(manifest2, out2, workers=1)
    assert repainted["fits"] == 1 and repainted["jobs"][0]["status"] == "ok"
    assert (out2 / "j1" / "rig.json").stat().st_mtime_ns != stamp
    stamp = (out2 / "j1" / "rig.json").stat().st_mtime_ns
    forced = run_batch(manifest2, out2, workers=1, force=True)
    assert forced["fits"] == 1 and forced["jobs"][0]["status"] == "ok"
    assert (out2 / "j1" / "rig.json").stat().st_mtime_ns != stamp


def test_killed_worker_loses_nothing_finished_and_the_job_is_retried(local_batch, jobs, monkeypatch, tmp_path):
    folder, _, out, _, _ = local_batch
    manifest = _setup_manifest(jobs, folder / "kill", [
        "jobs/j0/job.json", {"job": "jobs/j3/job.json", "name": "dies_once"}, {"job": "jobs/j3/job.json", "name": "dies_always"}])
    before = (out / "j0" / "rig.json").stat().st_mtime_ns
    marker = tmp_path / "died-once"
    monkeypatch.setenv("SHADINGRIG_TEST_KILL_WORKER", f"dies_once:{marker},dies_always")
    events = []
    summary = run_batch(manifest, out, workers=2, retries=1, progress=events.append)
    rows = _by_name(summary)
    assert marker.exists()  # the hook did kill a worker mid-fit
    assert rows["j0"]["status"] == "skipped" and (out / "j0" / "rig.json").stat().st_mtime_ns == before
    once = rows["dies_once"]
    assert once["status"] == "ok" and once["attempts"] == 2, once
    assert "attempt 2" in (out / "dies_once" / "log.txt").read_text()
    always = rows["dies_always"]
    assert always["status"] == "failed" and always["attempts"] == 2
    assert "worker process was killed by SIGKILL" in always["error"] and "2 attempts" in always["error"], always["error"]
    assert not (out / "dies_always" / "rig.json").exists() and not (out / "dies_always" / "done.json").exists()
    assert [e["name"] for e in events if e["event"] == "retry"].count("dies_always") == 1
    assert not list(out.glob(".*.partial-*"))  # what the killed attempts left was cleaned up
    for n in ("j1_tight", "j2"):  # the other finished outputs of the folder are untouched
        assert json.loads((out / n / "done.json").read_text())["status"] == "ok"


# ----------------------------------------------------------------------------- Dask


def test_dask_local_cluster_runs_the_same_jobs(jobs, tmp_path):
    pytest.importorskip("distributed")
    manifest = _setup_manifest(jobs, tmp_path, MAIN)
    out = tmp_path / "out"
    summary = run_batch(manifest, out, dask="local", workers=2)
    _check_main_batch(out, summary)
    assert summary["executor"] == "dask-local"
    pids = {r["worker"].split(":")[1] for r in summary["jobs"] if r.get("worker")}
    assert str(os.getpid()) not in pids  # fitted in the cluster's worker processes


def test_scheduler_and_dask_worker_pair_on_loopback(jobs, tmp_path):
    pytest.importorskip("distributed")
    manifest = _setup_manifest(jobs, tmp_path, ["jobs/j2/job.json", "jobs/bad_target/job.json"])
    sched_file = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(sched_file), "--idle-timeout", "120"],
            stdout=subprocess.DEVNULL, stderr=open(tmp_path / "scheduler.log", "wb")))
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "shadingrig", "dask-worker", address, "--nworkers", "1", "--host", "127.0.0.1",
             "--no-dashboard", "--lifetime", "240"],
            stdout=subprocess.DEVNULL, stderr=open(tmp_path / "worker.log", "wb")))
        out = tmp_path / "out"
        proc = subprocess.run([sys.executable, "-m", "shadingrig", "batch", str(manifest), "-o", str(out), "--scheduler", address],
                              capture_output=True, text=True, timeout=240)
        assert proc.returncode == 1, (proc.stdout, proc.stderr, (tmp_path / "worker.log").read_text()[-2000:])
        rows = _by_name(json.loads((out / "summary.json").read_text()))
        assert rows["j2"]["status"] == "ok" and rows["j2"]["threads_limited"] is True  # `shadingrig dask-worker` set them
        assert rows["j2"]["worker"].split(":")[1] not in {str(p.pid) for p in procs} | {str(os.getpid())}
        assert rows["bad_target"]["status"] == "failed"
        Rig.load(out / "j2" / "rig.json")
        assert "warning" not in proc.stderr, proc.stderr
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def test_a_failure_after_the_fit_is_a_failed_row_with_its_log(tmp_path, monkeypatch):
    """Writing done.json fails (disk full) after the fit's folder is renamed: the job is a failed row, not an
    exception out of the worker, its log says why, and no done.json marks the output finished."""
    import shadingrig.fit
    from shadingrig.batch import _runner

    def fake_run_job(job, out, **kw):
        (Path(out) / "rig.json").write_text("{}", encoding="utf-8")
        return {"ok": True, "edits": 1, "keys": [{"name": "k0", "iou": 0.99, "accuracy": 0.99, "ok": True}]}

    real_write = _runner.write_text_atomic

    def failing_write(path, text):
        if Path(path).name == "done.json":
            raise OSError(28, "No space left on device")
        return real_write(path, text)

    monkeypatch.setattr(shadingrig.fit, "run_job", fake_run_job)
    monkeypatch.setattr(_runner, "write_text_atomic", failing_write)
    spec = {"name": "a", "job": str(tmp_path / "job.json"), "overrides": {}, "out": str(tmp_path / "out"),
            "min_iou": None, "input_hash": "0" * 64, "attempt": 1}
    row = _runner.run_batch_job(spec)
    assert row["status"] == "failed" and "No space left on device" in row["error"]
    log = (tmp_path / "out" / "a" / "log.txt").read_text(encoding="utf-8")
    assert "ok in" in log and "failed: " in log and "No space left on device" in log
    assert not (tmp_path / "out" / "a" / "done.json").exists()
    assert not list((tmp_path / "out").glob(".a.partial-*"))
