"""Cost of derivatives through the solve against one forward solve.

    python -m benchmarks.gradients

For n = 5 (the reference) and n = 50 (the reference pattern of stiffnesses repeated), times
(median of 11 runs after a warm-up, ``block_until_ready``; compile time in its own column):
one solve; the full Jacobian of per-pair collision work with respect to all gaps and contact
stiffnesses, in forward and in reverse mode; and the gradient of the total collision work with
respect to the same parameters in reverse mode. Writes ``benchmarks/results/gradients.csv``.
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

import powerbalance as pb
from powerbalance._sensitivity import _jacobian
from solvers import final_state_adaptive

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
    y, ok = final_state_adaptive(model.vector_field, model.initial_state(), jnp.asarray(T1), "tsit5", RTOL, ATOL, 200_000)
    return y.collision_work, ok


def timed(fn, *args, repeats=11):
    start = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - start
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        runs.append(time.perf_counter() - start)
    run = statistics.median(runs)
    return run, max(first - run, 0.0)


def options(mode):
    return {"t1": jnp.asarray(T1), "rtol": jnp.asarray(RTOL), "atol": jnp.asarray(ATOL), "max_steps": 200_000,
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
        for label, of, mode in (
            ("Jacobian of per-pair work, forward", "collision_work", "forward"),
            ("Jacobian of per-pair work, reverse", "collision_work", "reverse"),
            ("gradient of total work, reverse", "total_collision_work", "reverse"),
            ("gradient of total work, forward", "total_collision_work", "forward"),
        ):
            run, comp = timed(lambda p: _jacobian(p, s, reg, wrt, of, "tsit5", options(mode)), params)
            rows.append({"n": n, "what": label, "run_s": run, "compile_s": comp, "ratio_to_solve": run / base})
        for r in rows[-5:]:
            print(f"n={r['n']:>3}  {r['what']:<38} run {r['run_s']:.4f} s  compile {r['compile_s']:.1f} s  "
                  f"x{r['ratio_to_solve']:.2f} of one solve")
    with (RESULTS / "gradients.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (RESULTS / "gradients_machine.txt").write_text(
        f"{platform.machine()}, {platform.processor() or 'cpu'}, Python {platform.python_version()}, jax {jax.__version__}, "
        f"CPU, {os.cpu_count()} cores; rtol {RTOL}, t1 {T1} s\n"
    )


if __name__ == "__main__":
    main()
