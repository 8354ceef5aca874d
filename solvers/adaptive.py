"""Adaptive integration of any smooth right-hand side with diffrax."""

from __future__ import annotations

from typing import Any, Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jax.flatten_util import ravel_pytree
from jaxtyping import Array, Float, PyTree

from ._flat import flat_field
from ._methods import METHODS, TABLE, evaluations, is_explicit
from ._solution import Solution, SolveError, check_tolerances
from ._structure import Sparsity
from .auto import auto_outputs, auto_run, auto_start, solve_auto
from .mesh_adjoint import explicit_tableau, final_state_mesh_adjoint
from .rosenbrock import AbstractRosenbrock, Rodas4, Rodas5P

__all__ = ["METHODS", "SOLVERS", "WeightedRMS", "controller", "final_state_adaptive", "integrate", "integrate_auto_stage", "is_explicit", "solve_adaptive", "stop_error", "evaluations"]

# The classes of the methods of solvers._methods (which names them, for callers that must not
# import diffrax): diffrax's, and this package's Rosenbrock methods.
SOLVERS: dict[str, type[diffrax.AbstractSolver]] = {
    name: {"rodas5p": Rodas5P, "rodas4": Rodas4}.get(name) or getattr(diffrax, cls) for name, (cls, _, _) in TABLE.items()
}


def _solver(method: str, sparsity: Sparsity | None) -> diffrax.AbstractSolver:
    cls = SOLVERS[method]
    return cls(sparsity=sparsity) if issubclass(cls, AbstractRosenbrock) else cls()


def _flat(vector_field, y0):
    """The diffrax term of ``vector_field`` on the flat state, the flat initial state, and the
    map back (:func:`solvers._flat.flat_field`)."""
    flat0, unravel = ravel_pytree(y0)
    return diffrax.ODETerm(flat_field(vector_field, unravel)), flat0, unravel


def _diffeqsolve(vector_field, y0, ts, solver, controller, dt0, max_steps):
    term, flat0, unravel = _flat(vector_field, y0)
    sol = diffrax.diffeqsolve(
        term,
        solver,
        t0=0.0,
        t1=ts[-1],
        dt0=dt0,
        y0=flat0,
        saveat=diffrax.SaveAt(subs=[diffrax.SubSaveAt(ts=ts), diffrax.SubSaveAt(t1=True)]),
        stepsize_controller=controller,
        max_steps=max_steps,
        throw=False,
    )
    stats = {**sol.stats, "t_reached": sol.ts[1][0], "y_reached": unravel(sol.ys[1][0])}
    return sol.ts[0], jax.vmap(unravel)(sol.ys[0]), sol.result, stats


def _auto_solve(vector_field, y0, ts, controller, max_steps, sparsity, stage="whole", carry=None):
    term, flat0, unravel = _flat(vector_field, y0)
    start = auto_start(term, flat0, ts, controller, sparsity) if carry is None else carry
    final = auto_run(term, ts, controller, max_steps, start, sparsity, explicit_only=stage == "explicit")
    sol_ts, ys, result, stats = auto_outputs(ts, final)
    stats = {**stats, "y_reached": unravel(stats["y_reached"])}
    return (sol_ts, jax.vmap(unravel)(ys), result, stats), final


class WeightedRMS(eqx.Module):
    """The root mean square of the scaled error with a weight per component, √(mean (wᵢeᵢ)²):
    diffrax's RMS norm where a state says that some of its components matter less than their own
    size (``weights``: a pytree like the state, or its flat vector, as the solve flattens it)."""

    weights: Float[Array, " N"]

    def __call__(self, x) -> Array:
        flat, _ = ravel_pytree(x)
        return optx.rms_norm(flat * self.weights)


def controller(rtol, atol, pcoeff=0.0, icoeff=1.0, dcoeff=0.0, dtmin=None, weights=None) -> diffrax.PIDController:
    """diffrax's PID step-size controller with every coefficient an array: traced, so that one
    compile serves every value (and a vmapped solve can take one per lane). ``weights``: the error
    weights of the state's components (a pytree like the state, :class:`WeightedRMS`), or None."""
    extra = {} if weights is None else {"norm": WeightedRMS(ravel_pytree(weights)[0])}
    return diffrax.PIDController(
        rtol=jnp.asarray(rtol, float), atol=jnp.asarray(atol, float), pcoeff=jnp.asarray(pcoeff, float),
        icoeff=jnp.asarray(icoeff, float), dcoeff=jnp.asarray(dcoeff, float),
        dtmin=None if dtmin is None else jnp.asarray(dtmin, float),
        force_dtmin=False, **extra,
    )


