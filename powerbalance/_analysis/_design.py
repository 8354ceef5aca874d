"""Design by gradient: choose a compliant infill in each gap to minimise the collision work."""

from __future__ import annotations

import dataclasses
import itertools
import time
from typing import Any, Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from solvers import SolveError, final_state_adaptive

from .._models._paper import PowerBalance, State
from .._scene import Scene, anonymous

__all__ = ["Design", "design"]

DEFAULT_BOUNDS = {"contact_stiffness": (1.0, 1000.0), "contact_loss_factor": (0.1, 2.0)}


@dataclasses.dataclass(frozen=True)
class Design:
    """The outcome of :func:`design`: the chosen fields per pair, the objective at the start and
    at the end, what it cost, and a grid search over a uniform infill at the same cost."""

    fields: dict[str, np.ndarray]
    collision_work: np.ndarray
    objective_start: float
    objective: float
    evaluations: int
    solves: int
    wall_time: float
    grid_fields: dict[str, float]
    grid_objective: float
    grid_solves: int
    grid_wall_time: float
    status: str

    def table(self) -> str:
        names = list(self.fields)
        n_pairs = len(self.collision_work)
        head = f"{'pair':>6}" + "".join(f"{f:>22}" for f in names) + f"{'collision work (J)':>22}"
        rows = [head]
        for r in range(n_pairs):
            rows.append(
                f"{f'{r + 1}-{r + 2}':>6}" + "".join(f"{self.fields[f][r]:>22.4g}" for f in names)
                + f"{self.collision_work[r]:>22.5g}"
            )
        rows += [
            "",
            f"objective: {self.objective_start:.5g} J at the start -> {self.objective:.5g} J "
            f"({self.evaluations} gradient evaluations = {self.solves} solve-equivalents, {self.wall_time:.1f} s; {self.status})",
            f"grid search of a uniform infill, {self.grid_solves} solves: {self.grid_objective:.5g} J at "
            + ", ".join(f"{k} = {v:.4g}" for k, v in self.grid_fields.items())
            + f" ({self.grid_wall_time:.1f} s)",
        ]
        return "\n".join(rows)


def _transform(lo: float, hi: float) -> tuple[Callable, Callable]:
    """Unconstrained z ↦ value in (lo, hi): logistic in log space for a range wider than 10×."""
    if lo > 0 and hi / lo > 10:
        a, b = np.log(lo), np.log(hi)
        return (lambda z: jnp.exp(a + (b - a) * jax.nn.sigmoid(z))), (lambda x: _logit((np.log(x) - a) / (b - a)))
    return (lambda z: lo + (hi - lo) * jax.nn.sigmoid(z)), (lambda x: _logit((x - lo) / (hi - lo)))


def _logit(u):
    u = np.clip(u, 1e-6, 1 - 1e-6)
    return np.log(u / (1 - u))


