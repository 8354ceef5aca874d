"""Constants of a direct simulation of a scene: dampers, the free impact of the contact, the step."""

from __future__ import annotations

import math
from typing import Literal

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._relations import _oscillator as osc
from .._relations import _pair as pair
from .._relations._contact import contact_damping, contact_frequency
from .._scene import Scene

ContactLaw = Literal["no_tension", "viscoelastic_gap"]
Displacements = Literal["relative", "absolute"]
CONTACT_LAWS = ("no_tension", "viscoelastic_gap")
DISPLACEMENTS = ("relative", "absolute")


# -- constants of the scene ----------------------------------------------------------------------
def damping_coefficient(scene: Scene) -> Float[Array, " n"]:
    """cᵣ = ηᵣkᵣ/ωᵣ = ηᵣ√(kᵣmᵣ) (N s/m): the viscous damper that dissipates, at resonance, what
    the loss factor ηᵣ does (eq. 3a: ηωE per unit time)."""
    return osc.viscous_damping(scene.mass, scene.stiffness, scene.loss_factor)


def dashpot_restitution(zeta: Float[ArrayLike, " p"], contact_law: ContactLaw = "no_tension") -> Float[Array, " p"]:
    """Restitution ε = −δ̇_out/δ̇_in of a free impact of two masses through the Kelvin–Voigt
    contact, in closed form (the linear damped oscillator δ = (v/ω_d)e^{−ζωt} sin ω_d t, of
    stiffness k_c and reduced mass m_i, ω_d = ω√(1 − ζ²), for ζ < 1):

    - ``"viscoelastic_gap"`` (no cut): the half cycle ends at δ = 0, ω_d t = π, and
      ε = exp(−ζπ/√(1 − ζ²));
    - ``"no_tension"``: the force k_cδ + c_cδ̇ reaches zero at ω_d t* = π − 2 arcsin ζ, the
      velocity there is exactly −v e^{−ζωt*}, and the masses then part freely:
      ε = exp(−ζ(π − 2 arcsin ζ)/√(1 − ζ²)), larger.

    Compare the model's eq. (43), ε = exp(−(η/4) ω̂_i t_c), with the hysteretic 1/4 of (A.7):
    its strongest impact (t_c = π/ω̂_i) gives exp(−πη/4) (0.474 on the reference), while the
    dashpot gives 0.17 (viscoelastic_gap) and 0.30 (no_tension) there, a viscous dashpot
    dissipating at a half cycle twice the hysteretic quarter-cycle work ((A.6) against (A.7))
    and the contact here alone setting ζ (no interaction spring: a free impact).
    """
    zeta = jnp.asarray(zeta, dtype=float)
    root = jnp.sqrt(1 - zeta * zeta)
    if contact_law == "viscoelastic_gap":
        return jnp.exp(-zeta * jnp.pi / root)
    if contact_law == "no_tension":
        return jnp.exp(-zeta * (jnp.pi - 2 * jnp.arcsin(zeta)) / root)
    raise ValueError(f"contact_law: expected one of {CONTACT_LAWS}, got {contact_law!r}")


def dashpot_contact_time(
    zeta: Float[ArrayLike, " p"], omega: Float[ArrayLike, " p"], contact_law: ContactLaw = "no_tension"
) -> Float[Array, " p"]:
    """Duration (s) of the free impact of :func:`dashpot_restitution` while δ > 0, ω = √(k_c/m_i):
    π/ω_d without the cut; with it, the force acts for (π − 2 arcsin ζ)/ω_d and the masses, then
    force-free, close the remaining penetration in 2ζ/ω."""
    zeta = jnp.asarray(zeta, dtype=float)
    omega_d = omega * jnp.sqrt(1 - zeta * zeta)
    if contact_law == "viscoelastic_gap":
        return jnp.pi / omega_d
    if contact_law == "no_tension":
        return (jnp.pi - 2 * jnp.arcsin(zeta)) / omega_d + 2 * zeta / omega
    raise ValueError(f"contact_law: expected one of {CONTACT_LAWS}, got {contact_law!r}")


class _Row(eqx.Module):
    """The scene's arrays alone (no name, excitation or record), so that one compiled
    :func:`_row_constants` serves every scene of a row length."""

    mass: Array
    stiffness: Array
    loss_factor: Array
    gap: Array
    contact_stiffness: Array
    contact_loss_factor: Array
    wave_speed: Array


@eqx.filter_jit
def _row_constants(row: _Row) -> dict[str, Array]:
    from ._ground_motion import base_positions

    return {
        "natural_frequency": osc.natural_frequency(row.mass, row.stiffness),
        "contact_frequency": contact_frequency(row),
        "damping": damping_coefficient(row),
        "contact_damping": contact_damping(row),
        "reduced_mass": pair.interaction_mass(row.mass),
        "delay": base_positions(row.gap) / row.wave_speed,
    }


def row_constants(scene: Scene) -> dict[str, np.ndarray]:
    """The constants the direct simulation needs, as NumPy arrays, in one compiled call (one
    dispatch instead of a few hundred eager operations): ``natural_frequency`` ωᵣ, the
    ``contact_frequency`` ω̂_iᵣ of eq. (38a), the ``damping`` cᵣ and ``contact_damping`` c_cᵣ,
    the ``reduced_mass`` m_iᵣ and the wave's ``delay`` τᵣ at each base."""
    row = _Row(*(getattr(scene, f) for f in _Row.__dataclass_fields__))
    return {k: np.array(v) for k, v in _row_constants(row).items()}


def default_time_step(scene: Scene, constants: dict[str, np.ndarray] | None = None) -> float:
    """The largest step (s): 1/50 of the shortest contact period 2π/ω̂_i (eq. 38a), 1/50 of the
    shortest oscillator period 2π/ωᵣ, and 1/20 of 1/f_hi (a band edge of 0 is no limit).
    ``constants``: the scene's :func:`row_constants`, if known."""
    constants = row_constants(scene) if constants is None else constants
    limits = [2 * math.pi / float(np.max(constants["natural_frequency"])) / 50]
    if scene.n > 1:
        limits.append(2 * math.pi / float(np.max(constants["contact_frequency"])) / 50)
    f_hi = float(scene.band[1])
    if f_hi > 0:
        limits.append(1 / (20 * f_hi))
    return min(limits)


def onset_stiffness(scene: Scene, dt: float | Float[Array, ""]) -> Float[Array, " n-1"]:
    """k_sᵣ = m_iᵣ/dt² (N/m), the cap on the contact dashpot's force, min(c_c δ̇, k_s δ), that
    keeps the contact force continuous at the onset (module docstring)."""
    return onset_cap(pair.interaction_mass(scene.mass), dt)


def onset_cap(reduced_mass, dt):
    """k_s = m_i/dt² from the reduced mass (works on NumPy and JAX arrays alike)."""
    return reduced_mass / (dt * dt)


def time_grid(t1: float, dt_max: float, save_every: int) -> tuple[float, int]:
    """(dt, steps): the fewest steps, a multiple of ``save_every``, of length ≤ ``dt_max`` that
    end exactly at t1."""
    steps = save_every * math.ceil(t1 / (dt_max * save_every) - 1e-12)
    return t1 / steps, steps
