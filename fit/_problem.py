"""What a fit is given and gives back: keys and their paintings, the solver's settings, per-key records.

``fit_rig`` (``fit._fit``) takes :class:`KeySpec` keys and :class:`FitSettings` and returns a
:class:`FitOutcome`; the job layer (``fit._run``) builds the keys from a job's keyframes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from jaxtyping import Float, Int

from shadingrig.render import Camera, GBuffer
from shadingrig.rigs import PARAMETER, Mesh, Rig

from ._params import DEFAULT_FREE, GAIN_MAX, SIZE_MIN
from ._shell import SHELL_MAX, SHELL_MIN
from ._solve import DEFAULT_SCHEDULE, Stage

Progress = Callable[[dict[str, Any]], None]
"""Called with one dict per event of a fit (``"key"``, ``"stage"``, …)."""


@dataclass(frozen=True)
class Painting:
    """One painted keyframe: its name, its camera and its tones (−1 where not cared for), and the posed mesh it
    was painted over (rig space; ``None``: the fit's own mesh)."""

    name: str
    camera: Camera
    labels: Int[np.ndarray, "H W"]
    mesh: Mesh | None = None

    def mesh_or(self, mesh: Mesh) -> Mesh:
        """The mesh this painting's G-buffer is traced on: its own posed mesh, else ``mesh``."""
        return mesh if self.mesh is None else self.mesh


@dataclass(frozen=True)
class KeySpec:
    """One key: a light (unit, rig space) and every painting made under it."""

    name: str
    light: Float[np.ndarray, " 3"]
    paintings: tuple[Painting, ...]
    frame: float | None = None


@dataclass(frozen=True)
class FitSettings:
    """Solver settings (the job file's ``fit`` block).

    **Fields:** ``max_edits`` (locked edits count towards it); ``free``: the parameters solved for (the others
    keep their seeded or ``init`` values); ``backend``: the G-buffer backend; ``schedule``: the annealing
    stages (``fit._solve``); ``reseed_rounds``: rounds of seeding new edits where the rig is still wrong;
    ``min_region_fraction``: the smallest region seeded and ``prune_fraction`` the smallest change an edit
    must make to be kept, as fractions of a key's pixels; and the artist's limits below.
    """

    max_edits: int = 8
    free: tuple[str, ...] = DEFAULT_FREE
    backend: str = "mitsuba"
    schedule: tuple[Stage, ...] = DEFAULT_SCHEDULE
    reseed_rounds: int = 3
    min_region_fraction: float = 0.002
    prune_fraction: float = 0.0005
    gain_range: tuple[float, float] = (0.0, GAIN_MAX)
    """The range of ``|G|`` the fit keeps every edit's gain in (the artist's limit; MODEL.md allows up to 4)."""
    size_range: tuple[float, float] = (SIZE_MIN, PARAMETER["size"].high)
    """The range of ``size`` (units of π radians) the fit keeps every edit in."""
    shell_range: tuple[float, float] = (SHELL_MIN, SHELL_MAX)
    """The locator's distance out from the mesh's outer surface, in bounding-box diagonals (``fit._shell``)."""


@dataclass
class KeyRecord:
    """What the fit did at one key (times in seconds).

    ``stages``: one dict per stage run (``level``, ``edits``, ``margin``, ``steps``, ``cost``, ``wrong_px``,
    ``wrong_fraction``: the keys' wrong fraction plus half the in-between rows', ``seconds``, ``in_between``:
    ``"painted"``, or ``"held"`` for the polish, whose in-between rows hold the rig's own halfway tones, so that
    its wrong fraction does not compare with the others').
    """

    name: str
    light: np.ndarray
    iterations: int = 0
    seconds: float = 0.0
    converged: bool = True
    stages: list[dict[str, Any]] = field(default_factory=list)
    warm_start: str | None = None


@dataclass(frozen=True)
class FitOutcome:
    """A fit's result: the rig (hard model, MODEL.md version 2, linear blend), one record per key, and the
    full-size G-buffers by painting name (for scoring and reports)."""

    rig: Rig
    records: tuple[KeyRecord, ...]
    gbuffers: dict[str, GBuffer]
