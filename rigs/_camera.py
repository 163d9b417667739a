"""Pinhole and orthographic cameras, their pixel rays, and projection back to pixels.

Conventions (MODEL.md, "Spaces and inputs"): one ray through each pixel
centre; pixel ``(row i, column j)`` has its centre at image coordinates
``(x, y) = (j + ½, i + ½)``; row 0 is the TOP of the image and ``x`` grows to
the right. The camera frame, from ``position`` ``c``, ``target`` ``t`` and
``up`` ``a``::

    f = normalize(t − c)            forward
    r = normalize(f × a)            right
    u = r × f                       true up

For a pixel centre, with ``W`` and ``H`` the image size,
``s = (2 (j + ½) / W − 1) · W / H`` and ``q = 1 − 2 (i + ½) / H`` (both in
units of half the image height):

- perspective: origin ``c``, direction ``normalize(f + tan(fov/2) (s r + q u))``;
- orthographic: origin ``c + (ortho_height / 2) (s r + q u)``, direction ``f``.

Orthographic rays start on the camera's plane, so geometry behind ``c`` is
not seen: put the camera outside the mesh.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal, Union

import numpy as np
from jaxtyping import Float

from ._errors import ShadingRigError
from ._lights import given_numbers
from ._limits import COORD_MAX, IMAGE_PIXELS_MAX, IMAGE_SIDE_MAX
from ._mesh import Mesh

Real = Union[float, int]
Vec3 = Union[Sequence[Real], np.ndarray]
"""Three numbers as given (list, tuple, array); a ``Camera`` stores them as a tuple of floats."""
Projection = Literal["perspective", "orthographic"]
PROJECTIONS: tuple[str, ...] = ("perspective", "orthographic")
_KEYS = ("position", "target", "up", "fov", "width", "height", "projection", "ortho_height")


def _vec3(value: Any, where: str) -> tuple[float, float, float]:
    v = given_numbers(value, where, "must be three numbers [x, y, z]", "must be three numbers [x, y, z]")
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ShadingRigError(f"{where} must be three finite numbers [x, y, z], got {value!r}")
    if np.any(np.abs(v) > COORD_MAX):
        raise ShadingRigError(f"{where} must be within ±{COORD_MAX:g} (mesh units) in every coordinate, got {value!r}")
    return (float(v[0]), float(v[1]), float(v[2]))


def _size(value: Any, where: str) -> int:
    if (isinstance(value, bool) or not isinstance(value, (int, np.integer, float))
            or (isinstance(value, float) and not math.isfinite(value)) or value != int(value) or value < 1):
        raise ShadingRigError(f"{where} must be a positive whole number of pixels, got {value!r}")
    if value > IMAGE_SIDE_MAX:
        raise ShadingRigError(f"{where} is {value!r} pixels: at most {IMAGE_SIDE_MAX} (render larger images in tiles or in the DCC)")
    return int(value)


def _positive(value: Any, where: str, upper: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ShadingRigError(f"{where} must be a number, got {value!r}")
    try:
        v = float(value)
    except OverflowError:
        v = math.inf
    if not (math.isfinite(v) and 0 < v < upper):
        bound = f"in (0, {upper:g})" if math.isfinite(upper) else "positive and finite"
        raise ShadingRigError(f"{where} must be {bound}, got {value!r}")
    return v


@dataclass(frozen=True)
class Camera:
    """A pinhole or orthographic camera in rig space.

    **Fields:** ``position``, ``target``, ``up`` (stored as tuples of three
    floats, mesh units; ``up`` need not
    be perpendicular to the view, only not parallel to it); ``fov`` vertical
    field of view in degrees, in (0, 180) (perspective); ``width``, ``height``
    in pixels; ``projection`` ``"perspective"`` or ``"orthographic"``;
    ``ortho_height`` the view's height in mesh units (orthographic; its
    ``fov`` is then ``None``, and a perspective camera's ``ortho_height`` is
    ignored).

    Constructing one checks every value and raises ``ShadingRigError``.
    """

    position: Vec3
    target: Vec3
    up: Vec3 = (0.0, 1.0, 0.0)
    fov: Real | None = 30.0
    width: int = 512
    height: int = 512
    projection: Projection = "perspective"
    ortho_height: Real | None = None

    def __post_init__(self) -> None:
        self._check("camera")

    def _check(self, where: str) -> None:
        set_ = object.__setattr__
        set_(self, "position", _vec3(self.position, f"{where}.position"))
        set_(self, "target", _vec3(self.target, f"{where}.target"))
        set_(self, "up", _vec3(self.up, f"{where}.up"))
        set_(self, "width", _size(self.width, f"{where}.width"))
        set_(self, "height", _size(self.height, f"{where}.height"))
        if self.width * self.height > IMAGE_PIXELS_MAX:
            raise ShadingRigError(f"{where}: {self.width} × {self.height} pixels is more than {IMAGE_PIXELS_MAX} in one image")
        if self.projection not in PROJECTIONS:
            raise ShadingRigError(
                f'{where}.projection must be "perspective" or "orthographic", got {self.projection!r}'
            )
        if self.projection == "perspective":
            if self.fov is None:
                raise ShadingRigError(f"{where}.fov (vertical field of view in degrees) is needed for a perspective camera")
            set_(self, "fov", _positive(self.fov, f"{where}.fov (degrees)", 180.0))
            set_(self, "ortho_height", None)
        else:
            if self.ortho_height is None:
                raise ShadingRigError(
                    f"{where}.ortho_height (view height in mesh units) is needed for an orthographic camera"
                )
            set_(self, "ortho_height", _positive(self.ortho_height, f"{where}.ortho_height", 2 * COORD_MAX))
            set_(self, "fov", None)  # an orthographic camera has no field of view
        forward = np.subtract(self.target, self.position)
        if np.linalg.norm(forward) == 0:
            raise ShadingRigError(f"{where}: position and target are the same point; move the target")
        f = forward / np.linalg.norm(forward)
        a = np.asarray(self.up)
        if np.linalg.norm(a) == 0 or np.linalg.norm(np.cross(f, a / np.linalg.norm(a))) < 1e-6:
            raise ShadingRigError(f"{where}.up must not be zero or parallel to the view direction, got {list(self.up)}")

    # ---- construction ---------------------------------------------------------------

    @classmethod
    def from_dict(cls, d: Any, where: str = "camera") -> Camera:
        """Read a camera from a JSON-like mapping.

        Keys: ``position``, ``target`` (required), ``width``, ``height``
        (required, pixels), ``up`` (default ``[0, 1, 0]``), ``projection``
        (default ``"perspective"``), ``fov`` (degrees, required for
        perspective), ``ortho_height`` (mesh units, required for orthographic).
        Messages name ``where`` (e.g. ``"job.json: cameras[0]"``).
        """
        if not isinstance(d, Mapping):
            raise ShadingRigError(f"{where} must be an object with keys {', '.join(_KEYS)}, got {d!r}")
        unknown = sorted(set(d) - set(_KEYS))
        if unknown:
            raise ShadingRigError(f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; valid keys: {', '.join(_KEYS)}")
        projection = d.get("projection", "perspective")
        if projection not in PROJECTIONS:
            raise ShadingRigError(f'{where}.projection must be "perspective" or "orthographic", got {projection!r}')
        required = ["position", "target", "width", "height"]
        required.append("fov" if projection == "perspective" else "ortho_height")
        missing = [k for k in required if k not in d]
        if missing:
            raise ShadingRigError(f"{where}: missing {', '.join(map(repr, missing))}")
        cam = cls.__new__(cls)
        for k, v in (
            ("position", d["position"]),
            ("target", d["target"]),
            ("up", d.get("up", (0.0, 1.0, 0.0))),
            ("fov", d.get("fov")),
            ("width", d["width"]),
            ("height", d["height"]),
            ("projection", projection),
            ("ortho_height", d.get("ortho_height")),
        ):
            object.__setattr__(cam, k, v)
        cam._check(where)
        return cam

    def to_dict(self) -> dict[str, Any]:
        """The camera as JSON-ready values; ``Camera.from_dict(c.to_dict()) == c``."""
        d: dict[str, Any] = {
            "position": list(self.position),
            "target": list(self.target),
            "up": list(self.up),
            "width": self.width,
            "height": self.height,
            "projection": self.projection,
        }
        if self.projection == "perspective":
            d["fov"] = self.fov
        else:
            d["ortho_height"] = self.ortho_height
        return d

    def with_size(self, width: int, height: int) -> Camera:
        """The same view at another image size (the vertical extent is kept)."""
        return replace(self, width=width, height=height)

    @classmethod
    def framing(
        cls,
        mesh: Mesh,
        width: int = 512,
        height: int = 512,
        direction: Vec3 = (0.0, 0.0, 1.0),
        fov: Real = 30.0,
        projection: Projection = "perspective",
        margin: Real = 1.05,
    ) -> Camera:
        """A camera that sees the whole mesh, looking at its bounding-box centre.

        The camera sits along ``direction`` (from the centre towards the
        camera) at the distance where the bounding sphere (radius half the
        diagonal, times ``margin``) fits the narrower of the two fields of
        view: ``distance = R / sin(φ/2)``, ``φ = min(fov, horizontal fov)``.
        Up is +Y, or −Z where ``direction`` is nearly ±Y. Orthographic:
        ``ortho_height = 2R · max(1, H / W)``, at the same distance.
        """
        d = np.asarray(_vec3(direction, "direction"))
        if np.linalg.norm(d) == 0:
            raise ShadingRigError("framing: direction must not be zero")
        d = d / np.linalg.norm(d)
        centre = mesh.centre
        radius = 0.5 * mesh.diagonal * margin
        half_v = math.radians(fov) / 2
        half_h = math.atan(math.tan(half_v) * width / height)
        distance = radius / math.sin(min(half_v, half_h))
        up = (0.0, 1.0, 0.0) if abs(d[1]) < 0.999 else (0.0, 0.0, -1.0)
        position = centre + distance * d
        common = dict(position=tuple(position), target=tuple(centre), up=up, width=width, height=height)
        if projection == "orthographic":
            return cls(**common, fov=None, projection="orthographic", ortho_height=2 * radius * max(1.0, height / width))
        return cls(**common, fov=fov)

    # ---- geometry -------------------------------------------------------------------

    def frame(self) -> tuple[Float[np.ndarray, "3"], Float[np.ndarray, "3"], Float[np.ndarray, "3"]]:
        """The camera's unit ``(right, up, forward)`` axes in rig space."""
        f = np.subtract(self.target, self.position)
        f = f / np.linalg.norm(f)
        r = np.cross(f, self.up)
        r = r / np.linalg.norm(r)
        return r, np.cross(r, f), f

    def _half_extent(self) -> float:
        """Half the image height on the plane at unit distance (perspective) or in mesh units (ortho)."""
        if self.projection == "perspective":
            return math.tan(math.radians(self.fov) / 2)
        return self.ortho_height / 2

    def rays(self) -> tuple[Float[np.ndarray, "H W 3"], Float[np.ndarray, "H W 3"]]:
        """One ray through each pixel centre (see the module doc for the formulas).

        **Returns:** ``(origins, directions)``, each ``(H, W, 3)`` float64 in
        rig space; directions are unit; row 0 is the top of the image.
        """
        w, h = self.width, self.height
        r, u, f = self.frame()
        k = self._half_extent()
        s = (2 * (np.arange(w) + 0.5) / w - 1) * (w / h) * k  # (W,)
        q = (1 - 2 * (np.arange(h) + 0.5) / h) * k  # (H,)
        offset = s[None, :, None] * r + q[:, None, None] * u  # (H, W, 3)
        c = np.asarray(self.position)
        if self.projection == "perspective":
            d = f + offset
            d = d / np.linalg.norm(d, axis=-1, keepdims=True)
            o = np.broadcast_to(c, d.shape).copy()
        else:
            o = c + offset
            d = np.broadcast_to(f, o.shape).copy()
        return o, d

    def project(
        self, points: Float[np.ndarray, "*batch 3"]
    ) -> tuple[Float[np.ndarray, "*batch 2"], Float[np.ndarray, "*batch"]]:
        """Image coordinates of rig-space points: the inverse of :meth:`rays`.

        With camera coordinates ``(X, Y, Z) = ((p − c)·r, (p − c)·u, (p − c)·f)``
        and ``k`` = ``tan(fov/2)`` (perspective, dividing ``X, Y`` by ``Z``) or
        ``ortho_height / 2``: ``x = (X / (k W/H) + 1) W / 2``,
        ``y = (1 − Y / k) H / 2``; pixel ``(i, j)``'s centre is ``(j + ½, i + ½)``.

        **Returns:** ``(xy, depth)``: ``xy (..., 2)`` float64 pixel coordinates
        ``(x right, y down)``, and ``depth (...)`` = ``Z`` in mesh units along the
        view direction. Perspective points with ``Z ≤ 0`` get ``xy = NaN``.
        """
        p = np.asarray(points, dtype=np.float64)
        r, u, f = self.frame()
        rel = p - np.asarray(self.position)
        x_c, y_c, z = rel @ r, rel @ u, rel @ f
        k = self._half_extent()
        if self.projection == "perspective":
            with np.errstate(divide="ignore", invalid="ignore"):
                ok = z > 0
                x_c = np.where(ok, x_c / np.where(ok, z, 1.0), np.nan)
                y_c = np.where(ok, y_c / np.where(ok, z, 1.0), np.nan)
        w, h = self.width, self.height
        x = (x_c / (k * w / h) + 1) * w / 2
        y = (1 - y_c / k) * h / 2
        return np.stack([x, y], axis=-1), np.asarray(z)
