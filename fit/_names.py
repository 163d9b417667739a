"""Edit names a TD can read: the edit's tone and where it sits on the character.

A fitted edit is called ``<tone>_<place>``, e.g. ``shadow_upper_left_front``:

- **tone**: ``light`` (its gain adds light), ``shadow`` (it adds shadow) or
  ``highlight`` (it adds light and most of the pixels it changes become the
  highlight band), the sign of the gain taken at the key where ``|G|`` is
  largest (the fit keeps one sign per edit).
- **place**: the direction ``d`` from the rig's pivot to the edit's locator,
  ``d = normalize(Σ_k normalize(p_e,k − p_o))`` over its keys, read in the
  character's frame: ``u`` the rig's up axis (``+Y`` or ``+Z``), ``f`` its
  front (``+Z`` for a Y-up rig, ``−Y`` for a Z-up rig, ``rigs._lights.FORWARD_AXES``)
  and ``l = u × f`` the character's own left (``+X`` in both). Each of the
  three words is said when the direction leans that way by more than
  22.5° from the plane across it (``|d · axis| > sin 22.5° ≈ 0.383``):
  ``upper``/``lower``, then ``left``/``right`` (the character's, not the
  viewer's), then ``front``/``back``. A unit vector leans more than that on at
  least one axis, so a place has one to three words.

Locators sit on the ray from the pivot through the painted region they serve
(``fit._init``), so the place is where the painted region sits on the
character, coarsely. Names are unique per rig: a second ``shadow_upper_left_front``
is ``shadow_upper_left_front_2`` (edits numbered in rig order). Edits named by
the user (those of an ``--init`` rig, locked or not) keep their names and take
theirs first; a job's ``names`` map (``"fit": {"names": {old: new}}``) then
renames edits by the names the fit gave them.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence

import numpy as np
from jaxtyping import Float

from shadingrig.rigs import Edit, Rig
from shadingrig.rigs.internal import FORWARD_AXES, UP_AXES

LEAN = math.sin(math.radians(22.5))
"""A place word is said where ``|d · axis|`` exceeds this (the direction leans more than 22.5° towards the axis)."""

TONES = ("light", "shadow", "highlight")
"""The tone words of edit names."""


def character_axes(up: str) -> tuple[Float[np.ndarray, "3"], Float[np.ndarray, "3"], Float[np.ndarray, "3"]]:
    """``(up, left, front)`` unit axes of the character in rig space for the rig's ``up`` (``"Y"`` or ``"Z"``).

    ``left = up × front`` is the character's own left (the viewer's right when it faces the camera).
    """
    u = np.asarray(UP_AXES[up], np.float64)
    f = np.asarray(FORWARD_AXES[up], np.float64)
    return u, np.cross(u, f), f


def place_words(direction: Float[np.ndarray, "3"], up: str) -> tuple[str, ...]:
    """The place words of a direction from the pivot (see the module docstring), e.g. ``("upper", "left", "front")``."""
    d = np.asarray(direction, np.float64)
    n = float(np.linalg.norm(d))
    if not math.isfinite(n) or n == 0.0:
        return ("centre",)
    d = d / n
    words = []
    for axis, (pos, neg) in zip(character_axes(up), (("upper", "lower"), ("left", "right"), ("front", "back"))):
        c = float(d @ axis)
        if c > LEAN:
            words.append(pos)
        elif c < -LEAN:
            words.append(neg)
    return tuple(words) or ("centre",)


def edit_direction(edit: Edit, pivot: Sequence[float]) -> Float[np.ndarray, "3"]:
    """``normalize(Σ_k normalize(p_e,k − p_o))``: the edit's mean direction from its pivot over its keys (zero if none)."""
    po = np.asarray(edit.pivot_or(tuple(pivot)), np.float64)
    total = np.zeros(3)
    for k in edit.keys:
        v = np.asarray(k.position, np.float64) - po
        n = float(np.linalg.norm(v))
        if n > 0 and math.isfinite(n):
            total += v / n
    n = float(np.linalg.norm(total))
    return total / n if n > 0 else total


