"""One collision between oscillators r and r+1: threshold, contact, restitution, transfer, loss
(paper §3.2–§3.4 and Appendix A)."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

__all__ = [
    "threshold_energy",
    "impact_ratio_squared",
    "energy_ratio",
    "impact_strength_squared",
    "contact_frequency",
    "max_contact_time",
    "contact_time",
    "half_cycle_time",
    "combined_loss_factor",
    "restitution",
    "collision_loss",
    "energy_transfer",
    "contact_share",
]


def threshold_energy(k_i: Float[Array, " p"], gap: Float[Array, " p"]) -> Float[Array, " p"]:
    """Eq. (34) as read in the notes: Ŝ₀ᵣ = k_iᵣΔᵣ²/2 (J), the difference strain energy at which
    the difference displacement reaches the gap."""
    return 0.5 * k_i * gap * gap


def impact_ratio_squared(t_hat: Float[Array, " p"], s0: Float[Array, " p"]) -> Float[Array, " p"]:
    """Eqs. (35)–(36): βᵣ² = T̂ᵣ/Ŝ₀ᵣ with T̂ᵣ = Êᵣ − Ŝ₀ᵣ the collision energy."""
    return t_hat / s0


def energy_ratio(beta2: Float[Array, " p"]) -> Float[Array, " p"]:
    """Eq. (57): ⟨ΔT/ΔE⟩ = β²/(1 + β²), which is eq. (58)'s 1 − Ŝ₀/Ê; from 0 at onset to 1."""
    return beta2 / (1 + beta2)


def impact_strength_squared(
    beta2: Float[Array, " p"], k_c: Float[Array, " p"], k_i: Float[Array, " p"]
) -> Float[Array, " p"]:
    """Eq. (37) squared: β̂ᵣ² = βᵣ²(1 + k_cᵣ/k_iᵣ)."""
    return beta2 * (1 + k_c / k_i)


def contact_frequency(omega_i: Float[Array, " p"], k_c: Float[Array, " p"], k_i: Float[Array, " p"]) -> Float[Array, " p"]:
    """Eq. (38a): ω̂_iᵣ = ω_iᵣ√(1 + k_cᵣ/k_iᵣ) (rad/s), the interaction frequency in contact."""
    return omega_i * jnp.sqrt(1 + k_c / k_i)


def max_contact_time(omega_hat_i: Float[Array, " p"]) -> Float[Array, " p"]:
    """Eq. (38b): t̂_cᵣ = π/ω̂_iᵣ (s), the contact time of a strong impact."""
    return jnp.pi / omega_hat_i


_NEGLIGIBLE = 1e-200


def contact_time(t_c_max: Float[Array, " p"], beta_hat2: Float[Array, " p"]) -> Float[Array, " p"]:
    """Eq. (39): t_cᵣ = t̂_cᵣ √(1 − 1/√(1 + β̂ᵣ²)) (s).

    Written as √(x/(√(1+x)(1+√(1+x)))) with x = β̂², which is the same number without the
    cancellation of 1 − 1/√(1+x) at small x. Below the onset the collision energy, and so x,
    decays exponentially (``smooth_positive_part``) and √x with it. Below x = 10⁻²⁰⁰ (t_c below
    10⁻¹⁰⁰ t̂_c) the `where` returns its limit, 0, and keeps the gradient finite. The cut sits far
    above the subnormal range: compiled code flushes subnormals to zero, so a guard at x > 0 could
    pass a value that the square root then sees as 0, with an infinite derivative (measured: NaN
    Jacobian rows on a fuzz scene whose collision energy had decayed to 10⁻³¹⁰).
    """
    positive = beta_hat2 > _NEGLIGIBLE
    x = jnp.where(positive, beta_hat2, 1.0)
    root = jnp.sqrt(1 + x)
    return jnp.where(positive, t_c_max * jnp.sqrt(x / (root * (1 + root))), 0.0)


