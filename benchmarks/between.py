"""The rig between its keys: held-out lights, leave-one-key-out and a painted stroke, against two baselines and today's fitter.

    python benchmarks/between.py [--quick] [--cases N] [--size 128] [--json OUT.json]
                                 [--old-commit feda408 | --no-old] [--new-commit C] [--no-loo]
                                 [--todo-margin 0.2] [--keep DIR [--reuse | --no-fit]]

Issue 9's measure of what a rig plays between the painted keys. All cases are
at 128² (``--size``) on the bundled meshes, from ``fit._synthetic``:

- ``moving_model_case`` (N cases): a model-made rig whose edits move between
  two keys 40–80° apart; ``moving_drawn_case`` (N cases): shapes drawn in
  image space that move and resize between two keys. Each is fitted to its two
  paintings and scored at the held-out lights ``t = 0.25, 0.5, 0.75`` of the
  way (``slerp``) against the truth there (parameters, or the shape's centre
  and size, linear in ``t``), as shadow IoU over the mesh.
- ``suzanne_stroke_case``: issue 9's example, one forehead shadow stroke
  painted at azimuth −60° and +60° (elevation 30°); its held-out IoUs as
  above, and the fraction of the stroke's pixels in shadow at each of 17
  lights from key to key (``slerp``, ends included: every 6.1°; the
  great circle passes over the top, elevation 49° half way), min over the sweep.
- ``moving_keys_case`` (⌈N/3⌉ cases, 3–5 keys): leave-one-key-out, refit
  without key k and score the rig at key k's light against its painting;
  every key in turn (the end keys of the path then lie outside the others,
  where the blend holds the nearest keys' values).

Every held-out light is scored for

(i)   the fitted rig (the working tree's fitter, as it plays: MODEL.md's blend);
(ii)  the plain toon (no edits);
(iii) a Todo-2007-style blend (Todo, Anjyo, Baxter, Igarashi 2007, "Locally
      controllable stylized shading"): per key a per-pixel offset field
      ``o_k`` in the key's camera image that makes the plain toon match the
      painting, ``o_k = τ − D_k ∓ m`` where the painting disagrees with
      ``D_k = n · L_k`` (``−m`` to paint shadow, ``+m`` light; ``m =
      TODO_MARGIN`` = 0.2, ``--todo-margin``), 0 elsewhere, blended over
      light with the rig's weights (MODEL.md v2 linear,
      ``rigs._interp.linear_weights``) and added to
      ``n · L``: ``S = n · L + Σ_k w_k(L) o_k``. Exact at every key by
      construction. (Every case here has one camera for all its keys.)
(iv)  today's fitter ("old"): the tree at ``--old-commit`` (default feda408,
      before issue 9) extracted with ``git archive``, laid out as a
      ``shadingrig`` package as pyproject.toml's package-dir maps it, and run
      first on ``PYTHONPATH``; its rigs (format version 1, spherical-Gaussian
      blend) are loaded here and played as version 1 files play.

Per case the worst of the three held-out lights is what the goals speak of:
model-made median ≥ 0.97 and worst ≥ 0.93; drawn median ≥ 0.92 and worst ≥
0.85; the rig beats both baselines on every case (the stroke's included);
the stroke keeps ≥ 80 % of its pixels at every light of the sweep. Also
printed: each fit's IoU at its own keys (min over keys) and the fit time
against today's fitter on the same jobs: each fitter runs in its own process
(``benchmarks/_betweenfit.py``, one warm-up fit first) and the two take the
same jobs in turn, one job at a time, alternating which goes first; the ratio
is new / old, with and without the XLA compile seconds JAX reports. Other
jobs may share the machine: compare the ratio within one run.

``--quick``: 2 + 2 cases, one 3-key case and the stroke. ``--keep DIR
--reuse`` resumes a run (fits already in DIR are read back); ``--keep DIR
--no-fit`` prints from what DIR holds, leaving out cases without fits.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from dataclasses import asdict
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
WORKER = HERE / "_betweenfit.py"

HELD_OUT = (0.25, 0.5, 0.75)
SWEEP_LIGHTS = 17
MAX_EDITS = 8
TODO_MARGIN = 0.2
"""How far past the threshold the Todo baseline's offsets move a disagreeing pixel (``n · L`` is in [−1, 1]).

