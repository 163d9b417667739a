"""The fitted rig between its keys, rendered for the report and scored for the summary.

For each pair of neighbouring keys (``fit._sweep.neighbour_pairs`` of the
keys' lights: the pairs MODEL.md's linear blend joins), everything is seen
from one camera, key A's first painting's:

- the *strip*: the rig and the plain toon at ``STRIP_COUNT`` lights on the
  great circle strictly between the keys (``t = 1/6 … 5/6``), with the two
  keys' paintings at the ends of the rig row (key B's only where one of its
  paintings shares that camera; otherwise the rig at B's light) and the plain
  toon at the key lights at the ends of the plain row;
- the *stability* figures: ``fit._sweep.stability`` of the rig and of the
  plain toon over ``STABILITY_LIGHTS`` lights from A to B, ends included.

The rig is rendered as saved (hard model, outlines off, as keys are scored).
A rig driven by frame does not follow the light: it has no such pairs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from shadingrig.render import GBuffer, gbuffer, render_tones
from shadingrig.rigs import Mesh, Rig

from ._fit import KeySpec
from ._report import PairReport, light_row
from ._sweep import angle_deg, flicker, neighbour_pairs, slerp, stability, sweep_ts

STRIP_COUNT = 5
"""Lights strictly between two keys shown in the report's strip (``t = 1/6 … 5/6``)."""
STABILITY_LIGHTS = 17
"""Lights of the sweep (ends included) that the stability figures count tone changes over."""


def key_pairs(keys: Sequence[KeySpec]) -> list[tuple[int, int]]:
    """The neighbouring pairs of ``keys`` (indices, ``i < j``); none for fewer than two keys.

    Key lights that the linear blend cannot place on one plane (spread more than
    80° from their mean) have no pairs either.
    """
    if len(keys) < 2:
        return []
    try:
        return neighbour_pairs(np.asarray([k.light for k in keys], np.float64))
    except ValueError:
        return []


def _tones_along(rig: Rig, mesh: Mesh, camera, gb: GBuffer, lights: np.ndarray, backend: str) -> np.ndarray:
    """Tone images ``(T, H, W)`` of ``rig`` at each light (a G-buffer per light where the rig casts shadows)."""
    out = []
    for L in lights:
        g = gbuffer(mesh, camera, backend, light=L) if rig.toon.cast_shadows else gb
        out.append(render_tones(rig, g, L, camera))
    return np.asarray(out, dtype=np.int8)


def between_keys(
    rig: Rig,
    mesh: Mesh,
    keys: Sequence[KeySpec],
    *,
    gbuffers: Mapping[str, GBuffer] | None = None,
    backend: str = "mitsuba",
    strip: int = STRIP_COUNT,
    lights: int = STABILITY_LIGHTS,
) -> list[PairReport]:
    """One :class:`PairReport` per pair of neighbouring keys (see the module docstring).

    **Arguments:**

    - ``rig``: the fitted rig, as saved.
    - ``mesh``, ``keys``: the job's mesh and keys (each key's paintings carry their cameras and labels).
    - ``gbuffers``: full-size G-buffers by painting name (``FitOutcome.gbuffers``), traced here where missing.
    - ``backend``: the G-buffer backend for what is traced here.
    - ``strip``: lights strictly between the keys in the strip; ``lights``: lights of the stability sweep.

    **Returns:** the pairs in ``key_pairs`` order; ``[]`` for a rig driven by frame.
    """
    if rig.drive != "light":
        return []
    gbuffers = dict(gbuffers or {})  # a copy: what is traced here for key A's camera is reused by its other pairs
    show = rig.replace(toon=rig.toon.replace(outline_threshold=None))
    out: list[PairReport] = []
    for i, j in key_pairs(keys):
        pa = keys[i].paintings[0]
        if pa.name not in gbuffers:
            gbuffers[pa.name] = gbuffer(pa.mesh_or(mesh), pa.camera, backend, light=keys[i].light if rig.toon.cast_shadows else None)
        out.append(_pair_report(show, mesh, keys[i], keys[j], gbuffers[pa.name], backend, strip, lights))
    return out


def _pair_report(show: Rig, mesh: Mesh, ka: KeySpec, kb: KeySpec, gb: GBuffer, backend: str, strip: int, lights: int
                 ) -> PairReport:
    """The strip and the stability figures of one pair, from key A's first painting's camera (G-buffer ``gb``)."""
    plain = show.replace(edits=())
    pa = ka.paintings[0]
    cam = pa.camera
    la, lb = np.asarray(ka.light, np.float64), np.asarray(kb.light, np.float64)
    strip_lights = slerp(la, lb, sweep_ts(strip))
    sweep_lights = slerp(la, lb, sweep_ts(lights, include_ends=True))
    rig_strip = _tones_along(show, mesh, cam, gb, strip_lights, backend)
    plain_strip = _tones_along(plain, mesh, cam, gb, strip_lights, backend)
    rig_sweep = _tones_along(show, mesh, cam, gb, sweep_lights, backend)
    plain_sweep = _tones_along(plain, mesh, cam, gb, sweep_lights, backend)
    # key B's end is its own painting where it has one from this camera; else the rig at its light
    same_cam = [p for p in kb.paintings if p.camera == cam and np.shape(p.labels) == np.shape(pa.labels)]
    if same_cam:
        end_b, painted_b, label_b = np.asarray(same_cam[0].labels), True, f"{kb.name} painted"
    else:
        end_b, painted_b, label_b = rig_sweep[-1], False, f"{kb.name} (rig; painted from another camera)"
    ends = (np.asarray(pa.labels), end_b, plain_sweep[0], plain_sweep[-1])
    return PairReport(
        a=ka.name, b=kb.name, camera=pa.name, angle_deg=angle_deg(la, lb), ts=sweep_ts(strip),
        rig=rig_strip, plain=plain_strip, ends=ends, end_labels=(f"{ka.name} painted", label_b),
        ends_painted=(True, painted_b), mesh_mask=np.asarray(gb.mask, bool), sweep_lights=int(lights),
        stability=stability(rig_sweep), plain_stability=stability(plain_sweep),
        flicker=flicker(rig_sweep), middle=rig_sweep[len(rig_sweep) // 2], halfway_light=slerp(la, lb, 0.5),
    )


def stability_rows(pairs: Sequence[PairReport]) -> list[dict[str, Any]]:
    """The pairs' figures, JSON-ready: ``a``, ``b``, ``camera``, ``angle_deg``, ``lights``, ``rig``, ``plain``,
    ``halfway_light``."""
    return [
        {"a": p.a, "b": p.b, "camera": p.camera, "angle_deg": round(p.angle_deg, 3), "lights": p.sweep_lights,
         "rig": round(p.stability, 6), "plain": round(p.plain_stability, 6), "halfway_light": light_row(p.halfway_light)}
        for p in pairs
    ]
