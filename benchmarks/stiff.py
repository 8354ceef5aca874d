"""The default on stiff rows against CVODE BDF, and its cost on long stiff rows.

    python -m benchmarks.stiff [--repeats 5] [--sizes 50,100,200,500]

Part 1: each stiff hard case (``pb.hard_cases()``: |mu| = 0.3, random 0, random 1, the unequal
pair) solved by the default (``auto``), by ``rodas5p`` alone, and by ``cvode-BDF`` (SUNDIALS,
its Jacobian by ``jax.jacfwd``), all at rtol 1e-8, atol 1e-12, in the same process: the median
warm wall time of ``repeats`` solves after a warm-up (compile apart), steps, and the collision
work's difference from a tight Rodas5P solve (rtol 1e-12).

Part 2: rows of n oscillators built by repeating the |mu| = 0.3 row (alternating heavy and light
buildings, each pair pinned), solved by the default over 12 s: warm wall time per n, steps, and
the exponent of a power-law fit of time against n (linear cost: 1).

Writes ``benchmarks/results/stiff.csv``, ``stiff_scaling.csv`` and ``stiff_machine.txt``.
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import statistics
import time
import warnings
from pathlib import Path

import jax
import numpy as np

import powerbalance as pb

RESULTS = Path(__file__).parent / "results"
STIFF = ["|mu| = 0.3", "random 0", "random 1", "unequal pair k = [60, 25]"]
CONTENDERS = ["auto", "rodas5p", "cvode-BDF"]
TOL = dict(rtol=1e-8, atol=1e-12)


def timed(scene, t1, repeats, **options):
    """Median warm wall time (s), its last result, and the compile (first call) time."""
    start = time.perf_counter()
    pb.simulate(scene, t1, **options)
    first = time.perf_counter() - start
    walls, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = pb.simulate(scene, t1, **options)
        jax.block_until_ready(result.state)
        walls.append(time.perf_counter() - start)
    median = statistics.median(walls)
    return median, result, first - median


def stiff_row(n: int) -> pb.Scene:
    mu = {c.name: c for c in pb.hard_cases()}["|mu| = 0.3"].scene
    rep = lambda field, size: np.resize(np.asarray(getattr(mu, field)), size)
    return pb.Scene(mass=rep("mass", n), stiffness=rep("stiffness", n), loss_factor=rep("loss_factor", n),
                    gap=rep("gap", n - 1), contact_stiffness=rep("contact_stiffness", n - 1),
                    contact_loss_factor=rep("contact_loss_factor", n - 1), psd=mu.psd, band=mu.band,
                    wave_speed=mu.wave_speed, name=f"stiff row of {n}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--sizes", default="50,100,200,500")
    p.add_argument("--only", choices=["cases", "scaling"], help="run one part only")
    args = p.parse_args(argv)
    warnings.simplefilter("ignore", pb.ValidityWarning)
    RESULTS.mkdir(exist_ok=True)
    cases = {c.name: c for c in pb.hard_cases()}
    rows = []
    for name in STIFF if args.only != "scaling" else []:
        c = cases[name]
        tight = pb.simulate(c.scene, c.t1, solver="rodas5p", rtol=1e-12, atol=1e-15, n_save=2, width_check=False)
        w_ref = float(tight.total_collision_work[-1])
        for solver in CONTENDERS:
            wall, r, compile_s = timed(c.scene, c.t1, args.repeats, solver=solver, n_save=2, width_check=False, **TOL)
            w = float(r.total_collision_work[-1])
            rows.append(dict(scene=name, n=c.scene.n, t1=c.t1, solver=solver, wall_s=wall, compile_s=compile_s,
                             steps=r.steps, stiff_steps=r.stiff_steps, work_error=abs(w - w_ref) / w_ref))
            print(rows[-1], flush=True)
    if rows:
        with open(RESULTS / "stiff.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    if args.only == "cases":
        return 0
    scaling = []
    for n in (int(s) for s in args.sizes.split(",")):
        wall, r, compile_s = timed(stiff_row(n), 12.0, max(1, args.repeats // 2), n_save=2, width_check=False, **TOL)
        scaling.append(dict(n=n, wall_s=wall, compile_s=compile_s, steps=r.steps, stiff_steps=r.stiff_steps,
                            wall_per_step_s=wall / max(r.steps, 1)))
        print(scaling[-1], flush=True)
    ns = np.array([s["n"] for s in scaling], float)
    exponent = float(np.polyfit(np.log(ns), np.log([s["wall_s"] for s in scaling]), 1)[0])
    per_step = float(np.polyfit(np.log(ns), np.log([s["wall_per_step_s"] for s in scaling]), 1)[0])
    with open(RESULTS / "stiff_scaling.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(scaling[0]))
        w.writeheader()
        w.writerows(scaling)
        f.write(f"# power-law exponent of wall time in n: {exponent:.3f}; of wall time per step: {per_step:.3f}\n")
    print(f"exponent of wall time in n: {exponent:.3f}; per step: {per_step:.3f}")
    (RESULTS / "stiff_machine.txt").write_text(
        f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, jax {jax.__version__}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
