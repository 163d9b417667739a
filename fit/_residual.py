"""The least-squares residual of a whole rig (every key at once), and its Jacobian formed edit by edit.

The unknowns are the rig's stored keys: ``raw (K, E, P)``, key ``k``'s row
for edit ``i`` being the raw numbers of its parameters there (``fit._params``).
MODEL.md version 2's blend is exact at every key (``w_k(L_k) = 1``), so the
rig *as it plays* at key ``k``'s light is key ``k``'s stored values: what is
scored at each painting is what the DCC shows there.

Field at key ``k`` (MODEL.md): ``S_k = D₀ₖ + Σ_i a_i B_i(θ_ki)`` with ``D₀ₖ``
the base term plus every locked edit (constant during the solve) and
``a_i ∈ {0, 1}`` marking the active rows of a padded edit stack.

Residual, three parts:

- per key a squared hinge on the field (chosen over a sigmoid residual:
  docs/fitter.md, "The residual"). With ``y = +1`` where the painting is lit
  and ``−1`` where it is shadow, and a margin ``m`` annealed towards 0::

      r_A = w · relu(m − y (S − τ_s))

  and, with a highlight band, ``r_B = w · relu(m − (τ_h − S))`` for lit pixels
  and ``w · relu(m − (S − τ_h))`` for highlight pixels. ``w`` is the pixel's
  care weight divided by ``sqrt(N_k)`` so costs compare across keys and levels;
- a small ridge ``sqrt(reg) (θ − θ₀)`` that keeps directions no painting
  determines where they started;
- the coupling of neighbouring keys: for each pair ``(k, l)`` that MODEL.md's
  blend joins, ``sqrt(μ / Ω_kl) (f(θ_ki) − f(θ_li))`` per edit, with ``Ω_kl``
  the angle between the two lights (radians: closer keys are held closer) and
  ``f`` the parameters in the units of a typical change between two keys
  (``COUPLING_UNITS``). It is a discrete ``∫ |dθ/dL|² dL``: an edit changes as
  little as it can from key to key and stays the same edit, its rotation
  unwrapped. ``μ`` (``Anneal.couple``) is annealed with the margin.

- the in-between: at the light halfway between two neighbouring keys (the
  midpoint of their segment in MODEL.md's blend plane, where the blend gives
  each of them weight ½), the pixels both keys' paintings (of one camera)
  paint alike are a target too: a shape painted at both keys is kept between
  them; the pixels they paint differently are a weak target (a tenth of the
  weight), the tone the painted shapes morphed halfway give them
  (``fit._morph``). The rig there plays ``blend(θ_k, θ_l, ½)`` (scalars averaged,
  locators about the pivot, MODEL.md), so these rows depend on both keys.

The rig's cost is minimised block by block (``fit._solver``): key ``k``'s numbers
are solved with its neighbours' held, so a coupling row here is
``f(θ_ki) − t_q`` with the target ``t_q = f(θ_li)`` given (``Coupling.target``),
and an in-between row group blends key ``k``'s edit with the neighbour's
held values (``KeyData.partner``, ``KeyData.w_self``). A block is one key's
pixels plus its in-between pixels, with the edit-by-edit Jacobian, and a few
coupling rows; a sweep over the keys is one Gauss-Seidel pass of the coupled
least-squares problem.

Jacobian: at key ``k`` edit ``i``'s raw parameters touch only ``B_ki``, so
``∂S_k/∂θ_ki = a_i ∂B_i/∂θ_ki`` is formed by ``vmap`` over keys and edits of
``jacfwd`` of one edit's push (P × N forward evaluations per edit and key),
and handed to JAX through a ``custom_jvp``: ``jax.linearize`` (Optimistix's
``jac="fwd"``) then sees a block-diagonal linear map instead of
differentiating the whole sum E times. The coupling rows are a few hundred
scalars and go through plain autodiff.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from shadingrig.render import EditParams, edit_push
from shadingrig.rigs import HIGHLIGHT, LIT, SHADOW

from ._params import Scale, from_raw, height_from_raw, unpack_one, width

COUPLING_UNITS: dict[str, tuple[float, ...]] = {
    "position": (0.15, 0.15, 0.05),
    "gain": (0.5,),
    "size": (0.05,),
    "rotation": (0.35,),
    "bend": (0.2,),
    "bulge": (0.2,),
    "anisotropy": (0.2,),
    "sharpness": (0.2,),
    "radius": (0.2,),
    "normal_smoothing": (0.2,),
}
"""What counts as one unit of change between two keys: the locator's direction 0.15 rad (≈ 9°, the
two tangent numbers) and height 0.05 diagonals, gain 0.5, size 0.05 (π rad), rotation 0.35 rad
(20°), the warps, anisotropy, sharpness and normal smoothing 0.2, radius 0.2 in log units."""


class KeyData(NamedTuple):
    """Row groups of pixels, padded to one bucket size: leading axis ``G`` (keys, or a block's groups).

    ``label``: 0 shadow, 1 lit, 2 highlight (anything for padding);
    ``weight``: care weight, 0 for pixels not cared for and padding;
    ``partner``/``w_self``: the edits play ``blend(own, partner, w_self)`` at these pixels
    (``w_self = 1``: a key's own pixels; ½: halfway to a neighbour whose values are ``partner``).
    """

    p: Float[Array, "G N 3"]
    n: Float[Array, "G N 3"]
    label: Int[Array, "G N"]
    weight: Float[Array, "G N"]
    base: Float[Array, "G N"]
    light: Float[Array, "G 3"]
    up: Float[Array, "G 3"]
    forward: Float[Array, "G 3"]
    partner: EditParams  # (G, E)
    w_self: Float[Array, " G"]


class Fixed(NamedTuple):
    """What the solve does not move: per-key fixed parameters, active rows, anchors, scale, start."""

    params: EditParams  # leading axes (K, E)
    active: Float[Array, " E"]
    anchor: Float[Array, "E 3 3"]
    scale: Scale
    raw0: Float[Array, "K E P"]


class Coupling(NamedTuple):
    """Coupling rows: key ``a_q`` of the solve held towards features ``target_q`` with weight ``1 / Ω_q``
    (radians⁻¹; 0 for padding rows)."""

    a: Int[Array, " Q"]
    target: Float[Array, "Q E P"]
    weight: Float[Array, " Q"]


class Anneal(NamedTuple):
    """One stage of the annealing schedule (traced scalars: no recompile between stages)."""

    margin: Float[Array, ""]
    mask_softness: Float[Array, ""]
    reg: Float[Array, ""]
    tau_s: Float[Array, ""]
    tau_h: Float[Array, ""]
    couple: Float[Array, ""]


def blend_pair(own: EditParams, partner: EditParams, w) -> EditParams:
    """MODEL.md version 2's blend of two keys of one edit with weights ``(w, 1 − w)`` (JAX).

    Scalars are averaged; the locator about the pivot, distance and direction apart. ``w = 1``
    returns ``own`` exactly.
    """
    mix = lambda a, b: w * a + (1.0 - w) * b  # noqa: E731
    po = own.pivot
    ra = jnp.sqrt(jnp.sum((own.position - po) ** 2))
    rb = jnp.sqrt(jnp.sum((partner.position - po) ** 2))
    su = mix((own.position - po) / ra, (partner.position - po) / rb)
    nu = jnp.sqrt(jnp.sum(su * su))
    # opposite directions mix to ~0, where none is defined: the plain mix there, as rigs' blend_positions does
    polar = po + mix(ra, rb) * su / jnp.where(nu > 1e-6, nu, 1.0)
    pos = jnp.where(nu > 1e-6, polar, mix(own.position, partner.position))
    pos = jnp.where(w >= 1.0, own.position, pos)  # a key's own pixels see its own locator bit for bit
    fields = {f: mix(getattr(own, f), getattr(partner, f)) for f in EditParams._fields if f not in ("position", "pivot", "projection")}
    return EditParams(position=pos, pivot=own.pivot, projection=own.projection, **fields)


def _one_push(raw_i, fixed_i, anchor_i, partner_i, data_g: KeyData, free, scale, softness):
    e = blend_pair(unpack_one(raw_i, fixed_i, anchor_i, free, scale), partner_i, data_g.w_self)
    return edit_push(e, data_g.p, data_g.n, data_g.light, data_g.up, data_g.forward, softness)


def _edit_jacobian(raw_i, fixed_i, anchor_i, partner_i, data_g: KeyData, free, scale, softness) -> Float[Array, "N P"]:
    """``∂B_i/∂θ_i`` of one edit's push at every pixel of one row group (``P`` forward passes)."""
    return jax.jacfwd(lambda r: _one_push(r, fixed_i, anchor_i, partner_i, data_g, free, scale, softness))(raw_i)


def _pixel_weight(data_k: KeyData) -> Float[Array, " N"]:
    """The residual's pixel weight: care weight / √N, N the cared-for pixels (costs compare across keys, levels)."""
    n_real = jnp.maximum(jnp.sum(data_k.weight > 0), 1)  # padding (weight 0) does not count; an empty group is 1
    return data_k.weight / jnp.sqrt(n_real.astype(data_k.weight.dtype))


def make_pushes_sum(free: tuple[str, ...]):
    """``(raw, params, active, anchor, scale, data_g, softness) ↦ Σ_i a_i B_i`` over one row group,
    with the edit-by-edit Jacobian as its JVP."""

    def push(raw_i, fixed_i, anchor_i, partner_i, data, scale, softness):
        return _one_push(raw_i, fixed_i, anchor_i, partner_i, data, free, scale, softness)

    @jax.custom_jvp
    def pushes_sum(raw, params, active, anchor, scale, data, softness):
        b = jax.vmap(push, in_axes=(0, 0, 0, 0, None, None, None))(raw, params, anchor, data.partner, data, scale, softness)
        return jnp.sum(b * active[:, None], axis=0)

    @pushes_sum.defjvp
    def _jvp(primals, tangents):
        raw, params, active, anchor, scale, data, softness = primals
        draw = tangents[0]

        def one(raw_i, fixed_i, anchor_i, partner_i):
            return (_one_push(raw_i, fixed_i, anchor_i, partner_i, data, free, scale, softness),
                    _edit_jacobian(raw_i, fixed_i, anchor_i, partner_i, data, free, scale, softness))

        # one jacfwd per edit (P passes over N pixels) instead of JAX differentiating the E-edit sum E times;
        # jax.linearize then holds these (E, N, P) blocks, the linear map LM applies and transposes
        b, jac = jax.vmap(one)(raw, params, anchor, data.partner)  # (E, N), (E, N, P)
        out = jnp.sum(b * active[:, None], axis=0)
        tan = jnp.einsum("enp,ep->n", jac * active[:, None, None], draw)
        return out, tan

    return pushes_sum


def column_norms(raw: Float[Array, "1 E P"], fixed: Fixed, data: KeyData, softness, free: tuple[str, ...]) -> Float[Array, "1 E P"]:
    """``‖w ⊙ ∂S/∂θ_ij‖₂`` over a block's row groups, per edit and raw parameter: how strongly each raw
    number moves the field.

    ``w`` is the residual's pixel weight (care weight / √N per group). The solver divides each raw
    number by its norm (``fit._solve``), so that LM's damping ``λ I`` acts on numbers of like influence
    (Marquardt's scaling, fixed within a stage).
    """

    def per_group(data_g):
        jac = jax.vmap(lambda r, f, a, q: _edit_jacobian(r, f, a, q, data_g, free, fixed.scale, softness))(
            raw[0], _first(fixed.params), fixed.anchor, data_g.partner)
        w = _pixel_weight(data_g)
        return jnp.einsum("enp,n->ep", jac * jac, w * w)

    sq = jnp.sum(jax.vmap(per_group)(data), axis=0)
    return (jnp.sqrt(sq) * fixed.active[:, None])[None]


def _first(params: EditParams) -> EditParams:
    return EditParams(*(x[0] for x in params))


def coupling_features(raw: Float[Array, "... P"], free: tuple[str, ...], scale: Scale) -> Float[Array, "... P"]:
    """Each raw number as the parameter it sets, in ``COUPLING_UNITS`` (the coupling compares these).

    The locator's tangent numbers are kept (≈ radians about the anchor); its height (diagonals above the
    shell), the gain's magnitude, size, the warps, anisotropy, sharpness and normal smoothing are taken to
    their values (``from_raw``, under the fit's ranges in ``scale``: a unit of gain is 0.5 of gain whatever
    the artist's ``gain_range``); rotation (radians) and radius (log) are their raw numbers.
    """
    cols, i = [], 0
    for name in free:
        w = width(name)
        r = raw[..., i : i + w]
        units = jnp.asarray(COUPLING_UNITS[name], raw.dtype)
        if name == "position":
            v = jnp.concatenate([r[..., :2], height_from_raw(r[..., 2:3], scale)], axis=-1)
        elif name in ("gain", "size", "anisotropy", "sharpness", "normal_smoothing", "bend", "bulge"):
            v = from_raw(name, r, scale)
        else:
            v = r
        cols.append(v / units)
        i += w
    return jnp.concatenate(cols, axis=-1)


def coupling_residual(raw: Float[Array, "K E P"], active: Float[Array, " E"], coupling: Coupling, couple,
                      free: tuple[str, ...], scale: Scale) -> Float[Array, " QEP"]:
    """``sqrt(μ w_q) (f(θ_a) − t_q)`` for every coupling row ``q`` and active edit."""
    f = coupling_features(raw, free, scale)  # (K, E, P)
    diff = f[coupling.a] - coupling.target  # (Q, E, P)
    row_weight = jnp.sqrt(couple * coupling.weight)[:, None, None] * active[None, :, None]
    return (row_weight * diff).reshape(-1)


def group_residual(raw_k, params_k, data_k: KeyData, fixed: Fixed, anneal: Anneal, pushes_sum, three_tones: bool):
    """The hinge rows of one row group (see the module docstring)."""
    s = data_k.base + pushes_sum(raw_k, params_k, fixed.active, fixed.anchor, fixed.scale, data_k, anneal.mask_softness)
    m = anneal.margin
    y = jnp.where(data_k.label == SHADOW, -1.0, 1.0)
    w = _pixel_weight(data_k)
    r_a = jnp.where(data_k.label == HIGHLIGHT, 0.0, w * jax.nn.relu(m - y * (s - anneal.tau_s)))
    parts = [r_a]
    if three_tones:
        r_b = jnp.where(
            data_k.label == LIT,
            w * jax.nn.relu(m - (anneal.tau_h - s)),
            jnp.where(data_k.label == HIGHLIGHT, w * jax.nn.relu(m - (s - anneal.tau_h)), 0.0),
        )
        parts.append(r_b)
    return jnp.concatenate(parts)


def residual(raw: Float[Array, "1 E P"], fixed: Fixed, data: KeyData, anneal: Anneal, coupling: Coupling, pushes_sum,
             three_tones: bool, free: tuple[str, ...]):
    """The residual vector of one key's block: the hinge rows of its row groups, its ridge, its coupling rows."""
    own = _first(fixed.params)
    hinge = jax.vmap(lambda d: group_residual(raw[0], own, d, fixed, anneal, pushes_sum, three_tones))(data)
    ridge = jnp.sqrt(anneal.reg) * (raw[0] - fixed.raw0[0]) * fixed.active[:, None]
    return jnp.concatenate([hinge.reshape(-1), ridge.reshape(-1), coupling_residual(raw, fixed.active, coupling, anneal.couple, free, fixed.scale)])


def field_of(raw, fixed: Fixed, data: KeyData, pushes_sum, softness=0.0) -> Float[Array, "K N"]:
    """The field ``S_k`` at every key's pixels (``raw (K, E, P)``, ``data`` of ``K`` keys' own groups)."""
    return jax.vmap(
        lambda r, p, d: d.base + pushes_sum(r, p, fixed.active, fixed.anchor, fixed.scale, d, softness)
    )(raw, fixed.params, data)


def block_field(raw, fixed: Fixed, data: KeyData, pushes_sum, softness=0.0) -> Float[Array, "G N"]:
    """The field of one key's block (``raw (1, E, P)``) at each of its row groups' pixels."""
    own = _first(fixed.params)
    return jax.vmap(lambda d: d.base + pushes_sum(raw[0], own, fixed.active, fixed.anchor, fixed.scale, d, softness))(data)
