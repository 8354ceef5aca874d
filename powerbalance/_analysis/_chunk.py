"""A chunk of a sweep: the compiled solve of one scene (:mod:`._program`), vmapped over lanes.

Each lane's solve runs to its own end (a lane that stops early, or whose values are not finite,
is marked in ``status`` and its values set to NaN; the other lanes go on). A vmapped while loop
runs until its slowest lane is done, so the sweep puts lanes of alike cost in one chunk.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

# diffrax and the solvers are imported where a program is traced: a sweep served from disk
# (powerbalance._analysis._exported) needs neither
from ._exported import call_stored
from ._program import DOMAIN_TOLERANCE, Config, bind, row_sparsity, solve_scene, solve_traced, trace_scene

__all__ = ["STATUS", "run_chunk", "solve_chunk", "gradient_chunk", "run_gradient_chunk"]

# a degrading lane's outputs beside the others (docs/model.md § 14)
DEGRADING_OUTPUTS = ("released_work", "damage_index", "contact_damage_index")

# status of a lane -> its meaning (the Dataset's `status` variable, CF flag_values/flag_meanings)
STATUS = {
    0: "reached_t1",
    1: "step_budget_spent",
    2: "solver_failed",
    3: "not_finite",
    4: "left_domain",
}


def _lane(values, widths, ts, rtol, atol, config: Config, carry=None) -> tuple[dict[str, Any], Any]:
    model, out = solve_traced(values, widths, ts, rtol, atol, None, None, config, carry)
    return _outputs(model, out), out.carry


def _outputs(model, out) -> dict[str, Any]:
    """A lane's values from its bound model and :class:`Outcome`."""
    ys = out.ys
    energy = model.energy(ys)
    balance = (
        jnp.sum(ys.input_work, -1) - jnp.sum(energy - energy[0], -1)
        - jnp.sum(ys.internal_work, -1) - jnp.sum(ys.collision_work, -1)
    )
    damage = model.scene.damage
    degrading = {}
    if damage is not None:  # docs/model.md § 14
        released = model.released_work(ys)
        balance = balance - jnp.sum(released, -1)
        degrading = {"released_work": released, "damage_index": damage.index(ys.internal_work),
                     "contact_damage_index": damage.contact_index(ys.collision_work)}
    import diffrax

    ok = out.result == diffrax.RESULTS.successful
    budget = out.result == diffrax.RESULTS.max_steps_reached
    status = jnp.where(
        ok,
        jnp.where(out.finite, jnp.where(out.margin >= -DOMAIN_TOLERANCE, 0, 4), 3),
        jnp.where(budget, 1, 2),
    )
    return {
        "collision_work": ys.collision_work,
        "internal_work": ys.internal_work,
        "input_work": ys.input_work,
        "energy": energy,
        "balance_error": balance,
        "steps": out.stats["num_accepted_steps"],
        "rejected_steps": out.stats["num_rejected_steps"],
        "attempted_steps": out.stats["num_steps"],
        "stiff_steps": out.stats.get("num_stiff_steps", jnp.asarray(0)),
        "t_reached": out.t_reached,
        "status": status,
        **degrading,
    }


_outputs_compiled = jax.jit(_outputs)


@functools.partial(jax.jit, static_argnames="config")
def solve_chunk(values, widths, ts, rtol, atol, config: Config, carry=None) -> tuple[dict[str, Any], Any]:
    """Every lane of ``values`` (scene fields, leading axis: lane) with its saved times ``ts``
    (lane, T), and (``config.stage == "explicit"``) each lane's carry; ``carry``: the lanes'
    carries for ``config.stage == "resume"``. One compile per Config and chunk size."""
    if carry is None:
        return jax.vmap(lambda v, t: _lane(v, widths, t, rtol, atol, config))(values, ts)
    return jax.vmap(lambda v, t, c: _lane(v, widths, t, rtol, atol, config, c))(values, ts, carry)


# The share of a chunk's lanes above which the lanes that stiffened resume together (the chunk's
# vmapped program with both methods), below which one by one (simulate's program).
RESUME_ONE_BY_ONE = 0.25


def _take(tree, rows: np.ndarray):
    return jax.tree_util.tree_map(lambda a: a[rows], tree)


