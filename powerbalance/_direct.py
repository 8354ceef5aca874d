"""Brute-force time histories of the row of oscillators, to validate the power balance.

Each oscillator r is a single degree of freedom on its own base, written in its displacement uᵣ
relative to that base (positive towards oscillator r+1, i.e. to the right; oscillator r stands
to the left of r+1):

    mᵣüᵣ + cᵣu̇ᵣ + kᵣuᵣ + Fᵣ₋₁ − Fᵣ = −mᵣaᵣ(t),      (Fᵣ: the force in contact r, ≥ 0 pushes apart)

with the base acceleration aᵣ of :mod:`powerbalance._ground_motion` (eq. 2's spectrum, delayed
by eq. 66's travel time). Internal damping is viscous, cᵣ = ηᵣkᵣ/ωᵣ, the hysteretic loss
factor ηᵣ (eq. 3a) matched at resonance. Contact r is closed while the penetration

    δᵣ = uᵣ − uᵣ₊₁ − Δᵣ > 0         (``displacements="relative"``, the energy model's reading)
    δᵣ = (uᵣ + x_g,r) − (uᵣ₊₁ + x_g,r₊₁) − Δᵣ > 0   (``"absolute"``: the bases move differently)

and then carries a Kelvin–Voigt force Fᵣ = k_c δ + c_c δ̇, cut at zero (``contact_law=
"no_tension"``, the default) or not (``"viscoelastic_gap"``, OpenSees' ViscoelasticGap, which
pulls near the end of a contact). The contact dashpot is c_c = η_c k_c/ω̂_i with ω̂_i the
contact frequency of eq. (38a), the contact loss factor matched at the frequency of the pair in
contact. Integration: :func:`solvers.newmark.solve_newmark` (average acceleration), which
books the work of every force.

Onset of contact. The Kelvin–Voigt force jumps from 0 to c_c δ̇ as δ crosses 0. The implicit
step then has no solution when the contact begins in the last fraction ≈ c_c dt/(4m_i) of a step
(3 % at the reference's default step; OpenSees' Newton iteration fails there). The dashpot force
is therefore capped, c_c δ̇ → min(c_c δ̇, k_s δ), by a spring of stiffness k_s = m_i/dt²
(:func:`onset_stiffness`, about 68 k_c on the reference): the force is then continuous, every step
has a solution, the fixed-point iteration contracts by at most ≈ 1/4 per iteration, and the cap
acts only while δ < c_c δ̇ dt²/m_i, within the first step of a contact. It vanishes as dt → 0.

Books. With E = Σᵣ(½mᵣu̇ᵣ² + ½kᵣuᵣ²) (eq. 1's oscillator energies),

    W_in + W_ci = ΔE + W_int + W_c

to round-off, for every realisation: W_in the work of the base force −mᵣaᵣ on u̇ᵣ, W_int the
work taken by the dampers, W_c = ∫Fᵣ dδᵣ all the work taken by contact r (spring and dashpot
together; where the no-tension cut leaves spring energy in a contact that opens, that energy is
in it too), W_ci = ∫Fᵣ d(x_g,r − x_g,r₊₁) the work the differential base motion does through
the contact (zero for ``"relative"``). The model's collision work (docs/model.md § 4.4) is the
contact's share cᵣ of the collision loss; compare it with W_c, and the model's internal work
with W_int (which includes the oscillators' damping during contact).

The model's Eᵣ is a cycle average; the instantaneous Eᵣ = ½mᵣu̇ᵣ² + ½kᵣuᵣ² of a lightly damped
oscillator changes little over a cycle, and the two agree in the ensemble mean (out of contact,
E → P/(ηω) = (mG/4)/(ηω) for both).
"""

from __future__ import annotations

import math
import time
from typing import Any, Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from solvers.newmark import NewmarkSolution, StepState, solve_newmark

from . import _collision as col
from . import _oscillator as osc
from . import _pair as pair
from ._ground_motion import (
    arrival_delays,
    realization_key,
    record_length,
    sample_base_acceleration,
    sample_ground_motion,
)
from ._contact import contact_damping, contact_damping_ratio, contact_frequency
from ._scene import Scene, anonymous
from ._limits import check_memory