def integrate(vector_field, y0, ts, method: str, controller: diffrax.PIDController, max_steps: int,
              sparsity: Sparsity | None = None, dt0: float | None = None):
    """The traceable adaptive solve behind :func:`solve_adaptive` (no checks, no host transfer):
    the saved times (inf where not reached), the saved states, diffrax's result and the step
    statistics with ``t_reached`` and ``y_reached``. It can be jitted and vmapped as a whole
    (``powerbalance``'s compiled scene solves and sweeps do both)."""
    if method == "auto":
        return _auto_solve(vector_field, y0, ts, controller, int(max_steps), sparsity)[0]
    return _diffeqsolve(vector_field, y0, ts, _solver(method, sparsity), controller, dt0, int(max_steps))


def integrate_auto_stage(vector_field, y0, ts, controller: diffrax.PIDController, max_steps: int,
                         sparsity: Sparsity | None = None, stage: str = "explicit", carry=None):
    """``integrate(..., method="auto")`` in two programs, so that a scene that never stiffens
    never compiles Rodas5P (:func:`solvers.auto.auto_run`): ``stage="explicit"`` runs Tsit5's
    stretch until t1 or the first switch; ``stage="resume"`` goes on from its ``carry`` with both
    methods. Returns what :func:`integrate` returns and the carry; where the explicit stage
    stopped to switch (:func:`solvers.auto.needs_implicit` of the carry), its outputs are
    partial and the resumed stage's are the solve's, equal step for step to the one program's."""
    if stage not in ("explicit", "resume"):
        raise ValueError(f"stage: expected 'explicit' or 'resume', got {stage!r}")
    return _auto_solve(vector_field, y0, ts, controller, int(max_steps), sparsity, stage, carry)


_integrate = eqx.filter_jit(integrate)


def final_state_adaptive(
    vector_field: Callable[[Any, PyTree, Any], PyTree],
    y0: PyTree[Float[Array, "..."]],
    t1: Float[Array, ""],
    method: str = "tsit5",
    rtol: float = 1e-10,
    atol: float = 1e-13,
    max_steps: int = 100_000,
    mode: str = "reverse",
    adjoint: str = "mesh",
    sparsity: np.ndarray | Sparsity | None = None,
) -> tuple[PyTree, Array]:
    """The state at ``t1`` and whether the solve succeeded, traceable, for differentiation through the
    solve. ``mode="forward"``: ``diffrax.ForwardMode`` (for ``jax.jacfwd``). ``mode="reverse"``
    (for ``jax.jacrev``/``jax.grad``): with ``adjoint="mesh"`` (the default, explicit Runge–Kutta
    methods) the pullback is taken along the accepted steps (:mod:`solvers.mesh_adjoint`); with
    ``adjoint="checkpoint"``, or for an implicit method, through diffrax's
    ``RecursiveCheckpointAdjoint``. Both give the same derivative, of the same discrete solve, to
    round-off. ``sparsity``: the Jacobian pattern for the Rosenbrock methods (as in
    :func:`solve_adaptive`). The caller checks the success flag on the primal."""
    if method not in SOLVERS:
        raise ValueError(f"method: unknown solver {method!r}; choose one of {', '.join(SOLVERS)}")
    if mode not in ("forward", "reverse"):
        raise ValueError(f"mode: expected 'forward' or 'reverse', got {mode!r}")
    if adjoint not in ("mesh", "checkpoint"):
        raise ValueError(f"adjoint: expected 'mesh' or 'checkpoint', got {adjoint!r}")
    if sparsity is not None and not isinstance(sparsity, Sparsity):
        sparsity = Sparsity(sparsity)
    solver = SOLVERS[method]
    if mode == "reverse" and adjoint == "mesh" and explicit_tableau(solver()) is not None:
        return final_state_mesh_adjoint(vector_field, y0, t1, solver, rtol, atol, max_steps)
    adjoint_ = diffrax.ForwardMode() if mode == "forward" else diffrax.RecursiveCheckpointAdjoint()
    controller = diffrax.PIDController(rtol=jnp.asarray(rtol, float), atol=jnp.asarray(atol, float))
    term, flat0, unravel = _flat(vector_field, y0)
    sol = diffrax.diffeqsolve(
        term, _solver(method, sparsity), t0=0.0, t1=t1, dt0=None, y0=flat0,
        saveat=diffrax.SaveAt(t1=True), stepsize_controller=controller, max_steps=int(max_steps),
        adjoint=adjoint_, throw=False,
    )
    return unravel(sol.ys[-1]), sol.result == diffrax.RESULTS.successful


