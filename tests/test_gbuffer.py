"""G-buffers: each backend on its own (fixture ``backend``), and the two against each other."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from shadingrig.render import Camera, GBuffer, _mitsuba, gbuffer, mesh_from_arrays
from shadingrig.rigs import ShadingRigError

# One triangle, v0 = origin, v1 on +x, v2 on +y, seen from +z, with distinct vertex normals.
TRI_V = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
TRI_N = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, -1.0, 1.0]]) / np.array([[1.0], [np.sqrt(2)], [np.sqrt(2)]])


def _triangle():
    return mesh_from_arrays(TRI_V, np.array([[0, 1, 2]]), normals=TRI_N, name="triangle")


def _check_layout(g: GBuffer, cam: Camera) -> None:
    h, w = cam.height, cam.width
    assert (g.width, g.height) == (w, h)
    for a, shape, dtype in [
        (g.position, (h, w, 3), np.float32),
        (g.normal, (h, w, 3), np.float32),
        (g.view, (h, w, 3), np.float32),
        (g.barycentric, (h, w, 3), np.float32),
        (g.mask, (h, w), np.bool_),
        (g.face, (h, w), np.int32),
    ]:
        assert a.shape == shape and a.dtype == dtype
    off = ~g.mask
    assert not g.position[off].any() and not g.normal[off].any() and not g.view[off].any()
    assert np.all(g.face[off] == -1) and np.all(g.face[g.mask] >= 0)
    np.testing.assert_allclose(np.linalg.norm(g.normal[g.mask], axis=-1), 1, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(g.view[g.mask], axis=-1), 1, atol=1e-5)
    np.testing.assert_allclose(g.barycentric[g.mask].sum(-1), 1, atol=1e-5)


def test_single_triangle_interpolates_vertex_normals(backend):
    """Normals and positions come from the hit's barycentrics, b0 on v0, b1 on v1, b2 on v2."""
    cam = Camera(position=(0.25, 0.25, 2.0), target=(0.25, 0.25, 0.0), width=64, height=64,
                 projection="orthographic", ortho_height=1.0)
    g = gbuffer(_triangle(), cam, backend)
    _check_layout(g, cam)
    o, _ = cam.rays()
    inside = (o[..., 0] > 0.01) & (o[..., 1] > 0.01) & (o[..., 0] + o[..., 1] < 0.99)
    assert g.mask[inside].all() and not g.mask[(o[..., 0] < -0.01) | (o[..., 1] < -0.01)].any()
    m = g.mask
    b1, b2 = o[..., 0][m], o[..., 1][m]  # on this triangle, (x, y) = (b1, b2)
    b = np.stack([1 - b1 - b2, b1, b2], axis=-1)
    np.testing.assert_allclose(g.barycentric[m], b, atol=1e-5)
    expected = b @ TRI_N
    expected /= np.linalg.norm(expected, axis=-1, keepdims=True)
    np.testing.assert_allclose(g.normal[m], expected, atol=1e-5)
    np.testing.assert_allclose(g.position[m], np.stack([b1, b2, 0 * b1], -1), atol=1e-5)
    np.testing.assert_allclose(g.view[m], np.tile([0, 0, 1.0], (m.sum(), 1)), atol=1e-6)


def test_mitsuba_barycentric_convention():
    """Mitsuba: prim_uv, and si.uv for a mesh without texcoords, are (b1, b2)."""
    import mitsuba as mi

    _mitsuba.variant()
    mesh = _triangle()
    scene = _mitsuba._scene(mesh, mi.variant())
    pts = np.array([[0.2, 0.3], [0.6, 0.1], [0.05, 0.9]])
    o = np.column_stack([pts, np.ones(3)]) - mesh.centre
    d = np.tile([0.0, 0.0, -1.0], (3, 1))
    if mi.variant() == _mitsuba.SCALAR_VARIANT:  # pragma: no cover - only without libLLVM
        pytest.skip("the vectorised variant is not available")
    ray = _mitsuba._rays(mi, o, d)
    pi = scene.ray_intersect_preliminary(ray)
    si = scene.ray_intersect(ray)
    np.testing.assert_allclose(np.array(pi.prim_uv).T, pts, atol=1e-6)
    np.testing.assert_allclose(np.array(si.uv).T, pts, atol=1e-6)
    np.testing.assert_allclose(np.array(si.t), 1.0, atol=1e-6)


def test_back_faces_keep_their_normal(backend):
    cam = Camera(position=(0.25, 0.25, -2.0), target=(0.25, 0.25, 0.0), width=16, height=16,
                 projection="orthographic", ortho_height=0.3)
    g = gbuffer(_triangle(), cam, backend)
    assert g.mask.all()
    assert np.all(g.normal[..., 2] > 0)  # facing away from this camera, kept raw
    assert np.all(g.view[..., 2] < 0)


