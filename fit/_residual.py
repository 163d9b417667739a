"""The least-squares residual of one key, and its Jacobian formed edit by edit.

Field (MODEL.md): ``S = D₀ + Σ_i a_i B_i(θ_i)`` with ``D₀`` the base term
plus every locked edit (constant during the solve) and ``a_i ∈ {0, 1}``
marking the active rows of a padded edit stack.

Residual: a squared hinge on the field itself (ARCHITECTURE.md measured it
against a sigmoid residual). With ``y = +1`` where the painting is lit and
``−1`` where it is shadow, and a margin ``m`` annealed towards 0::

    r_A = w · relu(m − y (S − τ_s))

and, with a highlight band, ``r_B = w · relu(m − (τ_h − S))`` for lit pixels
and ``w · relu(m − (S − τ_h))`` for highlight pixels. ``w`` is the pixel's
care weight divided by ``sqrt(N)`` so costs compare across pyramid levels.
A small ridge ``sqrt(reg) (θ − θ₀)`` keeps directions the painting does not
determine where they started.

Jacobian: edit ``i``'s raw parameters touch only ``B_i``, so
``∂S/∂θ_i = a_i ∂B_i/∂θ_i`` is formed by ``vmap`` over edits of ``jacfwd``
of one edit's push (P × N forward evaluations per edit), and handed to JAX
through a ``custom_jvp``: ``jax.linearize`` (Optimistix's ``jac="fwd"``)
then sees a linear map ``dθ ↦ Σ_i J_i dθ_i`` instead of differentiating
the whole sum E times.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from shadingrig.render._model import EditParams, edit_push

from ._params import Scale, unpack_one

SHADOW, LIT, HIGHLIGHT = 0, 1, 2


class KeyData(NamedTuple):
    """The pixels of one key (all its paintings), padded to a bucket size.

    ``label``: 0 shadow, 1 lit, 2 highlight (anything for padding);
    ``weight``: care weight, 0 for pixels not cared for and padding.
    """

    p: Float[Array, "N 3"]
    n: Float[Array, "N 3"]
    label: Int[Array, " N"]
    weight: Float[Array, " N"]
    base: Float[Array, " N"]
    light: Float[Array, "3"]
    up: Float[Array, "3"]
    forward: Float[Array, "3"]


class Fixed(NamedTuple):
    """What the solve does not move: fixed parameters, the active mask, the scale, the start."""

    params: EditParams
    active: Float[Array, " E"]
    scale: Scale
    raw0: Float[Array, "E P"]


class Anneal(NamedTuple):
    """One stage of the annealing schedule (traced scalars: no recompile between stages)."""

    margin: Float[Array, ""]
    mask_softness: Float[Array, ""]
    reg: Float[Array, ""]
    tau_s: Float[Array, ""]
    tau_h: Float[Array, ""]


def _one_push(raw_i, fixed_i, data: KeyData, free, scale, softness):
    e = unpack_one(raw_i, fixed_i, free, scale)
    return edit_push(e, data.p, data.n, data.light, data.up, data.forward, softness)


def _edit_jacobian(raw_i, fixed_i, data: KeyData, free, scale, softness) -> Float[Array, "N P"]:
    """``∂B_i/∂θ_i`` of one edit's push at every pixel (``P`` forward passes)."""
    return jax.jacfwd(lambda r: _one_push(r, fixed_i, data, free, scale, softness))(raw_i)


def _pixel_weight(data: KeyData) -> Float[Array, " N"]:
    """The residual's pixel weight: care weight / √N, N the cared-for pixels (costs compare across levels)."""
    n_real = jnp.maximum(jnp.sum(data.weight > 0), 1)
    return data.weight / jnp.sqrt(n_real.astype(data.weight.dtype))


