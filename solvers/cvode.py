"""SUNDIALS CVODE (variable-order BDF or Adams) through ``scikit-sundae``, on the same jitted
right-hand side, with a ``jax.jacfwd`` Jacobian for its Newton iterations."""

from __future__ import annotations

import contextlib
import io
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree

from ._host import host_problem
from ._solution import Solution, SolveError, check_tolerances

__all__ = ["CVODE_METHODS", "solve_cvode"]

CVODE_METHODS = ("BDF", "Adams")


@contextlib.contextmanager
def _captured_messages():
    """What scikit-sundae prints while it solves (SUNDIALS' failure messages, e.g.
    ``[CVode, Error: -1] At t = …, mxstep steps taken before reaching tout.``, go to standard
    output), captured so that it reaches the caller inside the ``SolveError`` instead of as a
    stray line."""
    said = io.StringIO()
    with contextlib.redirect_stdout(said), contextlib.redirect_stderr(said):
        yield said
    said.seek(0)


def solve_cvode(
    vector_field: Callable[[Any, PyTree, Any], PyTree],
    y0: PyTree[Float[Array, "..."]],
    ts: Float[Array, " T"],
    method: str = "BDF",
    rtol: float = 1e-6,
    atol: float = 1e-9,
    max_steps: int = 100_000,
) -> Solution:
    """Integrate with CVODE's ``method`` (``"BDF"``, orders 1–5, for stiff problems; ``"Adams"``,
    orders 1–12) from ``ts[0] = 0`` to ``ts[-1]``, saving at ``ts``, with a dense linear solver
    and the exact Jacobian. ``max_steps`` bounds the steps between two saved times.
    ``scikit-sundae`` does not report steps: ``steps`` and ``rejected`` are −1; ``nfev`` is
    CVODE's own count; ``stats`` holds ``njev`` and ``compile_s``.

    Needs the optional dependency ``scikit-sundae`` (``pip install "powerbalance[sundials]"``).
    """
    if method not in CVODE_METHODS:
        raise ValueError(f"method: unknown CVODE method {method!r}; choose one of {', '.join(CVODE_METHODS)}")
    check_tolerances(rtol, atol)
    if not (isinstance(max_steps, (int, np.integer)) and max_steps >= 1):
        raise ValueError(f"max_steps: must be an integer >= 1, got {max_steps!r}")
    try:
        from sksundae.cvode import CVODE
    except ImportError as e:  # pragma: no cover - exercised only without the extra
        raise ImportError(
            f"solver 'cvode-{method}' needs scikit-sundae: pip install \"powerbalance[sundials]\""
        ) from e
    problem = host_problem(vector_field, y0, jacobian=True)

    def rhs(t, y, yp):
        yp[:] = problem.fun(t, y)

    def jac(t, y, yp, jj):
        jj[:, :] = problem.jac(t, y)

    ts = np.asarray(ts, dtype=float)
    # CVODE needs at least two output times; a single saved time t1 = 0 is the initial state.
    # With exactly two output times scikit-sundae integrates over the span and returns every step
    # (as solve_ivp without t_eval), which also puts max_steps out of play: ask for a third, in
    # the middle, and keep the first and the last.
    if ts.size >= 3:
        span, keep = ts, slice(None)
    else:
        span, keep = np.array([0.0, 0.5 * float(ts[-1]), float(ts[-1])]), ([0, 2] if ts.size == 2 else [2])
    solver = CVODE(rhs, method=method, rtol=rtol, atol=atol, jacfn=jac, max_num_steps=int(max_steps))
    with _captured_messages() as said:
        sol = solver.solve(span, problem.y0)
    if not sol.success or sol.t.size != span.size:
        reached = float(sol.t[-1]) if sol.t.size else 0.0
        detail = " ".join(said.read().split())
        raise SolveError(
            f"CVODE {method} stopped at t = {reached:.6g} s before t1 = {ts[-1]:.6g} s: {sol.message}"
            + (f" ({detail})" if detail else "")
        )
    y = np.asarray(sol.y)[keep]
    if not np.all(np.isfinite(y)):
        raise SolveError(f"CVODE {method}: the solution holds NaN or infinity")
    ys = jax.vmap(problem.unravel)(jnp.asarray(y))
    return Solution(
        ts=jnp.asarray(ts), ys=ys, steps=-1, rejected=-1, nfev=int(sol.nfev), status=0,
        message=str(sol.message), method=f"cvode-{method}",
        stats={"njev": int(sol.njev), "compile_s": problem.compile_s},
    )
