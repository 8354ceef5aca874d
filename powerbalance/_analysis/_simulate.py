"""`simulate`: one scene, one solver, a Result."""

from __future__ import annotations

import dataclasses
import time
import warnings
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

# What a solve served from disk needs, and no more (powerbalance._analysis._exported): diffrax,
# SciPy's integrators and the sparsity patterns are imported where a traced or host solve needs them.
from solvers._methods import METHODS, evaluations, is_explicit
from solvers._solution import Solution, SolveError, check_tolerances
from solvers.paper import PaperScheme

from .._limits import check_memory
from .._models._base import AbstractModel, as_model
from .._models._domain import domain_message
from .._result import Result
from .._scene import Scene, ValidityWarning, anonymous, caller_stacklevel, check_horizon
from ._exported import solve_stored
from ._program import DOMAIN_TOLERANCE, config_of, scene_values, solve_scene, widths_of

__all__ = ["simulate", "step_budget", "DEFAULT_SOLVER", "STEPS_PER_CYCLE", "WIDTH_TOLERANCE"]

DEFAULT_SOLVER = "auto"

# Solvers that factorise a dense Jacobian of the whole state (diffrax's implicit methods, and the
# host solvers' implicit methods).
_DENSE_JACOBIAN = ("kvaerno3", "kvaerno4", "kvaerno5", "impliciteuler", "scipy-Radau", "scipy-BDF", "scipy-LSODA",
                   "cvode-BDF", "cvode-Adams")


def _check_size(n: int, saved: int, solver: str, size: int | None = None) -> None:
    """Refuse up front a solve whose histories (and, for a dense implicit solver, Jacobian) cannot
    fit in memory: the saved states, their unravelled copy and the solver's own buffer, 8 bytes
    per value of the state (5n − 2 values for the paper model)."""
    size = 5 * n - 2 if size is None else size
    check_memory(3 * 8.0 * saved * size, f"n = {n} oscillators with {saved} saved times",
                 "save fewer times (n_save or ts) or split the row")
    if solver in _DENSE_JACOBIAN:
        check_memory(3 * 8.0 * size * size, f"solver {solver!r} on n = {n} oscillators (a dense {size} x {size} Jacobian)",
                     "use the default solver, whose Jacobian is banded")


# The default step budget (max_steps) of the adaptive solves. Explicit methods: STEPS_PER_CYCLE
# steps per cycle of the row's fastest oscillator (t1 * max f_r cycles), rounded up to a power of
# two (the budget is a compile-time constant: a handful of values keeps compiles shared), at least
# MIN_STEPS. Measured on the fuzz scenes (benchmarks/robustness.py): explicit solves of scenes
# that never stiffen took at most 268 steps per cycle (1000 scenes), so a stiff scene stops an
# explicit method within a few times what it would need if it were not stiff. The default ("auto")
# and the implicit methods do not stall on a pinned phase; their budget is one constant,
# IMPLICIT_STEPS, far above the most the default took on any fuzz scene.
STEPS_PER_CYCLE = 1_000
MIN_STEPS = 2**13
IMPLICIT_STEPS = 2**22


def step_budget(scene: Scene, t1: float, solver: str) -> int:
    """The default ``max_steps`` of an adaptive solve of ``scene`` to ``t1`` (see
    ``STEPS_PER_CYCLE``): small for the explicit methods, so that a stiff scene stops them early
    with a message naming the stiff pair instead of spending 10⁵ steps first."""
    f_max = float(np.max(np.sqrt(np.asarray(scene.stiffness) / np.asarray(scene.mass)))) / (2 * np.pi)
    return budget_for_cycles(t1 * f_max, solver)


def budget_for_cycles(cycles: float, solver: str) -> int:
    """:func:`step_budget` for ``cycles`` cycles of the fastest oscillator (t1 · max fᵣ); a sweep
    passes its most demanding scene's."""
    if not is_explicit(solver):
        return IMPLICIT_STEPS
    raw = max(MIN_STEPS, STEPS_PER_CYCLE * cycles)
    return int(2 ** min(int(np.ceil(np.log2(raw))), 30))


# simulate's former keywords, now options of the model or the scheme object: where each one goes
MOVED_OPTIONS = {
    "regularisation": "the model object, pb.PaperModel(regularisation=...)",
    "refinement": "the scheme object, pb.PaperScheme(refinement=...)",
    "rates": "the scheme object, pb.PaperScheme(rates=...)",
    "phase_update": "the scheme object, pb.PaperScheme(phase_update=...)",
    "phase_drift": ("the model object, pb.PaperModel(phase_drift=...), for the adaptive solvers, or on the scheme "
                    "object, pb.PaperScheme(phase_drift=...), for the paper scheme"),
}