The smallest offsets (0) lose the shapes at once between the keys (per-case worst held-out IoU, median
over 4 model-made cases at 64²: 0.68 at 0, 0.80 at 0.05, 0.83 at 0.2, 0.81 at 0.4; drawn: 0.79, 0.82,
0.89, 0.91); 0.2 is about the strongest for model-made edits. ``--todo-margin`` sets it."""
GOALS = {"model_median": 0.97, "model_worst": 0.93, "drawn_median": 0.92, "drawn_worst": 0.85, "stroke_kept": 0.80,
         "time_ratio": 1.5}


# ------------------------------------------------------------------ cases and jobs
def build_cases(n_model: int, n_drawn: int, n_keys: int, size: int) -> dict[str, list]:
    from shadingrig.fit.internal import moving_drawn_case, moving_keys_case, moving_model_case, suzanne_stroke_case

    return {
        "model": [moving_model_case(s, size) for s in range(n_model)],
        "drawn": [moving_drawn_case(s, size) for s in range(n_drawn)],
        "stroke": [suzanne_stroke_case(size)],
        "keys": [moving_keys_case(s, size) for s in range(n_keys)],
    }


def job_of(name: str, case, keys=None) -> dict:
    """Plain data that ``_betweenfit.py`` builds a fit from, with either version of the package."""
    keys = case.keys if keys is None else keys
    return {
        "name": name, "mesh": str(case.mesh.path), "max_edits": MAX_EDITS, "toon": asdict(case.toon),
        "keys": [{"name": k.name, "light": [float(x) for x in k.light],
                  "paintings": [{"name": p.name, "camera": p.camera.to_dict(), "labels": np.asarray(p.labels, np.int8)}
                                for p in k.paintings]} for k in keys],
    }


def check_commit(commit: str, flag: str) -> None:
    """Exit with a message (status 1) unless ``commit`` names a commit of this repository and holds a ``pyproject.toml``."""
    ok = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", "--quiet", f"{commit}^{{commit}}"],
                        capture_output=True).returncode == 0
    if not ok:
        sys.exit(f"{flag} {commit}: not a commit of {ROOT} (give a hash or ref that `git log` shows, or leave the flag out)")
    if subprocess.run(["git", "-C", str(ROOT), "cat-file", "-e", f"{commit}:pyproject.toml"], capture_output=True).returncode:
        sys.exit(f"{flag} {commit}: that commit has no pyproject.toml to lay its package out by (give a later commit)")


def package_from_commit(commit: str, dest: Path) -> Path:
    """``commit``'s sources laid out as an importable ``shadingrig`` package under ``dest``; returns the folder
    to put first on ``sys.path``. The layout is the commit's own ``[tool.setuptools.package-dir]``."""
    shutil.rmtree(dest, ignore_errors=True)
    src, top = dest / "src", dest / "pkg"
    src.mkdir(parents=True)
    cfg = tomllib.loads(subprocess.run(["git", "-C", str(ROOT), "show", f"{commit}:pyproject.toml"], check=True,
                                       capture_output=True, text=True).stdout)
    mapping = cfg["tool"]["setuptools"]["package-dir"]
    dirs = sorted({d.split("/")[0] for d in mapping.values()})
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit, *dirs], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
    for pkg, d in sorted(mapping.items(), key=lambda kv: kv[0].count(".")):
        shutil.copytree(src / d, top.joinpath(*pkg.split(".")), dirs_exist_ok=True)
    return top


