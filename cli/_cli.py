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
from shadingrig.rigs import ShadingRigError  # noqa: E402

from shadingrig._help import HELP_OPTIONS, LoopGroup  # noqa: E402

app = typer.Typer(
    name="shadingrig",
    help="Fit Shading Rigs to toon paintovers, render them, and export them to Blender, USD, OSL and Maya.\n\n"
         "The loop: examples copy (a mesh and a starter job) → paintover → paint → fit → render → export.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    cls=LoopGroup,
    context_settings=HELP_OPTIONS,
)

BACKEND_CHOICES = "mitsuba|embree"
EXPORT_CHOICES = "blender|usd|osl|maya"
PARENT_TARGETS = ("usd", "maya", "blender")
"""The export targets that take ``--parent`` (the exporters' ``parent=`` option)."""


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


SWEEP_ELEVATION = 30.0
"""The elevation of ``render --sweep`` when ``--elevation`` is not given, in degrees."""


def _lights_from_args(lights: list[str], azimuth: Optional[float], elevation: Optional[float], sweep: Optional[str],
                      rig: Path) -> list[tuple[str, object]]:
    """The lights of ``render``, each with its caption: every ``--light``, the ``--azimuth``/``--elevation``
    light, the ``--sweep`` lights, in that order."""
    from shadingrig._commands import parse_sweep
    from shadingrig.rigs import light_from_angles
    from shadingrig.rigs.internal import parse_light_arg

    if lights and azimuth is not None:
        raise ShadingRigError("give either --light X,Y,Z or --azimuth/--elevation, not both")
    if sweep is not None and azimuth is not None:
        raise ShadingRigError("give either --sweep AZ0:AZ1:N or --azimuth, not both (--elevation sets the sweep's)")
    if lights and elevation is not None and sweep is None:
        raise ShadingRigError("give either --light X,Y,Z or --azimuth/--elevation, not both")
    up = "Y"  # a vector is rig space already; azimuth/elevation follow the rig's up axis (MODEL.md)
    if azimuth is not None or sweep is not None:
        from shadingrig.rigs import Rig

        up = Rig.load(rig).up
    out: list[tuple[str, object]] = [(text, parse_light_arg(text, "Y")) for text in lights]
    if azimuth is not None:
        if elevation is None:
            raise ShadingRigError("give the light as --light X,Y,Z or as --azimuth DEG --elevation DEG")
        out.append((f"az {azimuth:g}° el {elevation:g}°", light_from_angles(azimuth, elevation, up)))  # type: ignore[arg-type]
    if sweep is not None:
        out += parse_sweep(sweep, SWEEP_ELEVATION if elevation is None else elevation, up)
    if not out:
        raise ShadingRigError("give the light as --light X,Y,Z or as --azimuth DEG --elevation DEG")
    return out


