"""Relations of a single oscillator (paper §2)."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

__all__ = ["natural_frequency", "input_power", "free_dissipation"]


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


def free_dissipation(
    loss_factor: Float[Array, " n"], omega: Float[Array, " n"], energy: Float[Array, " n"]
) -> Float[Array, " n"]:
    """Eq. (3a): Ḋᵣ = ηᵣ ωᵣ Eᵣ (W), the internal dissipation of an oscillator out of contact."""
    return loss_factor * omega * energy
