"""`simulate`: one scene, one solver, a Result."""

from __future__ import annotations

import time
from typing import Any

import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

from solvers import CVODE_METHODS, METHODS, SCIPY_METHODS, solve_adaptive, solve_cvode, solve_paper, solve_scipy

from ._balance import PowerBalance
from ._limits import check_memory
from ._result import Result
from ._scene import Scene, anonymous
from ._smooth import Regularisation

__all__ = ["simulate", "DEFAULT_SOLVER"]

DEFAULT_SOLVER = "auto"


# Solvers that factorise a dense Jacobian of the whole state (diffrax's implicit methods, and the
# host solvers' implicit methods).
_DENSE_JACOBIAN = ("kvaerno3", "kvaerno4", "kvaerno5", "impliciteuler", "scipy-Radau", "scipy-BDF", "scipy-LSODA",
                   "cvode-BDF", "cvode-Adams")


def _check_size(n: int, saved: int, solver: str) -> None:
    """Refuse up front a solve whose histories (and, for a dense implicit solver, Jacobian) cannot
    fit in memory: the saved states, their unravelled copy and the solver's own buffer, 8 bytes
    per value of the 5n − 2 state values."""
    size = 5 * n - 2
    check_memory(3 * 8.0 * saved * size, f"n = {n} oscillators with {saved} saved times",
                 "save fewer times (n_save or ts) or split the row")
    if solver in _DENSE_JACOBIAN:
        check_memory(3 * 8.0 * size * size, f"solver {solver!r} on n = {n} oscillators (a dense {size} x {size} Jacobian)",
                     "use the default solver, whose Jacobian is banded")


