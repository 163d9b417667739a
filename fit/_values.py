"""What the fitter holds between solves: every free edit's parameters at every key, typed.

An edit's parameters take four forms on their way through a fit (docs/fitter.md, "What the fitter holds"):

- ``rigs.Key``: one key of one edit, as the rig file stores it (the output, and an ``init`` rig's input);
- :class:`EditValues`: every free edit at every key, one array per parameter of the table
  (``rigs.PARAMETERS``), leading axes ``(K, E)``: what seeding makes, the solve starts from and returns,
  merging and pruning select from, and the output rig is written from;
- ``render.EditParams``: the same numbers as JAX arrays with the pivot and projection the model needs
  (:func:`edit_params`), what the residual and the fields evaluate;
- the solver's raw numbers ``raw (K, E, P)`` (``fit._params.pack``/``unpack``), its unknowns.

:class:`EditSet` bundles the values with what travels with them through a fit: each edit's anchor
direction (its packing frame, ``fit._params``) and its name.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from jaxtyping import Float

from shadingrig.render import EditParams
from shadingrig.render.internal import as_params
from shadingrig.rigs import KEY_PARAMS, PARAMETER, Edit, Key, Rig, rig_params


@dataclass(frozen=True)
class EditValues:
    """Every free edit's parameters at every key: one float64 array per parameter of ``rigs.PARAMETERS``.

    Leading axes ``(K, E)`` (key ``k``, edit ``i``), or ``(E,)`` alone for one key (:meth:`at`). MODEL.md's
    units: ``position`` mesh units, rig space; ``size`` π rad; ``rotation`` degrees; ``radius`` mesh units;
    the rest unitless. The pivot is the rig's and the projection ``"pivot"`` for every fitted edit, so
    neither is held here (:func:`edit_params` adds them).
    """

    position: Float[np.ndarray, "*K E 3"]
    gain: Float[np.ndarray, "*K E"]
    size: Float[np.ndarray, "*K E"]
    rotation: Float[np.ndarray, "*K E"]
    bend: Float[np.ndarray, "*K E"]
    bulge: Float[np.ndarray, "*K E"]
    anisotropy: Float[np.ndarray, "*K E"]
    sharpness: Float[np.ndarray, "*K E"]
    radius: Float[np.ndarray, "*K E"]
    normal_smoothing: Float[np.ndarray, "*K E"]

    # the fields are the table's parameters in its order (tests/test_rigsolve.py holds them to it): every
    # method below goes by KEY_PARAMS, so a parameter added to the table needs only its field here

    @property
    def count(self) -> int:
        """``E``: the number of edits."""
        return int(self.gain.shape[-1])

    def at(self, k: int) -> EditValues:
        """Key ``k``'s values (leading axis ``E``)."""
        return EditValues(**{name: getattr(self, name)[k] for name in KEY_PARAMS})

    def select(self, keep: Sequence[int]) -> EditValues:
        """The edits ``keep``, in that order."""
        idx = np.asarray(keep, dtype=np.int64)
        return EditValues(**{name: np.take(getattr(self, name), idx, axis=_edit_axis(name)) for name in KEY_PARAMS})

    def joined(self, other: EditValues) -> EditValues:
        """These edits, then ``other``'s (same keys)."""
        return EditValues(**{name: np.concatenate([getattr(self, name), getattr(other, name)], axis=_edit_axis(name))
                             for name in KEY_PARAMS})

    def padded(self, count: int) -> EditValues:
        """``count ≥ E`` edits: these, then copies of the first (padding rows of a solve's edit bucket)."""
        pad = count - self.count
        return self.joined(self.select([0] * pad)) if pad else self

    def replace(self, **arrays: np.ndarray) -> EditValues:
        return dataclasses.replace(self, **arrays)


def _edit_axis(name: str) -> int:
    """The edit axis of a parameter's array: the last for scalars, the one before for ``position``'s points."""
    return -1 - (PARAMETER[name].width > 1)


def no_edits(n_keys: int) -> EditValues:
    """``E = 0`` edits at ``n_keys`` keys."""
    return EditValues(**{name: np.zeros((n_keys, 0) + ((3,) if PARAMETER[name].width > 1 else ())) for name in KEY_PARAMS})


def from_seeds(seeds: Sequence[Sequence[Mapping[str, Any]]], n_keys: int) -> EditValues:
    """The values of seeded edits: ``seeds[i][k]``, edit ``i`` at key ``k`` by parameter name (``fit._init``'s
    ``seed_group`` rows); ``n_keys`` keys when there are none."""
    if not seeds:
        return no_edits(n_keys)
    return EditValues(**{name: np.asarray([[np.asarray(s[k][name], np.float64) for s in seeds] for k in range(n_keys)])
                         for name in KEY_PARAMS})