def solver_object(solver: Any) -> tuple[str, Any]:
    """The name of ``solver`` and its solver object (None for a name that stands for no object):
    ``"paper"`` is :class:`PaperScheme` with its defaults; a solver object names the solver it is
    (its ``name``)."""
    if isinstance(solver, str):
        return solver, (PaperScheme() if solver == PaperScheme.name else None)
    name = getattr(solver, "name", None)
    if not isinstance(name, str) or not callable(getattr(solver, "solve", None)):
        raise TypeError(f"solver: expected a solver name or a powerbalance.PaperScheme, got {type(solver).__name__}")
    return name, solver


def _per_element(value, size: int, name: str, what: str) -> np.ndarray:
    """``value`` as ``size`` floats (one number for all, or one per {what}), or an error naming it."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name}: expected a number or {size} numbers (one per {what}), got {value!r}") from None
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != size):
        raise ValueError(f"{name}: expected one number or {size} (one per {what} of the scene), got shape {arr.shape}")
    return np.broadcast_to(arr, (size,))


def simulate(
    scene: Scene,
    t1: float = 12.0,
    *,
    model: str | AbstractModel = "paper",
    solver: str | PaperScheme | None = None,
    rtol: float = 1e-8,
    atol: float = 1e-12,
    max_steps: int | None = None,
    ts: Float[ArrayLike, " T"] | None = None,
    n_save: int = 241,
    energy0: Float[ArrayLike, " n"] | None = None,
    phase0: Float[ArrayLike, " n-1"] | None = None,
    width_check: bool | None = None,
    **solver_options: Any,
) -> Result:
    """Integrate the power balance of ``scene`` from t = 0 to ``t1`` (s).

    ``model``: ``"paper"`` (the default: the paper's energies and difference phases,
    :class:`PaperModel`), ``"moments"`` (the second-moment model, :class:`MomentModel`, which
    agrees with the direct simulation; ``docs/model.md`` § 11), or a model object carrying its
    options (``pb.PaperModel(regularisation=..., phase_drift=...)``, ``pb.MomentModel(bandwidth=3)``).
    Both give the same :class:`Result` (work per pair and oscillator, energies, books).

    ``solver``: ``"auto"`` (the default: Tsit5 while the problem is not stiff, Rodas5P while a
    pinned difference phase makes it stiff, switching as it goes; :mod:`solvers.auto`), a
    diffrax solver by name (``tsit5``, ``dopri5``, ``dopri8``, ``bosh3``, ``kvaerno5``, …) or a
    Rosenbrock method (``rodas5p``, ``rodas4``), all adaptive, with ``rtol``, ``atol``,
    ``max_steps`` (default :func:`step_budget`: per cycle of the fastest oscillator), ``"scipy-<method>"`` (``scipy.integrate.solve_ivp`` with ``RK45``, ``DOP853``,
    ``LSODA``, ``Radau``, ``BDF``, …; ``rtol``, ``atol``), ``"cvode-BDF"`` or ``"cvode-Adams"``
    (SUNDIALS CVODE through scikit-sundae, the ``sundials`` extra; ``rtol``, ``atol``,
    ``max_steps`` between saved times) or ``"paper"`` (the fixed-step scheme of §4 with its
    defaults) or a :class:`PaperScheme` object with its options
    (``solver=pb.PaperScheme(refinement=4, rates="model", phase_drift=1.0, phase_update="phase")``:
    ``refinement`` K, default 1; ``rates`` ``"printed"`` (default) or ``"model"``; ``phase_drift``
    2 as printed (default) or 1 as eq. 33; ``phase_update`` ``"cosine"`` as printed (default) or
    ``"phase"``). An option that the chosen solver does not take (``max_steps`` with SciPy, a
    controller option with the paper scheme, …) is an error, not ignored; so is one of the former
    keywords ``regularisation``, ``phase_drift`` (now on the model object) and ``refinement``,
    ``rates``, ``phase_update`` (now on the scheme object), with where it goes.
    ``ts``: saved times (default ``n_save`` evenly spaced in [0, t1]). ``energy0``, ``phase0``:
    the initial state (default at rest, with the phases of eq. 66).

    ``solver`` defaults to the model's own (``"auto"`` for the paper model, ``"tsit5"`` for the
    second-moment model, which is not stiff).

    ``width_check``: solve a second time with ``phase_width`` divided by 10 and report, in
    ``Result.width_change``, how much the total collision work moves (relative), with a
    :class:`ValidityWarning` above :data:`WIDTH_TOLERANCE`. ``None`` (default): only where a pinned
    difference phase was seen (``solver="auto"`` switched to its implicit method), the case in
    which the paper's phase equation makes the answer depend on the width (``docs/model.md`` § 6);
    ``True``: always; ``False``: never.
    """
    for key, where in MOVED_OPTIONS.items():
        if key in solver_options:
            raise TypeError(f"simulate() got {key!r}: give it on {where}")
    if width_check not in (None, True, False):
        raise ValueError(f"width_check: expected None, True or False, got {width_check!r}")
    spec = as_model(model)
    solver, scheme = solver_object(spec.default_solver if solver is None else solver)
    spec.check_options(solver, energy0, phase0, width_check)
    if not isinstance(scene, Scene):
        raise TypeError(f"scene: expected a powerbalance.Scene, got {type(scene).__name__}")
    spec.check_scene(scene)
    t1 = check_horizon(t1)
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
        e = _per_element(energy0, scene.n, "energy0", "oscillator")
        if not np.all(np.isfinite(e)) or np.any(e < 0):
            raise ValueError(f"energy0: must be finite and >= 0, got {e.tolist()!r}")
    if phase0 is not None:
        p = _per_element(phase0, scene.n - 1, "phase0", "pair")
        if not np.all(np.isfinite(p)):
            raise ValueError(f"phase0: must be finite, got {p.tolist()!r}")

    if solver.startswith("scipy-") and max_steps is not None:
        raise ValueError(f"max_steps: scipy.integrate.solve_ivp has no step budget; not an option of solver={solver!r}")
    if (solver.startswith("scipy-") or solver.startswith("cvode-") or scheme is not None) and solver_options:
        raise ValueError(f"{next(iter(solver_options))}: not an option of solver={solver!r}")
    degrading = scene.damage is not None
    _check_size(scene.n, len(ts), solver, spec.state_size(scene.n, _breakpoints(scene), degrading))
    spec.warn_cost(scene.n)
    if solver in METHODS:
        budget = step_budget(scene, float(ts[-1]), solver) if max_steps is None else max_steps
        if not (isinstance(budget, (int, np.integer)) and budget > 0):
            raise ValueError(f"max_steps: must be a positive integer, got {budget!r}")
        check_tolerances(rtol, atol)

    def solve(spec, dips="warn"):
        if solver in METHODS and solver_options:
            return _solve_adaptive_options(scene, spec, solver, ts, rtol, atol, budget, energy0, phase0, solver_options)
        if solver in METHODS:
            return _solve_compiled(scene, spec, solver, ts, rtol, atol, budget, energy0, phase0, dips=dips)
        return _solve_other(scene, spec, solver, scheme, ts, rtol, atol, max_steps, energy0, phase0)

    # the model's variants in turn (the second-moment model's input="auto": the equivalent input
    # where its final state is in the domain, the exact spectral input where it is not,
    # docs/model.md § 11.7)
    attempts = spec.attempts()
    for k, attempt in enumerate(attempts):
        if k > 0:
            _check_size(scene.n, len(ts), solver, attempt.state_size(scene.n, _breakpoints(scene), degrading))
        try:
            sol, model = solve(attempt)
            break
        except SolveError as error:
            if error.reason != "domain" or k == len(attempts) - 1:
                raise
    result = Result(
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
        wall_time=sol.stats.get("wall_time", float("nan")),
        stiff_steps=int(sol.stats.get("num_stiff_steps", 0)),
        switches=int(sol.stats.get("num_switches", 0)),
    )
    widths = widths_of(spec)
    if widths is not None and (width_check or (width_check is None and result.stiff_steps > 0)):
        finer = eqx.tree_at(lambda r: r.phase_width, widths, widths.phase_width / 10)
        options = dict(
            model=spec.with_widths(finer), solver=solver if scheme is None else scheme, rtol=rtol, atol=atol,
            max_steps=max_steps, ts=ts, energy0=energy0, phase0=phase0, width_check=False, **solver_options,
        )
        result = _with_width_change(result, scene, t1, options)
    return result


def padded_times(ts) -> np.ndarray:
    """The saved times padded with copies of t1 to the next power of two (at least 2): the compiled
    solve is specialised on their number, so every ``n_save`` up to that power shares one program
    (the steps do not depend on the saved times: diffrax interpolates between its steps)."""
    ts = np.asarray(ts, float)
    size = max(2, 1 << (ts.size - 1).bit_length())
    return np.concatenate([ts, np.full(size - ts.size, ts[-1])])


def _breakpoints(scene: Scene) -> int:
    return int(np.size(scene.spectrum.breakpoints()))


def _solve_compiled(scene, spec, method, ts, rtol, atol, budget, energy0, phase0, dips="warn"):
    """The adaptive solve through the compiled program (:mod:`._program`): one dispatch, the
    checks on the device, one transfer of the flags. ``dips``: a second-moment solve whose final
    state is in the domain but an earlier saved one is not warns (``"warn"``) or is refused
    (``"raise"``, a :class:`SolveError` of reason ``"domain"``)."""
    config = config_of(spec, scene.n, method, budget)
    e0 = None if energy0 is None else np.broadcast_to(np.asarray(energy0, float), (scene.n,))
    p0 = None if phase0 is None else np.broadcast_to(np.asarray(phase0, float), (scene.n - 1,))
    start = time.perf_counter()
    args = (scene_values(scene), widths_of(spec), padded_times(ts), np.float64(rtol), np.float64(atol), e0, p0)
    # the program kept on disk where the store is on (the command line's), without tracing;
    # None where it is off, or where the solve failed or stiffened: then the traced path below
    served = solve_stored(*args, config=dataclasses.replace(config, stage="explicit") if method == "auto" else config)
    if served is not None:
        model, out = served
    elif method == "auto":
        from solvers.auto import needs_implicit

        # Tsit5's stretch first, in a program without Rodas5P; the implicit method is compiled
        # (or loaded) only if this scene stiffens, and the solve goes on from where it stopped.
        model, out = solve_scene(*args, config=dataclasses.replace(config, stage="explicit"))
        if bool(needs_implicit(out.carry)):
            model, out = solve_scene(*args, carry=out.carry, config=dataclasses.replace(config, stage="resume"))
    else:
        model, out = solve_scene(*args, config=config)
    out = eqx.tree_at(lambda o: (o.ts, o.ys), out, (out.ts[: len(ts)], jax.tree_util.tree_map(lambda a: a[: len(ts)], out.ys)))
    code = 0 if out.result is None else out.result._value
    code, stats, finite, margin, t_reached = jax.device_get((code, out.stats, out.finite, out.margin, out.t_reached))
    wall = time.perf_counter() - start
    stats = {k: int(v) for k, v in stats.items()}
    if int(code) != 0:
        from solvers.adaptive import stop_error

        error = stop_error(method, out.result, np.asarray(out.ts), np.asarray(ts), float(t_reached), out.y_reached, stats, budget)
        raise spec.diagnose(model, error, method) from None
    if not bool(finite):
        raise SolveError(f"{method}: the solution holds NaN or infinity although the solver reported success")
    if float(margin) < -DOMAIN_TOLERANCE:
        raise SolveError(domain_message(model, jax.tree_util.tree_map(lambda a: a[-1], out.ys), float(ts[-1])), reason="domain")
    if out.saved_margin is not None:
        early = np.asarray(out.saved_margin)[: len(ts)]
        bad = np.flatnonzero(early < -DOMAIN_TOLERANCE)
        if bad.size and dips == "raise":
            k = int(bad[-1])
            raise SolveError(f"the second-moment model's saved states up to t = {float(ts[k]):.4g} s hold a negative variance "
                             f"(at worst {float(early.min()):.2g} of the largest)", reason="domain")
        if bad.size:
            k = int(bad[-1])
            warnings.warn(
                f"the second-moment model's saved states up to t = {float(ts[k]):.4g} s hold a negative variance "
                f"(at worst {float(early.min()):.2g} of the largest; the final state is in the domain): the transient "
                f"from rest under its input term dips below zero (docs/model.md § 11.7); read the histories after "
                f"t = {float(ts[min(k + 1, len(ts) - 1)]):.4g} s only, or take pb.MomentModel(input='spectral'), exact "
                f"from rest", ValidityWarning, stacklevel=caller_stacklevel())
    degrading = scene.damage is not None
    sol = Solution(
        ts=out.ts, ys=out.ys, steps=stats["num_accepted_steps"], rejected=stats["num_rejected_steps"],
        nfev=evaluations(method, stats, lambda: spec.jacobian_sparsity(scene.n, degrading), spec.state_size(scene.n, 0, degrading)),
        status=0, message="reached t1", method=method, stats={**stats, "wall_time": wall},
    )
    return sol, model


def _bound(scene, spec):
    """``spec`` bound to ``scene`` (anonymous), its widths the float64 scalars of the compiled solves."""
    return spec.with_widths(widths_of(spec)).bind(anonymous(scene))


def _solve_adaptive_options(scene, spec, method, ts, rtol, atol, budget, energy0, phase0, options):
    """An adaptive solve with controller options (``pcoeff``, ``dtmin``, …): through
    :func:`solvers.solve_adaptive`, which takes them."""
    from solvers import solve_adaptive

    model = _bound(scene, spec)
    y0 = model.initial_state(energy0, phase0)
    sparsity = spec.jacobian_sparsity(scene.n, scene.damage is not None)
    start = time.perf_counter()
    try:
        sol = solve_adaptive(model.vector_field, y0, ts, method=method, rtol=rtol, atol=atol, max_steps=budget,
                             sparsity=sparsity, **options)
    except SolveError as error:
        raise spec.diagnose(model, error, method) from None
    sol = dataclasses.replace(sol, stats={**sol.stats, "wall_time": time.perf_counter() - start})
    spec.check_domain(model, sol)
    return sol, model


def _solve_other(scene, spec, solver, scheme, ts, rtol, atol, max_steps, energy0, phase0):
    """A solver object's own solve (the paper's fixed-step scheme, ``scheme``) and the host solvers
    (SciPy, CVODE)."""
    from solvers import CVODE_METHODS, SCIPY_METHODS, solve_cvode, solve_scipy

    model = _bound(scene, spec if scheme is None else spec.for_scheme())
    y0 = model.initial_state(energy0, phase0)
    ts = jnp.asarray(ts)
    start = time.perf_counter()
    if scheme is not None:
        sol = scheme.solve(model, y0, ts, max_steps)
    elif solver.startswith("scipy-") and solver[6:] in SCIPY_METHODS:
        sol = solve_scipy(model.vector_field, y0, ts, method=solver[6:], rtol=rtol, atol=atol)
    elif solver.startswith("cvode-") and solver[6:] in CVODE_METHODS:
        steps = {} if max_steps is None else {"max_steps": max_steps}
        sol = solve_cvode(model.vector_field, y0, ts, method=solver[6:], rtol=rtol, atol=atol, **steps)
    else:
        host_names = ", ".join([f"scipy-{m}" for m in SCIPY_METHODS] + [f"cvode-{m}" for m in CVODE_METHODS])
        raise ValueError(f"solver: unknown {solver!r}; choose 'paper', one of {', '.join(METHODS)}, or {host_names}")
    sol = dataclasses.replace(sol, stats={**sol.stats, "wall_time": time.perf_counter() - start})
    spec.check_domain(model, sol)
    return sol, model


# Relative change of the total collision work, when phase_width is divided by 10, above which a
# result is reported width-dependent (ValidityWarning). docs/model.md § 6 gives the measured
# distribution of that change on random rows.
WIDTH_TOLERANCE = 0.1


def _with_width_change(result: Result, scene: Scene, t1: float, options: dict) -> Result:
    """``result`` with ``width_change`` from a second solve at a tenth of the phase width, and a
    ValidityWarning where it exceeds WIDTH_TOLERANCE (or the second solve fails)."""
    try:
        finer = simulate(scene, t1, **options)
    except SolveError as error:
        warnings.warn(
            f"width_check: the solve at phase_width / 10 failed, so the width dependence is unknown ({error})",
            ValidityWarning, stacklevel=caller_stacklevel(),
        )
        return dataclasses.replace(result, width_change=float("nan"))
    w, w_fine = np.asarray(result.collision_work[-1]), np.asarray(finer.collision_work[-1])
    total = float(np.sum(w))
    change = float((np.sum(w_fine) - total) / total) if total > 0 else 0.0
    out = dataclasses.replace(result, width_change=change)
    if abs(change) > WIDTH_TOLERANCE:
        r = int(np.argmax(np.abs(w_fine - w)))
        warnings.warn(
            f"the collision work changes by {100 * change:+.3g} % when phase_width is divided by 10 (most on pair "
            f"{r + 1}-{r + 2}): a pinned difference phase makes the paper's model width-dependent on this row "
            f"(docs/model.md § 6); compare phase widths before relying on its collision work",
            ValidityWarning, stacklevel=caller_stacklevel(),
        )
    return out
