"""Cost of derivatives through the solve against one forward solve.

    python -m benchmarks.gradients

For n = 5 (the reference) and n = 50 (the reference pattern of stiffnesses repeated), times
(median of 21 runs after a warm-up, 7 for a call over 0.1 s, ``block_until_ready``; compile time in its own column):
one solve; the full Jacobian of per-pair collision work with respect to all gaps and contact
stiffnesses, in forward and in reverse mode; and the gradient of the total collision work with
respect to the same parameters in both modes. Reverse mode twice: along the accepted mesh
(``solvers.mesh_adjoint``, the default) and through diffrax's ``RecursiveCheckpointAdjoint``.
Then what bounds any reverse pass: the cost of one right-hand-side call with and without its
pullback (n = 5 to 5000) and the solve's accepted and rejected steps; written to
``benchmarks/results/gradients_rhs.csv``. Writes ``benchmarks/results/gradients.csv``.
"""

from __future__ import annotations

import csv
import os
import platform
import statistics
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

import powerbalance as pb
from powerbalance._analysis._sensitivity import _jacobian
from solvers import final_state_adaptive, solve_adaptive

RESULTS = Path(__file__).parent / "results"
RTOL, ATOL, T1 = 1e-8, 1e-11, 12.0


def scene(n: int) -> pb.Scene:
    k = [10.0, 14.0, 12.0, 10.0, 14.0] * (n // 5)
    ref = pb.preset("reference")
    return pb.Scene(mass=1.0, stiffness=k, loss_factor=0.1, gap=0.1, contact_stiffness=100.0, contact_loss_factor=1.0,
                    psd=ref.psd, band=ref.band, wave_speed=ref.wave_speed, name=f"reference x{n // 5}")


@eqx.filter_jit
def solve(s):
    model = pb.PowerBalance(s)
    # mode="forward": diffrax's ForwardMode, whose primal is the plain solve (nothing saved).
    y, ok = final_state_adaptive(model.vector_field, model.initial_state(), jnp.asarray(T1), "tsit5", RTOL, ATOL, 200_000,
                                 "forward")
    return y.collision_work, ok


def right_hand_side_costs(n: int, wrt=("gap", "contact_stiffness"), calls: int = 200) -> dict:
    """What bounds a reverse pass: one right-hand-side call, and one call with its pullback
    (the vector–Jacobian product with respect to the state and ``wrt``), on the flat state a solve
    integrates, each timed inside a ``lax.fori_loop`` of ``calls`` calls (medians per call), at
    a state with every pair in contact; and the steps of the solve."""
    s = scene(n)
    model = pb.PowerBalance(s)
    y = model.initial_state(energy=jnp.full(n, 0.1), phase=jnp.full(n - 1, 1.0))
    flat, unravel = ravel_pytree(y)
    params = {f: getattr(s, f) for f in wrt}

    def field(p, sc, x):
        sc = eqx.tree_at(lambda c: [getattr(c, f) for f in wrt], sc, [p[f] for f in wrt])
        return ravel_pytree(pb.PowerBalance(sc).vector_field(0.0, unravel(x)))[0]

    # The scene is an argument, as in a solve: its parameter-only quantities are computed at
    # run time, not folded into constants.
    @eqx.filter_jit
    def forward(p, sc, x):
        return jax.lax.fori_loop(0, calls, lambda i, x: x + 1e-9 * field(p, sc, x), x)

    @eqx.filter_jit
    def with_pullback(p, sc, x):
        def body(i, state):
            x, g = state
            _, pullback = jax.vjp(lambda p_, x_: field(p_, sc, x_), p, x)
            dp, dx = pullback(x)
            return x + 1e-9 * dx, jax.tree_util.tree_map(jnp.add, g, dp)

        return jax.lax.fori_loop(0, calls, body, (x, jax.tree_util.tree_map(jnp.zeros_like, params)))

    fwd = timed(forward, params, s, flat)[0] / calls
    both = timed(with_pullback, params, s, flat)[0] / calls
    return {"n": n, "rhs_s": fwd, "rhs_and_pullback_s": both, "ratio": both / fwd}


def steps(n: int) -> dict:
    model = pb.PowerBalance(scene(n))
    sol = solve_adaptive(model.vector_field, model.initial_state(), jnp.linspace(0.0, T1, 2), "tsit5", RTOL, ATOL, 200_000)
    return {"accepted": sol.steps, "rejected": sol.rejected, "rhs_evaluations": sol.nfev}


def timed(fn, *args, repeats=None):
    """(median run time, compile time): the first call's excess over the median. ``repeats``:
    21 runs for a call under 0.1 s, 7 for a longer one, unless given."""
    start = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - start
    runs = []
    start = time.perf_counter()
    jax.block_until_ready(fn(*args))
    runs.append(time.perf_counter() - start)
    for _ in range((repeats or (21 if runs[0] < 0.1 else 7)) - 1):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        runs.append(time.perf_counter() - start)
    run = statistics.median(runs)
    return run, max(first - run, 0.0)


def options(mode, adjoint="mesh"):
    return {"adjoint": adjoint, "t1": jnp.asarray(T1), "rtol": jnp.asarray(RTOL), "atol": jnp.asarray(ATOL), "max_steps": 200_000,
            "mode": mode, "refinement": 1, "rates": "printed", "phase_drift": 2.0, "phase_update": "cosine",
            "energy0": None, "phase0": None}


def main() -> None:
    RESULTS.mkdir(exist_ok=True)
    rows = []
    wrt = ("gap", "contact_stiffness")
    for n in (5, 50):
        s = scene(n)
        params = {f: getattr(s, f) for f in wrt}
        reg = pb.Regularisation()
        base, base_compile = timed(solve, s)
        rows.append({"n": n, "what": "one solve", "run_s": base, "compile_s": base_compile, "ratio_to_solve": 1.0})
        for label, of, mode, adjoint in (
            ("Jacobian of per-pair work, forward", "collision_work", "forward", "mesh"),
            ("Jacobian of per-pair work, reverse", "collision_work", "reverse", "mesh"),
            ("Jacobian of per-pair work, reverse (checkpointed)", "collision_work", "reverse", "checkpoint"),
            ("gradient of total work, reverse", "total_collision_work", "reverse", "mesh"),
            ("gradient of total work, reverse (checkpointed)", "total_collision_work", "reverse", "checkpoint"),
            ("gradient of total work, forward", "total_collision_work", "forward", "mesh"),
        ):
            run, comp = timed(lambda p: _jacobian(p, s, reg, wrt, of, "tsit5", options(mode, adjoint)), params)
            rows.append({"n": n, "what": label, "run_s": run, "compile_s": comp, "ratio_to_solve": run / base})
        for r in rows[-7:]:
            print(f"n={r['n']:>3}  {r['what']:<52} run {r['run_s']:.4f} s  compile {r['compile_s']:.1f} s  "
                  f"x{r['ratio_to_solve']:.2f} of one solve")
    with (RESULTS / "gradients.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    # The floor of any reverse pass through the same discrete solve: the accepted steps again
    # (to recover their states) and one pullback per stage of each accepted step.
    rhs_rows = []
    for n in (5, 50, 500, 5000):
        row = right_hand_side_costs(n)
        if n in (5, 50):
            row.update(steps(n))
        rhs_rows.append(row)
        print(f"n={n:>4}  right-hand side {row['rhs_s'] * 1e6:.2f} us, with its pullback {row['rhs_and_pullback_s'] * 1e6:.2f} us"
              f" (x{row['ratio']:.2f})" + (f"; solve: {row['accepted']} accepted, {row['rejected']} rejected steps" if "accepted" in row else ""))
    with (RESULTS / "gradients_rhs.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["n", "rhs_s", "rhs_and_pullback_s", "ratio", "accepted", "rejected", "rhs_evaluations"])
        w.writeheader()
        w.writerows(rhs_rows)
    (RESULTS / "gradients_machine.txt").write_text(
        f"{platform.machine()}, {platform.processor() or 'cpu'}, Python {platform.python_version()}, jax {jax.__version__}, "
        f"CPU, {os.cpu_count()} cores; rtol {RTOL}, t1 {T1} s\n"
    )


if __name__ == "__main__":
    main()