def make_pushes_sum(free: tuple[str, ...]):
    """``(raw, fixed, data, softness) ↦ Σ_i a_i B_i`` with the edit-by-edit Jacobian as its JVP."""

    @jax.custom_jvp
    def pushes_sum(raw, fixed: Fixed, data: KeyData, softness):
        b = jax.vmap(_one_push, in_axes=(0, 0, None, None, None, None))(raw, fixed.params, data, free, fixed.scale, softness)
        return jnp.sum(b * fixed.active[:, None], axis=0)

    @pushes_sum.defjvp
    def _jvp(primals, tangents):
        raw, fixed, data, softness = primals
        draw = tangents[0]

        def one(raw_i, fixed_i):
            return (_one_push(raw_i, fixed_i, data, free, fixed.scale, softness),
                    _edit_jacobian(raw_i, fixed_i, data, free, fixed.scale, softness))

        b, jac = jax.vmap(one)(raw, fixed.params)  # (E, N), (E, N, P)
        a = fixed.active
        out = jnp.sum(b * a[:, None], axis=0)
        tan = jnp.einsum("enp,ep->n", jac * a[:, None, None], draw)
        return out, tan

    return pushes_sum


def column_norms(raw: Float[Array, "E P"], fixed: Fixed, data: KeyData, softness, free: tuple[str, ...]) -> Float[Array, "E P"]:
    """``‖w ⊙ ∂S/∂θ_ij‖₂`` per edit and raw parameter: how strongly each raw number moves the field.

    ``w`` is the residual's pixel weight (care weight / √N). The solver divides each raw number
    by its norm (``fit._solve``), so that LM's damping ``λ I`` acts on numbers of like influence
    (Marquardt's scaling, fixed within a stage).
    """
    jac = jax.vmap(lambda r, f: _edit_jacobian(r, f, data, free, fixed.scale, softness))(raw, fixed.params)  # (E, N, P)
    w = _pixel_weight(data)
    return jnp.sqrt(jnp.einsum("enp,n->ep", jac * jac, w * w)) * fixed.active[:, None]


def residual(raw: Float[Array, "E P"], fixed: Fixed, data: KeyData, anneal: Anneal, pushes_sum, three_tones: bool):
    """The residual vector of one key (see the module docstring)."""
    s = data.base + pushes_sum(raw, fixed, data, anneal.mask_softness)
    m = anneal.margin
    y = jnp.where(data.label == SHADOW, -1.0, 1.0)
    w = _pixel_weight(data)
    r_a = jnp.where(data.label == HIGHLIGHT, 0.0, w * jax.nn.relu(m - y * (s - anneal.tau_s)))
    parts = [r_a]
    if three_tones:
        r_b = jnp.where(
            data.label == LIT,
            w * jax.nn.relu(m - (anneal.tau_h - s)),
            jnp.where(data.label == HIGHLIGHT, w * jax.nn.relu(m - (s - anneal.tau_h)), 0.0),
        )
        parts.append(r_b)
    ridge = jnp.sqrt(anneal.reg) * (raw - fixed.raw0) * fixed.active[:, None]
    parts.append(ridge.reshape(-1))
    return jnp.concatenate(parts)


def field_of(raw, fixed: Fixed, data: KeyData, pushes_sum, softness=0.0) -> Float[Array, " N"]:
    """The field ``S`` of the current parameters at the key's pixels."""
    return data.base + pushes_sum(raw, fixed, data, softness)


def hard_labels(s: Float[Array, " N"], tau_s: float, tau_h: float | None) -> Int[Array, " N"]:
    """Tones of the field (0 shadow, 1 lit, 2 highlight), without outline."""
    t = jnp.where(s <= tau_s, SHADOW, LIT)
    if tau_h is not None:
        t = jnp.where(s > tau_h, HIGHLIGHT, t)
    return t


def wrong(s, data: KeyData, tau_s, tau_h) -> Bool[Array, " N"]:
    """Cared-for pixels whose hard tone differs from the painting."""
    return (hard_labels(s, tau_s, tau_h) != data.label) & (data.weight > 0)
