"""An ensemble of direct simulations and its statistics."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._scene import Scene
from ._model import DirectModel
from ._statistics import ContactStatistics

class DirectResult(eqx.Module):
    """An ensemble of direct simulations of one scene; leading axis R = realisation.

    ``ts`` (T,) saved times (s); ``displacement`` and ``velocity`` (R, T, n), relative to the
    base; ``input_work``, ``internal_work`` (R, n) and ``collision_work``,
    ``contact_input_work`` (R, n−1) at t1 (J); ``contacts``: :class:`ContactStatistics` (R, n−1);
    ``residual`` (R,): with ``integrator="newmark"`` the largest iteration residual (N), with
    ``"split"`` the largest difference between a booked contact force and the force of the state
    it produced (N, the split's defect); ``force_scale`` (R,) the largest total force (N); ``dt`` and ``steps``; ``wall_time`` (s, after compiling) and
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
    work_history: dict | None = None  # "input", "internal" (R, T, n), "collision" (R, T, n−1) (J), with history=True
    motion: str = eqx.field(static=True, default="random")  # "random" or "record"
    integrator: str = eqx.field(static=True, default="split")  # "split" or "newmark"
    amplitudes: str = eqx.field(static=True, default="gaussian")  # random motion's draw: "gaussian" or "fixed"
    # a scene with damage (docs/model.md § 14): the stored energy released by softening (R, n) and
    # the stiffness of each oscillator at the saved times (R, T, n)
    released_work: Float[Array, "R n"] | None = None
    stiffness_history: Float[Array, "R T n"] | None = None

    @property
    def t1(self) -> float:
        return float(self.ts[-1])

    @property
    def realizations(self) -> int:
        return int(self.displacement.shape[0])

    @property
    def energy(self) -> Float[Array, "R T n"]:
        """Eᵣ = ½mᵣu̇ᵣ² + ½kᵣuᵣ² at the saved times (J), kᵣ the stiffness then."""
        if self.stiffness_history is not None:
            m = jnp.asarray(self.scene.mass)
            return 0.5 * m * self.velocity**2 + 0.5 * self.stiffness_history * self.displacement**2
        return DirectModel(self.scene, jnp.asarray(self.dt)).energy(self.displacement, self.velocity)

    @property
    def books_defect(self) -> Float[Array, " R"]:
        """W_in + W_ci − E(t1) − W_int − W_c − W_rel (J), summed over the row; zero to round-off."""
        stored = jnp.sum(self.energy[:, -1] - self.energy[:, 0], axis=-1)
        put_in = jnp.sum(self.input_work, axis=-1) + jnp.sum(self.contact_input_work, axis=-1)
        taken = jnp.sum(self.internal_work, axis=-1) + jnp.sum(self.collision_work, axis=-1)
        if self.released_work is not None:
            taken = taken + jnp.sum(self.released_work, axis=-1)
        return put_in - stored - taken

    @property
    def relative_books_defect(self) -> Float[Array, " R"]:
        """:attr:`books_defect` over the total input work."""
        return self.books_defect / jnp.sum(self.input_work, axis=-1)

    # damage (zero without): indices at t1 per realisation and whether the element failed by t1
    @property
    def damage_index(self) -> Float[Array, "R n"]:
        """D = W_int / W_capacity of each oscillator at t1, per realisation."""
        d = self.scene.damage
        return jnp.zeros_like(self.internal_work) if d is None else d.index(self.internal_work)

    @property
    def contact_damage_index(self) -> Float[Array, "R n-1"]:
        """D = W_c / W_capacity of each contact at t1, per realisation."""
        d = self.scene.damage
        return jnp.zeros_like(self.collision_work) if d is None else d.contact_index(self.collision_work)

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
    from scipy.special import ndtri  # norm.ppf's own kernel, without scipy.stats's import (1.4 s)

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
        return mean, ndtri(0.5 + level / 2) * sd / np.sqrt(np.maximum(count, 1))
