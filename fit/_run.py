"""A fit job end to end: job file in; ``rig.json``, ``report.html`` and a summary out.

Every check a user's input can fail (mesh, targets, lights, cameras) runs
before any solving starts. The rig that is written is the hard model, and it
is what is scored: each keyframe's tones are rendered from the saved rig
(key blend included) and compared with its painting.

Between neighbouring keys the rig is rendered at lights along the great
circle and its stability measured (``fit._between``); for jobs with three keys
or more, each key is left out in turn and the refit scored there
(``fit._loo``, skipped with ``loo=False`` or the job's ``"fit": {"loo": false}``).
Both go into the report and the summary (``stability``, ``loo``).

Safe reruns: a fit into a folder that holds an earlier fit first moves that
fit (``rig.json``, ``summary.json``, ``report.html``, ``report/``) into
``DIR/history/NNN/`` (001 the oldest), so ``DIR/rig.json`` is always the
latest and no fit is lost. Targets that all equal their paintover template
(nothing painted differs from the plain toon) are said so in a warning, and
with ``allow_unpainted=False`` nothing is fitted. With an ``init`` rig, the
output keeps the init rig's edit order (edits the fit added come after).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shadingrig.render import Mesh, gbuffer, render_tones
from shadingrig.rigs import Edit, Rig, ShadingRigError, __version__, check_output_folder, file_sha256, write_text_atomic

from ._between import between_keys, stability_rows
from ._cards import Shot, card_record, describe_edits, locator_xy
from ._fit import FitOutcome, FitSettings, KeyRecord, KeySpec, Painting, Progress, fit_rig
from ._job import Job, group_keyframes_by_light, load_job
from ._loo import MIN_KEYS, leave_one_key_out
from ._names import lock_by_name
from ._metrics import key_metrics
from ._paintover import plain_tones
from ._params import check_free
from ._poses import job_mesh, posed_meshes
from ._report import KeyReport, write_report
from ._report_viewer import report_viewer
from ._targets import check_target, read_target


BACK_FACING_WARN = 0.5
"""A keyframe whose camera sees more than this fraction of the mesh's pixels from behind (``n · v < 0``) is warned
about: the camera is most likely inside the mesh, and a fit there still looks plausible (docs/fitter.md, "The job
layer")."""


def back_facing_fraction(gb) -> float:
    """The fraction of the mesh's pixels whose shading normal faces away from the camera (``n · v < 0``)."""
    m = np.asarray(gb.mask, bool)
    if not m.any():
        return 0.0
    d = np.sum(np.asarray(gb.normal)[m] * np.asarray(gb.view)[m], axis=-1)
    return float(np.mean(d < 0.0))


def prepare_keys(job: Job, mesh, warn: Callable[[str], None] | None = None, note: Callable[[str], None] | None = None,
                 poses: Mapping[str, Mesh] | None = None) -> tuple[list[KeySpec], dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Read every target and check it against its camera's view of the mesh (a keyframe's posed mesh in
    ``poses``, rig space, where it has one: ``fit._poses.posed_meshes``).

    **Returns:** the keys (keyframes that share a light grouped into one) and,
    per keyframe, ``(labels, care)``. Raises ``ShadingRigError`` for a target of
    the wrong size, a target with no painted pixel on the mesh, a mesh that
    misses a camera. ``warn`` is called with a line for a camera that sees the mesh mostly from behind,
    ``note`` with a line for a target at a whole multiple of its camera's size (area-downsampled).
    """
    poses = poses or {}
    per_frame: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for kf in job.keyframes:
        cam = kf.camera
        labels = read_target(kf.target_path, cam.width, cam.height, job.tones, job.palette, note=note)
        gb = gbuffer(poses.get(kf.name, mesh), cam, job.fit_options.backend)
        if not gb.mask.any():
            raise ShadingRigError(
                f"{job.path}: the mesh {Path(kf.mesh_path or job.mesh_path or 'the scene').name} is not in view of keyframe {kf.name}'s camera: "
                "aim the camera's target at the mesh and move it back until the mesh fits"
            )
        care = check_target(labels, gb.mask, kf.target_path)
        back = back_facing_fraction(gb)
        if warn is not None and back > BACK_FACING_WARN:
            warn(f"keyframe {kf.name}: {100 * back:.0f} % of the mesh's pixels face away from its camera: the camera "
                 "is most likely inside the mesh; move it out (the fit runs, but what it fits is the inside)")
        per_frame[kf.name] = (np.where(care, labels, -1).astype(np.int8), care)
    keys = []
    for group in group_keyframes_by_light(job.keyframes):
        first = job.keyframes[group[0]]
        paintings = tuple(Painting(job.keyframes[i].name, job.keyframes[i].camera, per_frame[job.keyframes[i].name][0],
                                   poses.get(job.keyframes[i].name)) for i in group)
        keys.append(KeySpec(name=first.name, light=np.asarray(first.light), paintings=paintings, frame=first.frame))
    return keys, per_frame


def painted_pixels(job: Job, mesh, per_frame: Mapping[str, tuple[np.ndarray, np.ndarray]],
                   poses: Mapping[str, Mesh] | None = None) -> dict[str, int]:
    """Per keyframe, the cared-for mesh pixels whose painted tone differs from the plain toon's there.

    The plain toon is the paintover template's (``fit._paintover.plain_tones``: no edits, outlines off), so
    an untouched template counts 0 everywhere: there is nothing for a fit to do.
    """
    out = {}
    for kf in job.keyframes:
        labels, care = per_frame[kf.name]
        plain, _ = plain_tones(job, kf, (poses or {}).get(kf.name, mesh))
        out[kf.name] = int(np.count_nonzero(care & (labels != plain)))
    return out


UNPAINTED = ("nothing painted differs from the plain toon: {targets} still show the paintover template as rendered; "
             "paint over them (dark = shadow, light = lit) and fit again")
"""The warning of a fit whose targets are all untouched templates (``{targets}``: the files)."""


def unpainted_warning(job: Job) -> str:
    """The warning for a job whose every target equals its template (``UNPAINTED``)."""
    names = [Path(kf.target_path).name for kf in job.keyframes if kf.target_path is not None]
    shown = ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
    return UNPAINTED.format(targets=f"the target {shown}" if len(names) == 1 else f"the targets {shown}")


FIT_OUTPUTS: tuple[str, ...] = ("rig.json", "summary.json", "report.html", "report")
"""What one fit writes into its folder; an earlier fit's are moved to ``DIR/history/NNN/`` before a new fit writes."""

HISTORY = "history"


def write_rest_mesh(out: Path, mesh: Mesh) -> Path:
    """``out/mesh-<digest>.obj``: a mesh with no file of its own (a USD shot's rest pose), written atomically
    (its own normals kept where it has them). Named by content, so that a rig kept in ``history/`` still finds
    the mesh it was fitted on after a later fit writes another."""
    import trimesh

    normals = mesh.normals if mesh.normals_from_file else None
    text = trimesh.Trimesh(mesh.vertices, mesh.faces, vertex_normals=normals, process=False).export(
        file_type="obj", include_normals=normals is not None)
    digest = hashlib.sha256(text.encode("utf-8")).hexdigest()[:12]
    return write_text_atomic(out / f"mesh-{digest}.obj", text)


def keep_earlier_fit(out: Path) -> Path | None:
    """Move an earlier fit in ``out`` to ``out/history/NNN/`` (the next free number from 001) and return it.

    ``rig.json`` is saved again in its new place (its mesh path stays right relative to the file), and the
    ``rig``/``report`` paths of ``summary.json`` follow it; a file that cannot be read as such is moved as it is.
    Returns ``None`` when ``out`` holds no earlier fit.
    """
    present = [n for n in FIT_OUTPUTS if (out / n).exists() or (out / n).is_symlink()]
    if not present:
        return None
    hist = out / HISTORY
    taken = [int(p.name) for p in hist.iterdir() if re.fullmatch(r"\d{3,}", p.name)] if hist.is_dir() else []
    number = max(taken, default=0) + 1
    dest = hist / f"{number:03d}"
    dest.mkdir(parents=True, exist_ok=False)  # never into an existing folder: a fit kept is never overwritten
    for n in present:
        src = out / n
        if n == "rig.json":
            try:  # saved again, not moved: its mesh path is relative to the file, which is now one folder deeper
                Rig.load(src).save(dest / n)
                src.unlink()
                continue
            except Exception:  # noqa: BLE001 - whatever the earlier rig is, it is kept: moved as it is below
                pass
        if n == "summary.json":
            try:
                data = json.loads(src.read_text(encoding="utf-8"))
                for k in ("rig", "report"):
                    if isinstance(data.get(k), str):
                        data[k] = str(dest / Path(data[k]).name)
                write_text_atomic(dest / n, json.dumps(data, indent=2) + "\n")
                src.unlink()
                continue
            except (OSError, ValueError, AttributeError):
                pass
        os.replace(src, dest / n)
    return dest


def in_init_order(edits: tuple[Edit, ...], init: Rig) -> tuple[Edit, ...]:
    """The fitted edits in the order of the ``init`` rig's (those the fit added after, in their order), each
    edit that came from the init rig keeping whether its file said ``locked`` (``Edit.locked_stated``)."""
    order = {e.name: i for i, e in enumerate(init.edits)}
    given = {e.name: e for e in init.edits}
    ranked = sorted(enumerate(edits), key=lambda ie: (order.get(ie[1].name, len(order)), ie[0]))
    out = []
    for _, e in ranked:
        g = given.get(e.name)
        if g is not None and g.locked == e.locked and g.locked_stated and not e.locked_stated:
            e = e.replace(locked_stated=True)
        out.append(e)
    return tuple(out)


def check_rig_name(name: str, what: str = "--name") -> str:
    """A rig name as a job's ``name`` may be (one line of 1 to 256 printable characters), else ``ShadingRigError``."""
    if not isinstance(name, str) or not name.strip() or len(name) > 256 or re.search(r"[\x00-\x1f\x7f]", name):
        raise ShadingRigError(f"{what} must be one line of 1 to 256 printable characters, got {name!r}")
    return name


def name_fitted_edits(rig: Rig, job: Job, mesh, keys, per_frame: Mapping[str, tuple[np.ndarray, np.ndarray]],
                      traced: dict, backend: str, init: Rig | None, warn: Callable[[str], None]) -> tuple[Rig, list]:
    """The fitted rig with its edits named (``fit._names``: tone and place, the job's ``fit.names`` map; an ``init``
    rig's edits keep theirs) and one report card per edit (``fit._cards``). Fills ``traced`` with each painting's
    G-buffer; a ``names`` entry that fits no edit is a warning."""
    plain_rig = rig.replace(edits=(), toon=rig.toon.replace(outline_threshold=None))
    shots = []
    for key in keys:
        for painting in key.paintings:
            kf = job.keyframe(painting.name)
            gb = traced.get(painting.name) or gbuffer(painting.mesh_or(mesh), kf.camera, backend,
                                                      light=kf.light if job.toon.cast_shadows else None)
            traced[painting.name] = gb
            labels, care = per_frame[painting.name]
            plain = render_tones(plain_rig, gb, kf.light, kf.camera)
            shots.append(Shot(painting.name, gb, np.asarray(kf.light), kf.camera, labels, care, plain))
    keep = [e.name for e in init.edits] if init is not None else []
    named, cards, problems = describe_edits(rig, shots, keep, dict(job.fit_options.names))
    for p in problems:
        warn(f"{job.path}: {p}")
    return named, cards


def artist_limits(o) -> dict[str, Any]:
    """The ``FitSettings`` fields of a job's artist's limits (``fit.gain_range``, ``size_range``, ``locator_distance``,
    ``one_edit_per_region``: ``reseed_rounds`` 0), only those the job sets."""
    kw: dict[str, Any] = {}
    for field_name, setting in (("gain_range", "gain_range"), ("size_range", "size_range"), ("locator_distance", "shell_range")):
        if getattr(o, field_name) is not None:
            kw[setting] = tuple(getattr(o, field_name))
    if o.one_edit_per_region:
        kw["reseed_rounds"] = 0
    return kw


def settings_from_job(job: Job) -> FitSettings:
    """The solver settings of a job's ``fit`` block."""
    o = job.fit_options
    kw: dict[str, Any] = {name: getattr(o, name) for name in ("reseed_rounds", "min_region_fraction", "prune_fraction")
                          if getattr(o, name) is not None}
    kw.update(artist_limits(o))
    try:
        free = check_free(o.free)
    except ValueError as e:
        raise ShadingRigError(f"{job.path}: fit.free: {e}") from None
    return FitSettings(max_edits=o.max_edits, free=free, backend=o.backend, **kw)


def loo_from_job(job: Job, loo: bool | None = None) -> bool:
    """Whether leave-one-key-out runs: ``loo`` when given, else the job's ``fit.loo`` (default true).

    It runs only for jobs with at least ``MIN_KEYS`` distinct lights whatever this says.
    """
    if loo is not None:
        return bool(loo)
    return job.fit_options.loo


def run_job(
    job_path: str | os.PathLike[str] | Job,
    out_dir: str | os.PathLike[str],
    *,
    overrides: Mapping[str, Any] | None = None,
    init: str | os.PathLike[str] | Rig | None = None,
    min_iou: float | None = None,
    progress: Progress | None = None,
    loo: bool | None = None,
    name: str | None = None,
    allow_unpainted: bool = True,
    lock: Sequence[str] = (),
) -> dict[str, Any]:
    """Fit one job and write ``DIR/rig.json``, ``DIR/report.html`` (and its PNGs), ``DIR/summary.json``.

    **Arguments:**

    - ``job_path``: the job file (or a loaded ``Job``).
    - ``out_dir``: the output folder (created).
    - ``overrides``: deep-merged over the job file (batch jobs).
    - ``init``: a rig to start from; its ``locked`` edits keep their values.
    - ``lock``: names of ``init``'s edits to lock as well (``--lock NAME``; the job's
      ``fit.lock`` too); a name it has not is a ``ShadingRigError`` before any solve.
    - ``min_iou``: a key whose shadow IoU is below it fails the job (default:
      the job's ``fit.min_iou``).
    - ``progress``: called with the fit's events (and ``"loo"``/``"loo_result"``, ``fit._loo``).
    - ``loo``: ``False`` skips leave-one-key-out (default: the job's
      ``fit.loo``, true); it runs only for jobs with 3 keys or more.
    - ``name``: the rig's name (default: the job's ``name``).
    - ``allow_unpainted``: with ``False``, a job whose every target equals its
      paintover template is not fitted: the summary says ``unpainted`` and
      ``ok`` false, and nothing is written. Either way it is a warning.

    An earlier fit in ``out_dir`` is moved to ``out_dir/history/NNN/`` first
    (the summary's ``earlier``).

    **Returns:** the summary: ``ok`` (every key reached ``min_iou``; leave-one-key-out
    does not change it), per-key metrics, ``stability`` (per pair of neighbouring
    keys: the fraction of mesh pixels whose tone changes more than once over 17
    lights from one key to the other, for the rig and the plain toon), ``loo`` (per
    key: the refit without it, scored at its light; ``None`` when not run), ``warnings``,
    ``notes``, ``unpainted``, ``earlier`` (where an earlier fit was kept, or ``None``), times, paths.
    """
    t_start = time.perf_counter()
    notices = Notices(progress)
    p = prepare_job(job_path, out_dir, notices, overrides=overrides, init=init, lock=lock, min_iou=min_iou, loo=loo, name=name)
    if p.unpainted:
        notices.warn(unpainted_warning(p.job))
        if not allow_unpainted:
            return unpainted_summary(p.rig_name, notices, time.perf_counter() - t_start, p.threshold)

    # fit_rig is looked up here, in this module, when the job runs: tests put a stand-in solve in its place
    outcome = fit_rig(p.mesh, p.keys, p.job.toon, up=p.job.up, settings=p.settings, init=p.init, name=p.rig_name,
                      progress=progress)
    fit_seconds = time.perf_counter() - t_start
    return write_fit(p, judge_fit(p, outcome, notices, progress), notices, fit_seconds, t_start)


@dataclass(frozen=True)
class JudgedFit:
    """A fitted rig, named and scored: what ``write_fit`` writes."""

    rig: Rig
    cards: list
    key_rows: list[dict[str, Any]]
    reports: list[KeyReport]
    pairs: list
    loo_rows: list[dict[str, Any]] | None
    loo_seconds: float


def judge_fit(p: PreparedJob, outcome: FitOutcome, notices: Notices, progress: Progress | None) -> JudgedFit:
    """The fitted rig in ``init``'s edit order with its edits named, scored at every keyframe, between keys and,
    for jobs of ``MIN_KEYS`` keys or more, without each key in turn."""
    rig = outcome.rig if p.init is None else outcome.rig.replace(edits=in_init_order(outcome.rig.edits, p.init))
    traced = dict(outcome.gbuffers)  # full size, by painting name (traced at its key's light where shadows are cast)
    rig, cards = name_fitted_edits(rig, p.job, p.mesh, p.keys, p.per_frame, traced, p.settings.backend, p.init, notices.warn)
    key_rows, reports = score_keys(rig, p, traced, outcome.records)
    pairs = between_keys(rig, p.mesh, p.keys, gbuffers=traced, backend=p.settings.backend)
    t_loo = time.perf_counter()
    loo_rows = None
    if p.run_loo:
        loo_rows = leave_one_key_out(p.mesh, p.keys, p.job.toon, up=p.job.up, settings=p.settings, init=p.init,
                                     progress=progress, fit=fit_rig, gbuffers=traced)
        for r in loo_rows:
            r["fit_iou"] = min(k["iou"] for k in key_rows if k["key"] == r["key"])  # the fit's own, beside it
    loo_seconds = time.perf_counter() - t_loo if p.run_loo else 0.0
    return JudgedFit(rig, cards, key_rows, reports, pairs, loo_rows, loo_seconds)


def write_fit(p: PreparedJob, f: JudgedFit, notices: Notices, fit_seconds: float, t_start: float) -> dict[str, Any]:
    """``rig.json`` (with its ``fit`` block), ``report.html`` and ``summary.json`` into the job's folder, an earlier
    fit there moved to ``history/`` first; returns the summary."""
    rig = f.rig.replace(fit=fit_record(p, f.rig, f.key_rows), units=p.job.units if p.job.units is not None else f.rig.units,
                        parent=p.job.parent if p.job.parent is not None else f.rig.parent)
    p.out.mkdir(parents=True, exist_ok=True)
    earlier = keep_earlier_fit(p.out)
    if p.job.mesh_path is None:  # a USD shot's rig: its mesh (the stage's at the rest frame) beside it, for the DCCs
        mesh_file = write_rest_mesh(p.out, p.mesh)
        rig = rig.replace(mesh_path=str(mesh_file), mesh_sha256=file_sha256(mesh_file))
    rig_path = rig.save(p.out / "rig.json")
    table = summary_table(p, rig, fit_seconds, f.loo_seconds if f.loo_rows is not None else None)
    report_path = write_report(p.out, f.reports, table, pairs=f.pairs, loo=f.loo_rows, cards=f.cards,
                               between_note=between_note(f.pairs, p.keys, rig), viewer=report_viewer(rig, p.mesh, p.job))
    summary = {
        "name": p.rig_name, "ok": all(r["ok"] for r in f.key_rows), "min_iou": p.threshold, "unpainted": p.unpainted,
        "keys": f.key_rows,
        "edits": len(rig.edits), "edit_cards": [card_record(c) for c in f.cards], "stability": stability_rows(f.pairs),
        "loo": f.loo_rows, "warnings": notices.warnings, "notes": notices.notes,
        "earlier": None if earlier is None else str(earlier), "seconds": round(time.perf_counter() - t_start, 3),
        "fit_seconds": round(fit_seconds, 3), "loo_seconds": round(f.loo_seconds, 3),
        "rig": str(rig_path), "report": str(report_path),
    }
    write_text_atomic(p.out / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


@dataclass(frozen=True)
class PreparedJob:
    """A job with every input checked, ready to fit (``prepare_job``)."""

    job: Job
    out: Path
    rig_name: str
    mesh: Mesh
    keys: list[KeySpec]
    per_frame: dict[str, tuple[np.ndarray, np.ndarray]]
    """Per keyframe, ``(labels, care)`` (``prepare_keys``)."""
    init: Rig | None
    settings: FitSettings
    threshold: float
    """The IoU every key must reach (``min_iou_of``)."""
    run_loo: bool
    unpainted: bool
    """Every target equals its paintover template."""


def prepare_job(job_path: str | os.PathLike[str] | Job, out_dir: str | os.PathLike[str], notices: Notices, *,
                overrides: Mapping[str, Any] | None = None, init: str | os.PathLike[str] | Rig | None = None,
                lock: Sequence[str] = (), min_iou: float | None = None, loo: bool | None = None,
                name: str | None = None) -> PreparedJob:
    """Everything ``run_job`` checks before the first solve (arguments as its): a user's input that cannot be
    fitted is a ``ShadingRigError`` here, and nothing is solved or written."""
    job = job_path if isinstance(job_path, Job) else load_job(job_path, overrides)
    out = check_output_folder(out_dir)
    rig_name = check_rig_name(job.name if name is None else name)
    if (out / HISTORY).exists() and not (out / HISTORY).is_dir():
        raise ShadingRigError(f"{out / HISTORY} is a file: earlier fits are kept in that folder; move the file away")
    mesh = job_mesh(job)
    poses = posed_meshes(job, mesh)
    keys, per_frame = prepare_keys(job, mesh, notices.warn, notices.notes.append, poses)
    init_rig = init_with_locks(init, job, lock)
    settings = settings_from_job(job)
    threshold = min_iou_of(job, min_iou)
    return PreparedJob(job=job, out=out, rig_name=rig_name, mesh=mesh, keys=keys, per_frame=per_frame, init=init_rig,
                       settings=settings, threshold=threshold, run_loo=loo_from_job(job, loo) and len(keys) >= MIN_KEYS,
                       unpainted=not any(painted_pixels(job, mesh, per_frame, poses).values()))


@dataclass
class Notices:
    """A job's warnings (each also a ``"warning"`` progress event) and notes, in the order they came."""

    progress: Progress | None = None
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def warn(self, msg: str) -> None:
        self.warnings.append(msg)
        if self.progress:
            self.progress({"event": "warning", "message": msg})


def init_with_locks(init: str | os.PathLike[str] | Rig | None, job: Job, lock: Sequence[str]) -> Rig | None:
    """The ``init`` rig (loaded where it is a path) with the job's ``fit.lock`` and ``lock``'s edits locked."""
    init_rig = Rig.load(init) if isinstance(init, (str, os.PathLike)) else init
    init_rig = lock_by_name(init_rig, job.fit_options.lock, f"{job.path}: fit.lock")
    return lock_by_name(init_rig, tuple(lock))


def min_iou_of(job: Job, min_iou: float | None) -> float:
    """The IoU every key must reach: ``min_iou`` when given (``--min-iou``), else the job's ``fit.min_iou``."""
    threshold = job.fit_options.min_iou if min_iou is None else float(min_iou)
    if not 0.0 <= threshold <= 1.0:
        raise ShadingRigError(f"--min-iou must be in [0, 1], got {threshold}")
    return threshold


def unpainted_summary(rig_name: str, notices: Notices, seconds: float, min_iou: float) -> dict[str, Any]:
    """The summary of a job not fitted because nothing is painted (``allow_unpainted=False``): nothing written."""
    return {"name": rig_name, "ok": False, "min_iou": min_iou, "unpainted": True, "keys": [], "edits": 0, "stability": [],
            "loo": None, "warnings": notices.warnings, "notes": notices.notes, "earlier": None,
            "seconds": round(seconds, 3), "fit_seconds": 0.0, "loo_seconds": 0.0, "rig": None, "report": None}


def score_keys(rig: Rig, p: PreparedJob, traced: dict, records: Sequence[KeyRecord]
               ) -> tuple[list[dict[str, Any]], list[KeyReport]]:
    """The hard model as saved, scored at every keyframe: one summary row and one report section each.

    The rig is rendered as a DCC shows it (key blend included, outlines off, so that an outline is no
    wrong pixel); ``traced`` gives (and keeps) each painting's full-size G-buffer.
    """
    shown = rig.replace(toon=rig.toon.replace(outline_threshold=None))
    plain_rig = shown.replace(edits=())
    rows, reports = [], []
    record = {r.name: r for r in records}
    for key in p.keys:
        rec = record[key.name]
        for painting in key.paintings:
            kf = p.job.keyframe(painting.name)
            gb = traced.get(painting.name) or gbuffer(painting.mesh_or(p.mesh), kf.camera, p.settings.backend,
                                                      light=kf.light if p.job.toon.cast_shadows else None)
            traced[painting.name] = gb
            fitted = render_tones(shown, gb, kf.light, kf.camera)
            plain = render_tones(plain_rig, gb, kf.light, kf.camera)
            labels, care = p.per_frame[painting.name]
            m = key_metrics(fitted, labels, care, gb.mask)
            locators = [(e.name, *locator_xy(e, rig, kf.light, kf.camera)) for e in rig.edits]
            status = "converged" if rec.converged else "max steps"
            rows.append({
                "name": kf.name, "key": key.name, "light": [float(x) for x in kf.light], "iou": round(m["iou"], 5),
                "accuracy": round(m["accuracy"], 5), "boundary_px": round(m["boundary_px"], 4),
                "iterations": rec.iterations, "seconds": round(rec.seconds, 3), "status": status,
                "ok": m["iou"] >= p.threshold,
            })
            reports.append(KeyReport(name=kf.name, light=kf.light, target=labels, fitted=fitted, plain=plain, mesh_mask=gb.mask,
                                     care=care, locators=locators, metrics=m, iterations=rec.iterations, time=rec.seconds,
                                     status=status))
    return rows, reports


def between_note(pairs: Sequence[Any], keys: Sequence[KeySpec], rig: Rig) -> str | None:
    """The report's line where it has no pair of keys to show between (``None`` when it has)."""
    if pairs:
        return None
    if len(keys) < 2:
        return "One key: there is nothing between keys to show."
    if rig.drive != "light":
        return "The rig is driven by frame, not by light: it does not change between key lights."
    return "The key lights have no neighbouring pairs that the key blend joins."


def fit_record(p: PreparedJob, rig: Rig, key_rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The rig's ``fit`` block: version, job, per-key metrics, settings.

    It holds no timings, so that the same job gives the same ``rig.json`` byte for byte (times are in
    ``summary.json``, the report and the log).
    """
    settings = p.settings
    return {
        "shadingrig": __version__,
        "job": str(p.job.path),
        "keys": [{k: v for k, v in row.items() if k != "seconds"} for row in key_rows],
        "edits": len(rig.edits),
        "min_iou": p.threshold,
        "settings": {"max_edits": settings.max_edits, "free": list(settings.free), "backend": settings.backend,
                     "gain_range": list(settings.gain_range), "size_range": list(settings.size_range),
                     "locator_distance": list(settings.shell_range)},
    }


def summary_table(p: PreparedJob, rig: Rig, fit_seconds: float, loo_seconds: float | None) -> dict[str, Any]:
    """The report's summary table (leave-one-key-out's time where it ran)."""
    table: dict[str, Any] = {"name": p.rig_name, "edits": len(rig.edits), "fit time (s)": round(fit_seconds, 2),
                             "min IoU": p.threshold, "shadingrig": __version__}
    if loo_seconds is not None:
        table["leave-one-key-out time (s)"] = round(loo_seconds, 2)
    return table
