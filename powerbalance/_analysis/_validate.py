"""How good is the power balance? The model against an ensemble of direct time histories.

:func:`validate` runs both on one scene from rest over [0, t1]: the power balance
(:func:`powerbalance.simulate`) and :func:`powerbalance.simulate_direct` (Newmark, one SDOF per
building, Kelvin–Voigt contacts). It reports, per pair and per oscillator, the direct ensemble's
mean with its 95 % confidence interval, the model's value, and their ratio; and, to find which
relation is responsible where they differ, the per-collision quantities of both: collision rate
against the model's νᵣ (from tᵣ, eq. 41), difference energy against Ê (eq. 31), impact energy
against T̂ (eq. 36), restitution against ε (eq. 43), energy passed against X (eq. 59), contact
duration against t_c (eq. 39) and collision work per collision against the contact's share of
D̂ (eq. 49, Appendix A). The model's side is averaged over the steady second half [t1/2, t1]; so
are the direct collision rate, difference energy and work per collision, while the direct
impact energy, restitution, transfer and duration are means over every contact of the run
(about half of them in the first half; over the second half alone they differ by 0.82–1.03×,
measured on 300 runs, small against the ratios they are compared with). The model keeps the
paper's relations; nothing here is tuned.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._relations import _pair as pair
from .._direct import DirectResult, mean_and_ci, simulate_direct
from .._models._base import AbstractModel, as_model
from .._scene import Scene
from ._simulate import simulate

__all__ = ["Comparison", "Validation", "validate", "trend"]


@dataclasses.dataclass(frozen=True)
class Comparison:
    """One quantity, per pair or per oscillator: the direct ensemble's ``mean`` and the
    half-width ``ci`` of its 95 % confidence interval, and the ``model``'s value; ``ratio`` is
    model / direct. ``samples`` holds the per-realisation values (R, ...) behind the mean."""

    name: str
    unit: str
    mean: np.ndarray
    ci: np.ndarray
    model: np.ndarray
    samples: np.ndarray = dataclasses.field(default=None, repr=False)

    @property
    def ratio(self) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.model / self.mean

    def as_dict(self) -> dict[str, Any]:
        return {
            "unit": self.unit,
            "direct_mean": self.mean.tolist(),
            "direct_ci95": self.ci.tolist(),
            "model": self.model.tolist(),
            "model_over_direct": self.ratio.tolist(),
        }


@dataclasses.dataclass(frozen=True)
class Validation:
    """The comparison of :func:`validate` for one scene.

    ``work``: collision work per pair and internal work per oscillator at t1, and their totals;
    ``steady``: steady-state (second-half) collision power per pair and mean energy per
    oscillator; ``diagnostics``: the per-collision quantities (module docstring says over which
    window each side is taken). ``direct`` is the ensemble itself; the wall times are those of the whole
    ensemble (compile apart) and of one power-balance solve (after a warm-up).
    """

    scene: Scene
    model: str  # "paper" or "moments"
    t1: float
    realizations: int
    seed: int
    contact_law: str
    displacements: str
    work: dict[str, Comparison]
    steady: dict[str, Comparison]
    diagnostics: dict[str, Comparison]
    direct: DirectResult
    result: Any  # the power balance's Result, at the direct ensemble's saved times
    record_run: DirectResult | None  # a scene with a record: the record itself (one run)
    direct_wall_s: float
    direct_compile_s: float
    model_wall_s: float
    books_defect: float  # the direct ensemble's largest relative books defect

    def summary(self) -> dict[str, Any]:
        """Plain Python numbers (the CLI's ``--json`` payload)."""
        return {
            "scene": self.scene.name,
            "model": self.model,
            "t1": self.t1,
            "realizations": self.realizations,
            "seed": self.seed,
            "contact_law": self.contact_law,
            "displacements": self.displacements,
            "amplitudes": self.direct.amplitudes,
            "dt": self.direct.dt,
            "work": {k: v.as_dict() for k, v in self.work.items()},
            "steady": {k: v.as_dict() for k, v in self.steady.items()},
            "diagnostics": {k: v.as_dict() for k, v in self.diagnostics.items()},
            "direct_wall_s": self.direct_wall_s,
            "direct_compile_s": self.direct_compile_s,
            "model_wall_s": self.model_wall_s,
            "direct_books_defect": self.books_defect,
        }

    def table(self) -> str:
        """Markdown: each compared quantity, per entry, direct ± CI, model and ratio."""
        lines = ["| quantity | index | direct (mean ± 95% CI) | model | model / direct |", "| --- | --- | --- | --- | --- |"]
        for group in (self.work, self.steady, self.diagnostics):
            for c in group.values():
                for i in range(c.mean.size):
                    lines.append(
                        f"| {c.name} ({c.unit}) | {i + 1 if c.mean.size > 1 else '—'} | {_g(c.mean.flat[i])} ± {_g(c.ci.flat[i])} "
                        f"| {_g(c.model.flat[i])} | {_g(c.ratio.flat[i], 3)} |"
                    )
        return "\n".join(lines)


def _g(x: float, digits: int = 4) -> str:
    return "—" if not np.isfinite(x) else f"{x:.{digits}g}"


def _compare(name: str, unit: str, samples: Any, model: Any) -> Comparison:
    samples = np.asarray(samples, dtype=float)
    mean, ci = mean_and_ci(samples)
    return Comparison(name, unit, np.atleast_1d(mean), np.atleast_1d(ci), np.atleast_1d(np.asarray(model, float)), samples)


@eqx.filter_jit
def _mean_pair_statistics(model, states):
    """The model's pair statistics at each state, averaged: one compiled program (eagerly, its
    few dozen operations each compiled or loaded a program of their own: 0.5 s of a warm
    `powerbalance validate`)."""
    stats = jax.vmap(lambda y: model.at(y).pair_statistics(y))(states)
    return {k: jnp.mean(v, axis=0) for k, v in stats.items()}


def _model_per_collision(result, late: np.ndarray) -> dict[str, np.ndarray]:
    """The model's per-collision quantities of each pair, averaged over the saved times in
    ``late``: νᵣ, T̂, ε, X, t_c and the contact's share of D̂ (paper model); ν, ½m_i⟨V²⟩, ε and
    the loss per impact (second-moment model, which has no transfer or duration: NaN)."""
    model = result.model
    states = jax.tree_util.tree_map(lambda a: a[late], result.state)
    # each state at its own properties (a degrading scene's, docs/model.md § 14)
    out = {k: np.asarray(v) for k, v in _mean_pair_statistics(model, states).items()}
    for absent in ("transfer", "duration"):  # the second-moment model has neither
        out.setdefault(absent, np.full(model.scene.n - 1, np.nan))
    return out


def _difference_motion(direct: DirectResult, late: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Of the difference motion x = uᵣ − uᵣ₊₁ of the direct ensemble over ``late``: ⟨x²⟩ and
    ⟨ẋ²⟩ per realisation (R, n−1), and Rice's mean rate of up-crossings of the gap by a Gaussian
    process of the ensemble's variances, (1/2π)(σ_ẋ/σ_x) exp(−Δ²/2σ_x²) — the collision rate a
    random response of that size would have (n−1,)."""
    u = np.asarray(direct.displacement)[:, late]
    v = np.asarray(direct.velocity)[:, late]
    x_u = np.mean((u[..., :-1] - u[..., 1:]) ** 2, axis=1)
    x_v = np.mean((v[..., :-1] - v[..., 1:]) ** 2, axis=1)
    var_u, var_v = x_u.mean(axis=0), x_v.mean(axis=0)
    gap = np.asarray(direct.scene.gap)
    rice = np.sqrt(var_v / var_u) / (2 * np.pi) * np.exp(-gap**2 / (2 * var_u))
    return x_u, x_v, rice


def _stages(enabled: bool):
    """A bar over what follows the direct ensemble (compile and solve the power balance, then the
    statistics), which takes seconds with no other feedback; a silent stand-in when disabled."""
    from tqdm.auto import tqdm

    return tqdm(total=3, desc="power balance", unit="stage", disable=not enabled, leave=False)


# The shortest run whose second half holds ten of the direct ensemble's saved times (every 0.05 s).
MIN_T1 = 1.0


def validate(
    scene: Scene,
    t1: float = 60.0,
    realizations: int = 1000,
    seed: int = 0,
    *,
    contact_law: str = "no_tension",
    displacements: str = "relative",
    dt: float | None = None,
    amplitudes: str = "auto",
    model: str | AbstractModel = "paper",
    solver: str | None = None,
    progress: bool = True,
    direct: DirectResult | None = None,
    record_run: DirectResult | None = None,
) -> Validation:
    """Compare the power balance of ``scene`` with ``realizations`` direct time histories (seed
    ``seed``), both from rest over [0, ``t1``] (s).

    ``contact_law``, ``displacements``, ``dt``, ``amplitudes`` (the draw: Gaussian by default):
    options of :func:`simulate_direct`; ``model``
    and ``solver``: the power balance's (as in :func:`powerbalance.simulate`). The second half of the run, [t1/2, t1], is taken as the steady
    state; choose t1 several times the build-up time 1/(ηω) (3 s on the presets) and long enough
    for contacts to be many (60 s by default).

    A modulated or recorded excitation (``docs/model.md`` § 12) is compared the same way, and the
    ensemble keeps its work histories for :func:`powerbalance.plot_history`. The ensemble of a
    scene with a record is its *spectrum with random phases*: Gaussian realisations of the
    record's Welch spectrum under the envelope fitted to its Arias intensity, the process the power
    balance takes; the record itself is run once beside it (``record_run``).

    ``direct`` (and, for a record, ``record_run``): the ensemble of an earlier validation of the
    same scene and t1 (``Validation.direct``), to compare a second model with it without running
    it again; the direct options then come from it.
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene: expected a powerbalance.Scene, got {type(scene).__name__}")
    spec = as_model(model)
    if scene.n < 2:
        raise ValueError(f"scene: validation compares collisions and needs n >= 2 oscillators, got n = {scene.n}")
    if isinstance(realizations, (int, np.integer)) and not isinstance(realizations, bool) and realizations < 2:
        raise ValueError(f"realizations: the statistics need at least 2 realisations (a confidence interval), got {realizations}")
    if isinstance(t1, (int, float, np.floating)) and np.isfinite(t1) and 0 < t1 < MIN_T1:
        raise ValueError(f"t1: {t1:g} s leaves no steady second half to average (the ensemble is saved every "
                         f"0.05 s; the statistics need t1 >= {MIN_T1:g} s, and several build-up times 1/(eta omega))")
    nonstationary = not scene.stationary
    from .._direct._ground_motion import resolve_amplitudes

    resolve_amplitudes(amplitudes)  # named before any work
    if direct is not None:
        if amplitudes != "auto" and isinstance(direct, DirectResult) and amplitudes != direct.amplitudes:
            raise ValueError(f"amplitudes: {amplitudes!r}, but the ensemble given as direct was drawn with {direct.amplitudes!r}")
        if not isinstance(direct, DirectResult) or direct.scene.n != scene.n or direct.scene.name != scene.name:
            raise ValueError(f"direct: expected the DirectResult of an earlier validation of {scene.name!r}")
        if abs(float(direct.ts[-1]) - float(t1)) > 1e-9 * max(1.0, float(t1)):
            raise ValueError(f"direct: its ensemble ends at {float(direct.ts[-1]):g} s, not at t1 = {float(t1):g} s")
        if (scene.damage is None) != (direct.released_work is None):
            raise ValueError(f"direct: an ensemble {'with' if scene.damage is None else 'without'} damage, and the scene "
                             f"{scene.name!r} {'has none' if scene.damage is None else 'degrades'}")
        if nonstationary and direct.work_history is None:
            raise ValueError("direct: a modulated or recorded excitation needs the ensemble's work history (history=True)")
        realizations, seed = direct.realizations, direct.seed
        contact_law, displacements = direct.contact_law, direct.displacements
    else:
        direct = simulate_direct(
            scene, t1, realizations=realizations, seed=seed, dt=dt, contact_law=contact_law,
            displacements=displacements, progress=progress, motion="random", history=nonstationary, amplitudes=amplitudes,
        )
    if scene.record is not None and record_run is None:
        record_run = simulate_direct(scene, t1, dt=dt, contact_law=contact_law, displacements=displacements,
                                     progress=False, motion="record", history=True)
    ts = np.asarray(direct.ts)
    t1 = float(ts[-1])
    stages = _stages(progress)
    stages.set_description("power balance (compile)")
    simulate(scene, t1, ts=ts, model=spec, solver=solver, width_check=False)  # warm-up: compile apart from the timed solve
    stages.update()
    stages.set_description("power balance (timed)")
    start = time.perf_counter()
    result = simulate(scene, t1, ts=ts, model=spec, solver=solver)
    jax.block_until_ready(result.state)
    model_wall = time.perf_counter() - start
    stages.update()
    stages.set_description("statistics")

    late = ts >= 0.5 * t1
    half = int(np.argmax(late))
    span = ts[-1] - ts[half]
    model = _model_per_collision(result, late)
    w_c = np.asarray(result.collision_work)
    w_int = np.asarray(result.internal_work)

    work = {
        "collision_work": _compare("collision work at t1", "J", direct.collision_work, w_c[-1]),
        "internal_work": _compare("internal work at t1", "J", direct.internal_work, w_int[-1]),
        "total_collision_work": _compare("total collision work at t1", "J", np.sum(direct.collision_work, axis=-1), w_c[-1].sum()),
        "total_internal_work": _compare("total internal work at t1", "J", np.sum(direct.internal_work, axis=-1), w_int[-1].sum()),
    }
    if scene.damage is not None:  # docs/model.md § 14: each realisation degraded by its own work
        work["damage_index"] = _compare("damage index at t1", "", direct.damage_index, np.asarray(result.damage_index[-1]))
        work["contact_damage_index"] = _compare("contact damage index at t1", "", direct.contact_damage_index,
                                                np.asarray(result.contact_damage_index[-1]))
        work["released_work"] = _compare("released work at t1", "J", direct.released_work, np.asarray(result.released_work[-1]))
    steady = {
        "collision_power": _compare(
            "steady collision power", "W", direct.steady_collision_power, (w_c[-1] - w_c[half]) / span
        ),
        "energy": _compare(
            "steady mean energy", "J", np.mean(np.asarray(direct.energy)[:, late], axis=1), np.mean(np.asarray(result.energy)[late], axis=0)
        ),
    }
    x_u, x_v, rice = _difference_motion(direct, late)
    m_i = np.asarray(pair.interaction_mass(scene.mass))
    # a degrading ensemble's stiffness: its mean over the realisations and the late saved times
    k = scene.stiffness if direct.stiffness_history is None else np.mean(np.asarray(direct.stiffness_history)[:, late], axis=(0, 1))
    k_i = np.asarray(pair.interaction_stiffness(jnp.asarray(k)))
    diagnostics = {
        "difference_energy": _compare(
            "difference energy ½m_i⟨ẋ²⟩ + ½k_i⟨x²⟩ vs Ê", "J", 0.5 * m_i * x_v + 0.5 * k_i * x_u, model["difference_energy"]
        ),
        "rate": _compare("collisions per second (steady) vs ν", "1/s", direct.steady_collision_rate, model["rate"]),
        "rice_rate": _compare(
            "collisions per second (steady) vs Rice's rate of the direct x (not the model)", "1/s",
            direct.steady_collision_rate, rice,
        ),
        "impact": _compare("impact energy ½m_iδ̇² vs T̂", "J", direct.mean_impact_energy, model["impact"]),
        "restitution": _compare("restitution (energy-weighted) vs ε", "–", direct.energy_restitution, model["restitution"]),
        "transfer": _compare("energy passed r → r+1 per collision vs X", "J", direct.mean_transfer, model["transfer"]),
        "duration": _compare("contact duration vs t_c", "s", direct.mean_duration, model["duration"]),
        "work_per_collision": _compare(
            "collision work per collision (steady) vs share × D̂", "J", direct.steady_work_per_collision,
            model["work_per_collision"],
        ),
    }
    stages.update()
    stages.close()
    return Validation(
        scene=scene, model=spec.name, t1=t1, realizations=direct.realizations, seed=seed, contact_law=contact_law,
        displacements=displacements, work=work, steady=steady, diagnostics=diagnostics, direct=direct,
        result=result, record_run=record_run, direct_wall_s=direct.wall_time, direct_compile_s=direct.compile_time, model_wall_s=model_wall,
        books_defect=float(np.max(np.abs(np.asarray(direct.relative_books_defect)))),
    )


def trend(before: Validation, after: Validation, key: str = "total_collision_work") -> dict[str, Any]:
    """How a total of ``work`` (``"total_collision_work"`` or ``"total_internal_work"``) changes
    from one scene to another: the direct ratio after/before with its 95 % interval, the model's
    ratio, and whether both move the same way (``None`` where the direct interval holds 1: the
    direct ensemble shows no change).

    The interval is the delta method on the ratio of two means. When both ensembles have the
    same size their realisations are paired by index (same seed: the same ground-motion phases,
    as in ``benchmarks/validation.py``), and the interval uses the spread of the paired
    differences yᵢ/ȳ − xᵢ/x̄, which holds the ensembles' correlation; otherwise they are taken
    as independent.
    """
    if key not in ("total_collision_work", "total_internal_work"):
        raise ValueError(f"key: expected 'total_collision_work' or 'total_internal_work', got {key!r}")
    a, b = before.work[key], after.work[key]
    x, y = a.samples, b.samples
    direct = float(y.mean() / x.mean())
    if x.shape == y.shape:
        spread = 1.959963984540054 * direct * float(np.std(y / y.mean() - x / x.mean(), ddof=1)) / math.sqrt(x.size)
    else:
        spread = direct * math.hypot(float(a.ci[0] / a.mean[0]), float(b.ci[0] / b.mean[0]))
    model = float(b.model[0] / a.model[0])
    same = None if abs(direct - 1) <= spread else bool(np.sign(direct - 1) == np.sign(model - 1))
    return {"direct_ratio": direct, "direct_ci95": spread, "model_ratio": model, "same_direction": same}