def half_cycle_time(
    omega_i: Float[Array, " p"], omega_hat_i: Float[Array, " p"], t_c: Float[Array, " p"]
) -> Float[Array, " p"]:
    """Eq. (41): tᵣ = (π/ω_iᵣ)(1 − t_cᵣ(ω̂_iᵣ − ω_iᵣ)/π) (s), the half cycle of the difference
    motion that holds one contact; between π/ω̂_iᵣ (t_c = t̂_c) and π/ω_iᵣ (no contact)."""
    return (jnp.pi - t_c * (omega_hat_i - omega_i)) / omega_i


def combined_loss_factor(
    eta_i: Float[Array, " p"], k_i: Float[Array, " p"], eta_c: Float[Array, " p"], k_c: Float[Array, " p"]
) -> Float[Array, " p"]:
    """Appendix A: η = (η_i k_i + η_c k_c)/(k_i + k_c), the loss factor of the contact spring in
    parallel with the interaction spring, both strained during contact."""
    return (eta_i * k_i + eta_c * k_c) / (k_i + k_c)


def restitution(
    eta: Float[Array, " p"], omega_hat_i: Float[Array, " p"], t_c: Float[Array, " p"]
) -> Float[Array, " p"]:
    """Eq. (43) with eq. (A.7): εᵣ = exp(−γ̂ᵣ t_cᵣ), γ̂ᵣ = (η/4) Re(ω̂_iᵣ) for hysteretic damping,
    η the combined loss factor (notes, item 7). ε → 1 at onset, where t_c → 0."""
    return jnp.exp(-0.25 * eta * omega_hat_i * t_c)


def collision_loss(t_hat: Float[Array, " p"], eps: Float[Array, " p"]) -> Float[Array, " p"]:
    """Eq. (49): D̂ᵣ = T̂ᵣ(1 − εᵣ²) (J), the energy lost in one collision."""
    return t_hat * (1 - eps * eps)


def energy_transfer(
    e_left: Float[Array, " p"],
    e_right: Float[Array, " p"],
    m_left: Float[Array, " p"],
    m_right: Float[Array, " p"],
    m_i: Float[Array, " p"],
    mu: Float[Array, " p"],
    beta2: Float[Array, " p"],
    t_hat: Float[Array, " p"],
    eps: Float[Array, " p"],
) -> Float[Array, " p"]:
    """Eq. (59), its bracket: the energy X passed from oscillator r to r+1 in one collision (J),

    X = (1 + ε)[m_i ⟨ΔT/ΔE⟩ (Eᵣ/mᵣ − Eᵣ₊₁/mᵣ₊₁) + μ T̂ (1 + ε)/2],

    so that oscillator r gains δEᵣ = −X − D̂/2 and oscillator r+1 gains δEᵣ₊₁ = X − D̂/2. The
    ratio 1 − Ŝ₀/Ê of eq. (59) is written as eq. (57)'s β²/(1 + β²), its equal, which stays
    finite at Ê = 0.
    """
    ratio = energy_ratio(beta2)
    return (1 + eps) * (m_i * ratio * (e_left / m_left - e_right / m_right) + 0.5 * mu * t_hat * (1 + eps))


def contact_share(
    eta_i: Float[Array, " p"], k_i: Float[Array, " p"], eta_c: Float[Array, " p"], k_c: Float[Array, " p"]
) -> Float[Array, " p"]:
    """Appendix A, eqs. (A.8)–(A.9): the share D̂_c/D̂ = η_c k_c/(η_i k_i + η_c k_c) of the collision
    loss taken in the contact; the rest, η_i k_i/(η_i k_i + η_c k_c), is taken inside the two
    oscillators (the form eq. 61 uses; the printed A.8–A.9 omit the combined loss factor that
    makes the two shares add to one). Defined as 1/2 when both loss factors vanish."""
    num_c = eta_c * k_c
    den = eta_i * k_i + num_c
    safe = den > 0
    # The `where` guards a 0/0 only (both loss factors zero, then D̂ = 0 and the share is moot).
    return jnp.where(safe, num_c / jnp.where(safe, den, 1.0), 0.5)