__all__ = [
    "CONTACT_LAWS",
    "DISPLACEMENTS",
    "ContactStatistics",
    "DirectModel",
    "DirectResult",
    "contact_damping",
    "contact_damping_ratio",
    "contact_force",
    "contact_frequency",
    "damping_coefficient",
    "dashpot_contact_time",
    "dashpot_restitution",
    "default_time_step",
    "mean_and_ci",
    "onset_stiffness",
    "simulate_direct",
    "time_grid",
]

ContactLaw = Literal["no_tension", "viscoelastic_gap"]
Displacements = Literal["relative", "absolute"]
CONTACT_LAWS = ("no_tension", "viscoelastic_gap")
DISPLACEMENTS = ("relative", "absolute")


# -- constants of the scene ----------------------------------------------------------------------
def damping_coefficient(scene: Scene) -> Float[Array, " n"]:
    """cᵣ = ηᵣkᵣ/ωᵣ = ηᵣ√(kᵣmᵣ) (N s/m): the viscous damper that dissipates, at resonance, what
    the loss factor ηᵣ does (eq. 3a: ηωE per unit time)."""
    return scene.loss_factor * scene.stiffness / osc.natural_frequency(scene.mass, scene.stiffness)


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


def default_time_step(scene: Scene) -> float:
    """The largest step (s): 1/50 of the shortest contact period 2π/ω̂_i (eq. 38a), 1/50 of the
    shortest oscillator period 2π/ωᵣ, and 1/20 of 1/f_hi (a band edge of 0 is no limit)."""
    limits = [2 * math.pi / float(np.max(osc.natural_frequency(scene.mass, scene.stiffness))) / 50]
    if scene.n > 1:
        limits.append(2 * math.pi / float(np.max(contact_frequency(scene))) / 50)
    f_hi = float(scene.band[1])
    if f_hi > 0:
        limits.append(1 / (20 * f_hi))
    return min(limits)


def onset_stiffness(scene: Scene, dt: float | Float[Array, ""]) -> Float[Array, " n-1"]:
    """k_sᵣ = m_iᵣ/dt² (N/m), the cap on the contact dashpot's force, min(c_c δ̇, k_s δ), that
    keeps the contact force continuous at the onset (module docstring)."""
    return pair.interaction_mass(scene.mass) / (dt * dt)


def time_grid(t1: float, dt_max: float, save_every: int) -> tuple[float, int]:
    """(dt, steps): the fewest steps, a multiple of ``save_every``, of length ≤ ``dt_max`` that
    end exactly at t1."""
    steps = save_every * math.ceil(t1 / (dt_max * save_every) - 1e-12)
    return t1 / steps, steps


# -- the contact law ---------------------------------------------------------------------------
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


# -- statistics of the contacts, accumulated step by step --------------------------------------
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


# -- the model ---------------------------------------------------------------------------------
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
        """x_g,r − x_g,r₊₁ and its rate and acceleration (zero for relative displacements)."""
        if self.displacements == "relative":
            zero = jnp.zeros(self.scene.n - 1)
            return zero, zero, zero
        x, v, a = drive["displacement"], drive["velocity"], drive["acceleration"]
        return x[:-1] - x[1:], v[:-1] - v[1:], a[:-1] - a[1:]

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
    ) -> tuple[NewmarkSolution, ContactStatistics]:
        """One realisation: ``drive`` holds the base ``acceleration`` (steps + 1, n), and for
        absolute displacements also ``velocity`` and ``displacement``. Starts at rest unless
        ``u0``, ``v0`` are given."""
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
        )
        return sol, sol.monitor


