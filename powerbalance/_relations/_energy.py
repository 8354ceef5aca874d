"""Sum and difference energies of a pair and the difference phase (paper §3.2, §4)."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ._smooth import floored_sqrt

__all__ = ["admissible_product", "geometric_mean_energy", "difference_energy", "sum_energy", "cos_phase", "cos_phase_partials"]


def admissible_product(
    e_left: Float[Array, " p"], e_right: Float[Array, " p"], floor: Float[Array, " p"]
) -> Float[Array, " p"]:
    """EᵣEᵣ₊₁, kept above −e²/2 so that a round-off-negative energy (−1e-20 J from a solver's
    step) cannot take the square root of a negative number. For admissible states (E ≥ 0) the
    `where` takes its first branch, the identity, with its gradient."""
    x = e_left * e_right
    return jnp.where(x > -0.5 * floor * floor, x, -0.5 * floor * floor)


def geometric_mean_energy(
    e_left: Float[Array, " p"], e_right: Float[Array, " p"], floor: Float[Array, " p"]
) -> Float[Array, " p"]:
    """s = √(EᵣEᵣ₊₁) (J), floored at rest (``Regularisation.energy_floor``)."""
    return floored_sqrt(admissible_product(e_left, e_right, floor), floor)


def difference_energy(
    e_left: Float[Array, " p"], e_right: Float[Array, " p"], phase: Float[Array, " p"], floor: Float[Array, " p"]
) -> Float[Array, " p"]:
    """Eqs. (31b) and (63): Ê = (Eᵣ + Eᵣ₊₁)/2 − √(EᵣEᵣ₊₁) cos θ̂ (J).

    This is eq. (31b), Ê = (E/2)(1 − q cos θ̂) with E = Eᵣ + Eᵣ₊₁, taking q from the energies
    as eq. (63) does, q = 2√(EᵣEᵣ₊₁)/(Eᵣ + Eᵣ₊₁), so that eq. (63) is its exact inverse.
    Ê lies between (√Eᵣ − √Eᵣ₊₁)²/2 (in phase) and (√Eᵣ + √Eᵣ₊₁)²/2 (anti-phase).
    """
    return 0.5 * (e_left + e_right) - geometric_mean_energy(e_left, e_right, floor) * jnp.cos(phase)


def sum_energy(
    e_left: Float[Array, " p"], e_right: Float[Array, " p"], phase: Float[Array, " p"], floor: Float[Array, " p"]
) -> Float[Array, " p"]:
    """Eq. (31a): Ē = Eᵣ + Eᵣ₊₁ − Ê (J), the energy of the in-phase motion."""
    return e_left + e_right - difference_energy(e_left, e_right, phase, floor)


def cos_phase(
    e_left: Float[Array, " p"], e_right: Float[Array, " p"], e_hat: Float[Array, " p"], floor: Float[Array, " p"]
) -> Float[Array, " p"]:
    """Eq. (63): cos θ̂ = (Eᵣ + Eᵣ₊₁ − 2Ê)/(2√(EᵣEᵣ₊₁)); unbounded, not clipped.

    The denominator is √(EᵣEᵣ₊₁ + e²) so that it never vanishes; this is the inverse of
    :func:`difference_energy` up to terms of order e/√(EᵣEᵣ₊₁).
    """
    s = geometric_mean_energy(e_left, e_right, floor) + floor
    return (e_left + e_right - 2 * e_hat) / (2 * s)


def cos_phase_partials(
    e_left: Float[Array, " p"], e_right: Float[Array, " p"], e_hat: Float[Array, " p"], floor: Float[Array, " p"]
) -> tuple[Float[Array, " p"], Float[Array, " p"], Float[Array, " p"]]:
    """Eq. (65): the partial derivatives of cos θ̂ (eq. 63) in Eᵣ, Eᵣ₊₁ and Ê (1/J).

    ∂/∂Eᵣ = (Eᵣ − Eᵣ₊₁ + 2Ê)/(4Eᵣ√(EᵣEᵣ₊₁)), ∂/∂Eᵣ₊₁ likewise, ∂/∂Ê = −1/√(EᵣEᵣ₊₁); the
    energies in the denominators are floored so that a start from rest is defined.
    """
    s = geometric_mean_energy(e_left, e_right, floor) + floor
    d_left = (e_left - e_right + 2 * e_hat) / (4 * (e_left + floor) * s)
    d_right = (e_right - e_left + 2 * e_hat) / (4 * (e_right + floor) * s)
    return d_left, d_right, -1.0 / s
