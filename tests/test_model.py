"""The JAX model against MODEL.md: hand-computed values, a float64 NumPy re-implementation, gradients."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _support import random_scalars
from shadingrig.rigs import PARAMETERS
from shadingrig.render import EditParams, edit_push, field, tones
from shadingrig.render.internal import soft_tones

UP = np.array([0.0, 1.0, 0.0])
FWD = np.array([0.0, 0.0, 1.0])


# --------------------------------------------------------------- reference
def ref_frame(e: dict, L: np.ndarray, up=UP, fwd=FWD) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """MODEL.md "One edit", step 1: the edit's frame ``(x, y, z)``, z from the pivot (or along the light)."""
    pe, po = np.asarray(e["position"], float), np.asarray(e["pivot"], float)
    z = L if e["projection"] == 1 else (pe - po) / np.linalg.norm(pe - po)
    a = fwd if abs(up @ z) > 0.999 else up
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    return x, np.cross(z, x), z


def ref_push(e: dict, p: np.ndarray, n: np.ndarray, L: np.ndarray, up=UP, fwd=FWD) -> np.ndarray:
    """MODEL.md "One edit", written again in float64 NumPy, point by point."""
    out = np.zeros(len(p))
    pe, po = np.asarray(e["position"], float), np.asarray(e["pivot"], float)
    x, y, z = ref_frame(e, L, up, fwd)
    for i in range(len(p)):
        v = pe - p[i]
        if np.linalg.norm(v) == 0:
            continue
        d = v / np.linalg.norm(v)
        dx, dy, dz = d @ x, d @ y, d @ z
        r = math.hypot(dx, dy)
        if r < 1e-12 and dz < 0:
            continue
        theta = math.atan2(r, dz)
        k = 1.0 if r < 1e-12 else theta / r
        q = np.array([dx, dy]) * k / (math.pi * e["size"])
        ang = math.radians(e["rotation"])
        R = lambda t: np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
        qr = R(ang) @ q
        w = np.array([e["bulge"], e["bend"]])
        t = 10.0 * (w @ qr)
        uw, vw = w + R(t) @ (qr - w)
        M = 1.0 if abs(t) < math.pi / 2 else 0.0
        lam = 1.0 - e["anisotropy"]
        I = math.exp(-lam * uw**2 - abs(vw) ** (2 - e["sharpness"]) / lam)
        rho = e["radius"]
        c = min(max((rho - np.linalg.norm(p[i] - pe)) / (rho / 4), 0.0), 1.0)
        omega = c * c * (3 - 2 * c)
        sd = p[i] - po
        if np.linalg.norm(sd) == 0:
            mix = n[i]
        else:
            mix = (1 - e["normal_smoothing"]) * n[i] + e["normal_smoothing"] * sd / np.linalg.norm(sd)
        if np.linalg.norm(mix) == 0:
            gamma = 0.0
        else:
            gamma = max((mix / np.linalg.norm(mix)) @ d, 0.0)
        out[i] = e["gain"] * M * omega * gamma * I
    return out


def ref_hemisphere_t(e: dict, p: np.ndarray, L: np.ndarray) -> np.ndarray:
    """The warp argument ``t`` per point (to stay away from the mask's step)."""
    pe = np.asarray(e["position"], float)
    x, y, z = ref_frame(e, L)
    d = pe - p
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    dx, dy, dz = d @ x, d @ y, d @ z
    r = np.hypot(dx, dy)
    k = np.where(r < 1e-12, 1.0, np.arctan2(r, dz) / np.maximum(r, 1e-300))
    q = np.stack([dx, dy], 1) * k[:, None] / (math.pi * e["size"])
    ang = math.radians(e["rotation"])
    qr = q @ np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]]).T
    return 10.0 * (qr @ np.array([e["bulge"], e["bend"]]))


