"""The command line: thin commands over the library.

User mistakes (``ShadingRigError``) end in one line on stderr and exit code 2,
never a traceback.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Optional

# Before numpy loads (shadingrig.rigs imports it): OpenBLAS on one thread unless the user chose.
# The fit's BLAS work is one N × 80 product per LM step, which a second thread does not speed up
# (one key at 256²: 4.0 s on one thread vs 4.5 s with the default pool, idle 2-core machine), and
# an oversubscribed pool made a 12k × 80 QR 15× slower under load (benchmarks/fit.py's note).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import typer  # noqa: E402

from shadingrig import __version__  # noqa: E402
from shadingrig.rigs._errors import ShadingRigError  # noqa: E402

app = typer.Typer(
    name="shadingrig",
    help="Fit Shading Rigs to toon paintovers, render them, and export them to Blender, USD, OSL and Maya.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _fail(msg: str, code: int = 2) -> "typer.Exit":
    typer.echo(f"shadingrig: error: {msg}", err=True)
    return typer.Exit(code)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"shadingrig {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version and exit."),
) -> None:
    """shadingrig: paintovers in, a Shading Rig out."""


def _parse_size(text: Optional[str]) -> Optional[tuple[int, int]]:
    if text is None:
        return None
    try:
        w, h = (int(t) for t in text.lower().split("x"))
    except ValueError:
        raise ShadingRigError(f"--size must be WIDTHxHEIGHT in pixels, e.g. 512x512, got {text!r}") from None
    if w <= 0 or h <= 0 or w * h > 16384 * 16384:
        raise ShadingRigError(f"--size must be positive and at most 16384x16384, got {text!r}")
    return w, h


def _light_from_args(light: Optional[str], azimuth: Optional[float], elevation: Optional[float], up: str):
    from shadingrig.rigs._lights import light_from_angles, parse_light_arg

    if light is not None and (azimuth is not None or elevation is not None):
        raise ShadingRigError("give either --light X,Y,Z or --azimuth/--elevation, not both")
    if light is not None:
        return parse_light_arg(light, up)  # type: ignore[arg-type]
    if azimuth is None or elevation is None:
        raise ShadingRigError("give the light as --light X,Y,Z or as --azimuth DEG --elevation DEG")
    return light_from_angles(azimuth, elevation, up)  # type: ignore[arg-type]


@app.command()
def render(
    rig: Path = typer.Argument(..., help="The rig file (JSON)."),
    out: Path = typer.Option(..., "-o", "--out", help="Output PNG (RGBA, alpha 0 off the mesh)."),
    light: Optional[str] = typer.Option(None, "--light", help="Direction towards the light, X,Y,Z in rig space."),
    azimuth: Optional[float] = typer.Option(None, "--azimuth", help="Light azimuth in degrees (with --elevation)."),
    elevation: Optional[float] = typer.Option(None, "--elevation", help="Light elevation in degrees."),
    camera: Optional[Path] = typer.Option(None, "--camera", help="Camera JSON; default: frame the whole mesh from the front."),
    size: Optional[str] = typer.Option(None, "--size", help="Image size WIDTHxHEIGHT (overrides the camera's)."),
    backend: str = typer.Option("mitsuba", "--backend", help="G-buffer backend: mitsuba or embree."),
    frame: Optional[float] = typer.Option(None, "--frame", help="Frame number, for a rig driven by frame."),
    field: Optional[Path] = typer.Option(None, "--field", help="Also write the raw field S as .npy (NaN off the mesh)."),
) -> None:
    """Render a rig's toon shading under one light to a PNG."""
    from shadingrig._commands import render_rig

    try:
        up = "Y"  # a vector is rig space already; azimuth/elevation follow the rig's up axis (MODEL.md)
        if light is None and azimuth is not None and elevation is not None:
            from shadingrig.rigs import Rig

            up = Rig.load(rig).up
        L = _light_from_args(light, azimuth, elevation, up)
        written = render_rig(rig, out, L, camera_path=camera, size=_parse_size(size), backend=backend, frame=frame,
                             field_path=field)
    except ShadingRigError as e:
        raise _fail(str(e))
    for p in written:
        typer.echo(str(p))


