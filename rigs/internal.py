"""What the other layers of shadingrig (render, fit, batch, the CLI) use of ``rigs`` beyond its public names.

As with ``equinox.internal`` for optimistix: these are stable within one shadingrig version only, and
a user's script should not need them. Everything else outside ``rigs`` imports from
``shadingrig.rigs`` itself; no module outside ``rigs`` imports a ``rigs._module`` (the import contract
in pyproject.toml, checked by tests/test_house.py).
"""

from ._blend import blend_plan as blend_plan
from ._errors import why_not_a_file as why_not_a_file
from ._interp import linear_weights as linear_weights
from ._jsonfile import ODD_JSON as ODD_JSON, read_json as read_json
from ._lights import FORWARD_AXES as FORWARD_AXES, UP_AXES as UP_AXES
from ._lights import given_numbers as given_numbers, parse_light_arg as parse_light_arg
from ._limits import COORD_MAX as COORD_MAX, IMAGE_PIXELS_MAX as IMAGE_PIXELS_MAX, IMAGE_SIDE_MAX as IMAGE_SIDE_MAX
from ._limits import NAME_MAX as NAME_MAX
from ._schema import SAME_LIGHT_EPS as SAME_LIGHT_EPS, json_path as json_path