def simulate(
    scene: Scene,
    t1: float = 12.0,
    *,
    solver: str = DEFAULT_SOLVER,
    rtol: float = 1e-8,
    atol: float = 1e-12,
    max_steps: int | None = None,
    ts: Float[ArrayLike, " T"] | None = None,
    n_save: int = 241,
    energy0: Float[ArrayLike, " n"] | None = None,
    phase0: Float[ArrayLike, " n-1"] | None = None,
    regularisation: Regularisation = Regularisation(),
    refinement: int | None = None,
    rates: str | None = None,
    phase_drift: float | None = None,
    phase_update: str | None = None,
    **solver_options: Any,
) -> Result:
    """Integrate the power balance of ``scene`` from t = 0 to ``t1`` (s).

    ``solver``: ``"auto"`` (the default: Tsit5 while the problem is not stiff, Rodas5P while a
    pinned difference phase makes it stiff, switching as it goes; :mod:`solvers.auto`), a
    diffrax solver by name (``tsit5``, ``dopri5``, ``dopri8``, ``bosh3``, ``kvaerno5``, …) or a
    Rosenbrock method (``rodas5p``, ``rodas4``), all adaptive, with ``rtol``, ``atol``,
    ``max_steps`` (default 100 000), ``"scipy-<method>"`` (``scipy.integrate.solve_ivp`` with ``RK45``, ``DOP853``,
    ``LSODA``, ``Radau``, ``BDF``, …; ``rtol``, ``atol``), ``"cvode-BDF"`` or ``"cvode-Adams"``
    (SUNDIALS CVODE through scikit-sundae, the ``sundials`` extra; ``rtol``, ``atol``,
    ``max_steps`` between saved times) or ``"paper"``,
    the fixed-step scheme of §4 (``refinement`` K, default 1; ``rates`` ``"printed"`` (default)
    or ``"model"``; ``phase_drift`` 2 as printed (default) or 1 as eq. 33; ``phase_update``
    ``"cosine"`` as printed (default) or ``"phase"``). An option that the chosen solver does not
    take (``refinement`` with an adaptive solver, ``max_steps`` with SciPy, …) is an error, not
    ignored.
    ``ts``: saved times (default ``n_save`` evenly spaced in [0, t1]). ``energy0``, ``phase0``:
    the initial state (default at rest, with the phases of eq. 66). ``regularisation``: the model's
    widths.
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene: expected a powerbalance.Scene, got {type(scene).__name__}")
    if not (np.isfinite(t1) and t1 > 0):
        raise ValueError(f"t1: must be > 0 and finite, got {t1!r}")
    if ts is None:
        if not (isinstance(n_save, (int, np.integer)) and n_save >= 2):
            raise ValueError(f"n_save: must be an integer >= 2, got {n_save!r}")
        ts = np.linspace(0.0, float(t1), int(n_save))
    else:
        ts = np.asarray(ts, dtype=float)
        if ts.ndim != 1 or ts.size < 1 or ts[0] < 0 or np.any(np.diff(ts) < 0) or not np.all(np.isfinite(ts)):
            raise ValueError(f"ts: expected increasing finite times >= 0, got {ts.tolist()!r}")
        if ts[0] != 0.0:
            ts = np.concatenate([[0.0], ts])
        if not np.isclose(ts[-1], t1):
            raise ValueError(f"ts: the last saved time {ts[-1]!r} must equal t1 = {t1!r}")
    if energy0 is not None:
        e = np.broadcast_to(np.asarray(energy0, dtype=float), (scene.n,))
        if not np.all(np.isfinite(e)) or np.any(e < 0):
            raise ValueError(f"energy0: must be finite and >= 0, got {e.tolist()!r}")
    if phase0 is not None:
        p = np.broadcast_to(np.asarray(phase0, dtype=float), (scene.n - 1,))
        if not np.all(np.isfinite(p)):
            raise ValueError(f"phase0: must be finite, got {p.tolist()!r}")

    scheme_options = {"refinement": refinement, "rates": rates, "phase_update": phase_update}
    if solver != "paper":
        given = [k for k, v in scheme_options.items() if v is not None]
        if given:
            raise ValueError(f"{given[0]}: an option of the paper scheme (solver='paper'), not of solver={solver!r}")
    if solver.startswith("scipy-") and max_steps is not None:
        raise ValueError(f"max_steps: scipy.integrate.solve_ivp has no step budget; not an option of solver={solver!r}")
    if (solver.startswith("scipy-") or solver.startswith("cvode-") or solver == "paper") and solver_options:
        raise ValueError(f"{next(iter(solver_options))}: not an option of solver={solver!r}")
    _check_size(scene.n, len(ts), solver)
    model = PowerBalance(anonymous(scene), regularisation)
    y0 = model.initial_state(energy0, phase0)
    ts = jnp.asarray(ts)
    start = time.perf_counter()
    if solver == "paper":
        drift = 2.0 if phase_drift is None else phase_drift
        steps = {} if max_steps is None else {"max_steps": max_steps}
        sol = solve_paper(
            model, y0, ts, refinement=1 if refinement is None else refinement, rates=rates or "printed",
            phase_drift=drift, phase_update=phase_update or "cosine", **steps,
        )
    elif solver.startswith("scipy-") and solver[6:] in SCIPY_METHODS:
        sol = solve_scipy(model.vector_field, y0, ts, method=solver[6:], rtol=rtol, atol=atol)
    elif solver.startswith("cvode-") and solver[6:] in CVODE_METHODS:
        steps = {} if max_steps is None else {"max_steps": max_steps}
        sol = solve_cvode(model.vector_field, y0, ts, method=solver[6:], rtol=rtol, atol=atol, **steps)
    elif solver in METHODS:
        if phase_drift not in (None, 1.0):
            model = PowerBalance(anonymous(scene), regularisation, phase_drift=float(phase_drift))
        sol = solve_adaptive(
            model.vector_field, y0, ts, method=solver, rtol=rtol, atol=atol,
            max_steps=100_000 if max_steps is None else max_steps, sparsity=model.jacobian_sparsity(), **solver_options,
        )
    else:
        host_names = ", ".join([f"scipy-{m}" for m in SCIPY_METHODS] + [f"cvode-{m}" for m in CVODE_METHODS])
        raise ValueError(f"solver: unknown {solver!r}; choose 'paper', one of {', '.join(METHODS)}, or {host_names}")
    wall = time.perf_counter() - start
    return Result(
        ts=sol.ts,
        state=sol.ys,
        model=model,
        scene=scene,
        steps=sol.steps,
        rejected_steps=sol.rejected,
        rhs_evaluations=sol.nfev,
        status=sol.status,
        message=sol.message,
        solver=sol.method,
        wall_time=wall,
        stiff_steps=int(sol.stats.get("num_stiff_steps", 0)),
        switches=int(sol.stats.get("num_switches", 0)),
    )
