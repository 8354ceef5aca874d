"""The stationary state of a stationary scene, solved for directly (``docs/model.md`` § 11.8).

Under stationary input every power of the second-moment model settles: a transient of 60 s is
integrated only to read off rates that a root of the right-hand side gives at once. ``steady_state``
finds that root by pseudo-transient continuation (:mod:`solvers.steady`) from the contact-free
stationary covariance, with the Jacobian built over its band, and reports the stationary powers
per pair and oscillator, the stationary moments, and the work at a time t from the linearised lag:

    W(t) ≈ P* t + ∇P·J⁻¹x*,

the exact integral of the linearised transient from rest (x(0) = 0, dx/dt = J(x − x*)), which keeps
the books: input = stored + internal + collision at every t.
"""

from __future__ import annotations

import functools
import time
import warnings
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from solvers._solution import SolveError
from solvers._structure import Factorisation, Sparsity, linearise
from solvers.steady import STATUS, PseudoTransient, solve_steady

from .._excitation._envelopes import Stationary
from .._models._base import AbstractModel, MomentModel, as_model
from .._models import _moments_steady as ms
from .._scene import Scene, ValidityWarning, anonymous
from ._exported import served
from ._program import DOMAIN_TOLERANCE

__all__ = ["SteadyState", "steady_state"]


class SteadyState(eqx.Module):
    """The stationary state of a scene under the second-moment model.

    Per pair (n−1): ``collision_power`` (W), ``collision_offset`` (J); per oscillator (n):
    ``internal_power``, ``input_power`` (W), ``internal_offset`` (J), ``energy`` (J, the stationary
    mean energy); the stationary ``second_moment`` (band storage of :class:`MomentState`) and
    ``mean``. The work at time t is ``power·t + offset`` (:meth:`work`). ``iterations``,
    ``rejected``, ``residual`` (scaled, root mean square): what the solve did; ``balance_error``: input −
    internal − collision power (W), zero at a stationary state."""

    scene: Scene
    collision_power: Float[Array, " n-1"]
    internal_power: Float[Array, " n"]
    input_power: Float[Array, " n"]
    energy: Float[Array, " n"]
    collision_offset: Float[Array, " n-1"]
    internal_offset: Float[Array, " n"]
    second_moment: Float[Array, "d n 2 2"]
    mean: Float[Array, "n 2"]
    iterations: Array
    rejected: Array
    residual: Array
    wall_time: float = eqx.field(static=True, default=float("nan"))

    @property
    def balance_error(self) -> Float[Array, ""]:
        return jnp.sum(self.input_power) - jnp.sum(self.internal_power) - jnp.sum(self.collision_power)

    @property
    def collision_lag(self) -> Float[Array, " n-1"]:
        """t_lag = −offset/P (s): W_c(t) ≈ P_c (t − t_lag); NaN for a pair that never collides."""
        p = self.collision_power
        return jnp.where(p > 0, -self.collision_offset / jnp.where(p > 0, p, 1.0), jnp.nan)

    def work(self, t: float) -> dict[str, Array]:
        """The works at time ``t`` (s) from rest by the linearised lag (module docstring): per pair
        ``collision``, per oscillator ``internal`` and ``input`` (exact: the input power of a
        stationary scene is constant), and ``stored`` (the stationary energy). The books close:
        Σinput = Σstored + Σinternal + Σcollision. Meant for t well beyond the lags (tens of
        seconds on the presets); the transient itself is :func:`simulate`'s."""
        lag = np.asarray(self.collision_lag) if not isinstance(self.collision_power, jax.core.Tracer) else None
        if lag is not None and not isinstance(t, jax.core.Tracer) and np.any(np.isfinite(lag)):
            late = np.nanmax(lag)
            if float(t) < late:
                k = int(np.nanargmax(lag))
                warnings.warn(
                    f"SteadyState.work: t = {float(t):.4g} s is shorter than pair {k + 1}-{k + 2}'s linearised lag "
                    f"({late:.3g} s): its collision work there is not meaningful (it can be negative); simulate "
                    "integrates the transient", ValidityWarning, stacklevel=2)
        t = jnp.asarray(t, float)
        return {
            "collision": self.collision_power * t + self.collision_offset,
            "internal": self.internal_power * t + self.internal_offset,
            "input": self.input_power * t,
            "stored": self.energy,
        }

    def summary(self, t1: float | None = None) -> dict[str, Any]:
        """The stationary powers (and, with ``t1``, the works at t1) as plain Python numbers."""
        out = {
            "scene": self.scene.name,
            "model": "moments",
            "n": self.scene.n,
            "collision_power": np.asarray(self.collision_power).tolist(),
            "internal_power": np.asarray(self.internal_power).tolist(),
            "input_power": float(jnp.sum(self.input_power)),
            "energy": np.asarray(self.energy).tolist(),
            "balance_error": float(self.balance_error),
            "iterations": int(self.iterations),
            "rejected_iterations": int(self.rejected),
            "residual": float(self.residual),
            "wall_time_s": self.wall_time,
        }
        if t1 is not None:
            w = self.work(t1)
            out.update({"t1": float(t1), "collision_work": np.asarray(w["collision"]).tolist(),
                        "internal_work": np.asarray(w["internal"]).tolist(), "input_work": float(jnp.sum(w["input"]))})
        return out


