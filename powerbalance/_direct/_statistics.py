"""Statistics of the contacts, accumulated step by step inside the time loop."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array

class ContactStatistics(eqx.Module):
    """Per contact r (arrays (..., n−1)), accumulated inside the time loop (no ragged lists).

    Contacts begin where δ crosses 0 upwards between two steps and end where it crosses back;
    the crossing time is interpolated linearly in δ, and the velocity there is extrapolated from
    the side out of contact (δ̇ₙ + δ̈ₙ s dt), so that it is the velocity of approach or parting.

    ``onsets``, ``late_onsets`` (after ``late_after``, the second half of the run) and
    ``completed`` (ended within the run) count contacts. Sums over onsets: ``impact_energy``
    (½m_iδ̇_in², the kinetic energy of the relative motion at onset). Sums over completed
    contacts: ``restitution`` (−δ̇_out/δ̇_in), ``impact_energy_completed``, ``parting_energy``
    (½m_iδ̇_out²), ``duration`` (s), ``energy_change_left`` and ``energy_change_right`` (the
    change of Eᵣ and of Eᵣ₊₁ from the last step before the onset to the first step after the
    end). ``collision_work`` W_c = ∫F dδ and ``contact_input_work`` W_ci = ∫F d(x_g,r − x_g,r₊₁)
    (trapezoidal, like every other book), and ``late_collision_work``, the part of W_c taken in
    steps after ``late_after`` (the steady half). The rest is the state of contacts in progress.
    """

    closed: Array
    onset_time: Array
    onset_rate: Array
    onset_energy_left: Array
    onset_energy_right: Array
    onsets: Array
    late_onsets: Array
    completed: Array
    impact_energy: Array
    impact_energy_completed: Array
    parting_energy: Array
    restitution: Array
    duration: Array
    energy_change_left: Array
    energy_change_right: Array
    collision_work: Array
    contact_input_work: Array
    late_collision_work: Array

    @classmethod
    def start(cls, p: int) -> "ContactStatistics":
        zeros = jnp.zeros(p)
        counts = jnp.zeros(p, dtype=jnp.int32)
        values = {f: zeros for f in cls.__dataclass_fields__}
        values.update(closed=jnp.zeros(p, dtype=bool), onsets=counts, late_onsets=counts, completed=counts)
        return cls(**values)
