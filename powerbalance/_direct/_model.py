"""The direct model of the row: forces, penetrations, energies, and one Newmark solve."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from solvers.newmark import NewmarkSolution, StepState, solve_newmark

from .._relations import _pair as pair
from .._relations._contact import contact_damping
from .._scene import Scene
from ._constants import damping_coefficient, onset_stiffness
from ._contact_law import _pair_loads, contact_force
from ._statistics import ContactStatistics

class DirectModel(eqx.Module):
    """The equations of motion of ``scene`` at step ``dt`` (module docstring): forces by name for
    :func:`solvers.newmark.solve_newmark`, the oscillator energies and the contact statistics."""

    scene: Scene
    dt: Float[Array, ""]
    contact_law: str = eqx.field(static=True, default="no_tension")
    displacements: str = eqx.field(static=True, default="relative")
    late_after: Float[Array, ""] = eqx.field(default_factory=lambda: jnp.asarray(jnp.inf))

    @property
    def damping(self) -> Float[Array, " n"]:
        return damping_coefficient(self.scene)

    @property
    def contact_damping(self) -> Float[Array, " n-1"]:
        return contact_damping(self.scene)

    @property
    def cap(self) -> Float[Array, " n-1"]:
        return onset_stiffness(self.scene, self.dt)

    @property
    def reduced_mass(self) -> Float[Array, " n-1"]:
        return pair.interaction_mass(self.scene.mass)

    def energy(self, u: Float[Array, "... n"], v: Float[Array, "... n"]) -> Float[Array, "... n"]:
        """Eᵣ = ½mᵣu̇ᵣ² + ½kᵣuᵣ² (J)."""
        return 0.5 * self.scene.mass * v * v + 0.5 * self.scene.stiffness * u * u

    def base_offset(self, drive: dict[str, Array]) -> tuple[Array, Array, Array]:
        """x_g,r − x_g,r₊₁ and its rate and acceleration (``drive["offset"]``, (3, n − 1); zero for
        relative displacements)."""
        if self.displacements == "relative":
            zero = jnp.zeros(self.scene.n - 1)
            return zero, zero, zero
        offset = drive["offset"]
        return offset[0], offset[1], offset[2]

    def penetration(self, u: Array, v: Array, drive: dict[str, Array]) -> tuple[Array, Array]:
        """δᵣ and δ̇ᵣ (m, m/s), on relative or absolute displacements."""
        dx, dv, _ = self.base_offset(drive)
        return u[:-1] - u[1:] - self.scene.gap + dx, v[:-1] - v[1:] + dv

    def contact(self, u: Array, v: Array, drive: dict[str, Array]) -> Float[Array, " n-1"]:
        """Fᵣ (N) of :func:`contact_force`."""
        delta, rate = self.penetration(u, v, drive)
        return contact_force(
            delta, rate, self.scene.contact_stiffness, self.contact_damping, self.cap, self.contact_law
        )

    def forces(self, u: Array, v: Array, t: Array, drive: dict[str, Array]) -> dict[str, Array]:
        """The named forces on the oscillators (N): base −mᵣaᵣ, spring −kᵣuᵣ, damper −cᵣu̇ᵣ, and
        contact, one row (n) per contact so that its work is booked per contact."""
        return {
            "base": -self.scene.mass * drive["acceleration"],
            "spring": -self.scene.stiffness * u,
            "damper": -self.damping * v,
            "contact": _pair_loads(self.contact(u, v, drive), self.scene.n),
        }

    def pair_force(self, forces: dict[str, Array]) -> Float[Array, " n-1"]:
        """Fᵣ read back from the contact rows of ``forces`` (the value the integrator used)."""
        p = self.scene.n - 1
        return forces["contact"][jnp.arange(p), jnp.arange(p) + 1]

    def monitor(self, stats: ContactStatistics, previous: StepState, current: StepState) -> ContactStatistics:
        """One step's contribution to :class:`ContactStatistics`."""
        dt = current.t - previous.t
        d0, r0 = self.penetration(previous.u, previous.v, previous.drive)
        d1, r1 = self.penetration(current.u, current.v, current.drive)
        acc0 = previous.a[:-1] - previous.a[1:] + self.base_offset(previous.drive)[2]
        acc1 = current.a[:-1] - current.a[1:] + self.base_offset(current.drive)[2]
        f0, f1 = self.pair_force(previous.forces), self.pair_force(current.forces)
        x0, x1 = self.base_offset(previous.drive)[0], self.base_offset(current.drive)[0]
        e0 = self.energy(previous.u, previous.v)
        e1 = self.energy(current.u, current.v)
        m_i = self.reduced_mass

        closed = d1 > 0
        onset = closed & ~stats.closed
        end = ~closed & stats.closed
        crossing = d0 / jnp.where(d0 != d1, d0 - d1, 1.0)  # fraction of the step before δ = 0
        rate_in = r0 + acc0 * crossing * dt
        rate_out = r1 - acc1 * (1 - crossing) * dt
        t_cross = previous.t + crossing * dt
        ratio = -rate_out / jnp.where(stats.onset_rate != 0, stats.onset_rate, 1.0)
        impact = 0.5 * m_i * rate_in**2
        mean_force = 0.5 * (f0 + f1)

        def add(total, condition, value):
            return total + jnp.where(condition, value, 0)

        return ContactStatistics(
            closed=closed,
            onset_time=jnp.where(onset, t_cross, stats.onset_time),
            onset_rate=jnp.where(onset, rate_in, stats.onset_rate),
            onset_energy_left=jnp.where(onset, e0[:-1], stats.onset_energy_left),
            onset_energy_right=jnp.where(onset, e0[1:], stats.onset_energy_right),
            onsets=add(stats.onsets, onset, 1),
            late_onsets=add(stats.late_onsets, onset & (t_cross > self.late_after), 1),
            completed=add(stats.completed, end, 1),
            impact_energy=add(stats.impact_energy, onset, impact),
            impact_energy_completed=add(stats.impact_energy_completed, end, 0.5 * m_i * stats.onset_rate**2),
            parting_energy=add(stats.parting_energy, end, 0.5 * m_i * rate_out**2),
            restitution=add(stats.restitution, end, ratio),
            duration=add(stats.duration, end, t_cross - stats.onset_time),
            energy_change_left=add(stats.energy_change_left, end, e1[:-1] - stats.onset_energy_left),
            energy_change_right=add(stats.energy_change_right, end, e1[1:] - stats.onset_energy_right),
            collision_work=stats.collision_work + mean_force * (d1 - d0),
            contact_input_work=stats.contact_input_work + mean_force * (x1 - x0),
            late_collision_work=add(stats.late_collision_work, previous.t >= self.late_after, mean_force * (d1 - d0)),
        )

    def solve(
        self,
        drive: dict[str, Array],
        steps: int,
        save_every: int = 1,
        iterations: int = 30,
        u0: Array | None = None,
        v0: Array | None = None,
        history: bool = False,
    ) -> tuple[NewmarkSolution, ContactStatistics]:
        """One realisation: ``drive`` holds the base ``acceleration`` (steps + 1, n), and for
        absolute displacements also the ``offset`` of neighbouring bases (steps + 1, 3, n − 1). Starts at rest unless
        ``u0``, ``v0`` are given. ``history``: keep the input, internal and collision work at
        every saved time (``sol.history``: a dict of them)."""
        n = self.scene.n
        zero = jnp.zeros(n)
        sol = solve_newmark(
            self.forces,
            self.scene.mass,
            zero if u0 is None else u0,
            zero if v0 is None else v0,
            self.dt,
            steps,
            drive=drive,
            save_every=save_every,
            iterations=iterations,
            monitor=self.monitor,
            monitor_init=ContactStatistics.start(n - 1),
            history=_work_history if history else None,
        )
        return sol, sol.monitor


def _work_history(work: dict[str, Array], stats: ContactStatistics) -> dict[str, Array]:
    """The work booked so far: input (the base force), internal (the dampers) and per contact."""
    return {"input": work["base"], "internal": -work["damper"], "collision": stats.collision_work}