# -- the result --------------------------------------------------------------------------------
class DirectResult(eqx.Module):
    """An ensemble of direct simulations of one scene; leading axis R = realisation.

    ``ts`` (T,) saved times (s); ``displacement`` and ``velocity`` (R, T, n), relative to the
    base; ``input_work``, ``internal_work`` (R, n) and ``collision_work``,
    ``contact_input_work`` (R, n−1) at t1 (J); ``contacts``: :class:`ContactStatistics` (R, n−1);
    ``residual`` (R,), the largest Newmark iteration residual (N), and ``force_scale`` (R,) the
    largest total force (N); ``dt`` and ``steps``; ``wall_time`` (s, after compiling) and
    ``compile_time`` (s, the first batch's compile, 0 if cached).
    """

    scene: Scene
    ts: Float[Array, " T"]
    displacement: Float[Array, "R T n"]
    velocity: Float[Array, "R T n"]
    input_work: Float[Array, "R n"]
    internal_work: Float[Array, "R n"]
    collision_work: Float[Array, "R n-1"]
    contact_input_work: Float[Array, "R n-1"]
    contacts: ContactStatistics
    residual: Float[Array, " R"]
    force_scale: Float[Array, " R"]
    dt: float = eqx.field(static=True)
    steps: int = eqx.field(static=True)
    seed: int = eqx.field(static=True)
    contact_law: str = eqx.field(static=True)
    displacements: str = eqx.field(static=True)
    wall_time: float = eqx.field(static=True, default=float("nan"))
    compile_time: float = eqx.field(static=True, default=float("nan"))

    @property
    def t1(self) -> float:
        return float(self.ts[-1])

    @property
    def realizations(self) -> int:
        return int(self.displacement.shape[0])

    @property
    def energy(self) -> Float[Array, "R T n"]:
        """Eᵣ = ½mᵣu̇ᵣ² + ½kᵣuᵣ² at the saved times (J)."""
        return DirectModel(self.scene, jnp.asarray(self.dt)).energy(self.displacement, self.velocity)

    @property
    def books_defect(self) -> Float[Array, " R"]:
        """W_in + W_ci − E(t1) − W_int − W_c (J), summed over the row; zero to round-off."""
        stored = jnp.sum(self.energy[:, -1] - self.energy[:, 0], axis=-1)
        put_in = jnp.sum(self.input_work, axis=-1) + jnp.sum(self.contact_input_work, axis=-1)
        taken = jnp.sum(self.internal_work, axis=-1) + jnp.sum(self.collision_work, axis=-1)
        return put_in - stored - taken

    @property
    def relative_books_defect(self) -> Float[Array, " R"]:
        """:attr:`books_defect` over the total input work."""
        return self.books_defect / jnp.sum(self.input_work, axis=-1)

    # per-realisation contact statistics, (R, n−1); NaN where a realisation has none
    @property
    def collision_rate(self) -> Float[Array, "R n-1"]:
        """Contact onsets per second over the run (1/s)."""
        return self.contacts.onsets / self.t1

    @property
    def steady_collision_power(self) -> Float[Array, "R n-1"]:
        """Collision work per second over the second half of the run (W)."""
        return self.contacts.late_collision_work / (0.5 * self.t1)

    @property
    def steady_work_per_collision(self) -> Float[Array, "R n-1"]:
        """Collision work per contact onset over the second half of the run (J)."""
        return self._per_contact(self.contacts.late_collision_work, self.contacts.late_onsets)

    @property
    def steady_collision_rate(self) -> Float[Array, "R n-1"]:
        """Contact onsets per second over the second half of the run (1/s)."""
        return self.contacts.late_onsets / (0.5 * self.t1)

    def _per_contact(self, total: Array, count: Array) -> Array:
        return jnp.where(count > 0, total / jnp.maximum(count, 1), jnp.nan)

    @property
    def mean_impact_energy(self) -> Float[Array, "R n-1"]:
        """Mean ½m_iδ̇_in² at the onset of a contact (J)."""
        return self._per_contact(self.contacts.impact_energy, self.contacts.onsets)

    @property
    def mean_restitution(self) -> Float[Array, "R n-1"]:
        """Mean −δ̇_out/δ̇_in over the completed contacts."""
        return self._per_contact(self.contacts.restitution, self.contacts.completed)

    @property
    def energy_restitution(self) -> Float[Array, "R n-1"]:
        """√(Σ½m_iδ̇_out² / Σ½m_iδ̇_in²) over the completed contacts: the restitution weighted by
        impact energy, which grazing contacts (δ̇_in → 0) do not dominate."""
        c = self.contacts
        some = (c.completed > 0) & (c.impact_energy_completed > 0)
        return jnp.where(some, jnp.sqrt(c.parting_energy / jnp.where(some, c.impact_energy_completed, 1.0)), jnp.nan)

    @property
    def mean_duration(self) -> Float[Array, "R n-1"]:
        """Mean time with δ > 0 per completed contact (s)."""
        return self._per_contact(self.contacts.duration, self.contacts.completed)

    @property
    def mean_transfer(self) -> Float[Array, "R n-1"]:
        """Mean X = ½(ΔEᵣ₊₁ − ΔEᵣ) per completed contact (J), energy passed from r to r+1 in the
        sense of eq. (59) (δEᵣ = −X − D/2, δEᵣ₊₁ = X − D/2)."""
        c = self.contacts
        return self._per_contact(0.5 * (c.energy_change_right - c.energy_change_left), c.completed)

    @property
    def mean_pair_energy_change(self) -> Float[Array, "R n-1"]:
        """Mean ΔEᵣ + ΔEᵣ₊₁ per completed contact (J): −D of eq. (59), with what the dampers and
        the base did during the contact."""
        c = self.contacts
        return self._per_contact(c.energy_change_left + c.energy_change_right, c.completed)


