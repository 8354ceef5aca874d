"""A stationary point of dx/dt = F(x) by pseudo-transient continuation.

Newton's method from a poor start can stall or leave the domain where F is defined; implicit
Euler steps of the ODE itself cannot (for a stable fixed point), and an implicit Euler step of
size Δt is a Newton step damped by I/Δt:

    (I/Δt − J(xₖ)) δ = F(xₖ),   xₖ₊₁ = xₖ + δ.

Δt grows as the residual falls (switched evolution relaxation, Mulder & van Leer 1985:
Δtₖ₊₁ = Δtₖ ‖Fₖ‖/‖Fₖ₊₁‖, at most ``growth`` times per step), so the iteration follows the
transient while it must and becomes Newton's (quadratic) near the fixed point (Kelley & Keyes
1998). A step whose residual is not finite, grows more than ``reject_growth`` times, or leaves the
domain (``admissible(x)`` false) is rejected and Δt divided by 4; an accepted step that raises
the residual with Δt beyond ``damp_dt`` first steps (near Newton's) halves Δt beyond the SER
ratio, so that Newton steps cycling about a kink of F give
way to damped ones, which converge.

The Jacobian is built from one forward-mode product per colour of the residual's
:class:`~solvers._structure.Sparsity` and the linear system solved with its factorisation (dense
inverse, or a band LU for a long banded system), so the cost of an iteration grows with the band,
not with the square of the size. Nothing here knows what F is.

The fixed point is differentiable: :func:`solve_steady` wraps the iteration in
``jax.lax.custom_root``, so derivatives of x* come from the implicit function theorem
(∂x*/∂θ = −J⁻¹ ∂F/∂θ, one linear solve with the same structure), not from the iterations.
"""

from __future__ import annotations

from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._structure import Factorisation, Sparsity, linearise

__all__ = ["PseudoTransient", "SteadyStats", "solve_steady", "STATUS"]

# The status codes of a steady solve, and what each means (the caller's error message says more).
STATUS = {
    0: "converged",
    1: "the iteration limit was reached before the step fell below the tolerance",
    2: "the pseudo-time step collapsed: every step tried left the domain or raised the residual",
}


class PseudoTransient(eqx.Module):
    """Options of the pseudo-transient continuation (module docstring).

    ``tol``: converged when the Newton step, divided by ``scale`` component by component, is below
    ``tol`` in the max norm with Δt beyond ``newton_dt`` (the iteration is then Newton's, and one
    more step would be of size tol²), or when the residual divided by ``rate_scale`` is below
    ``residual_tol`` (where F has a kink at the root and Newton's convergence is only linear). ``max_iterations``: the budget (accepted and rejected steps).
    ``growth``: the largest factor on Δt per step. ``reject_growth``: a step that raises the scaled
    residual by more than this is rejected; ``min_growth``: the smallest factor on Δt after a step
    that lowers it; ``damp_dt``: beyond this Δt (relative to the first) a rise halves Δt.
    ``min_dt``: below this Δt (relative to the first) the
    solve gives up."""

    tol: float = 1e-11
    max_iterations: int = 200
    growth: float = 10.0
    reject_growth: float = 10.0
    newton_dt: float = 1e6
    min_dt: float = 1e-8
    residual_tol: float = 1e-13
    damp_dt: float = 100.0
    min_growth: float = 1.5


class SteadyStats(eqx.Module):
    """What the iteration did: ``iterations`` (steps tried), ``rejected``, ``status`` (a key of
    :data:`STATUS`), the last scaled ``residual`` (root mean square) and scaled ``step`` (max norm), and the last Δt."""

    iterations: Array
    rejected: Array
    status: Array
    residual: Array
    step: Array
    dt: Array