def gain_sign(edit: Edit) -> int:
    """The sign of the edit's gain at the key where ``|G|`` is largest (+1, −1, or 0 for no gain)."""
    if not edit.keys:
        return 0
    g = max((float(k.gain) for k in edit.keys), key=abs)
    return 1 if g > 0 else (-1 if g < 0 else 0)


def edit_tone(edit: Edit, highlight: bool = False) -> str:
    """``"shadow"`` for a negative gain, ``"highlight"`` where it adds light and ``highlight`` says most of its pixels
    become the highlight band, ``"light"`` otherwise."""
    s = gain_sign(edit)
    if s < 0:
        return "shadow"
    return "highlight" if highlight else "light"


def auto_name(edit: Edit, rig: Rig, highlight: bool = False) -> str:
    """``<tone>_<place>`` of one edit of ``rig`` (not yet made unique)."""
    return "_".join((edit_tone(edit, highlight),) + place_words(edit_direction(edit, rig.pivot), rig.up))


def _unique(base: str, taken: set[str]) -> str:
    if base not in taken:
        return base
    i = 2
    while f"{base}_{i}" in taken:
        i += 1
    return f"{base}_{i}"


def name_edits(
    rig: Rig,
    keep: Collection[str] = (),
    highlights: Collection[str] = (),
    names: Mapping[str, str] | None = None,
) -> tuple[Rig, dict[str, str], list[str]]:
    """Give every edit of ``rig`` whose name is not in ``keep`` its ``<tone>_<place>`` name, then apply ``names``.

    **Arguments:**

    - ``keep``: edit names that stay (an ``--init`` rig's); they are taken first.
    - ``highlights``: names (before renaming) of edits that make the highlight band.
    - ``names``: a job's ``names`` map, from the names this gives (or kept
      ones) to the user's. An entry whose target is already an edit's name
      (a rerun from the renamed rig) is quietly satisfied.

    **Returns:** ``(rig, {old name: new name} for every edit, warnings)``:
    a warning for each ``names`` entry that matches no edit and for one whose
    new name another edit has.
    """
    keep = set(keep)
    taken = {e.name for e in rig.edits if e.name in keep}
    given: dict[int, str] = {}
    for i, e in enumerate(rig.edits):
        if e.name in keep:
            given[i] = e.name
        else:
            given[i] = _unique(auto_name(e, rig, e.name in highlights), taken)
            taken.add(given[i])
    warnings: list[str] = []
    final = dict(given)
    for old, new in (names or {}).items():
        hits = [i for i, n in given.items() if n == old]
        if not hits:
            if new not in given.values():
                warnings.append(f"names: no edit is called {old!r} in this fit (its edits: "
                                f"{', '.join(given.values()) or 'none'}); {new!r} not given")
            continue
        if new != old and new in final.values():
            warnings.append(f"names: {old!r} not renamed {new!r}: another edit has that name")
            continue
        final[hits[0]] = new
    edits = tuple(e.replace(name=final[i]) for i, e in enumerate(rig.edits))
    mapping = {e.name: final[i] for i, e in enumerate(rig.edits)}
    return rig.replace(edits=edits), mapping, warnings


def lock_by_name(init: Rig | None, lock: Sequence[str], where: str = "--lock") -> Rig | None:
    """``init`` with the edits named in ``lock`` marked ``locked`` (their values kept by the fit, and saved locked).

    A name that no edit of ``init`` has, or a ``lock`` without an ``init`` rig, is a ``ShadingRigError`` that says
    which names there are. ``where`` names the option in the message (``--lock`` or the job's ``fit.lock``).
    """
    from shadingrig.rigs import ShadingRigError

    if not lock:
        return init
    if init is None:
        raise ShadingRigError(f"{where} {lock[0]}: locking an edit by name needs the rig it is in: give --init RIG")
    have = [e.name for e in init.edits]
    missing = [n for n in lock if n not in have]
    if missing:
        raise ShadingRigError(f"{where} {missing[0]}: the --init rig has no edit called that; its edits: "
                              f"{', '.join(have) or 'none'}")
    wanted = set(lock)
    return init.replace(edits=tuple(e.replace(locked=True) if e.name in wanted else e for e in init.edits))