def solve_adaptive(
    vector_field: Callable[[Any, PyTree, Any], PyTree],
    y0: PyTree[Float[Array, "..."]],
    ts: Float[Array, " T"],
    method: str = "tsit5",
    rtol: float = 1e-6,
    atol: float = 1e-9,
    max_steps: int = 100_000,
    dt0: float | None = None,
    pcoeff: float = 0.0,
    icoeff: float = 1.0,
    dcoeff: float = 0.0,
    dtmin: float | None = None,
    sparsity: np.ndarray | Sparsity | None = None,
) -> Solution:
    """Integrate dy/dt = ``vector_field(t, y, None)`` from ``ts[0] = 0`` to ``ts[-1]``, saving at
    ``ts``, with ``method`` (one of :data:`METHODS`: ``"auto"``, or a diffrax or Rosenbrock solver
    of :data:`SOLVERS`) and a PID step-size controller (``pcoeff``, ``icoeff``, ``dcoeff``; the
    defaults are diffrax's integral controller). ``dtmin``: a step-size floor; a step that would
    fall below it ends the solve with an error (step-size collapse) instead of spending the step
    budget. ``sparsity``: which components of the flat state each rate depends on (a boolean
    matrix, or a :class:`solvers._structure.Sparsity`), used by the implicit steps of ``auto``,
    ``rodas5p`` and ``rodas4``; dense if not given. ``vector_field`` is any ``equinox.Module`` or
    function; it is traced, not specialised, so one compile serves every scene of the same
    shape.

    Raises :class:`SolveError` if the solve stops early (step budget spent, step size
    collapsed, non-finite state), naming the reason and the time reached.
    """
    if method not in METHODS:
        raise ValueError(f"method: unknown solver {method!r}; choose one of {', '.join(METHODS)}")
    check_tolerances(rtol, atol)
    if not (isinstance(max_steps, (int, np.integer)) and max_steps > 0):
        raise ValueError(f"max_steps: must be a positive integer, got {max_steps!r}")
    ts = jnp.asarray(ts, dtype=float)
    if sparsity is not None and not isinstance(sparsity, Sparsity):
        sparsity = Sparsity(sparsity)
    ctrl = controller(rtol, atol, pcoeff, icoeff, dcoeff, dtmin)
    sol_ts, sol_ys, result, sol_stats = _integrate(vector_field, y0, ts, method, ctrl, int(max_steps), sparsity, dt0)
    ok = result == diffrax.RESULTS.successful
    t_reached, y_reached = float(sol_stats.pop("t_reached")), sol_stats.pop("y_reached")
    stats = {k: int(v) for k, v in sol_stats.items() if jnp.ndim(v) == 0}
    if not bool(ok):
        raise stop_error(method, result, np.asarray(sol_ts), np.asarray(ts), t_reached, y_reached, stats, max_steps)
    leaves = jax.tree_util.tree_leaves(sol_ys)
    if not all(bool(jnp.all(jnp.isfinite(x))) for x in leaves):
        raise SolveError(f"{method}: the solution holds NaN or infinity although the solver reported success")
    return Solution(
        ts=sol_ts,
        ys=sol_ys,
        steps=stats["num_accepted_steps"],
        rejected=stats["num_rejected_steps"],
        nfev=evaluations(method, stats, sparsity, sum(np.size(x) for x in jax.tree_util.tree_leaves(y0))),
        status=0,
        message="reached t1",
        method=method,
        stats=stats,
    )


def stop_error(method: str, result: diffrax.RESULTS, saved: np.ndarray, wanted: np.ndarray, t_reached: float,
               y_reached: Any, stats: dict, max_steps: int) -> SolveError:
    """The :class:`SolveError` of a solve that stopped before t1: why (diffrax's words), when,
    between which saved times, and how many steps it took."""
    k = int(np.isfinite(saved).sum())
    if k == 0:
        where = f"before {wanted[min(1, wanted.size - 1)]:.6g} s, nothing saved"
    elif k < wanted.size:
        where = f"between the saved times {wanted[k - 1]:.6g} s and {wanted[k]:.6g} s"
    else:
        where = "at t1"
    return SolveError(
        f"{method} stopped at t = {t_reached:.6g} s, before t1 = {float(wanted[-1]):.6g} s: {_words(result)} "
        f"({where}; {stats.get('num_accepted_steps', '?')} accepted, "
        f"{stats.get('num_rejected_steps', '?')} rejected steps, max_steps = {max_steps})",
        t_reached=t_reached, state=y_reached,
        reason="max_steps" if result == diffrax.RESULTS.max_steps_reached else _words(result),
    )


def _words(result: diffrax.RESULTS) -> str:
    """diffrax's message for a result, without the enumeration's wrapping."""
    text = str(result)
    return text[text.index("<") + 1 : text.rindex(">")] if "<" in text and text.endswith(">") else text
