"""Derivatives of the work at t₁ with respect to scene parameters, by autodiff through the solve."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

# diffrax and the solvers' loops are imported where a derivative is traced: one served from
# disk (powerbalance._analysis._exported) needs neither
from solvers._methods import TABLE as SOLVERS
from solvers._solution import SolveError

from .._damage._damage import parameter_path
from .._models._base import AbstractModel, as_model
from .._scene import Scene, anonymous
from ._exported import call_stored
from ._simulate import simulate, solver_object
from .._relations._smooth import Regularisation

__all__ = ["Sensitivity", "sensitivity", "OUTPUTS", "PARAMETERS"]

# scene field -> what it is indexed by
PARAMETERS = {
    "gap": "pair",
    "contact_stiffness": "pair",
    "contact_loss_factor": "pair",
    "mass": "oscillator",
    "stiffness": "oscillator",
    "loss_factor": "oscillator",
    "psd": None,
    "wave_speed": None,
    "band": "band edge",
}
# output name -> (what it is indexed by, function of (model, final state))
OUTPUTS = {
    "collision_work": ("pair", lambda m, y: y.collision_work),
    "internal_work": ("oscillator", lambda m, y: y.internal_work),
    "energy": ("oscillator", lambda m, y: m.energy(y)),
    "input_work": ("oscillator", lambda m, y: y.input_work),
    "phase": ("pair", lambda m, y: y.phase),
    "difference_energy": ("pair", lambda m, y: m.difference_energy(y.energy, y.phase) if hasattr(y, "phase") else m.difference_energy(y)),
    "total_collision_work": (None, lambda m, y: jnp.sum(y.collision_work)),
    "total_internal_work": (None, lambda m, y: jnp.sum(y.internal_work)),
    # a scene with damage (docs/model.md § 14; zero without)
    "damage_index": ("oscillator", lambda m, y: _damage_of(m).index(y.internal_work)),
    "contact_damage_index": ("pair", lambda m, y: _damage_of(m).contact_index(y.collision_work)),
    "released_work": ("oscillator", lambda m, y: m.released_work(y)),
}


def _damage_of(model):
    from .._damage import Damage

    return Damage() if model.scene.damage is None else model.scene.damage


def _parameter_path(scene: Scene, name: str) -> tuple[str, ...] | None:
    """The attribute path of a ``wrt`` name on ``scene`` (None: not a parameter of it): a scene
    field, or a parameter of its damage laws (``damage.<property>.<loss|reference_work|factor>``,
    ``damage.capacity``, ``damage.contact_capacity``: :func:`parameter_path`)."""
    if name in PARAMETERS:
        return (name,)
    path = parameter_path(scene.damage, name)
    return None if path is None else ("damage",) + path


def _get(scene: Scene, name: str):
    value = scene
    for attribute in _parameter_path(scene, name):
        value = getattr(value, attribute)
    return value


def _kind_of(scene: Scene, name: str) -> str | None:
    """What a ``wrt`` name's entries are indexed by (a law's table: ``"entry"``)."""
    if name in PARAMETERS:
        return PARAMETERS[name]
    shape = np.shape(_get(scene, name))
    contact = name.startswith("damage.contact")
    if not shape:
        return None
    if name.endswith(".factor"):  # a law's table: its entries, whatever their number
        return "entry"
    if shape == ((scene.n - 1,) if contact else (scene.n,)):
        return "pair" if contact else "oscillator"
    return "entry"


# sensitivity(solver="auto") differentiates through Rodas5P where at least this share of the
# default's accepted steps were implicit. The hard cases split cleanly: a pinned phase takes 17-56 %
# of the steps implicit (|mu| = 0.3, random 0 and 1, the unequal pair), a short stiff spell at most
# 3 % (gap never closes, contact stiffness 1e6, frequency ratio 2, horizon 1e4 s), where Tsit5,
# the former default, finishes and its derivative is the one of the presets.
STIFF_SHARE = 0.1


def _labels(kind: str | None, n: int, name: str, size: int = 0) -> list[str]:
    if kind is None:
        return [name]
    if kind == "entry":
        return [f"{name}[{i}]" for i in range(size)]
    if kind == "pair":
        return [f"{name}[pair {r + 1}-{r + 2}]" for r in range(n - 1)]
    if kind == "oscillator":
        return [f"{name}[oscillator {r + 1}]" for r in range(n)]
    return [f"{name}[f_lo]", f"{name}[f_hi]"]


@dataclasses.dataclass(frozen=True)
class Sensitivity:
    """The Jacobian of ``of`` at t₁ with respect to the scene fields ``wrt``.

    ``jacobian[field][i, j]`` is d(output i)/d(field entry j) (for a scalar output the first axis
    is absent); ``output_labels[i]`` and ``input_labels[field][j]`` say which is which, e.g.
    ``"collision_work[pair 1-2]"`` and ``"gap[pair 2-3]"``.
    """

    of: str
    wrt: tuple[str, ...]
    value: np.ndarray
    jacobian: dict
    output_labels: list
    input_labels: dict
    mode: str
    solver: str
    wall_time: float

    def to_dict(self) -> dict[str, Any]:
        """Plain Python values (the CLI's ``--json``)."""
        return {
            "of": self.of,
            "wrt": list(self.wrt),
            "mode": self.mode,
            "solver": self.solver,
            "value": np.asarray(self.value).tolist(),
            "output_labels": self.output_labels,
            "input_labels": {k: v for k, v in self.input_labels.items()},
            "jacobian": {k: np.asarray(v).tolist() for k, v in self.jacobian.items()},
            "wall_time_s": self.wall_time,
        }


def _output(params, scene, spec, wrt, of, solver, options):
    from solvers import final_state_adaptive, final_state_paper

    s = eqx.tree_at(lambda sc: [_get(sc, f) for f in wrt], scene, [params[f] for f in wrt])
    model = spec.bind(s)
    y0 = model.initial_state(options["energy0"], options["phase0"])
    t1 = options["t1"]
    if solver == "paper":
        y, ok = final_state_paper(
            model, y0, t1, options["refinement"], options["rates"], options["phase_drift"],
            options["phase_update"], options["max_steps"],
        )
    else:
        y, ok = final_state_adaptive(
            model.vector_field, y0, t1, solver, options["rtol"], options["atol"], options["max_steps"], options["mode"],
            options["adjoint"], options["sparsity"],
        )
    out = OUTPUTS[of][1](model, y)
    return out, (out, ok)


@eqx.filter_jit
def _jacobian(params, scene, spec, wrt, of, solver, options):
    if options["mode"] == "forward":
        jac, (value, ok) = jax.jacfwd(_output, has_aux=True)(params, scene, spec, wrt, of, solver, options)
    else:
        jac, (value, ok) = jax.jacrev(_output, has_aux=True)(params, scene, spec, wrt, of, solver, options)
    return jac, value, ok


def _jacobian_stored(params, scene, spec, wrt, of, solver, options):
    """:func:`_jacobian` from the program kept on disk (the command line's store,
    :mod:`._exported`), or ``None`` where the store is off or the solve takes a sparsity
    pattern (a Rosenbrock method: the pattern is not part of the key). The arrays are its
    inputs; everything else (the model's options, the outputs asked for, the solver) is the key."""
    if options["sparsity"] is not None:
        return None
    dynamic, static = eqx.partition((params, scene, spec, options), eqx.is_array)
    config = (tuple(wrt), of, solver, str(jax.tree_util.tree_structure(static)), repr(jax.tree_util.tree_leaves(static)))

    def program(in_tree, trees):
        def run(*leaves):
            args = eqx.combine(jax.tree_util.tree_unflatten(in_tree, leaves), static)
            return _jacobian(*args[:3], wrt, of, solver, args[3])

        return run

    served = call_stored("sensitivity", config, dynamic, program)
    return None if served is None else served[0]


def sensitivity(
    scene: Scene,
    t1: float = 12.0,
    of: str = "collision_work",
    wrt: tuple[str, ...] | list[str] | str = ("gap", "contact_stiffness"),
    *,
    mode: str = "auto",
    model: str | AbstractModel = "paper",
    solver: str = "auto",
    rtol: float = 1e-10,
    atol: float = 1e-13,
    max_steps: int | None = None,
    regularisation: Regularisation | None = None,
    refinement: int = 1,
    rates: str = "printed",
    phase_drift: float = 2.0,
    phase_update: str = "cosine",
    energy0: Any = None,
    phase0: Any = None,
) -> Sensitivity:
    """The Jacobian of the output ``of`` at ``t1`` with respect to the scene fields ``wrt``, by
    automatic differentiation through the solve (starting at rest with the phases of eq. 66).

    ``of``: one of :data:`OUTPUTS` (per-pair ``collision_work`` by default; ``total_collision_work``,
    ``internal_work``, ``energy``, …; on a scene with damage also ``damage_index``,
    ``contact_damage_index``, ``released_work``). ``wrt``: scene fields (:data:`PARAMETERS`) and,
    on a scene with damage, its laws' parameters (``damage.<property>.loss``,
    ``damage.<property>.reference_work``, ``damage.<property>.factor``, ``damage.capacity``,
    ``damage.contact_capacity``). ``mode``:
    ``"forward"`` (diffrax ``ForwardMode``, ``jax.jacfwd``), ``"reverse"`` (``jax.jacrev``, back
    along the accepted steps, :mod:`solvers.mesh_adjoint`) or ``"auto"``: forward up to twice as
    many inputs as outputs (forward costs 0.9–2.4 solves per input, reverse 1.9–2.7 per output
    and about 1.5 s more compile), reverse beyond. ``solver``: ``"auto"`` (default: a first solve
    with :func:`powerbalance.simulate`'s default tells whether the scene stiffens; where at least
    :data:`STIFF_SHARE` of its steps were implicit the derivative is taken through Rodas5P, whose
    steps stay stable on a pinned phase, else through Tsit5, the derivative of the presets as before), an adaptive solver of ``solvers.SOLVERS``, or
    ``"paper"`` or a :class:`PaperScheme` (forward mode only; its options as in
    :func:`powerbalance.simulate`).
    ``Sensitivity.solver`` names the solver differentiated. ``energy0``, ``phase0``: the initial state
    (default at rest with the phases of eq. 66). ``model``: ``"paper"`` (default), ``"moments"``
    or a model object, as in :func:`powerbalance.simulate` (the second-moment model is not
    stiff: ``solver="auto"`` differentiates it through Tsit5; it has no ``phase`` output).
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene: expected a powerbalance.Scene, got {type(scene).__name__}")
    if not isinstance(solver, str):
        # a solver object (PaperScheme) carries its options
        solver, scheme = solver_object(solver)
        carried = scheme.options()
        refinement, rates, phase_drift, phase_update = (carried[k] for k in ("refinement", "rates", "phase_drift", "phase_update"))
    if isinstance(wrt, str):
        wrt = tuple(w.strip() for w in wrt.split(",") if w.strip())
    wrt = tuple(wrt)
    if not wrt:
        raise ValueError("wrt: name at least one scene field")
    for f in wrt:
        if _parameter_path(scene, f) is None:
            extra = (", damage.<property>.loss|reference_work|factor, damage.capacity, damage.contact_capacity"
                     if scene.damage is not None else "")
            raise ValueError(f"wrt: unknown scene field {f!r}; choose from {', '.join(PARAMETERS)}{extra}")
    if len(set(wrt)) != len(wrt):
        raise ValueError(f"wrt: a field is named twice in {list(wrt)}")
    if of not in OUTPUTS:
        raise ValueError(f"of: unknown output {of!r}; choose from {', '.join(OUTPUTS)}")
    spec = as_model(model, regularisation)
    if of == "phase" and not spec.has_phase:
        raise ValueError(f"of: model={spec.name!r} has no difference phase; choose another output")
    spec.check_options(solver, energy0, phase0, None)
    if not (np.isfinite(t1) and t1 > 0):
        raise ValueError(f"t1: must be > 0 and finite, got {t1!r}")
    if solver not in ("paper", "auto") and solver not in SOLVERS:
        raise ValueError(f"solver: unknown {solver!r}; choose 'auto', 'paper' or one of {', '.join(SOLVERS)}")
    if mode not in ("auto", "forward", "reverse"):
        raise ValueError(f"mode: expected 'auto', 'forward' or 'reverse', got {mode!r}")
    for f in wrt:
        if np.size(_get(scene, f)) == 0:
            raise ValueError(f"wrt: {f} has no entries on a scene of n = {scene.n} oscillator(s) (no pairs)")
    n_in = sum(int(np.size(_get(scene, f))) for f in wrt)
    kind = OUTPUTS[of][0]
    n_out = 1 if kind is None else (scene.n - 1 if kind == "pair" else scene.n)
    if n_out == 0:
        raise ValueError(f"of: {of} has no entries on a scene of n = {scene.n} oscillator(s) (no pairs)")
    if solver == "auto":
        solver = spec.default_solver  # the second-moment model's: it is not stiff
    if solver == "auto":
        # Only a detector: the default step budget keeps its compile shared with simulate's.
        primal = simulate(
            scene, t1, rtol=rtol, atol=atol, n_save=2, energy0=energy0, phase0=phase0,
            model=spec, width_check=False,
        )
        solver = "rodas5p" if primal.stiff_steps >= STIFF_SHARE * primal.steps else "tsit5"
    if mode == "auto":
        # Measured (benchmarks/gradients.py, n = 5 and 50): forward mode costs 0.9-2.4 solves
        # per input, reverse mode 1.9-2.7 per output and compiles about 1.5 s longer, so forward
        # wins up to about twice as many inputs.
        mode = "forward" if (solver == "paper" or n_in <= 2 * n_out) else "reverse"
    if solver == "paper" and mode == "reverse":
        raise ValueError("mode: the paper scheme's loop has no reverse-mode derivative; use mode='forward'")
    options = {
        "t1": jnp.asarray(float(t1)),
        "rtol": jnp.asarray(float(rtol)),
        "atol": jnp.asarray(float(atol)),
        "max_steps": int(max_steps if max_steps is not None else (1_000_000 if solver == "paper" else 100_000)),
        "mode": mode,
        "adjoint": "mesh",
        "refinement": int(refinement),
        "rates": rates,
        "phase_drift": float(phase_drift),
        "phase_update": phase_update,
        "energy0": None if energy0 is None else jnp.broadcast_to(jnp.asarray(energy0, float), (scene.n,)),
        "phase0": None if phase0 is None else jnp.broadcast_to(jnp.asarray(phase0, float), (scene.n - 1,)),
        "sparsity": spec.jacobian_sparsity(scene.n, scene.damage is not None) if solver in ("rodas5p", "rodas4") else None,
    }
    params = {f: jnp.asarray(_get(scene, f), float) for f in wrt}
    start = time.perf_counter()
    if spec.widths() is not None:  # traced: one compile for every width
        spec = spec.with_widths(jax.tree_util.tree_map(lambda w: jnp.asarray(w, float), spec.widths()))
    served = _jacobian_stored(params, anonymous(scene), spec, wrt, of, solver, options)
    jac, value, ok = served if served is not None else _jacobian(params, anonymous(scene), spec, wrt, of, solver, options)
    jac = jax.block_until_ready(jac)
    wall = time.perf_counter() - start
    if not bool(ok):
        raise SolveError(f"sensitivity: the {solver} solve to t1 = {t1:g} s failed (step budget, or an inadmissible state)")
    jac = {f: np.asarray(jac[f]) for f in wrt}
    for f, j in jac.items():
        if not np.all(np.isfinite(j)):
            raise SolveError(f"sensitivity: d {of} / d {f} holds NaN or infinity")
    return Sensitivity(
        of=of,
        wrt=wrt,
        value=np.asarray(value),
        jacobian=jac,
        output_labels=_labels(kind, scene.n, of),
        input_labels={f: _labels(_kind_of(scene, f), scene.n, f, int(np.size(_get(scene, f)))) for f in wrt},
        mode=mode,
        solver=solver,
        wall_time=wall,
    )
