"""Constants of a pair of neighbouring oscillators r and r+1 (paper §3.1)."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

__all__ = [
    "sum_mass",
    "difference_mass",
    "sum_stiffness",
    "difference_stiffness",
    "mass_ratio",
    "interaction_mass",
    "interaction_stiffness",
    "interaction_frequency",
    "interaction_loss_factor",
    "difference_frequency",
    "initial_phase",
    "to_oscillators",
]


def sum_mass(m: Float[Array, " n"]) -> Float[Array, " n-1"]:
    """Eq. (9a): m̄ᵣ = mᵣ + mᵣ₊₁."""
    return m[:-1] + m[1:]


def difference_mass(m: Float[Array, " n"]) -> Float[Array, " n-1"]:
    """Eq. (9a): m̂ᵣ = mᵣ − mᵣ₊₁."""
    return m[:-1] - m[1:]


def sum_stiffness(k: Float[Array, " n"]) -> Float[Array, " n-1"]:
    """Eq. (9b): k̄ᵣ = kᵣ + kᵣ₊₁."""
    return k[:-1] + k[1:]


def difference_stiffness(k: Float[Array, " n"]) -> Float[Array, " n-1"]:
    """Eq. (9b): k̂ᵣ = kᵣ − kᵣ₊₁."""
    return k[:-1] - k[1:]


def mass_ratio(m: Float[Array, " n"]) -> Float[Array, " n-1"]:
    """Eq. (9c): μᵣ = m̂ᵣ/m̄ᵣ, in (−1, 1); positive when oscillator r is the heavier."""
    return difference_mass(m) / sum_mass(m)


def interaction_mass(m: Float[Array, " n"]) -> Float[Array, " n-1"]:
    """Eq. (12a): m_iᵣ = mᵣmᵣ₊₁/(mᵣ + mᵣ₊₁), the reduced mass."""
    return m[:-1] * m[1:] / sum_mass(m)


def interaction_stiffness(k: Float[Array, " n"]) -> Float[Array, " n-1"]:
    """Eq. (12b): k_iᵣ = kᵣkᵣ₊₁/(kᵣ + kᵣ₊₁), the two springs in series."""
    return k[:-1] * k[1:] / sum_stiffness(k)


def interaction_frequency(m: Float[Array, " n"], k: Float[Array, " n"]) -> Float[Array, " n-1"]:
    """Eq. (12c): ω_iᵣ = √(k_iᵣ/m_iᵣ) (rad/s)."""
    return jnp.sqrt(interaction_stiffness(k) / interaction_mass(m))


def interaction_loss_factor(k: Float[Array, " n"], eta: Float[Array, " n"]) -> Float[Array, " n-1"]:
    """Loss factor η_iᵣ of the interaction stiffness (Appendix A's complex k_iᵣ).

    For two hysteretic springs in series the strain energy divides in the ratio of the
    compliances, so η_iᵣ = (ηᵣkᵣ₊₁ + ηᵣ₊₁kᵣ)/(kᵣ + kᵣ₊₁) to first order in the loss factors. It
    is ηᵣ when both oscillators share a loss factor, as eq. (61) writes it.
    """
    return (eta[:-1] * k[1:] + eta[1:] * k[:-1]) / sum_stiffness(k)


def difference_frequency(omega: Float[Array, " n"]) -> Float[Array, " n-1"]:
    """Eq. (33): ω̂ᵣ = ωᵣ − ωᵣ₊₁, the drift rate of the difference phase (rad/s)."""
    return omega[:-1] - omega[1:]


def initial_phase(
    omega: Float[Array, " n"], gap: Float[Array, " n-1"], wave_speed: Float[Array, ""]
) -> Float[Array, " n-1"]:
    """Eq. (66) as read in the notes: θ̂₀ᵣ = ωᵣΔᵣ/c, the wave's travel time across the gap
    times the frequency (the printed ωᵣc/Δᵣ is not a phase dimensionally)."""
    return omega[:-1] * gap / wave_speed


def to_oscillators(on_left: Float[Array, " n-1"], on_right: Float[Array, " n-1"]) -> Float[Array, " n"]:
    """Per-oscillator sums of per-pair terms: oscillator r receives ``on_left[r]`` from pair r (of
    which it is the left member) and ``on_right[r-1]`` from pair r−1."""
    zero = jnp.zeros(1, dtype=on_left.dtype)
    return jnp.concatenate([on_left, zero]) + jnp.concatenate([zero, on_right])
