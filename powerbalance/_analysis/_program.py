"""The compiled solve of one scene shape: scene values in, saved histories and flags out.

One function is compiled per row length, model, adaptive method and step budget; every scene of
that shape, every tolerance and every regularisation width reuses it, because they enter as
arrays. Everything a solve needs that used to run eagerly in Python around the jitted integrator
(building the bound model, its initial state, the controller, the finiteness and domain checks)
is traced into it, so that a warm ``simulate`` pays one dispatch and one small transfer
(``benchmarks/sweeps.py`` measures the overhead). ``sweep`` vmaps the same traced function over
chunks of scenes.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._models._base import AbstractModel
from .._models._domain import DOMAIN_TOLERANCE
from .._models._paper import PowerBalance, row_sparsity
from .._models._moments import MomentBalance
from .._relations._smooth import Regularisation
from .._scene import Scene

__all__ = ["DOMAIN_TOLERANCE", "SCENE_FIELDS", "Config", "Outcome", "config_of", "row_sparsity", "scene_values", "solve_scene",
           "trace_scene", "widths_of"]

# The array fields of a Scene, in the order of its constructor.
SCENE_FIELDS = ("mass", "stiffness", "loss_factor", "gap", "contact_stiffness", "contact_loss_factor", "psd", "band", "wave_speed")


@dataclasses.dataclass(frozen=True)
class Config:
    """What a compiled solve is specialised on (hashable: a static argument of the jit)."""

    n: int
    model: str  # "paper" or "moments"
    method: str  # a name of solvers.METHODS
    max_steps: int
    phase_drift: float = 1.0  # paper model
    bandwidth: int | None = None  # moments model
    closure: str = "truncated"  # moments model
    input: str = "equivalent"  # moments model
    impact: str = "free"  # moments model
    crossing: str = "symmetric"  # moments model
    # method "auto" only: "whole" (one program, both methods: sweeps), "explicit" (Tsit5's
    # stretch to t1 or to the first switch, without Rodas5P compiled) or "resume" (both methods,
    # from the explicit stage's carry): `simulate` compiles the implicit method only for a scene
    # that stiffens
    stage: str = "whole"


def config_of(spec: AbstractModel, n: int, method: str, max_steps: int) -> Config:
    """The :class:`Config` of a solve of the model ``spec`` on a row of n with ``method`` and the
    step budget ``max_steps`` (the model's own fields: :meth:`AbstractModel.config_fields`)."""
    return Config(n=n, method=method, max_steps=int(max_steps), **spec.config_fields())


def widths_of(spec: AbstractModel) -> Regularisation | None:
    """The model's regularisation widths as float64 scalars, traced by the jit (a second
    width, as in ``simulate``'s width check, reuses the compiled solve; NumPy scalars cost no
    device dispatch to make); ``None`` for a model without any (the moments model)."""
    widths = spec.widths()
    return None if widths is None else jax.tree_util.tree_map(lambda w: np.float64(w), widths)


# The excitation's modules (pytrees: their parameters are traced, their kind is the structure the
# compiled solve is specialised on). A sweep's lanes carry none: white, stationary noise.
EXCITATION_FIELDS = ("spectrum", "envelope")
# Likewise the damage (None: constant properties; its laws' kinds are structure, their values traced).
DAMAGE_FIELDS = ("damage",)


def scene_values(scene: Scene) -> dict[str, Any]:
    return {f: getattr(scene, f) for f in SCENE_FIELDS + EXCITATION_FIELDS + DAMAGE_FIELDS}


def trace_scene(values: dict[str, Any], n: int) -> Scene:
    """A Scene of traced values (inside jit or vmap; checked where the values were made)."""
    return Scene(**values, n=n)


def bind(config: Config, widths: Regularisation | None, scene: Scene) -> PowerBalance | MomentBalance:
    if config.model == "moments":
        return MomentBalance(scene, config.bandwidth, closure=config.closure, input=config.input, impact=config.impact,
                             crossing=config.crossing)
    return PowerBalance(scene, widths, phase_drift=config.phase_drift)


class Outcome(eqx.Module):
    """What one compiled solve returns: the saved times (inf where not reached) and states,
    diffrax's result, the step counts, where it stopped, and the device-side checks."""

    ts: Float[Array, " T"]
    ys: Any
    result: Any  # diffrax.RESULTS item
    stats: dict
    t_reached: Float[Array, ""]
    y_reached: Any
    finite: Array  # every saved value finite
    margin: Float[Array, ""]  # moments: the most negative relative variance at t1 (0: in the domain)
    saved_margin: Float[Array, " T"] | None = None  # moments: the same at every saved time
    carry: Any = None  # Config.stage "explicit": where the auto solve stopped (solvers.auto.auto_run)


def solve_traced(values, widths, ts, rtol, atol, energy0, phase0, config: Config, carry=None):
    """The bound model and the :class:`Outcome` of one scene, traceable (jit, vmap); ``carry``:
    the explicit stage's, for ``config.stage == "resume"``."""
    from solvers.adaptive import controller, integrate, integrate_auto_stage  # diffrax: only where a solve is traced

    model = bind(config, widths, trace_scene(values, config.n))
    y0 = model.initial_state(energy0, phase0)
    sparsity = row_sparsity(config.n, values.get("damage") is not None) if config.model == "paper" else None
    if config.method == "auto" and config.stage != "whole":
        (sol_ts, ys, result, stats), carry = integrate_auto_stage(
            model.vector_field, y0, ts, controller(rtol, atol, weights=model.error_weights()), config.max_steps, sparsity, config.stage, carry
        )
        carry = carry if config.stage == "explicit" else None
    else:
        sol_ts, ys, result, stats = integrate(
            model.vector_field, y0, ts, config.method, controller(rtol, atol, weights=model.error_weights()), config.max_steps, sparsity
        )
    t_reached, y_reached = stats.pop("t_reached"), stats.pop("y_reached")
    stats = {k: v for k, v in stats.items() if jnp.ndim(v) == 0}
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(ys)]))
    if config.model == "moments":
        saved_margin = jax.vmap(model.domain_margin)(ys)
        margin = saved_margin[-1]
    else:
        margin, saved_margin = jnp.asarray(0.0), None
    return model, Outcome(sol_ts, ys, result, stats, t_reached, y_reached, finite, margin, saved_margin=saved_margin, carry=carry)


solve_scene = jax.jit(solve_traced, static_argnames="config")
solve_scene.__doc__ = "`solve_traced`, compiled once per Config (row length, model, method, budget)."