def edit(**kw) -> dict:
    e = dict(
        position=[0.0, 0.0, 2.0], pivot=[0.0, 0.0, 0.0], gain=1.0, size=0.25, rotation=0.0, bend=0.0, bulge=0.0,
        anisotropy=0.0, sharpness=0.0, radius=100.0, normal_smoothing=0.0, projection=0,
    )
    e.update(kw)
    return e


def jparams(e: dict) -> EditParams:
    return EditParams(**{k: jnp.asarray(e[k], dtype=jnp.result_type(float)) for k in EditParams._fields})


def push(e: dict, p, n, L=(0.0, 0.0, 1.0), soft=0.0) -> np.ndarray:
    dt = jnp.result_type(float)
    return np.asarray(
        edit_push(jparams(e), jnp.asarray(p, dt), jnp.asarray(n, dt), jnp.asarray(L, dt), jnp.asarray(UP, dt), jnp.asarray(FWD, dt), soft)
    )


def point_at_angle(theta: float, phi: float = 0.0, pe=(0.0, 0.0, 2.0)) -> tuple[np.ndarray, np.ndarray]:
    """A point one unit from the locator whose direction to it makes angle θ with z, azimuth φ in the frame,
    and its normal facing the locator (γ = 1 with k_n = 0)."""
    d = np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)])
    return (np.asarray(pe) - d)[None], d[None]


# --------------------------------------------------------- hand-computed
def test_centre_gives_the_gain():
    p, n = np.array([[0.0, 0.0, 1.0]]), np.array([[0.0, 0.0, 1.0]])
    assert push(edit(gain=-2.5), p, n)[0] == pytest.approx(-2.5, abs=1e-6)


def test_x_axis_is_gaussian_in_u():
    # θ = π/8, σ = 0.25 → q = (0.5, 0); I = exp(−λ q²)
    p, n = point_at_angle(math.pi / 8)
    assert push(edit(), p, n)[0] == pytest.approx(math.exp(-0.25), rel=1e-5)
    assert push(edit(anisotropy=0.5), p, n)[0] == pytest.approx(math.exp(-0.5 * 0.25), rel=1e-5)


def test_y_axis_sharpness_zero_and_one():
    # along y: I = exp(−|v|^(2−s) / λ), v = 0.5
    p, n = point_at_angle(math.pi / 8, math.pi / 2)
    assert push(edit(sharpness=0.0), p, n)[0] == pytest.approx(math.exp(-0.25), rel=1e-5)
    assert push(edit(sharpness=1.0), p, n)[0] == pytest.approx(math.exp(-0.5), rel=1e-5)
    assert push(edit(sharpness=1.0, anisotropy=0.5), p, n)[0] == pytest.approx(math.exp(-1.0), rel=1e-5)


def test_rotation_by_90_degrees_swaps_the_axes():
    # a point on the x axis, rotated by 90°, reads as the y axis: with α = 0.5, exp(−v²/λ)
    p, n = point_at_angle(math.pi / 8)
    got = push(edit(rotation=90.0, anisotropy=0.5), p, n)[0]
    assert got == pytest.approx(math.exp(-0.25 / 0.5), rel=1e-5)
    p2, n2 = point_at_angle(math.pi / 8, math.pi / 2)
    assert got == pytest.approx(push(edit(anisotropy=0.5), p2, n2)[0], rel=1e-5)


def test_bulge_warp_by_hand():
    # q' = (0.2, 0) (θ = π/20 at σ = 0.25), w = (0.1, 0): t = 0.2, (u, v) = w + R(0.2)(0.1, 0)
    p, n = point_at_angle(math.pi / 20)
    u = 0.1 + 0.1 * math.cos(0.2)
    v = 0.1 * math.sin(0.2)
    assert push(edit(bulge=0.1), p, n)[0] == pytest.approx(math.exp(-u * u - v * v), rel=1e-5)