def _iterate(fn, x0, scale, rate_scale, sparsity, dt0, admissible, options: PseudoTransient):
    """The iteration of the module docstring, as one ``lax.while_loop``."""
    norm = lambda v: jnp.sqrt(jnp.mean((v / rate_scale) ** 2))  # noqa: E731
    f0 = fn(x0)

    def cond(c):
        x, f, dt, it, rej, step, status = c
        return (status < 0) & (it < options.max_iterations)

    def body(c):
        x, f, dt, it, rej, step, status = c
        lin = linearise(fn, x, sparsity)
        dx = Factorisation(lin, 1.0 / dt).solve(lin.f0)
        xn = x + dx
        fnew = fn(xn)
        r_old, r_new = norm(f), norm(fnew)
        ok = jnp.isfinite(r_new) & (r_new <= options.reject_growth * r_old) & admissible(xn)
        s = jnp.max(jnp.abs(dx / scale))
        ratio = jnp.where(r_new > 0, r_old / jnp.where(r_new > 0, r_new, 1.0), options.growth)
        # SER growth while the residual falls; a rise halves Δt beyond the ratio, so that Newton
        # steps that cycle (a kink of F near the root) give way to damped ones that converge
        ser = dt * jnp.where(ratio >= 1, jnp.clip(ratio, options.min_growth, options.growth), jnp.maximum(ratio, 1.0 / options.growth))
        dt_ok = jnp.where((ratio <= 1) & (dt >= options.damp_dt * dt0), 0.5 * ser, ser)
        dt_new = jnp.where(ok, jnp.minimum(dt_ok, 1e30), 0.25 * dt)
        done = ok & (((s < options.tol) & (dt >= options.newton_dt * dt0)) | (r_new < options.residual_tol))
        collapsed = dt_new < options.min_dt * dt0
        status_new = jnp.where(done, 0, jnp.where(collapsed, 2, -1))
        return (jnp.where(ok, xn, x), jnp.where(ok, fnew, f), dt_new, it + 1, rej + jnp.where(ok, 0, 1),
                jnp.where(ok, s, step), status_new)

    init = (x0, f0, jnp.asarray(dt0, x0.dtype), jnp.asarray(0), jnp.asarray(0), jnp.asarray(jnp.inf, x0.dtype), jnp.asarray(-1))
    x, f, dt, it, rej, step, status = jax.lax.while_loop(cond, body, init)
    status = jnp.where(status < 0, 1, status)
    return x, SteadyStats(it, rej, status, norm(f), step, dt)


def solve_steady(
    fn: Callable[[Float[Array, " N"], object], Float[Array, " N"]],
    x0: Float[Array, " N"],
    args,
    scale: Float[Array, " N"],
    sparsity: Sparsity,
    dt0: float,
    admissible: Callable[[Float[Array, " N"]], Array] | None = None,
    options: PseudoTransient = PseudoTransient(),
    rate_scale: Float[Array, " N"] | None = None,
) -> tuple[Float[Array, " N"], SteadyStats]:
    """x* with fn(x*, args) = 0, from ``x0``, by pseudo-transient continuation (module
    docstring). ``args``: the parameters (a pytree) that derivatives of x* are taken in;
    ``scale``: the size of each component (the norms divide by it); ``sparsity``: the pattern of
    ∂fn/∂x; ``dt0``: the first pseudo-time step; ``admissible``: the domain (default: all of it);
    ``rate_scale``: the size of each rate (the residual's norm divides by it; default ``scale``).
    Traceable; differentiable in ``args`` by the implicit function theorem."""
    admissible = admissible or (lambda x: jnp.asarray(True))
    rate_scale = scale if rate_scale is None else rate_scale

    # the iteration on values without tangents; custom_root then attaches the implicit-function
    # derivative at its root (its own aux output cannot carry the integer counts)
    frozen = jax.lax.stop_gradient(args)
    root, stats = _iterate(lambda x: fn(x, frozen), jax.lax.stop_gradient(x0), scale, rate_scale, sparsity, dt0, admissible, options)

    def tangent_solve(g, y):
        # g is linear (J·); solve J v = y with the same structure (σ = 0: (0·I − J) v = −y)
        lin = linearise(g, jnp.zeros_like(y), sparsity)
        return -Factorisation(lin, jnp.zeros((), y.dtype)).solve(y)

    x = jax.lax.custom_root(lambda x: fn(x, args), root, lambda f, guess: jax.lax.stop_gradient(root), tangent_solve)
    return x, stats
