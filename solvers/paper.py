"""The fixed-step scheme of the paper's §4, reimplemented as printed.

Each step has length dt = (mean over the pairs of the half-cycle time tᵣ, eq. 41)/K, recomputed
from the current state; K = 1 is the paper's own step, a larger K refines it. Energies and work
accumulators advance by explicit (Euler) increments, eq. (62). The difference phase advances
through its cosine, eq. (65), with the drift term cos(θ̂ + f ω̂ dt) − cos θ̂ (f = 2 as printed,
f = 1 as eq. 33), the cosine clipped to [−1, 1], and the angle recovered on the branch the phase
is drifting along (notes, item 5: ``arccos`` alone folds the phase into [0, π]).

The scheme asks the model only for rates (:meth:`powerbalance.PowerBalance.rates`): it knows
nothing of collisions.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._solution import Solution, SolveError

__all__ = ["PaperScheme", "final_state_paper", "solve_paper"]


def _branch_angle(cos_new: Float[Array, " p"], predicted: Float[Array, " p"]) -> Float[Array, " p"]:
    """The angle with cosine ``cos_new`` nearest to ``predicted``: ±arccos(c) + 2πk."""
    # arccos has an infinite slope at ±1, where the clip leaves a zero one: the doubled `where`
    # keeps the product zero there (a clipped phase does not move with the parameters).
    inner = jnp.abs(cos_new) < 1.0
    base = jnp.where(inner, jnp.arccos(jnp.where(inner, cos_new, 0.0)), jnp.where(cos_new > 0, 0.0, jnp.pi))
    turns = jnp.round(predicted / (2 * jnp.pi)) * 2 * jnp.pi
    candidates = jnp.stack(
        [turns + base, turns - base, turns + 2 * jnp.pi - base, turns - 2 * jnp.pi + base]
    )
    best = jnp.argmin(jnp.abs(candidates - predicted), axis=0)
    return jnp.take_along_axis(candidates, best[None], axis=0)[0]


@eqx.filter_jit
def _run(model, y0, ts, refinement, convention, drift, phase_update, max_steps):
    from powerbalance._relations._energy import cos_phase_partials  # eq. (65)'s partial derivatives

    t1 = ts[-1]
    floor = model.regularisation.energy_floor * model.energy_scale

    def step_length(rates, omega):
        t_r = rates.half_cycle_time
        mean = jnp.mean(t_r) if t_r.shape[0] else jnp.mean(jnp.pi / omega)
        return mean / refinement

    def advance(t, y):
        # the properties at the step's start (a degrading scene's, "updated for each time step")
        omega = model.at(y).omega if hasattr(model, "at") else model.omega
        omega_hat = omega[:-1] - omega[1:]
        r = model.rates(y, convention, t)
        dt = jnp.minimum(step_length(r, omega), t1 - t)
        dy = r.state
        energy = y.energy + dt * dy.energy
        # eq. (65): d cos θ̂ from dEᵣ, dEᵣ₊₁, dÊ = −D̂ (per collision, at the collision rate),
        # and the drift term.
        d_l, d_r, d_hat = cos_phase_partials(y.energy[:-1], y.energy[1:], r.difference_energy, floor)
        cos_old = jnp.cos(y.phase)
        d_cos = (
            d_l * dt * dy.energy[:-1]
            + d_r * dt * dy.energy[1:]
            - d_hat * dt * r.difference_energy_loss
            + jnp.cos(y.phase + drift * omega_hat * dt)
            - cos_old
        )
        if phase_update == "cosine":
            cos_new = jnp.clip(cos_old + d_cos, -1.0, 1.0)
            phase = _branch_angle(cos_new, y.phase + drift * omega_hat * dt)
        else:  # the model's smooth θ̂ equation, stepped like the energies
            phase = y.phase + dt * (dy.phase + (drift - model.phase_drift) * omega_hat)
        new = type(y)(
            energy,
            phase,
            y.collision_work + dt * dy.collision_work,
            y.internal_work + dt * dy.internal_work,
            y.input_work + dt * dy.input_work,
            None if y.released_work is None else y.released_work + dt * dy.released_work,
        )
        return t + dt, new

    def interpolate(t_a, y_a, t_b, y_b, t):
        w = jnp.where(t_b > t_a, (t - t_a) / jnp.where(t_b > t_a, t_b - t_a, 1.0), 1.0)
        return jax.tree_util.tree_map(lambda a, b: a + w * (b - a), y_a, y_b)

    out = jax.tree_util.tree_map(lambda x: jnp.zeros((ts.shape[0],) + x.shape, x.dtype), y0)
    out = jax.tree_util.tree_map(lambda o, x: o.at[0].set(x), out, y0)

    def admissible(y):
        finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(y)]))
        return finite & jnp.all(y.energy >= 0)

    def cond(carry):
        t, y, _, steps, _ = carry
        return (t < t1) & (steps < max_steps) & admissible(y)

    def body(carry):
        t, y, j, steps, out = carry
        t_new, y_new = advance(t, y)

        def save_cond(c):
            jj, _ = c
            return (jj < ts.shape[0]) & (ts[jj] <= t_new)

        def save_body(c):
            jj, o = c
            yi = interpolate(t, y, t_new, y_new, ts[jj])
            o = jax.tree_util.tree_map(lambda oo, x: oo.at[jj].set(x), o, yi)
            return jj + 1, o

        j, out = jax.lax.while_loop(save_cond, save_body, (j, out))
        return t_new, y_new, j, steps + 1, out

    t, y, j, steps, out = jax.lax.while_loop(cond, body, (ts[0], y0, jnp.asarray(1), jnp.asarray(0), out))
    return t, y, j, steps, out


def final_state_paper(
    model: Any,
    y0: Any,
    t1: Float[Array, ""],
    refinement: int = 1,
    rates: str = "printed",
    phase_drift: float = 2.0,
    phase_update: str = "cosine",
    max_steps: int = 1_000_000,
) -> tuple[Any, Array]:
    """The state at ``t1`` and whether the scheme got there with admissible energies,
    traceable for forward-mode differentiation (``jax.jacfwd``); the scheme's loop has no
    reverse-mode derivative."""
    ts = jnp.stack([jnp.zeros_like(t1), t1])
    t, y, j, steps, out = _run(model, y0, ts, float(refinement), rates, float(phase_drift), phase_update, int(max_steps))
    ok = (j >= 2) & jnp.all(y.energy >= 0) & jnp.all(jnp.isfinite(y.energy))
    return y, ok


def solve_paper(
    model: Any,
    y0: Any,
    ts: Float[Array, " T"],
    refinement: int = 1,
    rates: Literal["printed", "model"] = "printed",
    phase_drift: float = 2.0,
    phase_update: Literal["cosine", "phase"] = "cosine",
    max_steps: int = 1_000_000,
) -> Solution:
    """Step ``model`` (a :class:`powerbalance.PowerBalance`) from ``y0`` at ``ts[0] = 0`` to
    ``ts[-1]`` with the scheme of §4, saving (by linear interpolation between steps) at ``ts``.

    ``refinement``: K, steps of dt/K. ``rates``: ``"printed"`` (eq. 1 as printed: each
    oscillator sees its collisions at its own rate; the books then do not close) or ``"model"``
    (one rate per collision, as the adaptive solve). ``phase_drift``: the factor f of ω̂ in the
    drift term, 2 as printed in eqs. (64)–(65), 1 as eq. (33). ``phase_update``: ``"cosine"``
    (eq. 65, clipped, as printed) or ``"phase"`` (an explicit step of the model's regularised θ̂ equation, so that the scheme and
    the adaptive solve differ only as integrators).
    """
    if isinstance(refinement, bool) or not isinstance(refinement, (int, np.integer)) or refinement < 1:
        raise ValueError(f"refinement: must be an integer >= 1, got {refinement!r}")
    if rates not in ("printed", "model"):
        raise ValueError(f"rates: expected 'printed' or 'model', got {rates!r}")
    if not (np.isfinite(phase_drift) and phase_drift > 0):
        raise ValueError(f"phase_drift: must be > 0, got {phase_drift!r}")
    if phase_update not in ("cosine", "phase"):
        raise ValueError(f"phase_update: expected 'cosine' or 'phase', got {phase_update!r}")
    ts = jnp.asarray(ts, dtype=float)
    # K as an array: traced, so that one compile serves every refinement
    t, y, j, steps, out = _run(model, y0, ts, jnp.asarray(float(refinement)), rates, float(phase_drift), phase_update,
                               int(max_steps))
    steps = int(steps)
    energy = np.asarray(y.energy)
    if not (np.all(np.isfinite(energy)) and np.all(energy >= 0)):
        bad = int(np.argmax(~np.isfinite(energy) | (energy < 0)))
        raise SolveError(
            f"paper scheme: step {steps} (ending at t = {float(t):.6g} s) took E[{bad}] to {energy[bad]!r}: "
            f"the explicit step is too long for this scene; increase refinement (K = {refinement})"
        )
    if float(t) < float(ts[-1]) or int(j) < ts.shape[0]:
        raise SolveError(
            f"paper scheme stopped at t = {float(t):.6g} s before t1 = {float(ts[-1]):.6g} s: "
            f"max_steps = {max_steps} spent"
        )
    if not all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree_util.tree_leaves(out)):
        raise SolveError("paper scheme: the solution holds NaN or infinity")
    return Solution(
        ts=ts,
        ys=out,
        steps=steps,
        rejected=0,
        nfev=steps,
        status=0,
        message="reached t1",
        method=f"paper(K={refinement}, rates={rates}, drift={phase_drift:g}, phase={phase_update})",
        stats={"refinement": refinement, "rates": rates, "phase_drift": phase_drift, "phase_update": phase_update},
    )


class PaperScheme(eqx.Module):
    """The fixed-step scheme of §4 as a solver object carrying its options, as diffrax hands
    options to solver objects: ``simulate(scene, solver=PaperScheme(refinement=4))``;
    ``solver="paper"`` is ``PaperScheme()``. ``refinement``: K, steps of dt/K;
    ``rates``: ``"printed"`` or ``"model"``; ``phase_drift``: 2 as printed, 1 as eq. (33);
    ``phase_update``: ``"cosine"`` as printed or ``"phase"`` (:func:`solve_paper`).

    A solver object names the solver it is (``name``), gives its options (:meth:`options`) and
    solves through its own method (:meth:`solve`), so that a caller needs no test of its type."""

    refinement: int = eqx.field(static=True, default=1)
    rates: str = eqx.field(static=True, default="printed")
    phase_drift: float = eqx.field(static=True, default=2.0)
    phase_update: str = eqx.field(static=True, default="cosine")
    name: ClassVar[str] = "paper"

    def __check_init__(self):
        k = self.refinement
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"refinement: must be an integer >= 1, got {k!r}")
        if self.rates not in ("printed", "model"):
            raise ValueError(f"rates: expected 'printed' or 'model', got {self.rates!r}")
        if not (isinstance(self.phase_drift, (int, float)) and np.isfinite(self.phase_drift) and self.phase_drift > 0):
            raise ValueError(f"phase_drift: must be > 0, got {self.phase_drift!r}")
        if self.phase_update not in ("cosine", "phase"):
            raise ValueError(f"phase_update: expected 'cosine' or 'phase', got {self.phase_update!r}")

    def options(self) -> dict[str, Any]:
        """The scheme's options by name (``refinement``, ``rates``, ``phase_drift``, ``phase_update``)."""
        return {"refinement": self.refinement, "rates": self.rates, "phase_drift": self.phase_drift,
                "phase_update": self.phase_update}

    def solve(self, model: Any, y0: Any, ts: Float[Array, " T"], max_steps: int | None = None) -> Solution:
        """:func:`solve_paper` with this scheme's options (``max_steps``: its default where None)."""
        steps = {} if max_steps is None else {"max_steps": max_steps}
        return solve_paper(model, y0, ts, **self.options(), **steps)