def design(
    scene: Scene,
    t1: float = 12.0,
    *,
    bounds: dict[str, tuple[float, float]] | None = None,
    objective: str | Callable[[PowerBalance, State], Any] = "max_collision_work",
    max_steps: int = 40,
    rtol: float = 1e-8,
    smoothness: float = 0.01,
    grid: bool = True,
) -> Design:
    """Choose per-gap infill properties within ``bounds`` (default: contact stiffness 1–1000 N/m
    and contact loss factor 0.1–2) that minimise ``objective`` at ``t1``, with the BFGS
    minimiser of optimistix and forward-mode gradients through the solve.

    ``objective``: ``"max_collision_work"`` (the largest per-pair collision work, minimised
    through its smooth maximum τ·logsumexp(W/τ), τ = ``smoothness`` × the starting maximum),
    ``"max_internal_work"`` (the largest work inside an oscillator, likewise),
    ``"total_collision_work"``, or a function ``(model, final_state) -> scalar``. With ``grid``,
    a grid search over a uniform infill (the same values in every gap) spends the same number
    of solve-equivalents, for comparison. Each gradient evaluation is counted as 1 + (number
    of parameters) solve-equivalents, the cost of forward mode.
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene: expected a powerbalance.Scene, got {type(scene).__name__}")
    if scene.n < 2:
        raise ValueError(f"scene: a design needs at least one gap, got n = {scene.n}")
    if not (np.isfinite(t1) and t1 > 0):
        raise ValueError(f"t1: must be > 0 and finite, got {t1!r}")
    bounds = dict(DEFAULT_BOUNDS if bounds is None else bounds)
    for field, b in bounds.items():
        if field not in ("gap", "contact_stiffness", "contact_loss_factor"):
            raise ValueError(f"bounds: {field!r} is not a per-gap field (gap, contact_stiffness, contact_loss_factor)")
        lo, hi = (float(v) for v in b)
        if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo and (lo > 0 or field == "contact_loss_factor") and lo >= 0):
            raise ValueError(f"bounds[{field!r}]: expected 0 <= lo < hi (lo > 0 for {field}), got {b!r}")
        bounds[field] = (lo, hi)
    if not (isinstance(max_steps, int) and max_steps >= 1):
        raise ValueError(f"max_steps: must be a positive integer, got {max_steps!r}")
    fields = tuple(bounds)
    maps = {f: _transform(*bounds[f]) for f in fields}
    n_pairs = scene.n - 1

    def final(values: dict[str, Any]) -> tuple[PowerBalance, State, Any]:
        s = eqx.tree_at(lambda sc: [getattr(sc, f) for f in fields], scene, [values[f] for f in fields])
        model = PowerBalance(s)
        y, ok = final_state_adaptive(model.vector_field, model.initial_state(), jnp.asarray(float(t1)), "tsit5",
                                     rtol, rtol * 1e-3, 100_000, "forward")
        return model, y, ok

    def raw_objective(model: PowerBalance, y: State) -> Any:
        if callable(objective):
            return objective(model, y)
        if objective == "total_collision_work":
            return jnp.sum(y.collision_work)
        if objective == "max_internal_work":
            return jnp.max(y.internal_work)
        return jnp.max(y.collision_work)

    start_values = {f: getattr(scene, f) for f in fields}
    for f in fields:
        lo, hi = bounds[f]
        start_values[f] = jnp.clip(start_values[f], lo, hi)
    t_start = time.perf_counter()
    scene = anonymous(scene)
    model0, y0, ok0 = eqx.filter_jit(final)(start_values)
    if not bool(ok0):
        raise SolveError("design: the solve at the starting point failed (step budget)")
    start = float(raw_objective(model0, y0))
    if objective in ("max_collision_work", "max_internal_work"):
        tau = smoothness * max(start, 1e-30)
        which = "collision_work" if objective == "max_collision_work" else "internal_work"

        def smooth(model, y):
            return tau * jax.nn.logsumexp(getattr(y, which) / tau)
    elif objective in ("total_collision_work",) or callable(objective):
        smooth = raw_objective
    else:
        raise ValueError(
            "objective: expected 'max_collision_work', 'max_internal_work', 'total_collision_work' or a function, "
            f"got {objective!r}"
        )

    def fn(z, args):
        values = {f: maps[f][0](z[f]) for f in fields}
        model, y, ok = final(values)
        # A solve that stops early must not look like a low objective: +inf makes the line
        # search reject the step.
        return jnp.where(ok, smooth(model, y), jnp.inf), y.collision_work

    z0 = {f: jnp.asarray(maps[f][1](np.asarray(start_values[f]))) for f in fields}
    # BFGS starts from the identity Hessian, so its first steps are as long as the gradient:
    # scale the objective so that the starting gradient has unit norm in the unconstrained
    # coordinates (one extra gradient evaluation).
    g0 = eqx.filter_jit(jax.jacfwd(lambda z: fn(z, None)[0]))(z0)
    g_norm = float(jnp.sqrt(sum(jnp.sum(g * g) for g in jax.tree_util.tree_leaves(g0))))
    scale = 1.0 / g_norm if g_norm > 0 else 1.0

    def scaled(z, args):
        value, aux = fn(z, args)
        return scale * value, aux

    sol = optx.minimise(scaled, optx.BFGS(rtol=1e-6, atol=1e-9), z0, has_aux=True, max_steps=max_steps, throw=False,
                        options={"autodiff_mode": "fwd"})
    chosen = {f: np.asarray(maps[f][0](sol.value[f])) for f in fields}
    model1, y1, ok1 = eqx.filter_jit(final)({f: jnp.asarray(v) for f, v in chosen.items()})
    if not bool(ok1):
        raise SolveError("design: the solve at the chosen infill failed (step budget)")
    wall = time.perf_counter() - t_start
    reached = float(raw_objective(model1, y1))
    evaluations = int(sol.stats["num_steps"]) + 2  # the scaling gradient and the final solve
    solves = evaluations * (1 + len(fields) * n_pairs)

    grid_best, grid_fields, grid_solves, grid_wall = float("nan"), {}, 0, 0.0
    if grid:
        per_axis = max(int(np.floor(solves ** (1 / len(fields)))), 2)
        axes = {}
        for f in fields:
            lo, hi = bounds[f]
            axes[f] = np.geomspace(lo, hi, per_axis) if (lo > 0 and hi / lo > 10) else np.linspace(lo, hi, per_axis)
        def grid_objective(vals):
            model, y, ok = final(vals)
            return jnp.where(ok, raw_objective(model, y), jnp.nan)

        batched = eqx.filter_jit(jax.vmap(grid_objective))
        combos = list(itertools.product(*(axes[f] for f in fields)))
        values = {f: jnp.asarray([[c[i]] * n_pairs for c in combos]) for i, f in enumerate(fields)}
        t_grid = time.perf_counter()
        objectives = np.asarray(batched(values))
        grid_wall = time.perf_counter() - t_grid
        best = int(np.nanargmin(objectives))
        grid_best = float(objectives[best])
        grid_fields = {f: float(combos[best][i]) for i, f in enumerate(fields)}
        grid_solves = len(combos)
    return Design(
        fields=chosen,
        collision_work=np.asarray(y1.collision_work),
        objective_start=start,
        objective=reached,
        evaluations=evaluations,
        solves=solves,
        wall_time=wall,
        grid_fields=grid_fields,
        grid_objective=grid_best,
        grid_solves=grid_solves,
        grid_wall_time=grid_wall,
        status="converged" if sol.result == optx.RESULTS.successful else f"stopped after {max_steps} steps, not converged",
    )