@functools.lru_cache(maxsize=32)
def _sparsity(n: int, bandwidth: int) -> Sparsity:
    return Sparsity(ms.steady_layout(n, bandwidth).pattern())


def _solve(scene: Scene, spec: MomentModel, options: PseudoTransient):
    """The root, the rates there, the offsets ∇P·J⁻¹x*, the state and energies, the domain margin
    and the iteration's record (traceable: one compiled program per row length and band)."""
    balance = spec.bind(scene)
    layout = ms.steady_layout(balance.scene.n, balance.bandwidth)
    sp = _sparsity(layout.n, layout.bandwidth)
    x0 = jax.lax.stop_gradient(ms.initial_guess(layout, balance))
    scale = ms.scale_of(layout, balance)
    dt0 = jax.lax.stop_gradient(1.0 / jnp.max(balance.omega))

    def admissible(x):
        return balance.domain_margin(ms.state_of(layout, x)) >= -DOMAIN_TOLERANCE

    fn = lambda x, bal: ms.residual(layout, bal, x)  # noqa: E731
    x, stats = solve_steady(fn, x0, balance, scale, sp, dt0, admissible, options, ms.rate_scale_of(layout, balance, scale))
    # the offsets: ∫₀^∞ (x(s) − x*) ds = J⁻¹x* for the linearised transient from x(0) = 0; one jvp
    # gives the rates at x* and their change along it
    lin = linearise(lambda y: fn(y, balance), x, sp)
    area = -Factorisation(lin, jnp.zeros((), x.dtype)).solve(x)  # J⁻¹x*: (0·I − J)v = −x*
    d, d_area = jax.jvp(lambda y: ms.rates(layout, balance, y), (x,), (area,))
    off_c, off_i = d_area.collision_work, d_area.internal_work
    state = ms.state_of(layout, x)
    return state, d, off_c, off_i, stats, balance.domain_margin(state), balance.energy(state)


_solve_jit = eqx.filter_jit(_solve)