@app.command()
def demo(
    out: Path = typer.Option(Path("shadingrig-demo"), "-o", "--out", help="Folder for the demo's images, rig and report."),
    fit: bool = typer.Option(True, "--fit/--no-fit", help="Also paint over the templates and fit them."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress output."),
) -> None:
    """Render the bundled example (Spot with a hand-written rig), then paint over it and fit it."""
    from shadingrig._commands import run_demo

    try:
        summary = run_demo(out, fit=fit, quiet=quiet)
    except ShadingRigError as e:
        raise _fail(str(e))
    typer.echo(f"demo written to {out}/")
    if summary is not None and not quiet:
        typer.echo(json.dumps(summary, indent=2))


@app.command()
def paintover(
    job: Path = typer.Argument(..., help="The job file (JSON)."),
    out: Path = typer.Option(..., "-o", "--out", help="Folder for the templates and their job.json."),
    backend: Optional[str] = typer.Option(None, "--backend", help="G-buffer backend (default: the job's)."),
    force: bool = typer.Option(False, "--force", help="Overwrite templates already in DIR (they may be paintings)."),
) -> None:
    """Render, per keyframe, the plain toon template to paint over, and a job file pointing at it."""
    from shadingrig.fit import load_job, write_paintover

    try:
        written = write_paintover(load_job(job, require_targets=False), out, backend=backend, overwrite=force)
    except ShadingRigError as e:
        raise _fail(str(e))
    for p in written:
        typer.echo(str(p))


@app.command("fit")
def fit_cmd(
    job: Path = typer.Argument(..., help="The job file (JSON)."),
    out: Path = typer.Option(..., "-o", "--out", help="Folder for rig.json, report.html and images."),
    init: Optional[Path] = typer.Option(None, "--init", help="Start from this rig; its edits marked locked keep their values."),
    min_iou: Optional[float] = typer.Option(None, "--min-iou", help="Exit 1 when a key's shadow IoU is below this (default: the job's, else 0.9)."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress output."),
    as_json: bool = typer.Option(False, "--json", help="Print a machine-readable summary on stdout."),
    no_loo: bool = typer.Option(False, "--no-loo", help="Skip leave-one-key-out (by default, for 3 keys or more, each key is left out in turn and the refit scored there: one extra fit per key)."),
) -> None:
    """Fit a rig to the job's paintovers and write rig.json and report.html.

    The summary gives each key's scores, the stability between neighbouring keys (pixels whose tone changes more than once over 17 lights from one key to the other; the plain toon's beside it) and, for 3 keys or more, each key's score when the rig is refitted without it. Leave-one-key-out does not change the exit code.
    """
    from shadingrig.fit import run_job
    from shadingrig._progress import make_progress

    try:
        with make_progress(quiet or as_json) as progress:
            summary = run_job(job, out, init=init, min_iou=min_iou, progress=progress, loo=False if no_loo else None)
    except ShadingRigError as e:
        raise _fail(str(e))
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
    elif not quiet:
        for line in fit_summary_lines(summary):
            typer.echo(line)
    raise typer.Exit(0 if summary["ok"] else 1)


def fit_summary_lines(summary: dict) -> list[str]:
    """What ``shadingrig fit`` prints: per key, between neighbouring keys, leave-one-key-out, the files."""
    lines = [f"{k['name']}: IoU {k['iou']:.3f}  accuracy {k['accuracy']:.4f}  boundary {k['boundary_px']:.2f} px"
             for k in summary["keys"]]
    from shadingrig.fit._report import flagged

    pairs = summary.get("stability") or []
    if pairs:
        lights = pairs[0]["lights"]
        lines.append(f"between keys (pixels whose tone changes more than once over {lights} lights):")
        width = max(len(f"{p['a']} → {p['b']}") for p in pairs)
        for p in pairs:
            name = f"{p['a']} → {p['b']}"
            flag = "  (the rig flickers: see the report)" if flagged(p["rig"], p["plain"]) else ""
            lines.append(f"  {name:<{width}}  rig {100 * p['rig']:.2f} %  plain {100 * p['plain']:.2f} %{flag}")
    loo = summary.get("loo")
    if loo:
        lines.append("leave-one-key-out (refit without the key, scored at its light):")
        width = max(len(r["key"]) for r in loo)
        for r in loo:
            if r.get("iou") is None:
                lines.append(f"  {r['key']:<{width}}  no refit: {r.get('error')}")
                continue
            fit = f"  (fit {r['fit_iou']:.3f})" if r.get("fit_iou") is not None else ""
            lines.append(f"  {r['key']:<{width}}  IoU {r['iou']:.3f}  accuracy {r['accuracy']:.4f}{fit}")
    lines += [f"warning: {w}" for w in summary.get("warnings") or []]
    lines.append(f"rig: {summary['rig']}  report: {summary['report']}")
    return lines


@app.command("export")
def export_cmd(
    rig: Path = typer.Argument(..., help="The rig file (JSON)."),
    to: str = typer.Option(..., "--to", help="blender, usd, osl or maya."),
    out: Path = typer.Option(..., "-o", "--out", help="Output folder (created)."),
    blend: bool = typer.Option(False, "--blend", help="With --to blender: also build DIR/<rig>.blend with the bpy module ($SHADINGRIG_BPY_PYTHON)."),
) -> None:
    """Export a rig for Blender, USD pipelines, OSL renderers or Maya."""
    from shadingrig.rigs import Rig
    from shadingrig.rigs.export import export_rig

    try:
        if blend and to != "blender":
            raise ShadingRigError("--blend only applies to --to blender")
        written = export_rig(Rig.load(rig), to, out, **({"build_blend": True} if blend else {}))
    except ShadingRigError as e:
        raise _fail(str(e))
    except ImportError as e:
        raise _fail(f"the {to} exporter needs a package that is not installed ({e}): pip install 'shadingrig[{to}]'")
    for p in written:
        typer.echo(str(p))


@app.command("batch")
def batch_cmd(
    manifest: Path = typer.Argument(..., help="The manifest: a JSON list, or JSON lines, of job files (paths relative to it), each a path or {\"job\": ..., \"name\": ..., \"overrides\": {...}}."),
    out: Path = typer.Option(..., "-o", "--out", help="The batch folder: DIR/<job>/ (rig.json, report.html, log.txt, done.json) per job and DIR/summary.json."),
    workers: Optional[int] = typer.Option(None, "--workers", "-j", help="Worker processes of the local pool or of --dask local (default: the cores)."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Submit to the Dask scheduler at tcp://HOST:PORT (start its workers with `shadingrig dask-worker`)."),
    dask: Optional[str] = typer.Option(None, "--dask", help="'local': start a Dask LocalCluster on this machine (for testing the Dask path)."),
    force: bool = typer.Option(False, "--force", help="Fit every job again, also those whose finished output matches their inputs."),
    retries: int = typer.Option(1, "--retries", help="Times a job runs again after its worker process died (on Dask: the scheduler's allowed-failures)."),
    timeout: Optional[float] = typer.Option(None, "--timeout", help="Seconds a job may take on the local pool before its worker is stopped and the job failed."),
    min_iou: Optional[float] = typer.Option(None, "--min-iou", help="A key below this shadow IoU makes its job low_iou (default: each job's)."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress output and no table."),
    as_json: bool = typer.Option(False, "--json", help="Print the batch summary as JSON on stdout instead of the table."),
) -> None:
    """Fit every job of a manifest, on local worker processes or on Dask; exit 1 when a job is not ok.

    A rerun skips the jobs whose DIR/<job>/done.json matches their inputs (job file, overrides, mesh, targets, version) and fits the rest. See docs/batch.md.
    """
    from shadingrig._batch_progress import batch_progress, print_table
    from shadingrig.fit._batch import run_batch

    try:
        with batch_progress(quiet or as_json) as progress:
            summary = run_batch(manifest, out, workers=workers, scheduler=scheduler, dask=dask, force=force,
                                retries=retries, timeout=timeout, min_iou=min_iou, progress=progress)
    except ShadingRigError as e:
        raise _fail(str(e))
    except KeyboardInterrupt:
        raise _fail(f"interrupted: the finished jobs are kept in {out}; run the same command again to do the rest", 130)
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
    elif not quiet:
        print_table(summary)
    raise typer.Exit(0 if summary["ok"] else 1)


@app.command("dask-worker", context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
def dask_worker_cmd(
    ctx: typer.Context,
    scheduler: str = typer.Argument(..., help="The Dask scheduler, tcp://HOST:PORT."),
) -> None:
    """Start Dask workers for `batch --scheduler`: one thread each, limited before JAX loads.

    Runs `dask worker SCHEDULER --nworkers <cores> --nthreads 1 --preload shadingrig.fit._dask_preload` with OMP_NUM_THREADS=1 and XLA_FLAGS set; other options are passed on to `dask worker` (e.g. --nworkers 4).
    """
    import importlib.util

    from shadingrig.fit._worker import dask_worker_argv, worker_env

    if importlib.util.find_spec("distributed") is None:
        raise _fail("dask-worker needs dask.distributed: pip install 'shadingrig[dask]'")
    argv = dask_worker_argv(scheduler, list(ctx.args))
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(argv[0], argv, worker_env())


@app.command("view")
def view_cmd(
    rig: Path = typer.Argument(..., help="The rig file (JSON)."),
    out: Optional[Path] = typer.Option(None, "-o", "--out", help="Output HTML page (default: the rig's name with .html, beside it)."),
    open_page: bool = typer.Option(False, "--open", help="Open the page in the default web browser."),
    job: Optional[Path] = typer.Option(None, "--job", help="A job file: its keyframes' paintings are shown over the view at their key's camera and light."),
) -> None:
    """Write one self-contained HTML page that plays the rig live in the browser (WebGL2): move the light, orbit, compare. See docs/viewer.md."""
    from shadingrig.render._viewer import view_rig

    try:
        written = view_rig(rig, out, job_path=job)
    except ShadingRigError as e:
        raise _fail(str(e))
    typer.echo(str(written))
    if open_page:
        import webbrowser

        webbrowser.open(written.resolve().as_uri())


def main() -> None:
    """Entry point of the ``shadingrig`` command."""
    try:
        app()
    except ShadingRigError as e:  # raised outside a command body
        typer.echo(f"shadingrig: error: {e}", err=True)
        sys.exit(2)


if __name__ == "__main__":  # pragma: no cover
    main()
