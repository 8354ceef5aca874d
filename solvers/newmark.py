"""Fixed-step Newmark average acceleration (trapezoidal rule, γ = 1/2, β = 1/4) for a diagonal
mass matrix, M ü = Σₖ fₖ(u, v, t), with the work of every force component booked as it goes.

One step from (uₙ, vₙ, aₙ) solves the implicit relations

    uₙ₊₁ = uₙ + dt vₙ + (dt²/4)(aₙ + aₙ₊₁),    vₙ₊₁ = vₙ + (dt/2)(aₙ + aₙ₊₁),
    M aₙ₊₁ = Σₖ fₖ(uₙ₊₁, vₙ₊₁, tₙ₊₁)

by a fixed number of fixed-point iterations on aₙ₊₁ (the initial guess is aₙ). Each iteration
contracts the error by the spectral radius of M⁻¹(K_t dt²/4 + C_t dt/2), K_t and C_t the
tangent stiffness and damping of the forces: about (ω dt)²/4 + ζ ω dt for the stiffest mode, so
0.07 per iteration at dt = 1/50 of that mode's period with ζ = 0.5. The forces only need to be
Lipschitz (piecewise smooth is fine; Newton's method, which cycles between the pieces of a
piecewise-linear force, is not used). A force that *jumps* has no solution to converge to in
some steps; ``residual`` then says so.

Work. Component k is booked with the trapezoidal rule, Wₖ += ½(fₖ,ₙ + fₖ,ₙ₊₁) ⊙ (uₙ₊₁ − uₙ),
elementwise per degree of freedom (a component of shape (..., n) books work of that shape). With
average acceleration uₙ₊₁ − uₙ = (dt/2)(vₙ + vₙ₊₁) and M(vₙ₊₁ − vₙ) = (dt/2)(M aₙ + M aₙ₊₁), so

    ½ M vₙ₊₁² − ½ M vₙ² = ½ (M aₙ + M aₙ₊₁) ⊙ (uₙ₊₁ − uₙ) = Σₖ ΔWₖ

exactly, once M aₙ₊₁ = Σₖ fₖ,ₙ₊₁: the kinetic energy changes by the booked work to round-off
plus ½ rₙ₊₁ ⊙ (uₙ₊₁ − uₙ), rₙ₊₁ = M aₙ₊₁ − Σₖ fₖ,ₙ₊₁ the residual left by the iterations
(returned as its largest norm over the run, next to the largest force norm as a scale). The
books use the forces at the final state and the acceleration that produced it.

The integrator knows nothing of what the forces are. Time-varying inputs (a sampled ground
motion) come as ``drive``, a pytree of arrays with a leading axis over the time grid t₀ + n dt,
n = 0 … steps; the forces at tₙ see ``drive[n]``, so the trapezoidal rule uses the samples at
both ends of each step. A ``monitor`` may accumulate anything from consecutive steps inside the
scan (event counts, the work of a force on a coordinate that is not a degree of freedom).

Everything is jittable and vmappable (over realisations of ``drive``, initial states, or the
parameters closed over in ``forces``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PyTree

__all__ = ["NewmarkSolution", "StepState", "kinetic_energy", "solve_newmark"]

Forces = Callable[[Array, Array, Array, Any], dict[str, Array]]


class StepState(eqx.Module):
    """The state at one grid time, as a monitor sees it: time ``t``, displacement ``u``,
    velocity ``v``, acceleration ``a``, the force components ``forces`` (as ``forces``
    returned them) and the drive sample ``drive`` at that time."""

    t: Float[Array, ""]
    u: Float[Array, " n"]
    v: Float[Array, " n"]
    a: Float[Array, " n"]
    forces: dict[str, Array]
    drive: PyTree


class NewmarkSolution(eqx.Module):
    """Saved times ``ts`` (every ``save_every`` steps, t₀ and the final time included) and the
    states ``u``, ``v``, ``a`` there (leading axis = time); ``work``: each force component's
    booked work at the final time (its own shape, elementwise per degree of freedom);
    ``monitor``: the monitor's final carry; ``residual``: the largest ‖M aₙ₊₁ − Σₖ fₖ,ₙ₊₁‖∞ over
    all steps (N) and ``force_scale`` the largest ‖Σₖ fₖ,ₙ₊₁‖∞, its scale; ``steps``, ``dt``."""

    ts: Float[Array, " T"]
    u: Float[Array, "T n"]
    v: Float[Array, "T n"]
    a: Float[Array, "T n"]
    work: dict[str, Array]
    monitor: PyTree
    residual: Float[Array, ""]
    history: PyTree  # ``history(work, monitor)`` at the saved times after t₀ (None without it)
    force_scale: Float[Array, ""]
    dt: Float[Array, ""]
    steps: int = eqx.field(static=True)


def kinetic_energy(mass: Float[Array, " n"], v: Float[Array, "... n"]) -> Float[Array, "... n"]:
    """½ M v², per degree of freedom."""
    return 0.5 * mass * v * v


def _total_force(forces: dict[str, Array], n: int) -> Float[Array, " n"]:
    """Σₖ fₖ, each component summed over its leading axes to the n degrees of freedom."""
    leaves = [jnp.reshape(f, (-1, n)).sum(axis=0) for f in jax.tree.leaves(forces)]
    return sum(leaves, jnp.zeros(n))


def _trial(dt, u, v, a, a_next):
    """uₙ₊₁ and vₙ₊₁ of the average-acceleration rule for a guess of aₙ₊₁."""
    mean_a = 0.5 * (a + a_next)
    return u + dt * v + 0.5 * dt * dt * mean_a, v + dt * mean_a


def solve_newmark(
    forces: Forces,
    mass: Float[Array, " n"],
    u0: Float[Array, " n"],
    v0: Float[Array, " n"],
    dt: float | Float[Array, ""],
    steps: int,
    *,
    drive: PyTree = None,
    t0: float = 0.0,
    save_every: int = 1,
    iterations: int = 30,
    monitor: Callable[[Any, StepState, StepState], Any] | None = None,
    monitor_init: Any = None,
    history: Callable[[dict[str, Array], Any], PyTree] | None = None,
) -> NewmarkSolution:
    """Integrate M ü = Σₖ fₖ(u, v, t, drive) from t₀ over ``steps`` steps of length ``dt``.

    ``forces(u, v, t, drive_t)`` returns a dict of named components, each of shape (..., n);
    ``drive`` is a pytree with leading axis steps + 1 (or None); ``save_every`` must divide
    ``steps``; ``iterations`` is the fixed number of fixed-point iterations per step. ``monitor(
    carry, previous, current)`` returns the new carry from two consecutive :class:`StepState`;
    it starts from ``monitor_init``. ``history(work, monitor_carry)``: what to keep of the booked
    work and the monitor at every saved time after t₀ (``NewmarkSolution.history``).
    """
    if steps < 1 or steps % save_every:
        raise ValueError(f"steps: must be a positive multiple of save_every = {save_every}, got {steps}")
    mass = jnp.asarray(mass)
    n = mass.shape[0]
    dt = jnp.asarray(dt, dtype=mass.dtype)
    t0 = jnp.asarray(t0, dtype=mass.dtype)
    if drive is None:
        drive = jnp.zeros((steps + 1, 0))
    drive0 = jax.tree.map(lambda x: x[0], drive)
    f0 = forces(u0, v0, t0, drive0)
    a0 = _total_force(f0, n) / mass
    start = StepState(t0, u0, v0, a0, f0, drive0)
    work0 = jax.tree.map(jnp.zeros_like, f0)
    zero = jnp.zeros((), dtype=mass.dtype)

    def step(carry, indexed_drive):
        index, drive_next = indexed_drive
        state, work, mon, residual, scale = carry
        t_next = t0 + index * dt

        def iterate(_, a_next):
            u1, v1 = _trial(dt, state.u, state.v, state.a, a_next)
            return _total_force(forces(u1, v1, t_next, drive_next), n) / mass

        a_next = jax.lax.fori_loop(0, iterations, iterate, state.a)
        u1, v1 = _trial(dt, state.u, state.v, state.a, a_next)
        f1 = forces(u1, v1, t_next, drive_next)
        total = _total_force(f1, n)
        du = u1 - state.u
        work = jax.tree.map(lambda w, fa, fb: w + 0.5 * (fa + fb) * du, work, state.forces, f1)
        new = StepState(t_next, u1, v1, a_next, f1, drive_next)
        if monitor is not None:
            mon = monitor(mon, state, new)
        residual = jnp.maximum(residual, jnp.max(jnp.abs(mass * a_next - total), initial=0.0))
        scale = jnp.maximum(scale, jnp.max(jnp.abs(total), initial=0.0))
        return (new, work, mon, residual, scale), None

    blocks = steps // save_every
    indices = jnp.arange(1, steps + 1).reshape(blocks, save_every)
    later = jax.tree.map(lambda x: x[1:].reshape((blocks, save_every) + x.shape[1:]), drive)

    def block(carry, xs):
        carry, _ = jax.lax.scan(step, carry, xs)
        state = carry[0]
        saved = None if history is None else history(carry[1], carry[2])
        return carry, (state.u, state.v, state.a, saved)

    carry0 = (start, work0, monitor_init, zero, zero)
    (final, work, mon, residual, scale), (us, vs, as_, saved) = jax.lax.scan(block, carry0, (indices, later))
    ts = t0 + dt * jnp.arange(0, steps + 1, save_every)
    return NewmarkSolution(
        ts=ts,
        u=jnp.concatenate([u0[None], us]),
        v=jnp.concatenate([v0[None], vs]),
        a=jnp.concatenate([a0[None], as_]),
        work=work,
        monitor=mon,
        residual=residual,
        history=saved,
        force_scale=scale,
        dt=dt,
        steps=steps,
    )