def test_bundled_meshes(backend, spot, suzanne):
    for mesh in (spot, suzanne):
        cam = Camera.framing(mesh, 48, 40, direction=(0.3, 0.2, 1.0))
        g = gbuffer(mesh, cam, backend, light=[0.4, 0.8, 0.3])
        _check_layout(g, cam)
        assert 0.05 < g.coverage < 0.9 and g.backend == backend
        assert g.visible.dtype == np.bool_ and not g.visible[~g.mask].any()
        assert 0.3 < g.visible[g.mask].mean() < 1.0
        np.testing.assert_allclose(g.light, np.array([0.4, 0.8, 0.3]) / np.linalg.norm([0.4, 0.8, 0.3]))
        # perspective: v = normalize(camera − p)
        v = np.asarray(cam.position) - g.position[g.mask]
        np.testing.assert_allclose(g.view[g.mask], v / np.linalg.norm(v, axis=-1, keepdims=True), atol=1e-5)


def test_visibility_from_the_camera_and_from_behind(backend, spot):
    """Lit from the camera, everything seen is lit; lit from behind, nearly nothing is."""
    cam = Camera.framing(spot, 64, 64, direction=(0.2, 0.3, 1.0), projection="orthographic")
    towards_camera = -cam.frame()[2]
    front = gbuffer(spot, cam, backend, light=towards_camera)
    back = gbuffer(spot, cam, backend, light=-towards_camera)
    assert front.visible[front.mask].mean() > 0.995
    assert back.visible[back.mask].mean() < 0.02
    assert gbuffer(spot, cam, backend).visible is None


def test_light_as_angles(backend, spot):
    cam = Camera.framing(spot, 24, 24)
    g = gbuffer(spot, cam, backend, light={"azimuth": 90, "elevation": 0})
    np.testing.assert_allclose(g.light, [1, 0, 0], atol=1e-12)


def test_camera_that_misses_is_not_an_error(backend, spot):
    cam = Camera(position=(0, 0, 5), target=(0, 0, 10), width=16, height=8)  # looking away
    g = gbuffer(spot, cam, backend, light=[0, 1, 0])
    assert g.coverage == 0 and not g.mask.any() and not g.visible.any()
    _check_layout(g, cam)


def test_errors(spot):
    cam = Camera.framing(spot, 8, 8)
    with pytest.raises(ShadingRigError, match="unknown G-buffer backend 'optix'.*'mitsuba', 'embree'"):
        gbuffer(spot, cam, "optix")
    with pytest.raises(ShadingRigError, match="light"):
        gbuffer(spot, cam, light=[0, 0, 0])


@pytest.mark.parametrize("name", ["suzanne", "spot"])
def test_backends_agree(request, name):
    """Same camera (128²) through both backends: the numbers the report quotes."""
    mesh = request.getfixturevalue(name)
    cam = Camera.framing(mesh, 128, 128, direction=(0.4, 0.3, 1.0), margin=0.8)
    light = [-0.5, 0.6, 0.4]
    a = gbuffer(mesh, cam, "mitsuba", light=light)
    b = gbuffer(mesh, cam, "embree", light=light)
    assert a.coverage > 0.25
    assert (a.mask == b.mask).mean() >= 0.995
    both = a.mask & b.mask
    same_point = np.linalg.norm(a.position - b.position, axis=-1) < 1e-4 * mesh.diagonal
    assert same_point[both].mean() >= 0.999  # silhouette rays may pass a fold on one, hit it on the other
    assert np.abs(a.normal - b.normal).max(-1)[both & same_point].max() < 1e-3
    assert (a.visible == b.visible)[both].mean() >= 0.99


def test_mitsuba_scalar_fallback_warns_and_agrees(monkeypatch, spot):
    """Without libLLVM the backend warns and traces ray by ray with scalar_rgb."""
    import mitsuba as mi

    cam = Camera.framing(spot, 12, 10)
    fast = gbuffer(spot, cam, "mitsuba", light=[0, 1, 1])
    real_set_variant = mi.set_variant

    def no_llvm(*names):
        if _mitsuba.VECTOR_VARIANT in names:
            raise ImportError("libLLVM not found (simulated)")
        return real_set_variant(*names)

    with monkeypatch.context() as patch:
        patch.setattr(_mitsuba, "_chosen", [])
        patch.setattr(mi, "set_variant", no_llvm)
        with pytest.warns(RuntimeWarning, match="scalar_rgb"):
            slow = gbuffer(spot, cam, "mitsuba", light=[0, 1, 1])
        assert mi.variant() == _mitsuba.SCALAR_VARIANT
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = gbuffer(spot, cam, "mitsuba")  # back on the vectorised variant, silently
    assert mi.variant() == _mitsuba.VECTOR_VARIANT
    np.testing.assert_array_equal(slow.mask, fast.mask)
    np.testing.assert_array_equal(slow.visible, fast.visible)
    np.testing.assert_allclose(slow.normal, fast.normal, atol=1e-5)
    np.testing.assert_array_equal(again.mask, fast.mask)