@app.command()
def render(
    rig: Path = typer.Argument(..., help="The rig file (JSON)."),
    out: Path = typer.Option(..., "-o", "--out", help="Output PNG (RGBA, alpha 0 off the mesh); with several lights, a contact sheet."),
    light: Optional[list[str]] = typer.Option(None, "--light", metavar="X,Y,Z", help="Direction towards the light, X,Y,Z in rig space; repeat it for a contact sheet of several lights."),
    azimuth: Optional[float] = typer.Option(None, "--azimuth", help="Light azimuth in degrees (with --elevation)."),
    elevation: Optional[float] = typer.Option(None, "--elevation", help="Light elevation in degrees (of --azimuth, or of --sweep).", show_default="30 with --sweep"),
    sweep: Optional[str] = typer.Option(None, "--sweep", metavar="AZ0:AZ1:N", help="N lights at azimuths from AZ0 to AZ1 degrees (both included) at --elevation, on one contact sheet, rendered in one call."),
    camera: Optional[Path] = typer.Option(None, "--camera", help="Camera JSON, or a job file (its camera).", show_default="frame the whole mesh from the front"),
    size: Optional[str] = typer.Option(None, "--size", metavar="WxH", help="Image size WIDTHxHEIGHT, e.g. 512x512 (overrides the camera's).", show_default="the camera's, else 512x512"),
    plain: bool = typer.Option(False, "--plain", help="Render the plain toon: the rig's toon bands without its edits."),
    backend: str = typer.Option("mitsuba", "--backend", metavar=BACKEND_CHOICES, help="G-buffer backend."),
    frame: Optional[float] = typer.Option(None, "--frame", help="Frame number, for a rig driven by frame."),
    field: Optional[Path] = typer.Option(None, "--field", help="Also write the raw field S as .npy (NaN off the mesh); one light only."),
) -> None:
    """Render a rig's toon shading under a light to a PNG, or under several lights to one contact sheet."""
    from shadingrig._commands import render_rig

    try:
        lights = _lights_from_args(list(light or []), azimuth, elevation, sweep, rig)
        written = render_rig(rig, out, lights if len(lights) > 1 else lights[0][1], camera_path=camera,  # type: ignore[arg-type]
                             size=_parse_size(size), backend=backend, frame=frame, field_path=field, plain=plain)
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
    backend: Optional[str] = typer.Option(None, "--backend", metavar=BACKEND_CHOICES, help="G-buffer backend.", show_default="the job's fit.backend, mitsuba"),
    force: bool = typer.Option(False, "--force", help="Replace paintings too with fresh templates (the paintings are lost)."),
) -> None:
    """Render, per keyframe, the plain toon template to paint over, and DIR/job.json pointing at it.

    Into a folder that holds paintings already (a keyframe added to a painted job), only the missing templates are written: a PNG that differs from its template is a painting and is kept; one that still equals its template is written again. DIR/job.json keeps the job's name (default: the mesh's stem for a job.json), which names the fitted rig and what export writes.
    """
    from shadingrig.fit import load_job, write_paintover

    try:
        loaded = load_job(job, require_targets=False)
        written = write_paintover(loaded, out, backend=backend, overwrite=force)
    except ShadingRigError as e:
        raise _fail(str(e))
    for p in written:
        typer.echo(str(p))
    kept = [Path(out) / f"{k.name}.png" for k in loaded.keyframes
            if (Path(out) / f"{k.name}.png").resolve() not in {p.resolve() for p in written}]
    for p in kept:
        typer.echo(f"kept {p}: a painting (differs from its template)", err=True)


