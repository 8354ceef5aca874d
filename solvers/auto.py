"""Automatic stiffness switching: Tsit5 while the problem is not stiff, Rodas5P while it is.

The explicit method is the cheapest per step, but on a stiff problem its step is held at the
edge of its stability region (Tsit5: h|λ| ≤ 3.51 on the negative real axis) whatever the
accuracy asks, and it spends its step budget. The implicit method is L-stable and costs three
to five explicit steps per step. The solve goes in stretches, each one diffrax solve with one
method, which ends when that method finds the other should take over (after Hairer's stiffness
test in DOPRI5 and LSODA's switching):

- **Explicit → implicit.** Each accepted Tsit5 step advances a power iteration on ∂f/∂y by one
  difference quotient, ρ ≈ ‖f(y₀ + δv) − f(y₀)‖/δ along a carried unit direction v that turns
  towards the dominant mode over the steps (one evaluation more per step). A step with h·ρ above
  ``stability_limit`` is held by stability, not accuracy; it scores 3 and a free step takes 1
  off, and at 3·``stiff_steps`` the solver switches.
- **Implicit → explicit.** Each accepted Rodas5P step estimates ρ by power iteration on the
  Jacobian it has built. When h·ρ stays below half the stability limit, with the step no longer
  growing, for ``calm_steps`` accepted steps, Tsit5 could take the same step safely.

A step that decides to switch ends its stretch: it returns a result diffrax stops on (``_SWITCH``),
so diffrax keeps the step, saves its outputs and stops, and the driver starts the other method
from there, with the step-size controller's state, the last step size and the saved outputs
carried over. Switching per step instead would put a ``lax.cond`` around every step; on the CPU
that conditional alone costs as much as a Tsit5 step (measured: 1.5–1.9× the plain Tsit5 solve of
the reference scene). Under ``vmap`` each lane keeps its own method (both stretches are then
evaluated, and each lane takes its own).

Two programs. Most scenes never stiffen (the reference never does), and Rodas5P's half is most
of the compile (reference: tracing and XLA compile 9.7 s for both halves, 3.2 s for Tsit5's
alone). :func:`auto_run` with ``explicit_only=True`` traces Tsit5's stretch alone and stops
where the first switch would be; only a scene that got there (:func:`needs_implicit`) runs the
program with both halves, from that carry. ``powerbalance.simulate`` and ``sweep`` do this; the
steps, and so the answers, are those of :func:`solve_auto`'s one program.

Measured on the reference scene against a plain Tsit5 solve of the same steps (same process,
interleaved, minimum of 15): 1.36×, of which the stiffness probe is about a third and the rest
the stretch bookkeeping; on a fuzz scene of 755 steps 1.11×. On stiff scenes it takes fewer
steps than Rodas5P alone and is 1.0–1.4× faster (``benchmarks/robustness.py``).
"""

from __future__ import annotations

from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ._structure import Sparsity
from .rosenbrock import RODAS5P, AbstractRosenbrock, RosenbrockTableau, rosenbrock_step

__all__ = ["StiffnessAwareTsit5", "StiffnessAwareRodas5P", "solve_auto", "auto_start", "auto_run", "auto_outputs", "needs_implicit", "TSIT5_STABILITY_LIMIT"]

# The real stability boundary of Tsit5 is |R(z)| = 1 at z = −3.507 (R from its tableau). A step is
# taken as held by stability above 2.5: on stiff fuzz scenes 62–78 % of Tsit5's accepted steps
# have h·ρ(∂f/∂y) above 2.5 (median 3.1–3.2), on the reference scene none above 0.5 and on a
# non-stiff fuzz scene none above 1.34 (ρ from the eigenvalues of the Jacobian at each step).
TSIT5_STABILITY_LIMIT = 2.5
_PROBE_STEP = 1e-9

# A step that decides the other method should take over ends its diffrax solve with this result:
# diffrax keeps the accepted step, saves its outputs and stops (a result other than success ends
# its loop), and the driver reads it as "switch", not as a failure. It has to be a result diffrax
# treats as an error: an ``event_occurred`` from a solver is overwritten by the step-size
# controller's success. ``max_steps_rejected`` is otherwise raised only by a
# ``ClipStepSizeController`` storing rejected steps, which these solves never use.
_SWITCH = diffrax.RESULTS.max_steps_rejected


