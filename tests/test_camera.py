"""Camera: pixel-centre rays, image orientation, projection, framing, and the dict form."""

from __future__ import annotations

import numpy as np
import pytest

from shadingrig.render import Camera
from shadingrig.rigs import ShadingRigError

PERSP = Camera(position=(1.0, 2.0, 5.0), target=(0.0, 0.5, 0.0), up=(0, 1, 0), fov=40, width=101, height=51)
ORTHO = Camera(
    position=(1.0, 2.0, 5.0), target=(0.0, 0.5, 0.0), width=101, height=51, projection="orthographic", ortho_height=3.0
)


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


@pytest.mark.parametrize("cam", [PERSP, ORTHO], ids=["perspective", "orthographic"])
def test_rays_shape_and_unit(cam):
    o, d = cam.rays()
    assert o.shape == d.shape == (51, 101, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1, atol=1e-12)


def test_centre_pixel_ray_points_at_target():
    o, d = PERSP.rays()
    np.testing.assert_allclose(o[25, 50], PERSP.position)
    np.testing.assert_allclose(d[25, 50], _unit(np.subtract(PERSP.target, PERSP.position)), atol=1e-12)
    oo, od = ORTHO.rays()
    np.testing.assert_allclose(oo[25, 50], ORTHO.position, atol=1e-12)


def test_pixel_0_0_is_top_left():
    right, up, forward = PERSP.frame()
    _, d = PERSP.rays()
    assert d[0, 0] @ up > 0 and d[0, 0] @ right < 0  # top left
    assert d[-1, -1] @ up < 0 and d[-1, -1] @ right > 0  # bottom right
    assert d[0, 50] @ up > d[1, 50] @ up  # rows go down
    np.testing.assert_allclose(right, _unit(np.cross(forward, PERSP.up)))


def test_vertical_fov_and_square_pixels():
    cam = Camera(position=(0, 0, 0), target=(0, 0, -1), fov=60, width=300, height=200)
    _, d = cam.rays()
    # top and bottom edges of the image span the vertical fov: the outer pixel centres
    # sit half a pixel inside
    half = np.tan(np.radians(30))
    assert d[0, 150, 1] / -d[0, 150, 2] == pytest.approx(half * (1 - 1 / 200))
    assert d[100, -1, 0] / -d[100, -1, 2] == pytest.approx(half * 1.5 * (1 - 1 / 300))


def test_orthographic_rays_are_parallel():
    o, d = ORTHO.rays()
    np.testing.assert_allclose(d, np.broadcast_to(d[0, 0], d.shape), atol=1e-15)
    _, up, forward = ORTHO.frame()
    np.testing.assert_allclose(d[0, 0], forward)
    # the outer pixel centres span the view height less one pixel
    assert (o[0, 50] - o[-1, 50]) @ up == pytest.approx(3.0 * (1 - 1 / 51))
    assert abs((o[0, 0] - o[-1, -1]) @ forward) < 1e-12  # all on the camera's plane


@pytest.mark.parametrize("cam", [PERSP, ORTHO], ids=["perspective", "orthographic"])
def test_project_inverts_rays(cam):
    o, d = cam.rays()
    t = np.random.default_rng(0).uniform(0.5, 10, size=o.shape[:2])
    points = o + t[..., None] * d
    xy, depth = cam.project(points)
    j, i = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
    np.testing.assert_allclose(xy[..., 0], j + 0.5, atol=1e-9)
    np.testing.assert_allclose(xy[..., 1], i + 0.5, atol=1e-9)
    np.testing.assert_allclose(depth, t * (d @ cam.frame()[2]), atol=1e-9)


def test_project_behind_perspective_camera_is_nan():
    xy, depth = PERSP.project(np.array([[1.0, 2.0, 10.0], list(PERSP.target)]))
    assert np.isnan(xy[0]).all() and depth[0] < 0
    np.testing.assert_allclose(xy[1], [50.5, 25.5])


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
@pytest.mark.parametrize("size", [(64, 64), (128, 48), (40, 90)])
def test_framing_sees_the_whole_mesh(spot, projection, size):
    for direction in [(0, 0, 1), (1, 0.5, -0.2), (0, 1, 0)]:
        cam = Camera.framing(spot, *size, direction=direction, projection=projection)
        xy, depth = cam.project(spot.vertices)
        assert np.all(depth > 0)
        assert xy[:, 0].min() > 0 and xy[:, 0].max() < size[0]
        assert xy[:, 1].min() > 0 and xy[:, 1].max() < size[1]
        assert (cam.width, cam.height) == size


def test_dict_round_trip_and_with_size():
    for cam in (PERSP, ORTHO):
        d = cam.to_dict()
        assert Camera.from_dict(d) == cam
        assert ("fov" in d) == (cam.projection == "perspective")
    small = PERSP.with_size(32, 16)
    assert (small.width, small.height, small.fov, small.position) == (32, 16, PERSP.fov, PERSP.position)
    cam = Camera.from_dict({"position": [0, 0, 3], "target": [0, 0, 0], "fov": 45, "width": 8, "height": 6})
    assert cam.up == (0.0, 1.0, 0.0) and cam.projection == "perspective"
    assert isinstance(cam.position, tuple) and isinstance(cam.fov, float)


GOOD = {"position": [0, 0, 3], "target": [0, 0, 0], "fov": 45, "width": 8, "height": 6}


@pytest.mark.parametrize(
    "change, words",
    [
        ({"position": None}, "missing 'position'"),
        ({"width": None}, "missing 'width'"),
        ({"fov": None}, "missing 'fov'"),
        ({"projection": "orthographic"}, "missing 'ortho_height'"),
        ({"fov": 0}, "fov"),
        ({"fov": 180}, "fov"),
        ({"fov": "wide"}, "fov"),
        ({"width": 0}, "width"),
        ({"height": 2.5}, "height"),
        ({"height": True}, "height"),
        ({"position": [0, 0]}, "position"),
        ({"target": [0, 0, float("nan")]}, "target"),
        ({"target": "origin"}, "target"),
        ({"target": [0, 0, 3]}, "same point"),
        ({"up": [0, 0, 1]}, "parallel"),
        ({"up": [0, 0, 0]}, "up"),
        ({"projection": "fisheye"}, "projection"),
        ({"projection": "orthographic", "ortho_height": -1}, "ortho_height"),
        ({"fvo": 30}, "unknown key"),
    ],
)
def test_from_dict_errors(change, words):
    d = {**GOOD, **change}
    d = {k: v for k, v in d.items() if v is not None}
    with pytest.raises(ShadingRigError) as e:
        Camera.from_dict(d, where="job.json: cameras[1]")
    assert str(e.value).startswith("job.json: cameras[1]") and words in str(e.value)


def test_from_dict_needs_a_mapping():
    with pytest.raises(ShadingRigError, match="must be an object"):
        Camera.from_dict([0, 0, 3])
