"""Relations of a single oscillator (paper §2)."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ._pair import to_oscillators

__all__ = ["natural_frequency", "input_power", "free_dissipation", "internal_dissipation"]


def natural_frequency(mass: Float[Array, " n"], stiffness: Float[Array, " n"]) -> Float[Array, " n"]:
    """ωᵣ = √(kᵣ/mᵣ) (rad/s), the real part of the natural frequency."""
    return jnp.sqrt(stiffness / mass)


def input_power(
    mass: Float[Array, " n"],
    omega: Float[Array, " n"],
    psd: Float[Array, ""],
    band: Float[Array, " 2"],
) -> Float[Array, " n"]:
    """Eq. (2): Pᵣ = mᵣ G/4 for a natural frequency fᵣ = ωᵣ/2π inside the band [f_lo, f_hi] of
    the one-sided base-acceleration spectrum G ((m/s²)²/Hz), and zero outside it (notes, item 8).

    The band edge is a step in the *parameters* (a frequency that crosses it), never in the state.
    """
    f = omega / (2 * jnp.pi)
    inside = (f >= band[0]) & (f <= band[1])
    return jnp.where(inside, mass * psd / 4, 0.0)


def viscous_damping(
    mass: Float[Array, " n"], stiffness: Float[Array, " n"], loss_factor: Float[Array, " n"]
) -> Float[Array, " n"]:
    """cᵣ = ηᵣkᵣ/ωᵣ = ηᵣ√(kᵣmᵣ) (N s/m): the viscous damper that dissipates, at resonance, what
    the loss factor ηᵣ does (eq. 3a: ηωE per unit time). The direct simulator's dashpot and the
    second-moment model's."""
    return loss_factor * stiffness / natural_frequency(mass, stiffness)


def free_dissipation(
    loss_factor: Float[Array, " n"], omega: Float[Array, " n"], energy: Float[Array, " n"]
) -> Float[Array, " n"]:
    """Eq. (3a): Ḋᵣ = ηᵣ ωᵣ Eᵣ (W), the internal dissipation of an oscillator out of contact."""
    return loss_factor * omega * energy


def internal_dissipation(
    loss_factor: Float[Array, " n"],
    omega: Float[Array, " n"],
    energy: Float[Array, " n"],
    collision_energy: Float[Array, " n-1"],
    floor: Float[Array, " n-1"],
) -> Float[Array, " n"]:
    """Eq. (61) in the form that meets eq. (3a) at the onset (notes, item 4) (W):

    Ḋᵣ = ηᵣωᵣ (Eᵣ − Σ_pairs σᵣ T̂),  σᵣ = Eᵣ / (2(Eᵣ + E_other + e)),

    the sum over the one or two pairs of oscillator r. Out of contact (T̂ = 0) this is eq. (3a).
    In contact the part T̂ of each difference energy above the threshold no longer dissipates
    in the hysteresis of the oscillators (it goes to the collision); what remains is eq. (61)'s
    sum-motion term plus its threshold term πηŜ₀/2 per cycle, at the free cycle rate ω/2π, with
    eq. (60) taken as an identity. The share σᵣ is 1/4 for equal energies, as eq. (60) has it, and
    never more than oscillator r holds, so Ḋᵣ ≥ 0.
    """
    total = energy[:-1] + energy[1:] + floor
    relief = to_oscillators(energy[:-1] / (2 * total) * collision_energy, energy[1:] / (2 * total) * collision_energy)
    return loss_factor * omega * (energy - relief)