def _start_direction(size: int, dtype) -> Array:
    """A fixed start for the power iterations, with components of both signs and no zeros."""
    return jnp.asarray(1.0 + 0.5 * np.cos(np.arange(size) * 2.4), dtype)


class ExplicitState(eqx.Module):
    tsit5: tuple  # Tsit5's own (FSAL) state
    direction: Float[Array, " N"]  # of the power iteration on ∂f/∂y
    stiff_count: Int[Array, ""]  # score of steps held by stability
    calm_count: Int[Array, ""]  # score of steps at h·ρ above 1
    last_dt: Float[Array, ""]
    accepted: Int[Array, ""]  # solver states are kept only for accepted steps


class StiffnessAwareTsit5(diffrax.AbstractAdaptiveSolver):
    """Tsit5, watching whether its steps are held by stability (module docstring)."""

    sparsity: Sparsity | None = eqx.field(static=True, default=None)
    stiff_steps: int = eqx.field(static=True, default=15)
    mild_steps: int = eqx.field(static=True, default=300)
    refresh: int = eqx.field(static=True, default=32)
    stability_limit: float = eqx.field(static=True, default=TSIT5_STABILITY_LIMIT)

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar = diffrax.Tsit5.interpolation_cls

    def _coupled(self, x: Array) -> Array:
        """x on the components some rate depends on, zero on the passive ones: the power
        iteration must stay there (J maps the coupled components into the passive rows too, and
        a direction drifting into them would read ρ from a part J does not act on)."""
        if self.sparsity is None or not self.sparsity.passive.size:
            return x
        mask = np.zeros(self.sparsity.size)
        mask[self.sparsity.coupled] = 1.0
        return x * jnp.asarray(mask, x.dtype)

    def order(self, terms) -> int:
        return 5

    def init(self, terms, t0, t1, y0, args) -> ExplicitState:
        zero = jnp.zeros((), jnp.int32)
        return ExplicitState(
            diffrax.Tsit5().init(terms, t0, t1, y0, args), self._coupled(_start_direction(y0.shape[0], y0.dtype)), zero, zero,
            jnp.asarray(t1 - t0, y0.dtype), zero,
        )

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, state: ExplicitState, made_jump):
        y1, y_error, dense, tsit5_state, result = diffrax.Tsit5().step(terms, t0, t1, y0, args, state.tsit5, made_jump)
        h = t1 - t0
        # One step of a power iteration on ∂f/∂y along the carried direction v, by a difference
        # quotient from f(y₀), the first stage (one evaluation; a forward-mode product costs
        # four, and made the Tsit5 solve 1.6× slower). The step δ = 10⁻⁹ on a unit direction
        # resolves the narrow nonlinearity of a pinned phase (δ = 10⁻⁷(1 + ‖y‖) spanned it and
        # read ρ ten times low on a stiff fuzz scene).
        # Every ``refresh`` accepted steps the direction restarts from the fixed start: a carried
        # direction converges onto the dominant mode of its stretch of the row and stays exactly
        # zero elsewhere (where the Jacobian has exact zeros), so a mode that stiffens elsewhere
        # later would never be found (measured: 10⁵ steps without a switch). A perturbation mixed
        # in at every step cannot do it: below 10⁻⁷ it is lost in the rounding of y₀ + δv, and
        # above 10⁻⁸ the far-from-normal Jacobian (‖J‖₂ = 10¹¹ against |λ| ≤ 1.5·10³, from ∂s/∂E at
        # an energy near zero) reads it as ρ ≈ 10³.
        start = self._coupled(_start_direction(y0.shape[0], y0.dtype))
        direction = jnp.where(state.accepted % self.refresh == 0, start, state.direction)
        v = direction / jnp.linalg.norm(direction)
        w = self._coupled((terms.vf(t0, y0 + _PROBE_STEP * v, args) - dense["k"][0] / h) / _PROBE_STEP)
        rho = jnp.linalg.norm(w)
        held = h * rho > self.stability_limit
        # A held step scores 3, a free one takes 1 off (floor 0): a stretch where at least a
        # quarter of the steps are held reaches the verdict.
        stiff_count = jnp.maximum(jnp.where(held, state.stiff_count + 3, state.stiff_count - 1), 0)
        # The fast mode can also hold the step through the error estimate, below the stability
        # edge: a fuzz scene ran 10⁵ Tsit5 steps of h·ρ = 1.2–1.8 where Rodas5P needs 1331 in all.
        # A run of steps at h·ρ > 1 (scoring +1, −1 below; ``mild_steps`` to switch) catches it;
        # a non-stiff fuzz scene whose Tsit5 steps have h·ρ of median 1.1 takes 756 steps in all.
        calm = jnp.maximum(jnp.where(h * rho > 1.0, state.calm_count + 1, state.calm_count - 1), 0)
        direction = jnp.where(jnp.isfinite(rho) & (rho > 0), w, state.direction)
        new = ExplicitState(tsit5_state, direction, stiff_count, calm, jnp.asarray(h, y0.dtype), state.accepted + 1)
        return y1, y_error, dense, new, diffrax.RESULTS.where(self.wants_other(new), _SWITCH, result)

    def wants_other(self, state: ExplicitState) -> Bool[Array, ""]:
        return (state.stiff_count >= 3 * self.stiff_steps) | (state.calm_count >= self.mild_steps)

    def resume(self, state: ExplicitState) -> ExplicitState:
        """The state to start a later stretch from: counters cleared, Tsit5 to re-evaluate its
        first stage (its FSAL value belongs to the old point)."""
        first, f0 = state.tsit5
        zero = 0 * state.stiff_count
        return ExplicitState((jnp.asarray(True), f0), state.direction, zero, zero, state.last_dt, state.accepted)


