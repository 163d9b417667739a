"""The fitter's internals, for tests, benchmarks and the CLI: the rig solver and its pieces, without private paths.

As ``equinox.internal`` is to Optimistix: what is here may change with the fitter, and a user's code
wants ``shadingrig.fit`` (``fit_rig``, ``run_job``, …). docs/fitter.md says what each piece holds.

- the fit's edits: :class:`EditValues` (every free edit at every key, one array per parameter of the
  table), :class:`EditSet` (with anchors and names), and their conversions;
- the pixels: :func:`level_factors`, :func:`bucket`, :class:`Level`, :class:`LockedEdits`;
- the solver: :class:`RigSolver` (its :meth:`~RigSolver.start`, :meth:`~RigSolver.solve`,
  :meth:`~RigSolver.run_block`, working set, scoring, seeding), :func:`neighbours`, ``WORKING_SET_MIN``;
- one stage: :class:`Stage`, :func:`run_stage`, :func:`compiled`, :func:`lm_solver`, :class:`StepBudget`,
  the schedule's constants; the residual (:func:`residual`, :func:`make_pushes_sum`, :class:`Anneal`,
  :class:`KeyData`, :class:`Fixed`, :class:`Coupling`, :func:`coupling_features`);
- packing (:func:`pack`, :func:`unpack`, :class:`Scale`, :func:`anchor_frames`, …) and the shell;
- the output rig: :func:`build_rig`;
- test problems for the benchmarks and tests: :func:`model_case`, :func:`drawn_case`, the moving cases of
  the between-keys sweep, :func:`score`, and the sweep's measures (:func:`sweep_ts`, :func:`region_kept`,
  :func:`stability`, :func:`slerp`, :func:`neighbour_pairs`);
- for the command line: :func:`job_from_dict`, :func:`dumps_job`, :func:`range_problems` (a ``fit.*_range``
  option's problems, as a job's), :func:`flagged` (a pair of keys whose rig flickers more than the plain toon).
"""

from ._assemble import build_rig as build_rig, unwrap_rotations as unwrap_rotations
from ._fit import similar_pairs as similar_pairs
from ._init import FADE_GAIN as FADE_GAIN, Region as Region, group_regions as group_regions, seed_group as seed_group
from ._job import _range_problems as range_problems, dumps_job as dumps_job, job_from_dict as job_from_dict
from ._params import (
    DEFAULT_FREE as DEFAULT_FREE,
    GAIN_MAX as GAIN_MAX,
    SIZE_MIN as SIZE_MIN,
    Scale as Scale,
    anchor_frames as anchor_frames,
    pack as pack,
    position_to_raw as position_to_raw,
    to_raw as to_raw,
    unpack as unpack,
    unpack_one as unpack_one,
)
from ._problem import KeyRecord as KeyRecord
from ._report import flagged as flagged
from ._morph import halfway_guess as halfway_guess, signed_distance as signed_distance
from ._pyramid import GUESS_WEIGHT as GUESS_WEIGHT, MID_WEIGHT as MID_WEIGHT, Level as Level, LockedEdits as LockedEdits, bucket as bucket
from ._pyramid import key_levels as key_levels, level_factors as level_factors
from ._residual import Anneal as Anneal, Coupling as Coupling, Fixed as Fixed, KeyData as KeyData
from ._residual import blend_pair as blend_pair, make_pushes_sum as make_pushes_sum, residual as residual
from ._residual import COUPLING_UNITS as COUPLING_UNITS, coupling_features as coupling_features
from ._shell import N_LAT as N_LAT, N_LON as N_LON, SHELL_MAX as SHELL_MAX, SHELL_MIN as SHELL_MIN, Shell as Shell
from ._shell import make_shell as make_shell, outer_radius_np as outer_radius_np
from ._solve import (
    COUPLE as COUPLE,
    COUPLE_FIRM as COUPLE_FIRM,
    DEFAULT_SCHEDULE as DEFAULT_SCHEDULE,
    MAX_STEPS as MAX_STEPS,
    Stage as Stage,
    StageResult as StageResult,
    StepBudget as StepBudget,
    block_hard_field as block_hard_field,
    compiled as compiled,
    firm_without_pyramid as firm_without_pyramid,
    hard_field as hard_field,
    lm_solver as lm_solver,
    run_stage as run_stage,
    solve_scaled as solve_scaled,
)
from ._solver import WORKING_SET_MIN as WORKING_SET_MIN, RigSolver as RigSolver, Start as Start, neighbours as neighbours
from ._values import EditSet as EditSet, EditValues as EditValues, edit_params as edit_params, from_rig as from_rig
from ._values import from_seeds as from_seeds, no_edits as no_edits
from ._sweep import neighbour_pairs as neighbour_pairs, region_kept as region_kept, slerp as slerp
from ._sweep import stability as stability, sweep_ts as sweep_ts
from ._synthetic import drawn_case as drawn_case, model_case as model_case, moving_drawn_case as moving_drawn_case
from ._synthetic import moving_keys_case as moving_keys_case, moving_model_case as moving_model_case
from ._synthetic import deformed_model_case as deformed_model_case, jaw_open as jaw_open, squash as squash
from ._synthetic import turning_head as turning_head, write_case_job as write_case_job, write_case_stage as write_case_stage
from ._run import Notices as Notices, prepare_job as prepare_job, prepare_keys as prepare_keys
from ._synthetic import score as score, spoiled as spoiled, suzanne_stroke_case as suzanne_stroke_case
