"""The result of a simulation: saved histories, derived quantities as functions of them."""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float


__all__ = ["Result"]


class Result(eqx.Module):
    """Histories at the saved times ``ts`` (leading axis), and how the solve went.

    ``energy`` (T, n) J; ``phase`` (T, n−1) rad; ``collision_work`` (T, n−1) J per contact;
    ``internal_work`` (T, n) J per oscillator; ``input_work`` (T, n) J per oscillator; on a
    scene with damage also ``released_work`` (T, n) J (stored energy released by softening),
    ``damage_index`` (T, n), ``contact_damage_index`` (T, n−1) and the ``failure_time`` of each
    element (``docs/model.md`` § 14);
    ``steps``, ``rejected_steps``, ``rhs_evaluations``; ``stiff_steps`` (accepted steps of the
    implicit method) and ``switches`` (changes of method) of ``solver="auto"``; ``width_change``
    (relative change of the total collision work at a tenth of the phase width, ``nan`` where not
    checked: ``simulate``'s ``width_check``); ``status`` (0:
    reached t1) and ``message``; ``solver`` (name and settings); ``wall_time`` (s, including any
    compile; the width check's second solve not included).
    """

    ts: Float[Array, " T"]
    state: Any  # State (paper model) or MomentState (second-moment model)
    model: Any  # the bound model: PowerBalance or MomentBalance
    scene: Any  # the scene as given (the model holds an anonymous copy, see `anonymous`)
    steps: int = eqx.field(static=True)
    rejected_steps: int = eqx.field(static=True)
    rhs_evaluations: int = eqx.field(static=True)
    status: int = eqx.field(static=True)
    message: str = eqx.field(static=True)
    solver: str = eqx.field(static=True)
    wall_time: float = eqx.field(static=True, default=float("nan"))
    stiff_steps: int = eqx.field(static=True, default=0)  # accepted steps taken by the implicit method
    switches: int = eqx.field(static=True, default=0)  # changes of method (solver="auto")
    # relative change of the total collision work at phase_width / 10 (simulate's width_check); nan: not checked
    width_change: float = eqx.field(static=True, default=float("nan"))

    @property
    def energy(self) -> Float[Array, "T n"]:
        """Eᵣ at each saved time (J): the paper model's cycle-averaged energy, the second-moment
        model's mean energy ½kᵣ⟨uᵣ²⟩ + ½mᵣ⟨u̇ᵣ²⟩."""
        return self.model.energy(self.state)

    @property
    def phase(self) -> Float[Array, "T n-1"]:
        """θ̂ᵣ (rad), the paper model's difference phases."""
        if not hasattr(self.state, "phase"):
            raise AttributeError("phase: the second-moment model has no difference phase (see difference_energy)")
        return self.state.phase

    @property
    def collision_work(self) -> Float[Array, "T n-1"]:
        return self.state.collision_work

    @property
    def internal_work(self) -> Float[Array, "T n"]:
        return self.state.internal_work

    @property
    def input_work(self) -> Float[Array, "T n"]:
        return self.state.input_work

    @property
    def released_work(self) -> Float[Array, "T n"]:
        """Stored energy released by softening stiffnesses (J), zero without damage."""
        return self.model.released_work(self.state)

    @property
    def damage_index(self) -> Float[Array, "T n"]:
        """D = W_int / W_capacity of each oscillator at each saved time (zero without damage)."""
        d = self.scene.damage
        return jnp.zeros_like(self.internal_work) if d is None else d.index(self.internal_work)

    @property
    def contact_damage_index(self) -> Float[Array, "T n-1"]:
        """D = W_c / W_capacity of each contact at each saved time (zero without damage)."""
        d = self.scene.damage
        return jnp.zeros_like(self.collision_work) if d is None else d.contact_index(self.collision_work)

    @property
    def work_variance(self) -> dict[str, np.ndarray]:
        """The variance across realisations of each element's work at each saved time (J²), the
        second-moment model's (:meth:`MomentBalance.work_variance_rates`, ``docs/model.md``
        § 14.3) integrated over the saved times (trapezoidal): ``{"oscillator": (T, n)`` internal
        work, ``"contact": (T, n−1)`` collision work``}``."""
        rates = getattr(self.model, "work_variance_rates", None)
        if rates is None:
            raise ValueError("work_variance: the spread across realisations comes from the second moments; "
                             "model='moments' carries them, the paper model does not")
        internal, collision = (np.asarray(x) for x in jax.vmap(rates)(self.state))
        dt = np.diff(np.asarray(self.ts))[:, None]

        def integrated(r):
            return np.concatenate([np.zeros((1, r.shape[1])), np.cumsum(0.5 * (r[1:] + r[:-1]) * dt, axis=0)])

        return {"oscillator": integrated(internal), "contact": integrated(collision)}

    @property
    def failure_probability(self) -> dict[str, np.ndarray]:
        """The probability that each element has failed (its work past its capacity) by each saved
        time, from the second-moment model's mean and :attr:`work_variance` of the work, taken as
        Gamma distributed across realisations (``docs/model.md`` § 14.3): ``{"oscillator": (T, n),
        "contact": (T, n−1)}``; zero where an element has no capacity (or no work yet)."""
        from scipy.special import gammaincc

        d = self.scene.damage
        variance = self.work_variance
        out = {}
        for kind, mean, capacity in (("oscillator", self.internal_work, None if d is None else d.capacity),
                                     ("contact", self.collision_work, None if d is None else d.contact_capacity)):
            mean, var = np.asarray(mean, float), variance[kind]
            if capacity is None:
                out[kind] = np.zeros_like(mean)
                continue
            capacity = np.broadcast_to(np.asarray(capacity, float), mean.shape[-1:])
            some = (mean > 0) & (var > 0) & np.isfinite(capacity)
            safe_var, safe_mean = np.where(some, var, 1.0), np.where(some, mean, 1.0)
            p = gammaincc(safe_mean**2 / safe_var, capacity * safe_mean / safe_var)
            out[kind] = np.where(some, p, np.where(mean >= capacity, 1.0, 0.0))
        return out

    @property
    def failure_time(self) -> dict[str, np.ndarray]:
        """When each element's damage index first reaches 1 (s, linear between saved times;
        ``nan``: not by t1): ``{"oscillator": (n,), "contact": (n−1,)}``."""
        return {"oscillator": first_crossing(self.ts, self.damage_index),
                "contact": first_crossing(self.ts, self.contact_damage_index)}

    @property
    def difference_energy(self) -> Float[Array, "T n-1"]:
        """Ê of each pair at each saved time (J), eq. (31b)/(63); for the second-moment model
        ½m_i⟨ẋ²⟩ + ½k_i⟨x²⟩ of the relative motion."""
        if hasattr(self.state, "phase"):
            return self.model.difference_energy(self.energy, self.phase)
        return self.model.difference_energy(self.state)

    @property
    def total_collision_work(self) -> Float[Array, " T"]:
        return jnp.sum(self.collision_work, axis=-1)

    @property
    def balance_error(self) -> Float[Array, " T"]:
        """Input work − (stored energy change + internal work + collision work + released work) (J)."""
        stored = jnp.sum(self.energy - self.energy[0], axis=-1)
        return (
            jnp.sum(self.input_work, axis=-1)
            - stored
            - jnp.sum(self.internal_work, axis=-1)
            - jnp.sum(self.collision_work, axis=-1)
            - jnp.sum(self.released_work, axis=-1)
        )

    def summary(self) -> dict[str, Any]:
        """The final values as plain Python numbers (the CLI's ``--json`` payload)."""
        return {
            "scene": self.scene.name,
            "solver": self.solver,
            "model": "moments" if not hasattr(self.state, "phase") else "paper",
            "t1": float(self.ts[-1]),
            "n": self.scene.n,
            "input_work": float(jnp.sum(self.input_work[-1])),
            "internal_work": np.asarray(self.internal_work[-1]).tolist(),
            "collision_work": np.asarray(self.collision_work[-1]).tolist(),
            "final_energy": np.asarray(self.energy[-1]).tolist(),
            "balance_error": float(self.balance_error[-1]),
            "steps": self.steps,
            "rejected_steps": self.rejected_steps,
            "status": self.status,
            "wall_time_s": self.wall_time,
            **({} if self.scene.damage is None else self._damage_summary()),
        }

    def _damage_summary(self) -> dict[str, Any]:
        failed = self.failure_time
        out = {
            "released_work": np.asarray(self.released_work[-1]).tolist(),
            "damage_index": np.asarray(self.damage_index[-1]).tolist(),
            "contact_damage_index": np.asarray(self.contact_damage_index[-1]).tolist(),
            "failure_time": {k: [None if np.isnan(x) else float(x) for x in v] for k, v in failed.items()},
        }
        if hasattr(self.model, "work_variance_rates"):  # the second-moment model: the spread too
            out["failure_probability"] = {k: v[-1].tolist() for k, v in self.failure_probability.items()}
        return out


def first_crossing(ts: Any, index: Any) -> np.ndarray:
    """The first time each column of ``index`` (T, m) reaches 1, linear between the saved times
    ``ts`` (T,); ``nan`` where it never does."""
    ts, index = np.asarray(ts, float), np.asarray(index, float)
    out = np.full(index.shape[1], np.nan)
    for j in range(index.shape[1]):
        above = np.flatnonzero(index[:, j] >= 1.0)
        if above.size:
            k = int(above[0])
            if k == 0:
                out[j] = ts[0]
            else:
                d0, d1 = index[k - 1, j], index[k, j]
                out[j] = ts[k - 1] + (1.0 - d0) / (d1 - d0) * (ts[k] - ts[k - 1])
    return out