class ImplicitState(eqx.Module):
    calm_count: Int[Array, ""]
    last_dt: Float[Array, ""]
    accepted: Int[Array, ""]


class StiffnessAwareRodas5P(AbstractRosenbrock):
    """Rodas5P, watching whether Tsit5 could take its steps (module docstring)."""

    tableau: ClassVar[RosenbrockTableau] = RODAS5P
    calm_steps: int = eqx.field(static=True, default=10)
    stability_limit: float = eqx.field(static=True, default=TSIT5_STABILITY_LIMIT)

    def init(self, terms, t0, t1, y0, args) -> ImplicitState:
        zero = jnp.zeros((), jnp.int32)
        return ImplicitState(zero, jnp.asarray(t1 - t0, y0.dtype), zero)

    def step(self, terms, t0, t1, y0, args, state: ImplicitState, made_jump):
        del made_jump
        y1, y_error, dense, rho = rosenbrock_step(self.tableau, self.sparsity, terms, t0, t1, y0, args, spectral_radius=True)
        h = t1 - t0
        # Calm: Tsit5 could take this step stably, and the step is no longer growing (the step
        # inherited from a stability-held explicit stretch is small, and any such step is calm).
        settled = h <= 1.5 * state.last_dt
        calm = jnp.where((h * rho < 0.5 * self.stability_limit) & settled, state.calm_count + 1, 0)
        new = ImplicitState(calm, jnp.asarray(h, y0.dtype), state.accepted + 1)
        return y1, y_error, dense, new, diffrax.RESULTS.where(self.wants_other(new), _SWITCH, diffrax.RESULTS.successful)

    def wants_other(self, state: ImplicitState) -> Bool[Array, ""]:
        return state.calm_count >= self.calm_steps

    def resume(self, state: ImplicitState) -> ImplicitState:
        return ImplicitState(0 * state.calm_count, state.last_dt, state.accepted)


class _Carry(eqx.Module):
    t: Float[Array, ""]
    y: Float[Array, " N"]
    dt: Float[Array, ""]
    stiff: Bool[Array, ""]
    explicit: ExplicitState
    implicit: ImplicitState
    controller: tuple
    ys: Float[Array, "T N"]
    steps: Int[Array, ""]  # attempted steps
    stiff_steps: Int[Array, ""]  # attempted implicit steps
    switches: Int[Array, ""]
    result: diffrax.RESULTS
    done: Bool[Array, ""]


