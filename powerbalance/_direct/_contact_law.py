"""The Kelvin–Voigt contact force of each gap, and its loads on the oscillators."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ._constants import ContactLaw

def contact_force(
    delta: Float[Array, " p"],
    rate: Float[Array, " p"],
    stiffness: Float[Array, " p"],
    damping: Float[Array, " p"],
    cap: Float[Array, " p"],
    contact_law: ContactLaw,
) -> Float[Array, " p"]:
    """The force Fᵣ (N) in each contact, ≥ 0 pushing the pair apart: k_c δ + min(c_c δ̇, k_s δ)
    while δ > 0 (the cap k_s only at the onset, see the module docstring), cut at zero for
    ``"no_tension"``, and zero while δ ≤ 0."""
    force = stiffness * delta + jnp.minimum(damping * rate, cap * delta)
    if contact_law == "no_tension":
        force = jnp.maximum(force, 0.0)
    return jnp.where(delta > 0, force, 0.0)


def _pair_loads(force: Float[Array, " p"], n: int) -> Float[Array, "p n"]:
    """Row r: the load of contact r on the oscillators, −Fᵣ on r and +Fᵣ on r+1."""
    p = force.shape[0]
    return force[:, None] * (jnp.eye(p, n, k=1) - jnp.eye(p, n))