def test_bend_warp_by_hand():
    # q' = (0, 0.2), w = (0, 0.1): t = 0.2, (u, v) = w + R(0.2)(0, 0.1)
    p, n = point_at_angle(math.pi / 20, math.pi / 2)
    u = -0.1 * math.sin(0.2)
    v = 0.1 + 0.1 * math.cos(0.2)
    assert push(edit(bend=0.1), p, n)[0] == pytest.approx(math.exp(-u * u - v * v), rel=1e-5)


def test_hemisphere_mask_cuts_where_the_warp_turns_past_a_right_angle():
    # bulge 1 with q' = (0.2, 0): t = 2 > π/2 → B = 0; q' = (0.1, 0): t = 1 → B > 0
    p, n = point_at_angle(math.pi / 20)
    assert push(edit(bulge=1.0), p, n)[0] == 0.0
    p, n = point_at_angle(math.pi / 40)
    assert push(edit(bulge=1.0), p, n)[0] > 0.1
    # the soft mask is a logistic of (π/2 − |t|) / T
    p, n = point_at_angle(math.pi / 20)
    soft = push(edit(bulge=1.0), p, n, soft=0.5)[0]
    u, v = 1 + math.cos(2.0) * (0.2 - 1.0), math.sin(2.0) * (0.2 - 1.0)
    assert soft == pytest.approx(math.exp(-u * u - v * v) / (1 + math.exp(-(math.pi / 2 - 2.0) / 0.5)), rel=1e-4)


def test_distance_falloff_is_a_smoothstep():
    # the point is 1 from the locator; ρ = 8/7 → (ρ − 1)/(ρ/4) = 0.5 → ω = 0.5
    p, n = np.array([[0.0, 0.0, 1.0]]), np.array([[0.0, 0.0, 1.0]])
    assert push(edit(radius=8.0 / 7.0), p, n)[0] == pytest.approx(0.5, rel=1e-5)
    assert push(edit(radius=1.0), p, n)[0] == 0.0


def test_normal_weight():
    p = np.array([[0.0, 0.0, 1.0]])
    # n at 53.13° from d: γ = n · d = 0.6 with no smoothing
    n = np.array([[0.8, 0.0, 0.6]])
    assert push(edit(), p, n)[0] == pytest.approx(0.6, rel=1e-5)
    # full smoothing: n' = normalize(p − p_o) = z, γ = 1
    assert push(edit(normal_smoothing=1.0), p, n)[0] == pytest.approx(1.0, rel=1e-5)
    # a normal facing away gives nothing
    assert push(edit(), p, -n)[0] == 0.0
    # half way: n' = normalize(0.5 n + 0.5 z)
    m = 0.5 * n[0] + 0.5 * np.array([0.0, 0.0, 1.0])
    assert push(edit(normal_smoothing=0.5), p, n)[0] == pytest.approx(m[2] / np.linalg.norm(m), rel=1e-5)


def test_light_projection_uses_the_light_as_axis():
    # projection "light" with L = +x: a point whose direction to the locator is +x is the centre
    e = edit(projection=1, position=[2.0, 0.0, 0.0])
    p, n = np.array([[1.0, 0.0, 0.0]]), np.array([[1.0, 0.0, 0.0]])
    assert push(e, p, n, L=(1.0, 0.0, 0.0))[0] == pytest.approx(1.0, rel=1e-5)
    # with L = +z the same point is a quarter turn off the axis: q = (π/2) / (π σ) = 2, I = exp(−4)
    assert push(e, p, n, L=(0.0, 0.0, 1.0))[0] == pytest.approx(math.exp(-4.0), rel=1e-5)


