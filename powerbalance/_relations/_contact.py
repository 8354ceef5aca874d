"""The Kelvin–Voigt contact shared by the direct simulator and the second-moment model.

Contact r is a spring k_cᵣ with a dashpot c_cᵣ in parallel, cut at zero force (no tension). These
relations are written once: the direct simulator integrates the contact step by step, the
second-moment model (:mod:`powerbalance._models._moments`) uses its free impact in closed form.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from . import _collision as col
from . import _pair as pair

__all__ = [
    "contact_frequency",
    "contact_damping",
    "contact_damping_ratio",
    "kelvin_voigt_restitution",
]


def contact_frequency(scene) -> Float[Array, " n-1"]:
    """ω̂_iᵣ = ω_iᵣ√(1 + k_cᵣ/k_iᵣ) (rad/s), eq. (38a) with ω_i, k_i of eq. (12)."""
    k_i = pair.interaction_stiffness(scene.stiffness)
    omega_i = pair.interaction_frequency(scene.mass, scene.stiffness)
    return col.contact_frequency(omega_i, scene.contact_stiffness, k_i)


def contact_damping(scene) -> Float[Array, " n-1"]:
    """c_cᵣ = η_cᵣk_cᵣ/ω̂_iᵣ (N s/m), the contact loss factor as a dashpot matched at the
    contact frequency of eq. (38a)."""
    return scene.contact_loss_factor * scene.contact_stiffness / contact_frequency(scene)


def contact_damping_ratio(scene) -> Float[Array, " n-1"]:
    """ζᵣ = c_cᵣ/(2√(k_cᵣm_iᵣ)): the damping ratio of the contact alone on the reduced mass
    m_iᵣ of eq. (12a), which is what a free two-mass impact sees."""
    m_i = pair.interaction_mass(scene.mass)
    return contact_damping(scene) / (2 * jnp.sqrt(scene.contact_stiffness * m_i))


# Half-width of the interval around critical damping where the two closed forms are replaced by
# the straight line between their values at 1 ± _CRITICAL (both lose digits to cancellation at
# ζ = 1, the line is within 10⁻⁹ of either there, checked in tests/test_contact.py).
_CRITICAL = 1e-5


def _underdamped(zeta):
    return jnp.exp(-zeta * (jnp.pi - 2 * jnp.arcsin(zeta)) / jnp.sqrt(1 - zeta * zeta))


def _overdamped(zeta):
    q = jnp.sqrt(zeta * zeta - 1)
    ratio = (2 * zeta * (zeta + q) - 1) / (2 * zeta * (zeta - q) - 1)
    tau = jnp.log(ratio) / (2 * q)
    s1, s2 = -(zeta - q), -(zeta + q)
    return -(s1 * jnp.exp(s1 * tau) - s2 * jnp.exp(s2 * tau)) / (2 * q)


def kelvin_voigt_restitution(zeta: Float[ArrayLike, " p"], no_tension: bool = True) -> Float[Array, " p"]:
    """Restitution ε = −δ̇_out/δ̇_in of a free impact of two masses (reduced mass m_i) through the
    Kelvin–Voigt contact of damping ratio ζ, for every ζ ≥ 0, in closed form. In the time
    τ = ω t, ω = √(k_c/m_i), the penetration obeys δ'' + 2ζδ' + δ = 0 from δ = 0, δ' = 1.

    Without the cut the contact ends at δ = 0 (ζ < 1 only): ε = exp(−ζπ/√(1 − ζ²)). With the
    no-tension cut it ends where the force δ + 2ζδ' reaches zero and the masses part freely:

    - ζ < 1: at ω_d t* = π − 2 arcsin ζ, ε = exp(−ζ(π − 2 arcsin ζ)/√(1 − ζ²));
    - ζ > 1: with q = √(ζ² − 1), s₁,₂ = −ζ ± q, at τ* = ln R/(2q), R = (2ζ(ζ+q) − 1)/(2ζ(ζ−q) − 1),
      ε = −(s₁e^{s₁τ*} − s₂e^{s₂τ*})/(2q);
    - ζ = 1: both limits give e⁻² (a straight line between 1 ± 10⁻⁵ there).

    The underdamped branch is the direct simulator's dashpot_restitution; both branches are
    checked against an integration of the contact (``tests/test_contact.py``).
    """
    zeta = jnp.asarray(zeta, dtype=float)
    if not no_tension:
        return jnp.exp(-zeta * jnp.pi / jnp.sqrt(1 - zeta * zeta))
    lo, hi = 1 - _CRITICAL, 1 + _CRITICAL
    under = zeta < lo
    over = zeta > hi
    # Each branch sees only arguments where it is defined (the doubled `where` keeps gradients finite).
    e_under = _underdamped(jnp.where(under, zeta, 0.5))
    e_over = _overdamped(jnp.where(over, zeta, 2.0))
    a, b = _underdamped(jnp.asarray(lo)), _overdamped(jnp.asarray(hi))
    e_mid = a + (b - a) * (zeta - lo) / (hi - lo)
    return jnp.where(under, e_under, jnp.where(over, e_over, e_mid))