class Fitter:
    """One ``_betweenfit.py`` process that fits ``jobs`` on request, started at the first job it must fit.

    ``pythonpath`` (a callable, called then) gives the folder to put first on ``sys.path``, or None for
    the working tree. With ``reuse``, a job whose result is already in ``tmp/<tag>/`` (from a run with
    the same job names) is read back instead of fitted; with ``fit=False`` nothing is fitted at all
    (``run`` returns None for a job with no result there).
    """

    def __init__(self, tag: str, jobs: list[dict], tmp: Path, pythonpath, reuse: bool = False, fit: bool = True):
        self.tag, self.jobs, self.tmp, self.pythonpath, self.fit = tag, jobs, tmp, pythonpath, fit
        self.out = tmp / tag
        names = [j["name"] for j in jobs]
        names_path = tmp / f"{tag}.names.json"
        same = reuse and names_path.exists() and json.loads(names_path.read_text()) == names
        if not same:
            shutil.rmtree(self.out, ignore_errors=True)
        self.out.mkdir(parents=True, exist_ok=True)
        names_path.write_text(json.dumps(names))
        info_path = tmp / f"{tag}.info.json"
        self.info = json.loads(info_path.read_text()) if same and info_path.exists() else {"package": "not started"}
        self.proc = None

    def _start(self) -> None:
        jp = self.tmp / f"{self.tag}.pkl"
        with open(jp, "wb") as fh:
            pickle.dump(self.jobs, fh)
        env = os.environ.copy()
        env.setdefault("OPENBLAS_NUM_THREADS", "1")
        top = self.pythonpath() if self.pythonpath else None
        if top is not None:
            env["PYTHONPATH"] = str(top) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self.log_path = self.tmp / f"{self.tag}.log"
        self.log = open(self.log_path, "a")
        self.proc = subprocess.Popen([sys.executable, str(WORKER), str(jp), str(self.out), "--warmup"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self.log, env=env, cwd=str(self.tmp), text=True, bufsize=1)
        self.info = json.loads(self._line())
        (self.tmp / f"{self.tag}.info.json").write_text(json.dumps(self.info))
        if top is not None and not self.info["package"].startswith(str(top)):
            raise RuntimeError(f"{self.tag}: imported shadingrig from {self.info['package']}, not from {top}")

    def _line(self) -> str:
        line = self.proc.stdout.readline()
        if not line:
            self.log.flush()
            raise RuntimeError(f"{self.tag} fitter ended (rc {self.proc.wait()}):\n{self.log_path.read_text()[-3000:]}")
        return line.strip()

    def run(self, i: int) -> dict | None:
        done = self.out / f"{i}.json"
        if done.exists():
            return json.loads(done.read_text())
        if not self.fit:
            return None
        if self.proc is None:
            self._start()
        self.proc.stdin.write(f"{i}\n")
        self.proc.stdin.flush()
        got = self._line()
        assert got == f"done {i}", got
        return json.loads(done.read_text())

    def close(self) -> None:
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.stdin.write("\n")
                self.proc.stdin.flush()
                self.proc.wait(timeout=60)
            self.log.close()


# ------------------------------------------------------------------ scoring
class Scene:
    """One case's camera, G-buffer and plain field; tones of a rig, of the plain toon and of the Todo blend."""

    def __init__(self, case, camera, margin: float = TODO_MARGIN):
        from shadingrig.render import gbuffer
        from shadingrig.rigs import Rig

        cams = {p.camera for k in case.keys for p in k.paintings}
        assert len(cams) == 1, "every case here has one camera"
        self.case, self.camera = case, camera
        self.gb = gbuffer(case.mesh, camera)
        self.mask = np.asarray(self.gb.mask, bool)
        self.plain_rig = Rig(edits=(), pivot=tuple(float(x) for x in case.mesh.centre), toon=case.toon)
        self.tau = float(case.toon.shadow_threshold)
        self.margin = float(margin)

    def field(self, light) -> np.ndarray:
        from shadingrig.render import render_field

        return np.nan_to_num(render_field(self.plain_rig, self.gb, np.asarray(light, np.float64)), nan=0.0)

    def rig_tones(self, rig, light) -> np.ndarray:
        from shadingrig.render import render_tones

        return render_tones(rig, self.gb, np.asarray(light, np.float64), self.camera)

    def plain_tones(self, light) -> np.ndarray:
        return self.rig_tones(self.plain_rig, light)

    def todo_offsets(self, keys) -> tuple[np.ndarray, np.ndarray]:
        """The key lights ``(K, 3)`` and per-key offset fields ``(K, H, W)`` of the Todo baseline."""
        lights, offs = [], []
        for k in keys:
            d = self.field(k.light)
            lab = np.asarray(k.paintings[0].labels)
            o = np.zeros_like(d)
            want_shadow = (lab == 0) & (d > self.tau) & self.mask
            want_light = (lab >= 1) & (d <= self.tau) & self.mask
            o[want_shadow] = self.tau - d[want_shadow] - self.margin
            o[want_light] = self.tau - d[want_light] + self.margin
            lights.append(np.asarray(k.light, np.float64))
            offs.append(o)
        return np.asarray(lights), np.asarray(offs)

    def todo_tones(self, todo: tuple[np.ndarray, np.ndarray], light) -> np.ndarray:
        from shadingrig.rigs.internal import linear_weights

        lights, offs = todo
        w = np.ones(1) if len(lights) == 1 else linear_weights(lights, np.asarray(light, np.float64))
        s = self.field(light) + np.tensordot(w, offs, axes=(0, 0))
        return np.where(self.mask, np.where(s <= self.tau, 0, 1), -1).astype(np.int8)

    def iou(self, pred, truth) -> float:
        from shadingrig.fit import shadow_iou

        return shadow_iou(pred, truth, self.mask)


def load_rig(d: dict):
    from shadingrig.rigs import Rig

    return Rig.from_dict(d)


def key_iou(scene: Scene, rig) -> float:
    """The rig's shadow IoU at its own keys, min over keys."""
    return min(scene.iou(scene.rig_tones(rig, k.light), k.paintings[0].labels) for k in scene.case.keys)


def held_out_row(kind: str, bc, new: dict, old: dict | None, margin: float = TODO_MARGIN) -> dict:
    scene = Scene(bc.case, bc.camera, margin)
    rig = load_rig(new["rig"])
    old_rig = load_rig(old["rig"]) if old else None
    todo = scene.todo_offsets(bc.case.keys)
    per = {m: [] for m in ("rig", "plain", "todo", "old")}
    for t in HELD_OUT:
        L, truth = bc.light(t), bc.truth_at(t)
        per["rig"].append(scene.iou(scene.rig_tones(rig, L), truth))
        per["plain"].append(scene.iou(scene.plain_tones(L), truth))
        per["todo"].append(scene.iou(scene.todo_tones(todo, L), truth))
        if old_rig is not None:
            per["old"].append(scene.iou(scene.rig_tones(old_rig, L), truth))
    row = {"kind": kind, "case": bc.name, "keys": len(bc.case.keys), "held_out_t": list(HELD_OUT), "iou": per,
           "worst": {m: (min(v) if v else None) for m, v in per.items()},
           "key_iou": {"rig": key_iou(scene, rig), "old": key_iou(scene, old_rig) if old_rig else None},
           "seconds": {"new": new["seconds"], "old": old["seconds"] if old else None},
           "compile_s": {"new": new["compile_s"], "old": old["compile_s"] if old else None},
           "edits": {"new": len(rig.edits), "old": len(old_rig.edits) if old_rig else None}}
    if bc.shape is not None:
        from shadingrig.fit.internal import region_kept, stability, sweep_ts

        ts = sweep_ts(SWEEP_LIGHTS, include_ends=True)
        lights = [bc.light(t) for t in ts]
        sweeps = {"rig": [scene.rig_tones(rig, L) for L in lights], "plain": [scene.plain_tones(L) for L in lights],
                  "todo": [scene.todo_tones(todo, L) for L in lights]}
        if old_rig is not None:
            sweeps["old"] = [scene.rig_tones(old_rig, L) for L in lights]
        row["sweep_t"] = ts.tolist()
        row["kept"] = {m: region_kept(np.asarray(v), bc.shape).tolist() for m, v in sweeps.items()}
        row["kept_min"] = {m: float(min(v)) for m, v in row["kept"].items()}
        row["stability"] = {m: stability(np.asarray(v)) for m, v in sweeps.items()}
    return row


def loo_row(bc, full_new: dict, full_old: dict | None, loo: dict, margin: float = TODO_MARGIN) -> dict:
    """Leave-one-key-out: the rig refitted without key k scored at key k (``loo["loo"]``, from the worker),
    and the baselines there: the plain toon, the Todo blend of the other keys."""
    scene = Scene(bc.case, bc.camera, margin)
    rig, old_rig = load_rig(full_new["rig"]), (load_rig(full_old["rig"]) if full_old else None)
    per = {"rig": [], "plain": [], "todo": []}
    for k, key in enumerate(bc.case.keys):
        others = [o for j, o in enumerate(bc.case.keys) if j != k]
        lab = key.paintings[0].labels
        got = loo["loo"][k]
        assert got["key"] == key.name, (got["key"], key.name)
        per["rig"].append(float(got["iou"]))
        per["plain"].append(scene.iou(scene.plain_tones(key.light), lab))
        per["todo"].append(scene.iou(scene.todo_tones(scene.todo_offsets(others), key.light), lab))
    return {"kind": "loo", "case": bc.name, "keys": len(bc.case.keys), "iou": per, "loo_from": loo["loo_from"],
            "worst": {m: min(v) for m, v in per.items()} | {"old": None},
            "interior_worst": {m: min(v[1:-1]) for m, v in per.items()},
            "key_iou": {"rig": key_iou(scene, rig), "old": key_iou(scene, old_rig) if old_rig else None},
            "seconds": {"new": full_new["seconds"], "old": full_old["seconds"] if full_old else None},
            "compile_s": {"new": full_new["compile_s"], "old": full_old["compile_s"] if full_old else None},
            "edits": {"new": len(rig.edits), "old": len(old_rig.edits) if old_rig else None}}


# ------------------------------------------------------------------ printing
def f3(x) -> str:
    return "  —  " if x is None else f"{x:5.3f}"


def fs(x) -> str:
    return "    —" if x is None else f"{x:5.1f}" if x < 1000 else f"{x:5.0f}"


def print_row(r: dict) -> None:
    w, k, s = r["worst"], r["key_iou"], r["seconds"]
    ratio = None if s["old"] in (None, 0) else s["new"] / s["old"]
    if r["kind"] == "loo":
        ts = "   ".join(["  —  "] * 3)
        note = "held-out keys: rig " + " ".join(f"{x:.3f}" for x in r["iou"]["rig"]) + \
               " | todo " + " ".join(f"{x:.3f}" for x in r["iou"]["todo"])
    else:
        ts = "   ".join(f3(x) for x in r["iou"]["rig"])
        note = ""
        if "kept_min" in r:
            km = r["kept_min"]
            note = "kept min " + " ".join(f"{m} {km[m]:.2f}" for m in km) + \
                   " | stability rig " + f"{r['stability']['rig']:.3f}"
    print(f"{r['kind']:6s} {r['case'][:36]:36s} {r['keys']:2d}  {ts}   {f3(w['rig'])} {f3(w['plain'])} {f3(w['todo'])} {f3(w['old'])}"
          f"   {f3(k['rig'])} {f3(k['old'])}  {fs(s['new'])} {fs(s['old'])} {'   —' if ratio is None else f'{ratio:4.2f}'}  {note}",
          flush=True)


def header() -> None:
    groups = f"{'':48s}{'rig IoU at t':21s}   {'worst of the three t':23s}   {'IoU at keys':11s}  {'fit seconds':16s}"
    labels = (f"{'kind':6s} {'case':36s} {'K':>2s}  {' 0.25':5s}   {' 0.50':5s}   {' 0.75':5s}   "
              f"{'  rig':5s} {'plain':5s} {' todo':5s} {'  old':5s}   {'  rig':5s} {'  old':5s}  {'  new':5s} {'  old':5s} {'×':>4s}")
    print(groups)
    print(labels)


def summary(rows: list[dict], have_old: bool) -> dict:
    out: dict = {}

    def stats(kind: str, m: str):
        v = [r["worst"][m] for r in rows if r["kind"] == kind and r["worst"].get(m) is not None]
        return (float(np.median(v)), float(min(v))) if v else (None, None)

    def verdict(ok: bool) -> str:
        return "met" if ok else "NOT met"

    for kind, label in (("model", "model-made moving edits"), ("drawn", "drawn moving shapes")):
        if not any(r["kind"] == kind for r in rows):
            continue
        med, worst = stats(kind, "rig")
        gm, gw = GOALS[f"{kind}_median"], GOALS[f"{kind}_worst"]
        base = {m: stats(kind, m) for m in ("plain", "todo", "old")}
        out[kind] = {"median": med, "worst": worst} | {f"{m}_median": v[0] for m, v in base.items()} | \
                    {f"{m}_worst": v[1] for m, v in base.items()}
        print(f"{label}: held-out IoU (per case the worst of t = 0.25/0.5/0.75) median {med:.3f} (goal ≥ {gm}: {verdict(med >= gm)}), "
              f"worst {worst:.3f} (goal ≥ {gw}: {verdict(worst >= gw)}); plain toon {base['plain'][0]:.3f} / {base['plain'][1]:.3f}, "
              f"Todo blend {base['todo'][0]:.3f} / {base['todo'][1]:.3f}"
              + (f", today's fitter {base['old'][0]:.3f} / {base['old'][1]:.3f}" if have_old else ""))
    held = [r for r in rows if r["kind"] in ("model", "drawn", "stroke")]
    losers = [r["case"] for r in held if not (r["worst"]["rig"] > r["worst"]["plain"] and r["worst"]["rig"] > r["worst"]["todo"])]
    out["beats_both"] = {"cases": len(held), "losing": losers}
    print(f"rig beats both baselines (worst held-out IoU above the plain toon's and the Todo blend's): "
          f"{len(held) - len(losers)} of {len(held)} cases (goal: all: {verdict(not losers)})"
          + (f"; not on {', '.join(losers)}" if losers else ""))
    for r in rows:
        if "kept_min" in r:
            km = r["kept_min"]
            out["stroke"] = {"kept_min": km, "stability": r["stability"]}
            print(f"Suzanne stroke: keeps at least {km['rig']*100:.0f} % of its pixels at each of {SWEEP_LIGHTS} lights "
                  f"(goal ≥ {GOALS['stroke_kept']*100:.0f} %: {verdict(km['rig'] >= GOALS['stroke_kept'])}); plain toon "
                  f"{km['plain']*100:.0f} %, Todo {km['todo']*100:.0f} %" + (f", today's fitter {km['old']*100:.0f} %" if "old" in km else "")
                  + f"; stability (pixels flipping twice or more) rig {r['stability']['rig']:.3f}, plain {r['stability']['plain']:.3f}")
    loo = [r for r in rows if r["kind"] == "loo"]
    if loo:
        allv = {m: [x for r in loo for x in r["iou"][m]] for m in ("rig", "plain", "todo")}
        inner = {m: [x for r in loo for x in r["iou"][m][1:-1]] for m in ("rig", "plain", "todo")}
        out["loo"] = {m: {"median": float(np.median(v)), "worst": float(min(v)),
                          "interior_median": float(np.median(inner[m])), "interior_worst": float(min(inner[m]))} for m, v in allv.items()}
        lo = out["loo"]
        print(f"leave-one-key-out ({len(loo)} cases, {len(allv['rig'])} held-out keys): rig median {lo['rig']['median']:.3f}, "
              f"worst {lo['rig']['worst']:.3f} (interior keys {lo['rig']['interior_median']:.3f} / {lo['rig']['interior_worst']:.3f}); "
              f"plain {lo['plain']['median']:.3f} / {lo['plain']['worst']:.3f}; Todo {lo['todo']['median']:.3f} / {lo['todo']['worst']:.3f} "
              f"(interior {lo['todo']['interior_median']:.3f} / {lo['todo']['interior_worst']:.3f})")
    keys_new = [r["key_iou"]["rig"] for r in rows]
    keys_old = [r["key_iou"]["old"] for r in rows if r["key_iou"]["old"] is not None]
    out["keys"] = {"median": float(np.median(keys_new)), "worst": float(min(keys_new)),
                   "old_median": float(np.median(keys_old)) if keys_old else None, "old_worst": float(min(keys_old)) if keys_old else None}
    print(f"keys (IoU at the painted keys, min over keys): median {out['keys']['median']:.3f}, worst {out['keys']['worst']:.3f}"
          + (f"; today's fitter {out['keys']['old_median']:.3f} / {out['keys']['old_worst']:.3f}" if keys_old else "")
          + " (the key goals are benchmarks/quality.py's)")
    if have_old:
        new = [r["seconds"]["new"] for r in rows]
        old = [r["seconds"]["old"] for r in rows]
        ratios = [a / b for a, b in zip(new, old)]
        total = sum(new) / sum(old)
        cn = sum(r["compile_s"]["new"] for r in rows)
        co = sum(r["compile_s"]["old"] for r in rows)
        bare = (sum(new) - cn) / (sum(old) - co)
        out["time"] = {"new_s": sum(new), "old_s": sum(old), "ratio_total": total, "ratio_median": float(np.median(ratios)),
                       "ratio_max": float(max(ratios)), "new_compile_s": cn, "old_compile_s": co, "ratio_without_compile": bare}
        print(f"fit time on the same {len(new)} jobs: {sum(new):.0f} s vs today's {sum(old):.0f} s, new/old {total:.2f}× in all "
              f"(per job median {np.median(ratios):.2f}×, max {max(ratios):.2f}×; goal ≤ {GOALS['time_ratio']}×: "
              f"{verdict(total <= GOALS['time_ratio'])}); XLA compile in that {cn:.0f} s vs {co:.0f} s, "
              f"{bare:.2f}× without it")
    return out


# ------------------------------------------------------------------ entry
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 model-made, 2 drawn, one 3-key case and the stroke")
    ap.add_argument("--cases", type=int, default=8, help="model-made and drawn cases each (seeds 0..N-1); ⌈N/3⌉ multi-key cases")
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--old-commit", default="feda408", help="today's fitter: the commit to time and score against")
    ap.add_argument("--no-old", action="store_true", help="leave today's fitter out")
    ap.add_argument("--new-commit", default=None, help="fit with this commit instead of the working tree (same layout as --old-commit)")
    ap.add_argument("--no-loo", action="store_true", help="leave the leave-one-key-out fits out")
    ap.add_argument("--todo-margin", type=float, default=TODO_MARGIN, help="the Todo baseline's margin past the threshold")
    ap.add_argument("--keep", default=None, help="folder for the jobs, the workers' JSON and logs (default: a temporary one)")
    ap.add_argument("--reuse", action="store_true", help="with --keep: read back the fits already there, fit only the rest")
    ap.add_argument("--no-fit", action="store_true", help="with --keep: print from the fits already there, leave out cases without")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if (a.reuse or a.no_fit) and not a.keep:
        ap.error("--reuse and --no-fit need --keep DIR")
    if not a.no_old:
        check_commit(a.old_commit, "--old-commit")
    if a.new_commit:
        check_commit(a.new_commit, "--new-commit")
    n_model = n_drawn = 2 if a.quick else a.cases
    n_keys = 0 if a.no_loo else 1 if a.quick else max(1, math.ceil(a.cases / 3))

    t_all = time.perf_counter()
    tmp = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="shadingrig-between-"))
    tmp.mkdir(parents=True, exist_ok=True)
    cases = build_cases(n_model, n_drawn, n_keys, a.size)
    held = [(kind, bc) for kind in ("model", "drawn", "stroke") for bc in cases[kind]]
    timed = [job_of(bc.name, bc.case) for _, bc in held] + [job_of(bc.name, bc.case) for bc in cases["keys"]]
    loo_jobs = [job_of(f"{bc.name}-loo", bc.case) | {"loo": True} for bc in cases["keys"]]
    load0 = os.getloadavg()
    print(f"between-the-keys benchmark at {a.size}²: {n_model} model-made, {n_drawn} drawn, the Suzanne stroke, "
          f"{n_keys} multi-key case(s) for leave-one-key-out ({sum(len(bc.case.keys) for bc in cases['keys'])} more fits); max_edits {MAX_EDITS}; "
          f"{os.cpu_count()} CPUs, load average at start {load0[0]:.1f}; Todo margin {a.todo_margin}")
    reuse, fit = a.reuse or a.no_fit, not a.no_fit
    new = Fitter("new", timed + loo_jobs, tmp, (lambda: package_from_commit(a.new_commit, tmp / "new-src")) if a.new_commit else None,
                 reuse, fit)
    old = None if a.no_old else Fitter("old", timed, tmp, lambda: package_from_commit(a.old_commit, tmp / "old-src"), reuse, fit)
    by_new: dict = {}
    by_old: dict = {}
    try:
        for i, job in enumerate(timed):  # alternate which goes first, so that a drift in load falls on both
            order = [(new, by_new), (old, by_old)] if i % 2 == 0 else [(old, by_old), (new, by_new)]
            for fitter, into in order:
                if fitter is not None:
                    into[job["name"]] = fitter.run(i)
        for i, job in enumerate(loo_jobs, start=len(timed)):
            by_new[job["name"]] = new.run(i)
    finally:
        new.close()
        if old is not None:
            old.close()
    print(f"fitter: {a.new_commit or 'the working tree'} ({new.info['package']}); today's: "
          + ("left out" if old is None else f"{a.old_commit} ({old.info['package']})")
          + "; the two took the timed jobs in turn, one at a time" + (" (fits read back from --keep)" if reuse else ""))
    print()
    header()
    rows, missing = [], []
    for kind, bc in held:
        if by_new.get(bc.name) is None or (old is not None and by_old.get(bc.name) is None):
            missing.append(bc.name)
            continue
        rows.append(held_out_row(kind, bc, by_new[bc.name], by_old.get(bc.name), a.todo_margin))
        print_row(rows[-1])
    for bc in cases["keys"]:
        if by_new.get(bc.name) is None or by_new.get(f"{bc.name}-loo") is None or (old is not None and by_old.get(bc.name) is None):
            missing.append(bc.name)
            continue
        rows.append(loo_row(bc, by_new[bc.name], by_old.get(bc.name), by_new[f"{bc.name}-loo"], a.todo_margin))
        print_row(rows[-1])
    print()
    if missing:
        print(f"left out (no fit in {tmp}): {', '.join(missing)}")
    summ = summary(rows, bool(by_old))
    print(f"({time.perf_counter() - t_all:.0f} s in all; load average at the end {os.getloadavg()[0]:.1f})")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"summary": summ, "rows": rows, "left_out": missing, "size": a.size, "old_commit": None if a.no_old else a.old_commit,
                       "todo_margin": a.todo_margin}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