def mean_and_ci(x: ArrayLike, axis: int = 0, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Mean over realisations (``axis``) and the half-width of its ``level`` confidence interval
    (normal approximation, 1.96 standard errors at 95 %); NaN entries are left out."""
    from scipy.stats import norm

    x = np.asarray(x, dtype=float)
    count = np.sum(~np.isnan(x), axis=axis)
    total = np.nansum(x, axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        # Where nothing was measured (no contact in any realisation) the mean is NaN, said by
        # the tables as "—", not by a NumPy warning.
        mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
        dev = np.where(np.isnan(x), 0.0, x - np.expand_dims(mean, axis))
        var = np.sum(dev * dev, axis=axis) / np.maximum(count - 1, 1)
        sd = np.where(count > 1, np.sqrt(var), np.nan)
        return mean, norm.ppf(0.5 + level / 2) * sd / np.sqrt(np.maximum(count, 1))


# -- running an ensemble -----------------------------------------------------------------------
def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_positive(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number, got {value!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise ValueError(f"{name}: must be > 0 and finite, got {value!r}")
    return x


def _check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ValueError(f"{name}: expected one of {', '.join(map(repr, choices))}, got {value!r}")
    return value


def _check_state(name: str, value: Any, n: int) -> Array | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected {n} finite values (one per oscillator), got {np.asarray(value).tolist()!r}")
    return jnp.asarray(arr)


@eqx.filter_jit
def _run_batch(model, keys, steps, save_every, iterations, length, u0, v0):
    """Draw the ground motion of each key and integrate it (vmapped over the keys)."""

    def one(key):
        if model.displacements == "absolute":
            g = sample_ground_motion(model.scene, model.dt, steps, key, length)
            drive = {"acceleration": g.acceleration, "velocity": g.velocity, "displacement": g.displacement}
        else:
            drive = {"acceleration": sample_base_acceleration(model.scene, model.dt, steps, key, length)}
        sol, stats = model.solve(drive, steps, save_every, iterations, u0, v0)
        work = sol.work
        return (
            sol.u,
            sol.v,
            work["base"],
            -work["damper"],
            stats,
            sol.residual,
            sol.force_scale,
        )

    return jax.vmap(one)(keys)


def _progress(total: int, enabled: bool):
    if enabled:
        try:
            from tqdm.auto import tqdm

            return tqdm(total=total, desc="realisations", unit="real")
        except ImportError:
            pass
    return None


def _check_size(scene, t1, step, steps, length, realizations, batch, save_every, displacements) -> None:
    """Refuse an ensemble that cannot fit in memory, before anything is allocated: per batch the
    complex spectrum of each record (FFT length L) and the base motions at every step, and in all
    the saved displacements, velocities and work of every realisation."""
    records = 3 if displacements == "absolute" else 1
    per_batch = min(batch, realizations) * (3 * 16.0 * length + 3 * 8.0 * records * (steps + 1) * scene.n)
    saved = realizations * (steps // save_every + 1) * scene.n * 8.0 * 6
    check_memory(
        per_batch + saved,
        f"a direct ensemble of {realizations} realisations of t1 = {t1:g} s at dt = {step:.3g} s ({steps} steps; "
        f"dt from band[1] = {float(scene.band[1]):g} Hz and the contact and oscillator periods)",
        "lower band[1], t1 or realizations, or give a larger dt",
    )


def simulate_direct(
    scene: Scene,
    t1: float,
    realizations: int = 1000,
    seed: int = 0,
    dt: float | None = None,
    contact_law: ContactLaw = "no_tension",
    displacements: Displacements = "relative",
    save_every: int | None = None,
    batch: int | None = None,
    progress: bool = True,
    iterations: int = 30,
    initial_displacement: ArrayLike | None = None,
    initial_velocity: ArrayLike | None = None,
) -> DirectResult:
    """Integrate ``realizations`` independent realisations of the ground motion of ``scene``
    from rest over [0, t1] (s), by Newmark average acceleration (module docstring).

    ``dt``: the largest step (default :func:`default_time_step`); the step used is t1/steps,
    with steps a multiple of ``save_every`` (default: about every 0.05 s). ``contact_law``:
    ``"no_tension"`` or ``"viscoelastic_gap"``; ``displacements``: ``"relative"`` or
    ``"absolute"``. Realisation i is drawn from ``realization_key(seed, i)``, whatever the
    ``batch`` (default min(realizations, 250)) it runs in; batches are vmapped and share one
    compiled program. ``iterations``: fixed-point iterations per step. ``initial_displacement``
    and ``initial_velocity`` (n,) replace the start at rest (e.g. a free impact with psd = 0).

    Accuracy at the default dt (reference, 30 s): the ensemble-mean collision work per pair is
    within 0.7 % of its value at dt/8; single contacts are less accurate (the restitution of a
    free impact is 5 % high without the cut, 0.7 % with it, from the first-order error of the
    force that jumps at the onset), and a quarter of the step brings both below 0.5 %.
    ``progress`` shows a ``tqdm`` bar over realisations where tqdm is installed.
    """
    realizations = _check_int("realizations", realizations, 1)
    seed = _check_int("seed", seed, 0)
    t1 = _check_positive("t1", t1)
    dt_max = default_time_step(scene) if dt is None else _check_positive("dt", dt)
    contact_law = _check_choice("contact_law", contact_law, CONTACT_LAWS)
    displacements = _check_choice("displacements", displacements, DISPLACEMENTS)
    if save_every is None:
        save_every = max(1, round(0.05 / dt_max))
    save_every = _check_int("save_every", save_every, 1)
    batch = _check_int("batch", min(realizations, 250) if batch is None else batch, 1)
    iterations = _check_int("iterations", iterations, 1)
    u0 = _check_state("initial_displacement", initial_displacement, scene.n)
    v0 = _check_state("initial_velocity", initial_velocity, scene.n)

    step, steps = time_grid(t1, dt_max, save_every)
    length = record_length(steps, step, float(np.max(arrival_delays(scene))))
    _check_size(scene, t1, step, steps, length, realizations, batch, save_every, displacements)
    plain = anonymous(scene)
    model = DirectModel(plain, jnp.asarray(step), contact_law, displacements, jnp.asarray(0.5 * t1))
    bar = _progress(realizations, progress)
    parts, start = [], time.perf_counter()
    for first in range(0, realizations, batch):
        count = min(batch, realizations - first)
        indices = jnp.arange(first, first + batch)  # padded to one batch shape: one compile
        keys = jax.vmap(lambda i: realization_key(seed, i))(indices)
        tic = time.perf_counter()
        out = jax.block_until_ready(_run_batch(model, keys, steps, save_every, iterations, length, u0, v0))
        if first == 0:
            first_batch = time.perf_counter() - tic
        parts.append(jax.tree.map(lambda x: np.asarray(x[:count]), out))
        if bar is not None:
            bar.update(count)
    if bar is not None:
        bar.close()
    elapsed = time.perf_counter() - start
    if len(parts) > 1:  # the first batch also compiled: estimate its run time by the others
        per_batch = (elapsed - first_batch) / (len(parts) - 1)
        compile_time = max(first_batch - per_batch, 0.0)
    else:
        compile_time = float("nan")  # one batch: compile and run are not told apart
    u, v, w_in, w_int, stats, residual, scale = jax.tree.map(lambda *xs: jnp.asarray(np.concatenate(xs)), *parts)
    return DirectResult(
        scene=scene,
        ts=jnp.arange(0, steps + 1, save_every) * step,
        displacement=u,
        velocity=v,
        input_work=w_in,
        internal_work=w_int,
        collision_work=stats.collision_work,
        contact_input_work=stats.contact_input_work,
        contacts=stats,
        residual=residual,
        force_scale=scale,
        dt=step,
        steps=steps,
        seed=seed,
        contact_law=contact_law,
        displacements=displacements,
        wall_time=elapsed - (0.0 if math.isnan(compile_time) else compile_time),
        compile_time=compile_time,
    )
