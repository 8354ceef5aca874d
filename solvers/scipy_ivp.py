"""``scipy.integrate.solve_ivp`` on the same right-hand side, jitted, with a ``jax.jacfwd``
Jacobian for the implicit methods."""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree
from scipy.integrate import solve_ivp

from ._host import host_problem
from ._solution import Solution, SolveError, check_tolerances

__all__ = ["SCIPY_METHODS", "solve_scipy"]

SCIPY_METHODS = ("RK45", "RK23", "DOP853", "LSODA", "Radau", "BDF")
_IMPLICIT = ("LSODA", "Radau", "BDF")


def solve_scipy(
    vector_field: Callable[[Any, PyTree, Any], PyTree],
    y0: PyTree[Float[Array, "..."]],
    ts: Float[Array, " T"],
    method: str = "DOP853",
    rtol: float = 1e-6,
    atol: float = 1e-9,
) -> Solution:
    """Integrate with ``scipy.integrate.solve_ivp(method=...)`` from ``ts[0] = 0`` to ``ts[-1]``,
    saving at ``ts``. The state pytree is flattened; the right-hand side (and, for ``LSODA``,
    ``Radau`` and ``BDF``, its Jacobian by ``jax.jacfwd``) is compiled once per call.
    ``stats["compile_s"]`` holds the compile time apart from the solve. ``solve_ivp`` does not
    report its steps: ``steps`` and ``rejected`` are −1; ``nfev`` is its own count."""
    if method not in SCIPY_METHODS:
        raise ValueError(f"method: unknown solve_ivp method {method!r}; choose one of {', '.join(SCIPY_METHODS)}")
    check_tolerances(rtol, atol)
    problem = host_problem(vector_field, y0, jacobian=method in _IMPLICIT)
    ts = np.asarray(ts, dtype=float)
    options = {"jac": problem.jac} if method in _IMPLICIT else {}
    try:
        sol = solve_ivp(
            problem.fun, (0.0, float(ts[-1])), problem.y0, method=method, t_eval=ts,
            rtol=rtol, atol=atol, **options,
        )
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as e:
        # e.g. Radau's LU of a Jacobian gone non-finite: "array must not contain infs or NaNs"
        raise SolveError(f"scipy-{method} (solve_ivp) failed before t1 = {ts[-1]:.6g} s: {e}") from None
    if sol.status != 0:
        reached = float(sol.t[-1]) if sol.t.size else 0.0
        raise SolveError(f"scipy-{method} (solve_ivp) stopped at t = {reached:.6g} s before t1 = {ts[-1]:.6g} s: {sol.message}")
    if not np.all(np.isfinite(sol.y)):
        raise SolveError(f"scipy-{method} (solve_ivp): the solution holds NaN or infinity")
    ys = jax.vmap(problem.unravel)(jnp.asarray(sol.y.T))
    return Solution(
        ts=jnp.asarray(sol.t), ys=ys, steps=-1, rejected=-1, nfev=int(sol.nfev), status=0,
        message=str(sol.message), method=f"scipy-{method}",
        stats={"njev": int(sol.njev), "nlu": int(sol.nlu), "compile_s": problem.compile_s},
    )