def steady_state(
    scene: Scene,
    *,
    model: str | AbstractModel = "moments",
    tol: float | None = None,
    max_iterations: int | None = None,
) -> SteadyState:
    """The stationary state of ``scene`` (stationary input: no envelope, no record) under the
    second-moment model (``model="moments"`` or a :class:`MomentModel` with its bandwidth and
    closure): the stationary powers per pair and oscillator, the stationary moments, and the works
    at any time by the linearised lag (:class:`SteadyState`, module docstring).

    Solved by pseudo-transient continuation from the contact-free stationary covariance
    (:mod:`solvers.steady`); ``tol``: the scaled Newton step at which it stops (default 1e-11);
    ``max_iterations`` (default 200). Compiled once per row length and bandwidth; differentiable
    in every scene value (implicit function theorem). A solve that does not settle raises
    :class:`SolveError` saying why."""
    if isinstance(scene, str):
        raise TypeError(f"scene: expected a Scene, got the string {scene!r} (a preset: pb.preset({scene!r}))")
    if not isinstance(scene, Scene):
        raise TypeError(f"scene: expected a Scene, got {type(scene).__name__}")
    spec = as_model(model)
    if not spec.has_steady_state:
        raise ValueError(f"model: the stationary solve is the second-moment model's (model='moments'), not model={spec.name!r}")
    if spec.input == "spectral":
        raise ValueError("input: the stationary solve takes the equivalent input (input='equivalent' or 'auto'); with "
                         "input='spectral' integrate with pb.simulate (docs/model.md § 11.7)")
    if scene.record is not None:
        raise ValueError("scene: a recorded motion is not stationary; steady_state takes a stationary scene (simulate integrates a record)")
    from .._damage._damage import refuse_damage

    refuse_damage(scene, "the stationary solve (a degrading row has no stationary state)")
    if not isinstance(scene.envelope, Stationary):
        raise ValueError(f"envelope: {type(scene.envelope).__name__} is not stationary; steady_state takes a stationary scene "
                         "(simulate integrates an envelope)")
    if tol is not None and not (isinstance(tol, (int, float)) and not isinstance(tol, bool) and np.isfinite(tol) and tol > 0):
        raise ValueError(f"tol: expected a positive number, got {tol!r}")
    if max_iterations is not None and (isinstance(max_iterations, bool) or not isinstance(max_iterations, int) or max_iterations < 1):
        raise ValueError(f"max_iterations: expected a positive integer, got {max_iterations!r}")
    chosen = {"tol": float(tol)} if tol is not None else {}
    if max_iterations is not None:
        chosen["max_iterations"] = max_iterations
    # every option a traced value: one compiled program whatever the options
    options = jax.tree_util.tree_map(jnp.asarray, PseudoTransient(**chosen))
    tic = time.perf_counter()
    # from the command line's store where it is on (a new process skips the 3-4 s of tracing)
    state, d, off_c, off_i, stats, margin, energy = served("steady", _solve_jit, {"scene": anonymous(scene), "spec": spec, "options": options})
    traced = any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(scene))
    if traced:
        # under jax.grad / jit: the checks run on the device (EQX_ON_ERROR), the message is shorter
        bad = (stats.status != 0) | ~jnp.isfinite(stats.residual) | (margin < -DOMAIN_TOLERANCE)
        d = eqx.error_if(d, bad, "steady_state: no stationary state found (pb.steady_state on concrete values says why)")
    else:
        status = int(stats.status)
        if status != 0 or not np.isfinite(float(stats.residual)):
            raise SolveError(
                f"steady_state: no stationary state found for scene {scene.name!r}: {STATUS.get(status, 'non-finite residual')} "
                f"(after {int(stats.iterations)} iterations, {int(stats.rejected)} rejected; scaled residual "
                f"{float(stats.residual):.3g}, last step {float(stats.step):.3g}, pseudo-time step {float(stats.dt):.3g} s); "
                "simulate integrates the transient instead", reason="steady")
        if float(margin) < -DOMAIN_TOLERANCE:
            raise SolveError(f"steady_state: the stationary state of scene {scene.name!r} lies outside the model's domain "
                             f"(a variance {float(margin):.2g} of the largest)", reason="domain")
    return SteadyState(
        scene, d.collision_work, d.internal_work, d.input_work, energy, off_c, off_i,
        state.second_moment, state.mean, stats.iterations, stats.rejected, stats.residual,
        wall_time=float("nan") if traced else time.perf_counter() - tic)