def solve_auto(
    term: diffrax.AbstractTerm,
    y0: Float[Array, " N"],
    ts: Float[Array, " T"],
    controller: diffrax.PIDController,
    max_steps: int,
    sparsity: Sparsity | None = None,
    explicit: StiffnessAwareTsit5 | None = None,
    implicit: StiffnessAwareRodas5P | None = None,
    start_stiff: bool = False,
) -> tuple[Float[Array, " T"], Float[Array, "T N"], diffrax.RESULTS, dict]:
    """Integrate ``term`` from ts[0] to ts[-1] on the flat state ``y0``, switching between
    Tsit5 and Rodas5P (module docstring), saving at ``ts``. Returns the saved times (inf where not
    reached), the saved states, the result, and the step counts (``num_accepted_steps``,
    ``num_rejected_steps``, ``num_steps``; ``num_stiff_steps`` accepted and
    ``num_stiff_attempted`` attempted by Rodas5P; ``num_switches``; ``t_reached`` and
    ``y_reached``, where the solve stopped). ``max_steps``
    bounds each stretch and, checked between stretches, the whole solve.

    The same solve in two programs: :func:`auto_start` then :func:`auto_run` with
    ``explicit_only=True`` (Tsit5's stretch alone, compiled without Rodas5P: it stops where the
    first switch would be), then, only where it stopped there, :func:`auto_run` again from its
    carry; :func:`auto_outputs` of the last carry is this function's result, step for step."""
    carry = auto_start(term, y0, ts, controller, sparsity, explicit, implicit, start_stiff)
    final = auto_run(term, ts, controller, max_steps, carry, sparsity, explicit, implicit)
    return auto_outputs(ts, final)


def auto_start(
    term: diffrax.AbstractTerm,
    y0: Float[Array, " N"],
    ts: Float[Array, " T"],
    controller: diffrax.PIDController,
    sparsity: Sparsity | None = None,
    explicit: StiffnessAwareTsit5 | None = None,
    implicit: StiffnessAwareRodas5P | None = None,
    start_stiff: bool = False,
) -> _Carry:
    """The carry of :func:`solve_auto` at ts[0]: nothing saved yet, Tsit5 on (or Rodas5P with
    ``start_stiff``)."""
    explicit = StiffnessAwareTsit5(sparsity=sparsity) if explicit is None else explicit
    implicit = StiffnessAwareRodas5P(sparsity=sparsity) if implicit is None else implicit
    t0, t_end = ts[0], ts[-1]
    tnext, ctrl_state = controller.init(term, t0, t_end, y0, None, None, explicit.func, 5)
    return _Carry(
        t0, y0, jnp.asarray(tnext - t0, y0.dtype), jnp.asarray(start_stiff),
        explicit.init(term, t0, tnext, y0, None), implicit.init(term, t0, tnext, y0, None), ctrl_state,
        jnp.full(ts.shape + y0.shape, jnp.inf, y0.dtype), jnp.asarray(0), jnp.asarray(0), jnp.asarray(0),
        diffrax.RESULTS.successful, jnp.asarray(False),
    )


def needs_implicit(carry: _Carry) -> Bool[Array, ""]:
    """Whether a carry returned by ``auto_run(..., explicit_only=True)`` stopped to switch to
    Rodas5P (and must go on with ``explicit_only=False``), rather than at t1 or on a failure."""
    return carry.stiff & ~carry.done


