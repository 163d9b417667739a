"""The one table of an edit key's parameters (MODEL.md, "Parameters of an edit"): name, default, range, unit, DCC names.

Every place that lists an edit's parameters reads it from here: the rig data model (``Key``'s defaults),
the schema checks (ranges, and a test that compares ``rigs/schema/rig.schema.json`` with this table),
the fitter's packing, the report, and the exporters (attribute names in USD and Maya, array names in
OSL; the Blender add-on, which imports nothing of shadingrig, gets the table written into its source at
export time).

A range is ``low ≤ x ≤ high``, with ``low_open``/``high_open`` making an end strict (``size`` ∈ (0, 1]).
``position`` is a point (three numbers, mesh units, rig space) with no default: every key gives it.
``radius`` has no fixed default either: it defaults to the mesh's bounding-box diagonal
(:data:`MESH_DEFAULT`).
"""

from __future__ import annotations

from dataclasses import dataclass

from ._limits import COORD_MAX

MESH_DEFAULT = "mesh bounding-box diagonal"
"""``Parameter.default_text`` of a parameter whose default comes from the mesh (``radius``)."""


@dataclass(frozen=True)
class Parameter:
    """One per-key parameter of an edit.

    **Fields:**

    - ``name``: its name in rig files and MODEL.md (``normal_smoothing``).
    - ``width``: numbers it takes (3 for ``position``, else 1).
    - ``default``: the value a key that omits it takes, or ``None`` (``position``: required;
      ``radius``: the mesh's bounding-box diagonal).
    - ``low``, ``high``, ``low_open``, ``high_open``: the range MODEL.md allows.
    - ``unit``: what one unit is (``"mesh units"``, ``"degrees"``, ``"π rad"``, ``""`` for unitless).
    - ``attribute``: the camelCase name DCC attributes use (USD ``shadingRig:<attribute>``, Maya
      locator attributes): ``normalSmoothing``.
    - ``label``: a short title for UIs and reports (``"normal smoothing"``).
    - ``doc``: one line on what it does.
    - ``symbol``: the unit's sign in a column heading (``"°"``, ``"×π rad"``); ``""`` where it has none
      (unitless, and mesh units, whose size only the mesh knows).
    - ``fmt``: the ``format`` spec a report writes one of its numbers with (``".3f"``; ``"+.3f"`` shows
      the gain's sign, which says light or shadow).
    """

    name: str
    width: int
    default: float | None
    low: float
    high: float
    low_open: bool
    high_open: bool
    unit: str
    attribute: str
    label: str
    doc: str
    symbol: str = ""
    fmt: str = ".3f"

    @property
    def heading(self) -> str:
        """A column heading: the label and the unit's sign, ``"rotation (°)"``, ``"gain"``."""
        return f"{self.label} ({self.symbol})" if self.symbol else self.label

    @property
    def range_text(self) -> str:
        """The range as the rig schema's messages and MODEL.md's table write it: ``(0, 1]``, ``[-4, 4]``.

        The unit follows where a reader could take another: ``rotation``'s degrees (not radians) and
        ``position``'s mesh units (a point: the range is per coordinate), ``[-1e6, 1e6] (degrees)``. Sizes
        in π rad and radii read as MODEL.md's table has them, the interval alone (``radius``: ``(0, 1e6]``).
        """
        text = f"{'(' if self.low_open else '['}{_num(self.low)}, {_num(self.high)}{')' if self.high_open else ']'}"
        return f"{text} ({self.unit})" if self.unit == "degrees" or self.width > 1 else text

    @property
    def default_text(self) -> str:
        """The default as a user reads it: a number, ``"required"`` or :data:`MESH_DEFAULT`."""
        if self.default is not None:
            return _num(self.default)
        return "required" if self.name == "position" else MESH_DEFAULT

    def contains(self, x: float) -> bool:
        """Whether the number ``x`` lies in the range (NaN never does)."""
        above = x > self.low if self.low_open else x >= self.low
        below = x < self.high if self.high_open else x <= self.high
        return bool(above and below)


def _num(x: float) -> str:
    """``4.0`` → ``"4"``, ``1e6`` → ``"1e6"``, ``0.98`` → ``"0.98"``: short, exact for the table's numbers."""
    if x == int(x) and abs(x) < 1e5:
        return str(int(x))
    text = f"{x:g}".replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")
    return text


PARAMETERS: tuple[Parameter, ...] = (
    Parameter("position", 3, None, -COORD_MAX, COORD_MAX, False, False, "mesh units", "position", "position",
              "The edit locator p_e, rig space."),
    Parameter("gain", 1, 1.0, -4.0, 4.0, False, False, "", "gain", "gain",
              "Signed strength: > 0 adds light, < 0 adds shadow.", fmt="+.3f"),
    Parameter("size", 1, 0.1, 0.0, 1.0, True, False, "π rad", "size", "size",
              "Angular scale in units of pi radians.", symbol="×π rad"),
    Parameter("rotation", 1, 0.0, -COORD_MAX, COORD_MAX, False, False, "degrees", "rotation", "rotation",
              "Spin of the shape about its axis, degrees.", symbol="°", fmt=".1f"),
    Parameter("bend", 1, 0.0, -1.0, 1.0, False, False, "", "bend", "bend",
              "Warp w_y: bends the shape sideways."),
    Parameter("bulge", 1, 0.0, -1.0, 1.0, False, False, "", "bulge", "bulge",
              "Warp w_x: swells one side of the shape."),
    Parameter("anisotropy", 1, 0.0, 0.0, 0.98, False, False, "", "anisotropy", "anisotropy",
              "Elongation; lambda = 1 - anisotropy."),
    Parameter("sharpness", 1, 0.0, 0.0, 1.0, False, False, "", "sharpness", "sharpness",
              "0 round (Gaussian), 1 pointed."),
    Parameter("radius", 1, None, 0.0, COORD_MAX, True, False, "mesh units", "radius", "radius",
              "Distance falloff from the locator, mesh units; default the mesh's bounding-box diagonal.", fmt=".3g"),
    Parameter("normal_smoothing", 1, 0.5, 0.0, 1.0, False, False, "", "normalSmoothing", "normal smoothing",
              "Pulls the normal towards the pivot sphere.", fmt=".2f"),
)
"""Every per-key parameter of an edit, in rig-file order (MODEL.md's table without ``pivot``)."""

PARAMETER: dict[str, Parameter] = {p.name: p for p in PARAMETERS}
""":data:`PARAMETERS` by name."""

KEY_PARAMS: tuple[str, ...] = tuple(p.name for p in PARAMETERS)
"""The per-key parameters' names, in file order."""

KEY_SCALARS: tuple[str, ...] = tuple(p.name for p in PARAMETERS if p.width == 1)
"""The per-key scalar parameters (all but ``position``), in file order."""

KEY_DEFAULTS: dict[str, float] = {p.name: p.default for p in PARAMETERS if p.default is not None}
"""MODEL.md's defaults; ``radius`` defaults to the mesh's bounding-box diagonal, ``position`` is required."""