@app.command("fit")
def fit_cmd(
    job: Path = typer.Argument(..., help="The job file (JSON)."),
    out: Path = typer.Option(..., "-o", "--out", help="Folder for rig.json, report.html and images (an earlier fit there is moved to DIR/history/NNN/)."),
    init: Optional[Path] = typer.Option(None, "--init", help="Start from this rig; its edits marked locked keep their values, and the output keeps its edit order."),
    lock: Optional[list[str]] = typer.Option(None, "--lock", metavar="NAME", help="Lock this edit of the --init rig by name: it keeps its values (and is saved locked). Repeat for more; adds to the job's fit.lock."),
    gain_range: Optional[str] = typer.Option(None, "--gain-range", metavar="MIN:MAX", help="Keep every edit's |gain| within MIN..MAX (0 <= MIN < MAX <= 4); the job's fit.gain_range.", show_default="0:3"),
    size_range: Optional[str] = typer.Option(None, "--size-range", metavar="MIN:MAX", help="Keep every edit's size (units of pi radians) within MIN..MAX (0 < MIN < MAX <= 1); the job's fit.size_range.", show_default="0.01:1"),
    locator_distance: Optional[str] = typer.Option(None, "--locator-distance", metavar="MIN:MAX", help="Keep the locators MIN..MAX bounding-box diagonals out from the mesh's surface (0 <= MIN < MAX <= 2); the job's fit.locator_distance.", show_default="0:0.5"),
    one_edit_per_region: bool = typer.Option(False, "--one-edit-per-region", help="One edit per painted region (matched across keys), no re-seeding where the rig is still wrong; the job's fit.one_edit_per_region."),
    name: Optional[str] = typer.Option(None, "--name", help="The rig's name; export names its files and prims after it.", show_default="the job's name; for a job.json without one, the mesh's stem"),
    min_iou: Optional[float] = typer.Option(None, "--min-iou", help="Exit 1 when a key's shadow IoU is below this.", show_default="the job's fit.min_iou, 0.9"),
    allow_unpainted: bool = typer.Option(False, "--allow-unpainted", help="Fit even when no target differs from the plain toon (untouched templates): still a warning, and the exit code is the fit's."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress output."),
    as_json: bool = typer.Option(False, "--json", help="Print a machine-readable summary on stdout."),
    no_loo: bool = typer.Option(False, "--no-loo", help="Skip leave-one-key-out (by default, for 3 keys or more, each key is left out in turn and the refit scored there: one extra fit per key)."),
) -> None:
    """Fit a rig to the job's paintovers and write DIR/rig.json and DIR/report.html.

    An earlier fit in DIR is never overwritten: it is moved to DIR/history/001/ (then 002, ...) first, so DIR/rig.json is always the latest. Targets that all still equal their paintover templates are a warning and exit 1, nothing fitted (--allow-unpainted fits them). The summary gives each key's scores, the stability between neighbouring keys (pixels whose tone changes more than once over 17 lights from one key to the other; the plain toon's beside it) and, for 3 keys or more, each key's score when the rig is refitted without it. Leave-one-key-out does not change the exit code.
    """
    from shadingrig.fit import run_job
    from shadingrig._progress import make_progress

    try:
        with make_progress(quiet or as_json) as progress:
            limits = fit_limit_overrides(gain_range=gain_range, size_range=size_range, locator_distance=locator_distance,
                                         one_edit_per_region=one_edit_per_region)
            summary = run_job(job, out, init=init, min_iou=min_iou, progress=progress, loo=False if no_loo else None,
                              name=name, allow_unpainted=allow_unpainted, lock=tuple(lock or ()),
                              overrides={"fit": limits} if limits else None)
    except ShadingRigError as e:
        raise _fail(str(e))
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
    elif not quiet:
        for line in fit_summary_lines(summary):
            typer.echo(line)
    if summary.get("unpainted") and not allow_unpainted:
        if quiet or as_json:  # the progress printed it otherwise
            typer.echo(f"warning: {summary['warnings'][-1]}", err=True)
        typer.echo("nothing fitted: paint over the templates, or give --allow-unpainted to fit them as they are", err=True)
        raise typer.Exit(1)
    raise typer.Exit(0 if summary["ok"] else 1)


def fit_limit_overrides(**options) -> dict:
    """The ``fit`` block entries of ``shadingrig fit``'s artist's limits: ``MIN:MAX`` texts as ``[min, max]``
    (checked by the job's rules), ``one_edit_per_region`` only when given. A text that is not two numbers is a
    ``ShadingRigError`` naming the option."""
    out: dict = {}
    for name, value in options.items():
        if isinstance(value, bool):
            if value:
                out[name] = True
            continue
        if value is None:
            continue
        parts = value.split(":")
        try:
            if len(parts) != 2:
                raise ValueError
            out[name] = [float(parts[0]), float(parts[1])]
        except ValueError:
            raise ShadingRigError(f"--{name.replace('_', '-')} must be MIN:MAX (two numbers), got {value!r}") from None
        from shadingrig.fit.internal import range_problems

        problems = range_problems(name, out[name])
        if problems:
            raise ShadingRigError(problems[0].replace(f"fit.{name}", f"--{name.replace('_', '-')}"))
    return out


def edit_card_lines(cards: list) -> list[str]:
    """One line per fitted edit: its name, what it does, the painted regions it serves (``summary["edit_cards"]``)."""
    does = {"light": "adds light", "shadow": "adds shadow", "highlight": "adds a highlight"}
    lines = [f"edits ({len(cards)}; see the report's cards):"] if cards else []
    for c in cards:
        serves = ", ".join(f"{r['painting']} region {r['region']} ({100 * r['share']:.0f} %)" for r in c["serves"])
        locked = ", locked" if c.get("locked") else ""
        lines.append(f"  {c['name']}: {does.get(c['tone'], c['tone'])}{locked}; serves {serves or 'no painted region'}")
    return lines


def fit_summary_lines(summary: dict) -> list[str]:
    """What ``shadingrig fit`` prints: per key, between neighbouring keys, leave-one-key-out, the files."""
    lines = [f"{k['name']}: IoU {k['iou']:.3f}  accuracy {k['accuracy']:.4f}  boundary {k['boundary_px']:.2f} px"
             + ("" if k["ok"] else f"  (below min_iou {summary['min_iou']:g})") for k in summary["keys"]]
    low = [k for k in summary["keys"] if not k["ok"]]
    if low:
        lines.append(f"not ok: {len(low)} of {len(summary['keys'])} keys below min_iou {summary['min_iou']:g} (the job's"
                     " fit.min_iou, or --min-iou); the report's difference images show where. A key with little"
                     " shadow loses much IoU to a few pixels: its accuracy is the share of pixels right")
    from shadingrig.fit.internal import flagged

    pairs = summary.get("stability") or []
    if pairs:
        lights = pairs[0]["lights"]
        lines.append(f"between keys (pixels whose tone changes more than once over {lights} lights; a key painted at"
                     " a pair's halfway light pins what plays between its keys):")
        width = max(len(f"{p['a']} → {p['b']}") for p in pairs)
        for p in pairs:
            name = f"{p['a']} → {p['b']}"
            flag = "  (the rig flickers: see the report)" if flagged(p["rig"], p["plain"]) else ""
            lines.append(f"  {name:<{width}}  rig {100 * p['rig']:.2f} %  plain {100 * p['plain']:.2f} %"
                         f"  halfway light {json.dumps(p['halfway_light'])}{flag}")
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
    lines += edit_card_lines(summary.get("edit_cards") or [])
    lines += [f"note: {n}" for n in summary.get("notes") or []]
    lines += [f"warning: {w}" for w in summary.get("warnings") or []]
    if summary.get("earlier"):
        lines.append(f"the earlier fit in this folder is kept in {summary['earlier']}")
    if summary.get("rig") is not None:
        lines.append(f"rig: {summary['rig']}  report: {summary['report']}")
    return lines


@app.command("export")
def export_cmd(
    rig: Path = typer.Argument(..., help="The rig file (JSON)."),
    to: str = typer.Option(..., "--to", metavar=EXPORT_CHOICES, help="The application to export for."),
    out: Path = typer.Option(..., "-o", "--out", help="Output folder (created)."),
    name: Optional[str] = typer.Option(None, "--name", help="The name to export under: files, prims and shaders are named after it.", show_default="the rig's name, which fit takes from the job"),
    blend: bool = typer.Option(False, "--blend", help="With --to blender: also build DIR/<rig>.blend with the bpy module ($SHADINGRIG_BPY_PYTHON)."),
    parent: Optional[str] = typer.Option(None, "--parent", help="With --to usd: the prim the rig moves with (/Char/Skel/Head), its edits written under it; with --to maya: the node (a joint) whose matrices the rig's network takes; with --to blender: the object or OBJECT:BONE (Armature:head) the add-on attaches the rig to.", show_default="the rig's space.parent"),
) -> None:
    """Export a rig for Blender, USD pipelines, OSL renderers or Maya."""
    from shadingrig.rigs import Rig
    from shadingrig.rigs.export import export_rig

    try:
        if blend and to != "blender":
            raise ShadingRigError("--blend only applies to --to blender")
        if parent is not None and to not in PARENT_TARGETS:
            raise ShadingRigError(f"--parent applies only to --to {' and --to '.join(PARENT_TARGETS)}")
        options = {**({"build_blend": True} if blend else {}), **({"parent": parent} if parent is not None else {})}
        written = export_rig(Rig.load(rig), to, out, name=name, **options)
    except ShadingRigError as e:
        raise _fail(str(e))
    except ImportError as e:
        raise _fail(f"the {to} exporter needs a package that is not installed ({e}): pip install 'shadingrig[{to}]'")
    for p in written:
        typer.echo(str(p))


examples_app = typer.Typer(
    name="examples",
    help="The bundled example meshes: list them, or copy one out with a starter job.",
    cls=LoopGroup,
    invoke_without_command=True,
    context_settings=HELP_OPTIONS,
)
app.add_typer(examples_app, name="examples")


@examples_app.callback()
def examples_cmd(ctx: typer.Context) -> None:
    """The bundled example meshes: `shadingrig examples` lists them, `examples copy NAME -o DIR` copies one out."""
    if ctx.invoked_subcommand is None:
        examples_list()


@examples_app.command("list")
def examples_list() -> None:
    """List the bundled meshes: name, what it is, and where the file is."""
    from shadingrig._examples import example_lines

    for line in example_lines():
        typer.echo(line)


@examples_app.command("copy")
def examples_copy(
    name: str = typer.Argument(..., help="The example: suzanne or spot (`shadingrig examples` lists them)."),
    out: Path = typer.Option(..., "-o", "--out", help="Folder for the mesh and its starter job.json (created)."),
    force: bool = typer.Option(False, "--force", help="Replace the mesh or job.json if the folder has them already."),
) -> None:
    """Copy a bundled mesh into DIR with a starter DIR/job.json (its camera, two key lights, no targets yet).

    Then: shadingrig paintover DIR/job.json -o DIR/paint/, paint over the templates, and fit DIR/paint/job.json.
    """
    from shadingrig._examples import copy_example

    try:
        written = copy_example(name, out, force=force)
    except ShadingRigError as e:
        raise _fail(str(e))
    for p in written:
        typer.echo(str(p))


@app.command("batch")
def batch_cmd(
    manifest: Path = typer.Argument(..., help="The manifest: a JSON list, or JSON lines, of job files (paths relative to it), each a path or {\"job\": ..., \"name\": ..., \"overrides\": {...}}."),
    out: Path = typer.Option(..., "-o", "--out", help="The batch folder: DIR/<job>/ (rig.json, report.html, log.txt, done.json) per job and DIR/summary.json."),
    workers: Optional[int] = typer.Option(None, "--workers", "-j", help="Worker processes of the local pool or of --dask local.", show_default="the cores"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Submit to the Dask scheduler at tcp://HOST:PORT (start its workers with `shadingrig dask-worker`)."),
    dask: Optional[str] = typer.Option(None, "--dask", help="'local': start a Dask LocalCluster on this machine (for testing the Dask path)."),
    force: bool = typer.Option(False, "--force", help="Fit every job again, also those whose finished output matches their inputs."),
    retries: int = typer.Option(1, "--retries", help="Times a job runs again after its worker process died (on Dask: the scheduler's allowed-failures)."),
    timeout: Optional[float] = typer.Option(None, "--timeout", help="Seconds a job may take on the local pool before its worker is stopped and the job failed."),
    min_iou: Optional[float] = typer.Option(None, "--min-iou", help="A key below this shadow IoU makes its job low_iou.", show_default="each job's"),
    quiet: bool = typer.Option(False, "--quiet", help="No progress output and no table."),
    as_json: bool = typer.Option(False, "--json", help="Print the batch summary as JSON on stdout instead of the table."),
) -> None:
    """Fit every job of a manifest, on local worker processes or on Dask; exit 1 when a job is not ok.

    A rerun skips the jobs whose DIR/<job>/done.json matches their inputs (job file, overrides, mesh, targets, version) and fits the rest. See docs/batch.md.
    """
    from shadingrig._batch_progress import batch_progress, print_table
    from shadingrig.batch import run_batch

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

    Runs `dask worker SCHEDULER --nworkers <cores> --nthreads 1 --preload shadingrig.batch.dask_preload` with OMP_NUM_THREADS=1 and XLA_FLAGS set; other options are passed on to `dask worker` (e.g. --nworkers 4).
    """
    import importlib.util

    from shadingrig.batch import dask_worker_argv, worker_env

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
    from shadingrig.render import view_rig

    try:
        loaded = None
        if job is not None:
            from shadingrig.fit import load_job

            loaded = load_job(job, require_targets=False)
        written = view_rig(rig, out, job=loaded)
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