def _solve(values, widths, ts, rtol, atol, config: Config) -> dict[str, np.ndarray]:
    """The chunk's outputs on the host. With the method "auto", as ``simulate``: Tsit5's stretch
    for every lane in a program without Rodas5P, then only the lanes that stiffened, from where
    they stopped, their outputs replacing the first stage's: together in the chunk's vmapped
    program with both methods where many did, else one by one in ``simulate``'s own. A sweep that never stiffens never compiles the implicit method."""
    args = (np.float64(rtol), np.float64(atol))
    served = _served(values, widths, ts, *args, config=dataclasses.replace(config, stage="explicit") if config.method == "auto" else config)
    if served is not None:
        return served
    if config.method != "auto":
        out, _ = solve_chunk(values, widths, ts, *args, config=config)
        return {k: np.asarray(v) for k, v in jax.device_get(out).items()}
    out, carry = solve_chunk(values, widths, ts, *args, config=dataclasses.replace(config, stage="explicit"))
    out = {k: np.array(v) for k, v in jax.device_get(out).items()}
    from solvers.auto import needs_implicit

    stiff = np.flatnonzero(np.asarray(jax.device_get(needs_implicit(carry))))
    resume = dataclasses.replace(config, stage="resume")
    if stiff.size > RESUME_ONE_BY_ONE * len(ts):
        rows = np.concatenate([stiff, np.full(len(ts) - stiff.size, stiff[-1])])  # padded: the chunk's own shape
        again, _ = solve_chunk(_take(values, rows), widths, ts[rows], *args, carry=_take(carry, rows), config=resume)
        for k, v in jax.device_get(again).items():
            out[k][stiff] = np.asarray(v)[: stiff.size]
    else:
        # a few lanes: one by one through the compiled solve of `simulate` (the same program, so
        # a sweep and a simulate of the same row length compile it once between them)
        for i in stiff:
            lane = _take(values, i)  # the scene's fields and its excitation's modules, as simulate passes them
            model, one = solve_scene(lane, widths, ts[i], *args, None, None, carry=_take(carry, i), config=resume)
            for k, v in jax.device_get(_outputs_compiled(model, one)).items():
                out[k][i] = np.asarray(v)
    return out


def _served(values, widths, ts, rtol, atol, config: Config) -> dict[str, np.ndarray] | None:
    """The chunk's outputs from the program kept on disk (the command line's store,
    :mod:`._exported`), or ``None``: the store is off, or a lane stiffened under "auto" (then the
    traced path above, which resumes it)."""

    def program(in_tree, trees):
        def run(*leaves):
            from solvers.auto import needs_implicit

            v, w, t, r, a = jax.tree_util.tree_unflatten(in_tree, leaves)
            out, carry = solve_chunk(v, w, t, r, a, config=config)
            stiff = needs_implicit(carry) if config.stage == "explicit" else jnp.zeros(t.shape[0], bool)
            return {"out": out, "stiff": stiff}

        return run

    served = call_stored("chunk", config, (values, widths, ts, rtol, atol), program)
    if served is None or np.any(served[0]["stiff"]):
        return None
    return {k: np.array(v) for k, v in served[0]["out"].items()}


def run_chunk(values: dict[str, np.ndarray], widths, ts: np.ndarray, rtol: float, atol: float, config: Config,
              gradients: tuple[str, tuple[str, ...]] | None = None) -> dict[str, np.ndarray]:
    """:func:`solve_chunk` on host arrays, back as NumPy arrays, failed lanes' values NaN; with
    ``gradients = (method, fields)`` also :func:`gradient_chunk`'s derivatives, as
    ``grad_<field>``. A plain function of plain arguments: what a Dask worker runs."""
    out = _solve(values, widths, np.asarray(ts, float), rtol, atol, config)
    bad = out["status"] != 0
    if bad.any():
        for k in ("collision_work", "internal_work", "input_work", "energy", "balance_error", *DEGRADING_OUTPUTS):
            if k not in out:
                continue
            v = out[k].astype(float)
            v[bad] = np.nan
            out[k] = v
    if gradients is not None:
        method, wrt = gradients
        grads = run_gradient_chunk(values, widths, np.asarray(ts, float)[:, -1], rtol, atol, config, method, wrt)
        for f, g in grads.items():
            g[bad] = np.nan
            out[f"grad_{f}"] = g
    return out


def _total_collision_work(wrt_values, values, widths, t1, rtol, atol, config: Config, method: str):
    from solvers import final_state_adaptive

    scene = trace_scene({**values, **wrt_values}, config.n)
    model = bind(config, widths, scene)
    sparsity = row_sparsity(config.n, values.get("damage") is not None) if config.model == "paper" else None
    y, ok = final_state_adaptive(model.vector_field, model.initial_state(), t1, method, rtol, atol, config.max_steps,
                                 "reverse", "mesh", sparsity)
    return jnp.sum(y.collision_work), ok


@functools.partial(jax.jit, static_argnames=("config", "method", "wrt"))
def gradient_chunk(values, widths, t1, rtol, atol, config: Config, method: str, wrt: tuple[str, ...]):
    """d(total collision work at t1)/d(field) for each field of ``wrt``, every lane (reverse mode
    through the solve, as :func:`sensitivity`), and whether each lane's solve succeeded."""

    def one(v, t):
        grad, ok = jax.grad(_total_collision_work, has_aux=True)({f: v[f] for f in wrt}, v, widths, t, rtol, atol, config, method)
        return grad, ok

    return jax.vmap(one)(values, t1)


def run_gradient_chunk(values, widths, t1, rtol, atol, config: Config, method: str, wrt: tuple[str, ...]) -> dict[str, np.ndarray]:
    """:func:`gradient_chunk` on host arrays; a lane whose solve failed gets NaN."""
    grad, ok = jax.device_get(gradient_chunk(values, widths, np.asarray(t1, float), np.float64(rtol), np.float64(atol),
                                             config=config, method=method, wrt=tuple(wrt)))
    ok = np.asarray(ok)
    out = {}
    for f, g in grad.items():
        g = np.array(g, dtype=float)
        g[~ok] = np.nan
        out[f] = g
    return out
