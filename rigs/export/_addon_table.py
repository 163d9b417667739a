"""The Blender add-on's copy of the parameter table, generated into its source between two markers.

The add-on (``templates/shadingrig_blender.py``) runs inside Blender and imports nothing of shadingrig,
so it cannot read ``rigs/_parameters.py``. Instead the lines between :data:`BEGIN` and :data:`END`
are written from the tables (``PARAMETERS`` and ``rigs._rig.UNITS``) by :func:`table_block`: the
add-on's ``KEY_SCALARS``, ``KEY_DEFAULTS``, ``KEY_RANGES`` (slider bounds and tooltips) and ``UNITS``.
The exporter writes the add-on with the block regenerated (:func:`with_table_block`), and a test holds
the shipped template's block equal to what :func:`table_block` writes today, so the template stays a
working add-on on its own and cannot drift from the table.
"""

from __future__ import annotations

import json
from pathlib import Path

from .._parameters import KEY_DEFAULTS, KEY_SCALARS, PARAMETER
from .._rig import UNITS

BEGIN = (
    "# >>> parameters: generated from shadingrig's rigs/_parameters.py and rigs/_rig.py UNITS; do not edit.\n"
    "# The exporter rewrites this block; rigs/export/_addon_table.regenerate_template() rewrites it here.\n"
)
"""The first lines of the generated block in the add-on's source."""

END = "# <<< parameters\n"
"""The block's last line."""

OPEN_LOW_FLOOR: dict[str, float] = {"size": 1e-4, "radius": 1e-6}
"""The Blender slider's minimum for a parameter whose range is open at its low end (``size`` ∈ (0, 1],
``radius`` > 0): Blender's ``min`` is inclusive, so the slider stops a little above the end, where the
shading still has finite numbers (``1 / (π · size)``, ``1 / radius``). A rig file's own value below it is
kept as written; only dragging the slider stops there. The table has no field for it (a UI's choice, not
MODEL.md's), so it lives here."""


def _literal(x: float) -> str:
    """A float as a short Python literal: ``1.0``, ``0.98``, ``1e-4``, ``-1e6`` (the table's numbers, exact)."""
    x = float(x)
    if x != 0.0 and (abs(x) >= 1e5 or abs(x) < 1e-3):
        mantissa, exponent = f"{x:e}".split("e")
        mantissa = mantissa.rstrip("0").rstrip(".")
        text = f"{mantissa}e{int(exponent)}"
        assert float(text) == x, x  # the table's large and small numbers are round powers of ten
        return text
    return repr(x)


def slider_range(name: str) -> tuple[float, float]:
    """``(min, max)`` of the parameter's Blender slider: the table's range, an open low end raised to
    :data:`OPEN_LOW_FLOOR` (no parameter's range is open at its high end)."""
    p = PARAMETER[name]
    if p.high_open:  # pragma: no cover - a table change the add-on would need a ceiling for
        raise ValueError(f"{name}: the add-on's sliders need a closed high end; add a ceiling beside OPEN_LOW_FLOOR")
    low = OPEN_LOW_FLOOR[name] if p.low_open else p.low
    return low, p.high


def _tooltip(name: str) -> str:
    """The table's one-line doc as a Blender tooltip (Blender's are written without the final period)."""
    return PARAMETER[name].doc.rstrip(".")


def table_block() -> str:
    """The generated block, markers included: the add-on's constants from the tables, as Python source."""
    lines = [BEGIN, "\n", "KEY_SCALARS = (\n"]
    lines += [f"    {json.dumps(name)},\n" for name in KEY_SCALARS]
    lines += [
        ")\n",
        '"""A key\'s scalar parameters, in file order (MODEL.md\'s table without position and pivot)."""\n',
        "\n",
        "KEY_DEFAULTS = {\n",
    ]
    lines += [f"    {json.dumps(name)}: {_literal(value)},\n" for name, value in KEY_DEFAULTS.items()]
    lines += [
        "}\n",
        '"""MODEL.md\'s defaults; a key without a ``radius`` takes the mesh\'s bounding-box diagonal."""\n',
        "\n",
        "KEY_RANGES = {\n",
    ]
    for name in KEY_SCALARS:
        low, high = slider_range(name)
        lines.append(f"    {json.dumps(name)}: ({_literal(low)}, {_literal(high)}, {json.dumps(_tooltip(name))}),\n")
    units = ", ".join(f"{json.dumps(unit)}: {metres!r}" for unit, metres in UNITS.items())
    lines += [
        "}\n",
        '"""Per parameter: its slider\'s (min, max) and its tooltip (MODEL.md\'s range and doc)."""\n',
        "\n",
        f"UNITS = {{{units}}}\n",
        '"""A rig\'s ``units`` → metres per unit (shadingrig\'s ``rigs._rig.UNITS``): the scene\'s unit scale."""\n',
        "\n",
        END,
    ]
    return "".join(lines)


def with_table_block(source: str) -> str:
    """``source`` (the add-on's template) with its generated block replaced by :func:`table_block`'s.

    Raises ``ValueError`` where the template does not hold the two markers once each, in order.
    """
    start, end = source.find(BEGIN), source.find(END)
    if start < 0 or end < start or source.count(BEGIN) != 1 or source.count(END) != 1:
        raise ValueError("the add-on template must hold the '# >>> parameters' and '# <<< parameters' markers once each")
    return source[:start] + table_block() + source[end + len(END):]



def regenerate_template() -> Path:
    """Rewrite the shipped template's block from the tables (after a change to the table):
    ``python -c "from shadingrig.rigs.export._addon_table import regenerate_template as r; r()"``."""
    template = Path(__file__).with_name("templates") / "shadingrig_blender.py"
    template.write_text(with_table_block(template.read_text(encoding="utf-8")), encoding="utf-8")
    return template
