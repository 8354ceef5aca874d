"""Robustness on the fuzz set: every valid scene must solve with the default, at a bounded cost.

    python -m benchmarks.robustness [--scenes 10000] [--start 0] [--solver auto] [--before 500]

Solves ``pb.random_case(seed)`` for seeds ``start … start + scenes − 1`` (scenes of 1–12
oscillators over the ranges of ``pb.RANGES``, each at its own horizon of 5–100 s) with
``pb.simulate`` and the solver given (the default's), and records per scene: the outcome
(``ok`` or the error), accepted, rejected and implicit steps, switches, the warm wall time
(each row length is compiled once, on its first scene, and that compile is timed apart),
the books (|input − stored − dissipated| over the input), the most negative energy relative to
the largest, the largest decrease of a work accumulator between saved times relative to the
input work (``max_decrease``) and to its own final value (``max_decrease_own``), whether anything
non-finite came out, and ``width_change`` (the default's second solve at a tenth of the phase
width, where a pinned phase was seen). ``wall_s`` includes that second solve, ``solve_s`` is the
first solve alone. ``--before N``
also solves the first N scenes with the previous default (Tsit5, its former budget of 10⁵ steps)
for the before/after comparison. The reference scene
(12 s) is solved in the same run, before and after the fuzz set, and every cost is also given
as a ratio to its median.

Writes ``benchmarks/results/robustness.csv`` (one row per scene and solver),
``robustness_summary.json`` (outcomes, percentiles, worst cases), ``robustness.png`` (the
distribution of cost against the reference) and ``robustness_machine.txt``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import statistics
import sys
import time
import warnings
from pathlib import Path

import jax
import numpy as np
from tqdm import tqdm

import powerbalance as pb

RESULTS = Path(__file__).parent / "results"
FIELDS = ["seed", "solver", "n", "t1", "outcome", "message", "steps", "rejected", "stiff_steps", "switches", "wall_s", "solve_s",
          "compile_s", "books", "min_energy", "max_decrease", "max_decrease_own", "nonfinite", "collision_work",
          "width_change"]


def check(result: pb.Result) -> dict:
    """The books, the sign of the energies and the monotony of the accumulators of one result."""
    energy = np.asarray(result.energy)
    works = [np.asarray(w) for w in (result.collision_work, result.internal_work, result.input_work)]
    finite = all(np.all(np.isfinite(a)) for a in [energy, *works, np.asarray(result.phase)])
    input_work = float(np.sum(works[2][-1]))
    books = abs(float(result.balance_error[-1])) / input_work if input_work > 0 else abs(float(result.balance_error[-1]))
    scale = max(float(np.max(np.abs(energy))), 1e-300)
    min_energy = float(np.min(energy)) / scale
    decrease = own = 0.0
    for w in works:
        if w.shape[1] == 0:
            continue
        drops = np.min(np.diff(w, axis=0), axis=0)
        decrease = min(decrease, float(np.min(drops)) / max(input_work, 1e-300))
        own = min(own, float(np.min(drops / np.maximum(np.abs(w[-1]), 1e-300))))
    return {"books": books, "min_energy": min_energy, "max_decrease": decrease, "max_decrease_own": own,
            "nonfinite": not finite, "collision_work": float(np.sum(works[0][-1])) if works[0].shape[1] else 0.0,
            "width_change": result.width_change}


def solve_one(case: pb.HardCase, solver: str, compiled: set, **options) -> dict:
    row = {"seed": case.name.split()[-1], "solver": solver, "n": case.scene.n, "t1": case.t1, "compile_s": 0.0}
    # The step budget is a compile-time constant: warm up with the one this solve will use.
    budget = options.get("max_steps", pb.step_budget(case.scene, case.t1, solver))
    key = (solver, case.scene.n, budget)
    try:
        if key not in compiled:
            start = time.perf_counter()
            try:
                pb.simulate(case.scene, 1e-3, solver=solver, max_steps=budget)
            except pb.SolveError:
                pass
            row["compile_s"] = time.perf_counter() - start
            compiled.add(key)
        start = time.perf_counter()
        result = pb.simulate(case.scene, case.t1, solver=solver, **options)
        row["wall_s"] = time.perf_counter() - start
        row.update(outcome="ok", message="", solve_s=result.wall_time, steps=result.steps, rejected=result.rejected_steps,
                   stiff_steps=result.stiff_steps, switches=result.switches, **check(result))
    except pb.SolveError as e:
        row["wall_s"] = time.perf_counter() - start
        row.update(outcome="fail", message=str(e)[:200], steps=-1, rejected=-1, stiff_steps=-1, switches=-1,
                   books=float("nan"), min_energy=float("nan"), max_decrease=float("nan"),
                   max_decrease_own=float("nan"), nonfinite=False, collision_work=float("nan"), width_change=float("nan"))
    return row


def reference_cost(solver: str, repeats: int = 7) -> tuple[float, int]:
    scene = pb.preset("reference")
    pb.simulate(scene, 12.0, solver=solver)
    walls = []
    for _ in range(repeats):
        r = pb.simulate(scene, 12.0, solver=solver)
        walls.append(r.wall_time)
    return statistics.median(walls), r.steps


def percentiles(values: list[float]) -> dict:
    if not values:
        return {}
    a = np.asarray(values, dtype=float)
    return {f"p{q}": float(np.percentile(a, q)) for q in (50, 90, 99)} | {"max": float(a.max())}


def summarise(rows: list[dict], solver: str, ref_wall: float, ref_steps: int) -> dict:
    mine = [r for r in rows if r["solver"] == solver]
    ok = [r for r in mine if r["outcome"] == "ok"]
    walls = [r["wall_s"] for r in ok]
    solves = [r["solve_s"] for r in ok]
    steps = [r["steps"] for r in ok]
    worst = sorted(ok, key=lambda r: -r["wall_s"])[:5]
    return {
        "solver": solver,
        "scenes": len(mine),
        "failures": len(mine) - len(ok),
        "nonfinite": sum(bool(r["nonfinite"]) for r in ok),
        "books_max": max((r["books"] for r in ok), default=float("nan")),
        "min_energy": min((r["min_energy"] for r in ok), default=float("nan")),
        "max_decrease": min((r["max_decrease"] for r in ok), default=float("nan")),
        "max_decrease_own": min((r["max_decrease_own"] for r in ok), default=float("nan")),
        "width_checked": int(sum(np.isfinite(r["width_change"]) for r in ok)),
        "width_change_abs": percentiles([abs(r["width_change"]) for r in ok if np.isfinite(r["width_change"])]),
        "width_warned": int(sum(abs(r["width_change"]) > pb.WIDTH_TOLERANCE for r in ok if np.isfinite(r["width_change"]))),
        "steps": percentiles(steps),
        "wall_s": percentiles(walls),
        "wall_over_reference": percentiles([w / ref_wall for w in walls]),
        "solve_s": percentiles(solves),
        "solve_over_reference": percentiles([w / ref_wall for w in solves]),
        "steps_over_reference": percentiles([s / ref_steps for s in steps]),
        "stiff_fraction": float(np.mean([r["stiff_steps"] > 0 for r in ok])) if ok else float("nan"),
        "worst": [{k: r[k] for k in ("seed", "n", "t1", "steps", "wall_s")} for r in worst],
        "failed_seeds": [r["seed"] for r in mine if r["outcome"] != "ok"][:50],
    }


def plot(rows: list[dict], summaries: list[dict], ref_wall: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for s in summaries:
        ok = [r for r in rows if r["solver"] == s["solver"] and r["outcome"] == "ok"]
        label = f"{s['solver']} ({s['failures']} of {s['scenes']} failed)"
        for axis, key, scale in ((ax[0], "wall_s", ref_wall), (ax[1], "steps", None)):
            v = np.sort([r[key] / (scale or 1.0) for r in ok])
            axis.semilogx(v, np.arange(1, v.size + 1) / s["scenes"], label=label)
    ax[0].axvline(20, color="grey", ls="--", lw=0.8)
    ax[0].set_xlabel("warm wall time / the reference scene's")
    ax[1].set_xlabel("accepted steps")
    for a in ax:
        a.set_ylabel("fraction of fuzz scenes solved")
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=8)
    fig.suptitle("Fuzz set: cost of every scene (failures never reach 1)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenes", type=int, default=10_000)
    p.add_argument("--start", type=int, default=0)
    p.add_argument("--solver", default=pb.DEFAULT_SOLVER)
    p.add_argument("--before", type=int, default=0, help="also solve the first N scenes with tsit5")
    p.add_argument("--output", default=str(RESULTS / "robustness.csv"))
    args = p.parse_args(argv)
    warnings.simplefilter("ignore", pb.ValidityWarning)
    RESULTS.mkdir(exist_ok=True)
    ref_before = reference_cost(args.solver)
    rows, compiled = [], set()
    seeds = range(args.start, args.start + args.scenes)
    runs = [(args.solver, seeds, {})]
    if args.before:
        runs.append(("tsit5", seeds[: args.before], {"max_steps": 100_000}))
    with open(args.output, "w", newline="") as f:  # written as it goes: a long run can be read early
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        for solver, chosen, options in runs:
            for seed in tqdm(chosen, desc=f"fuzz set ({solver})", file=sys.stderr, mininterval=30):
                rows.append(solve_one(pb.random_case(seed), solver, compiled, **options))
                w.writerow({k: rows[-1].get(k, "") for k in FIELDS})
                f.flush()
    solvers = [run[0] for run in runs]
    ref_after = reference_cost(args.solver)
    ref_wall = 0.5 * (ref_before[0] + ref_after[0])
    tsit5_ref = reference_cost("tsit5") if args.before else None
    summaries = [summarise(rows, s, ref_wall, ref_before[1]) for s in solvers]
    summary = {
        "reference": {"solver": args.solver, "wall_s_before": ref_before[0], "wall_s_after": ref_after[0],
                      "steps": ref_before[1], "tsit5_wall_s": tsit5_ref[0] if tsit5_ref else None},
        "seeds": [args.start, args.start + args.scenes - 1],
        "solvers": summaries,
    }
    Path(args.output).with_name("robustness_summary.json").write_text(json.dumps(summary, indent=1))
    plot(rows, summaries, ref_wall, Path(args.output).with_suffix(".png"))
    (RESULTS / "robustness_machine.txt").write_text(
        f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, jax {jax.__version__}\n")
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