def test_frame_switches_to_forward_near_up():
    # a locator straight above its pivot: z ≈ up, the frame falls back to forward; values stay finite
    e = edit(position=[0.0, 2.0, 0.0], rotation=30.0, anisotropy=0.5)
    rng = np.random.default_rng(0)
    p = rng.normal(size=(64, 3))
    n = rng.normal(size=(64, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    got = push(e, p, n)
    want = ref_push(e, p, n, np.array([0.0, 0.0, 1.0]))
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_antipode_and_locator_itself_give_zero():
    e = edit()
    # the point exactly behind the locator as seen along -z: d = -z → B = 0
    p = np.array([[0.0, 0.0, 3.0], [0.0, 0.0, 2.0]])
    n = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    assert np.all(push(e, p, n) == 0.0)


# ------------------------------------------------------ random vs reference
WIDE_RANGES = {**{p.name: (p.low, p.high) for p in PARAMETERS if p.width == 1},
               "size": (0.05, 1.0), "rotation": (-360.0, 360.0), "radius": (0.5, 6.0)}
"""Where the random edits draw their scalars, wide, so the reference is checked across MODEL.md's ranges:
MODEL.md's whole range (the table's) for all but the size (from 0.05), the rotation (two turns) and the
radius (0.5 to 6 units; the locators lie about 1.5 out)."""


def random_edit(rng: np.random.Generator) -> dict:
    return edit(
        position=(rng.normal(size=3) * 1.5).tolist(),
        pivot=(rng.normal(size=3) * 0.2).tolist(),
        **random_scalars(rng, WIDE_RANGES),
        projection=int(rng.integers(0, 2)),
    )


@pytest.mark.parametrize("seed", range(6))
def test_random_edits_match_the_numpy_reference(seed):
    rng = np.random.default_rng(seed)
    e = random_edit(rng)
    L = rng.normal(size=3)
    L /= np.linalg.norm(L)
    p = rng.normal(size=(400, 3))
    n = rng.normal(size=(400, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    # keep away from the hemisphere mask's step, where float32 may fall on either side
    t = ref_hemisphere_t(e, p, L)
    keep = np.abs(np.abs(t) - math.pi / 2) > 1e-3
    got = push(e, p, n, L)[keep]
    want = ref_push(e, p[keep], n[keep], L)
    np.testing.assert_allclose(got, want, atol=1e-5 * max(1.0, abs(e["gain"])), rtol=1e-4)


def test_field_sums_edits_over_the_base_term_and_matches_in_float64():
    rng = np.random.default_rng(7)
    es = [random_edit(rng) for _ in range(4)]
    L = np.array([0.3, 0.6, 0.74])
    L /= np.linalg.norm(L)
    p = rng.normal(size=(300, 3))
    n = rng.normal(size=(300, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    want = n @ L + sum(ref_push(e, p, n, L) for e in es)
    with jax.enable_x64(True):
        stacked = EditParams(*[jnp.asarray(np.stack([np.asarray(e[f], float) for e in es])) for f in EditParams._fields])
        got = np.asarray(field(stacked, jnp.asarray(p), jnp.asarray(n), jnp.asarray(L), jnp.asarray(UP), jnp.asarray(FWD)))
        assert got.dtype == np.float64
    np.testing.assert_allclose(got, want, atol=1e-10)
    # float32 by default
    assert jnp.asarray(push(es[0], p, n, L)).dtype == jnp.float32


def test_cast_shadows_set_the_base_term_to_minus_one():
    p = np.zeros((3, 3))
    n = np.tile([0.0, 0.0, 1.0], (3, 1))
    empty = EditParams(*[jnp.zeros((0, 3) if f in ("position", "pivot") else (0,)) for f in EditParams._fields])
    s = field(empty, jnp.asarray(p), jnp.asarray(n), jnp.asarray([0.0, 0.0, 1.0]), jnp.asarray(UP), jnp.asarray(FWD),
              jnp.asarray([True, False, True]))
    np.testing.assert_allclose(np.asarray(s), [1.0, -1.0, 1.0])


def test_tones_codes():
    s = jnp.asarray([-0.5, 0.0, 0.2, 0.9, 0.9])
    ndv = jnp.asarray([1.0, 1.0, 1.0, 1.0, 0.05])
    mask = jnp.asarray([True, True, True, True, True])
    np.testing.assert_array_equal(np.asarray(tones(s, 0.0, 0.5, ndv, 0.1, mask)), [0, 0, 1, 2, 3])
    np.testing.assert_array_equal(np.asarray(tones(s, 0.0)), [0, 0, 1, 1, 1])
    np.testing.assert_array_equal(np.asarray(tones(s, 0.0, mask=jnp.asarray([False] * 5))), [-1] * 5)
    st = np.asarray(soft_tones(s, 0.0, 0.5, 0.01))
    np.testing.assert_allclose(st.sum(-1), 1.0, atol=1e-6)
    assert st[0].argmax() == 0 and st[2].argmax() == 1 and st[3].argmax() == 2


# ------------------------------------------------------------- gradients
PARAMS = ["position", "pivot", "gain", "size", "rotation", "bend", "bulge", "anisotropy", "sharpness", "radius",
          "normal_smoothing"]


@pytest.mark.parametrize("name", PARAMS)
def test_soft_gradients_match_finite_differences(name):
    """Every parameter's gradient of the soft model against central differences, in float64."""
    rng = np.random.default_rng(3)
    e = edit(position=[0.3, 0.4, 2.0], pivot=[0.05, -0.1, 0.0], gain=1.3, size=0.3, rotation=20.0, bend=0.15,
             bulge=-0.1, anisotropy=0.3, sharpness=0.4, radius=2.6, normal_smoothing=0.4)
    p = rng.normal(size=(200, 3)) * 0.6 + np.array([0.0, 0.0, 0.6])
    n = rng.normal(size=(200, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    L = np.array([0.0, 0.0, 1.0])
    with jax.enable_x64(True):
        base = jparams(e)
        pj, nj, Lj, uj, fj = (jnp.asarray(a) for a in (p, n, L, UP, FWD))
        w = jnp.asarray(rng.normal(size=200))

        def loss(v):
            ee = base._replace(**{name: v})
            return jnp.sum(w * edit_push(ee, pj, nj, Lj, uj, fj, 0.3))

        v0 = getattr(base, name)
        g = np.asarray(jax.grad(loss)(v0)).reshape(-1)
        flat = np.asarray(v0, float).reshape(-1)
        h = 1e-6
        fd = []
        for i in range(flat.size):
            up_, dn = flat.copy(), flat.copy()
            up_[i] += h
            dn[i] -= h
            fd.append((float(loss(jnp.asarray(up_.reshape(np.shape(v0))))) - float(loss(jnp.asarray(dn.reshape(np.shape(v0)))))) / (2 * h))
        np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-6)
        assert np.any(np.abs(g) > 1e-6), f"{name} has no effect on the soft model"


def test_no_nan_in_value_or_gradient_on_the_axis_at_the_antipode_and_the_locator():
    e = edit(sharpness=1.0, bend=0.2, bulge=0.1)
    pe = np.array(e["position"])
    # on the axis (θ = 0), at the antipode, on the locator itself, and on the pivot
    p = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 3.0], pe, [0.0, 0.0, 0.0], [1e-9, 0.0, 1.0]])
    n = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    for soft in (0.0, 0.3):
        vals = push(e, p, n, soft=soft)
        assert np.all(np.isfinite(vals))

        def total(params):
            dt = jnp.result_type(float)
            return jnp.sum(edit_push(params, jnp.asarray(p, dt), jnp.asarray(n, dt), jnp.asarray([0.0, 0.0, 1.0], dt),
                                     jnp.asarray(UP, dt), jnp.asarray(FWD, dt), soft))

        grads = jax.grad(total)(jparams(e))
        for f, g in zip(EditParams._fields, grads):
            assert np.all(np.isfinite(np.asarray(g))), f

        # gradient with respect to the points too (the G-buffer side)
        gp = jax.grad(lambda pp: jnp.sum(edit_push(jparams(e), pp, jnp.asarray(n, jnp.float32), jnp.asarray([0.0, 0.0, 1.0]),
                                                   jnp.asarray(UP), jnp.asarray(FWD), soft)))(jnp.asarray(p, jnp.float32))
        assert np.all(np.isfinite(np.asarray(gp)))