def from_rig(rig: Rig, lights: Sequence[Float[np.ndarray, " 3"]]) -> EditValues:
    """The values of ``rig``'s edits as MODEL.md's linear blend by light plays them at each of ``lights``."""
    played = rig.replace(drive="light", interpolation="linear")
    per_key = [rig_params(played, np.asarray(L, np.float64)) for L in lights]
    return EditValues(**{name: np.stack([p[name] for p in per_key]) for name in KEY_PARAMS})


def from_edit_params(params: EditParams, count: int) -> EditValues:
    """The first ``count`` edits of a stack ``EditParams (E',)`` of one key, as float64 (``E = count``)."""
    return EditValues(**{name: np.asarray(getattr(params, name), np.float64)[:count] for name in KEY_PARAMS})


def stack_keys(per_key: Sequence[EditValues]) -> EditValues:
    """Values of one key each (``(E,)``) stacked into ``(K, E)``."""
    return EditValues(**{name: np.stack([getattr(v, name) for v in per_key]) for name in KEY_PARAMS})


def edit_params(values: EditValues, pivot: Float[np.ndarray, " 3"]) -> EditParams:
    """``values`` as the model evaluates them (JAX's float dtype), every edit about the rig's ``pivot``
    with ``"pivot"`` projection (code 0)."""
    arrays = {name: getattr(values, name) for name in KEY_PARAMS}
    # a fitted edit never has a pivot of its own (nor light projection): an artist may give it one afterwards
    arrays["pivot"] = np.broadcast_to(np.asarray(pivot, np.float64), values.position.shape)
    arrays["projection"] = np.zeros(values.gain.shape)
    return as_params(arrays)


def rig_keys(values: EditValues, i: int, lights: Sequence[Float[np.ndarray, " 3"]], frames: Sequence[float | None]
             ) -> tuple[Key, ...]:
    """Edit ``i``'s keys as the rig file stores them: its values at key ``k`` stored at ``lights[k]``."""
    out = []
    for k, (light, frame) in enumerate(zip(lights, frames)):
        params = {name: (tuple(float(x) for x in getattr(values, name)[k, i]) if PARAMETER[name].width > 1
                         else float(getattr(values, name)[k, i])) for name in KEY_PARAMS}
        out.append(Key(light=tuple(float(x) for x in light), frame=frame, **params))
    return tuple(out)


def rig_edits(names: Sequence[str], values: EditValues, lights: Sequence[Float[np.ndarray, " 3"]],
              frames: Sequence[float | None]) -> tuple[Edit, ...]:
    """One ``rigs.Edit`` per fitted edit, named ``names[i]``, keyed at every key's light."""
    return tuple(Edit(name=name, keys=rig_keys(values, i, lights, frames)) for i, name in enumerate(names))


@dataclass(frozen=True)
class EditSet:
    """The free edits of a fit in progress: their values at every key, anchor directions and names.

    ``anchors[i]`` is edit ``i``'s unit direction from the pivot that its locator's two tangent numbers are
    measured about at every key (``fit._params``), so that its keys' numbers compare; ``names[i]`` the name
    the rig will give it. The three always change together (:meth:`select`, :meth:`joined`).
    """

    values: EditValues
    anchors: Float[np.ndarray, "E 3"]
    names: tuple[str, ...]

    @property
    def count(self) -> int:
        return len(self.names)

    def select(self, keep: Sequence[int]) -> EditSet:
        """The edits ``keep``, in that order."""
        return EditSet(self.values.select(keep), self.anchors[np.asarray(keep, dtype=np.int64)].reshape(-1, 3),
                       tuple(self.names[i] for i in keep))

    def joined(self, other: EditSet) -> EditSet:
        """These edits, then ``other``'s."""
        return EditSet(self.values.joined(other.values), np.concatenate([self.anchors, other.anchors]).reshape(-1, 3),
                       self.names + other.names)

    def with_values(self, values: EditValues) -> EditSet:
        """The same edits with new values (a solve's answer)."""
        return EditSet(values, self.anchors, self.names)


def new_names(taken: Sequence[str], count: int) -> list[str]:
    """``count`` names ``edit_NN`` that none of ``taken`` has (``fit._names`` gives the readable ones later)."""
    out: list[str] = []
    i = 0
    while len(out) < count:
        n = f"edit_{i:02d}"
        if n not in taken and n not in out:
            out.append(n)
        i += 1
    return out