def auto_run(
    term: diffrax.AbstractTerm,
    ts: Float[Array, " T"],
    controller: diffrax.PIDController,
    max_steps: int,
    carry: _Carry,
    sparsity: Sparsity | None = None,
    explicit: StiffnessAwareTsit5 | None = None,
    implicit: StiffnessAwareRodas5P | None = None,
    explicit_only: bool = False,
) -> _Carry:
    """The stretches of :func:`solve_auto` from ``carry`` to t1 (or a failure). With
    ``explicit_only`` (static) only Tsit5's stretch is traced, and the loop also stops where it
    hands over to Rodas5P (:func:`needs_implicit`): a program that never compiles the implicit
    method, for the many scenes that never stiffen."""
    explicit = StiffnessAwareTsit5(sparsity=sparsity) if explicit is None else explicit
    implicit = StiffnessAwareRodas5P(sparsity=sparsity) if implicit is None else implicit
    t_end = ts[-1]

    def stretch(c: _Carry, stiff: bool) -> _Carry:
        """The stretch of one method, from where the carry stands; of no steps if the carry
        says the other method is on."""
        solver = implicit if stiff else explicit
        on = c.stiff if stiff else ~c.stiff
        until = jnp.where(on & ~c.done, t_end, c.t)
        saveat = diffrax.SaveAt(
            subs=[diffrax.SubSaveAt(ts=jnp.clip(ts, c.t, until)), diffrax.SubSaveAt(t1=True)],
            solver_state=True, controller_state=True,
        )
        sol = diffrax.diffeqsolve(
            term, solver, c.t, until, c.dt, c.y, saveat=saveat, stepsize_controller=controller,
            max_steps=max_steps, solver_state=c.implicit if stiff else c.explicit, controller_state=c.controller,
            throw=False,
        )
        keep = lambda new, old: jax.tree_util.tree_map(lambda a, b: jnp.where(on, a, b), new, old)
        t_new, y_new = sol.ts[1][0], sol.ys[1][0]
        fresh = on & (ts >= c.t) & (ts <= until) & jnp.isfinite(sol.ts[0])  # times this stretch saved
        ys = jnp.where(fresh[:, None], sol.ys[0], c.ys)
        reached = (sol.result == diffrax.RESULTS.successful) & (t_new >= t_end)
        switch = sol.result == _SWITCH
        # Accepted steps are counted by the solvers' own states, not read from the stretch's
        # statistics: keeping those alive out of the nested loops slowed every step by a third
        # (XLA on the CPU; measured on a fuzz scene).
        steps = c.steps + sol.stats["num_steps"]
        out_of_budget = switch & (steps >= max_steps)
        failed = ~(reached | switch)
        result = diffrax.RESULTS.where(
            failed, sol.result, diffrax.RESULTS.where(out_of_budget, diffrax.RESULTS.max_steps_reached, c.result)
        )
        state = solver.resume(sol.solver_state)
        ex, im = (c.explicit, state) if stiff else (state, c.implicit)
        new = _Carry(
            t_new, y_new, state.last_dt, jnp.where(switch, not stiff, stiff), ex, im, sol.controller_state, ys,
            steps, c.stiff_steps + (sol.stats["num_steps"] if stiff else 0), c.switches + switch.astype(steps.dtype),
            result, ~switch | out_of_budget,
        )
        return keep(new, c)

    if explicit_only:
        return jax.lax.while_loop(lambda c: ~c.done & ~c.stiff, lambda c: stretch(c, False), carry)

    def body(c: _Carry) -> _Carry:
        # The explicit stretch runs unconditionally (with no steps when the implicit method is
        # on): inside a `lax.cond` its loop ran 40 % slower per step on the CPU. The implicit
        # stretch sits in a `lax.cond`, where that costs a few per cent of its dearer steps, and
        # an empty implicit solve costs more than the cheap explicit reference solve itself.
        c = stretch(c, False)
        return jax.lax.cond(c.stiff & ~c.done, lambda c: stretch(c, True), lambda c: c, c)

    return jax.lax.while_loop(lambda c: ~c.done, body, carry)


def auto_outputs(ts: Float[Array, " T"], final: _Carry) -> tuple[Float[Array, " T"], Float[Array, "T N"], diffrax.RESULTS, dict]:
    """What :func:`solve_auto` returns, from the carry where the stretches ended."""
    saved_ts = jnp.where(jnp.isfinite(final.ys[:, 0]), ts, jnp.inf)
    accepted = final.explicit.accepted + final.implicit.accepted
    stats = {
        "num_steps": final.steps,
        "num_accepted_steps": accepted,
        "num_rejected_steps": final.steps - accepted,
        "num_stiff_steps": final.implicit.accepted,
        "num_stiff_attempted": final.stiff_steps,
        "num_switches": final.switches,
        "t_reached": final.t,
        "y_reached": final.y,
    }
    return saved_ts, final.ys, final.result, stats
