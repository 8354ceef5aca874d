"""The second-moment model's numerics: cost against the paper model, the band's error, scaling in
n, and the robustness fuzz set.

    python -m benchmarks.moments [--repeats 5] [--fuzz 300]

1. Cost at n = 5 (the reference, 12 s and 60 s): warm medians of ``pb.simulate`` with the paper
   model (its default solver) and the second-moment model (both closures), compile apart, steps.
2. The band: collision work per pair with bandwidth b = 1, 2, 3, 4, 6 against the full covariance
   on rows of n = 8, 12 and 20.
3. Scaling: rows of n = 5 … 500 (12 s), the full covariance up to n = 50 and the band b = 3 at
   every n; time per solve, steps, and cost per oscillator-step.
4. Robustness: ``--fuzz`` scenes of ``pb.random_case`` (the paper model's fuzz set): failures,
   non-finite values, books.

Writes ``benchmarks/results/moments_cost.csv``, ``moments_band.csv``, ``moments_scaling.csv``,
``moments_fuzz.csv`` / ``.json`` and ``moments_machine.txt``.
"""

from __future__ import annotations

import argparse
import csv
import json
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


def row(n: int, seed: int = 0, gap: float = 0.05) -> pb.Scene:
    """A row of n unequal oscillators (masses 0.5–2 kg, stiffnesses 5–30 N/m, log-uniform), one gap,
    k_c = 300 N/m, η_c = 0.8, the reference's excitation."""
    rng = np.random.default_rng(seed)
    return pb.Scene(mass=10 ** rng.uniform(np.log10(0.5), np.log10(2.0), n), stiffness=10 ** rng.uniform(np.log10(5), np.log10(30), n),
                    loss_factor=0.1, gap=gap, contact_stiffness=300.0, contact_loss_factor=0.8, psd=0.1, band=[0.0, 5.0],
                    wave_speed=2.0, name=f"row of {n}")


def timed(scene: pb.Scene, t1: float, model, repeats: int) -> tuple[float, float, pb.Result]:
    """(compile-including first call, warm median) in seconds, and the result."""
    start = time.perf_counter()
    first = pb.simulate(scene, t1, model=model, n_save=2, width_check=False)
    jax.block_until_ready(first.state)
    cold = time.perf_counter() - start
    walls = []
    for _ in range(repeats):
        start = time.perf_counter()
        r = pb.simulate(scene, t1, model=model, n_save=2, width_check=False)
        jax.block_until_ready(r.state)
        walls.append(time.perf_counter() - start)
    return cold, statistics.median(walls), r


def cost(repeats: int) -> list[dict]:
    out = []
    scene = pb.preset("reference")
    models = {"paper": "paper", "moments": pb.MomentModel(), "moments (gaussian closure)": pb.MomentModel(closure="gaussian")}
    for t1 in (12.0, 60.0):
        base = None
        for label, model in models.items():
            cold, warm, r = timed(scene, t1, model, repeats)
            base = warm if base is None else base
            out.append({"t1": t1, "model": label, "solver": r.solver, "steps": r.steps, "first_call_s": cold,
                        "warm_s": warm, "over_paper": warm / base})
            print(out[-1], flush=True)
    return out


def band(repeats: int) -> list[dict]:
    out = []
    for n in (8, 12, 20):
        for gap in (0.01, 0.05):
            scene = row(n, seed=n, gap=gap)
            full = pb.simulate(scene, 30.0, model=pb.MomentModel(), n_save=2)
            w_full = np.asarray(full.collision_work[-1])
            for b in (1, 2, 3, 4, 6):
                try:
                    r = pb.simulate(scene, 30.0, model=pb.MomentModel(bandwidth=b), n_save=2)
                except pb.SolveError as error:
                    out.append({"n": n, "gap": gap, "bandwidth": b, "max_pair_error": float("nan"), "total_error": float("nan"),
                                "failed": str(error)[-160:]})
                    print(out[-1], flush=True)
                    continue
                w = np.asarray(r.collision_work[-1])
                out.append({"n": n, "gap": gap, "bandwidth": b, "max_pair_error": float(np.max(np.abs(w / w_full - 1))),
                            "total_error": float(w.sum() / w_full.sum() - 1), "failed": ""})
                print(out[-1], flush=True)
    return out


def scaling(repeats: int) -> list[dict]:
    out = []
    for n in (5, 10, 20, 50, 100, 200, 500):
        scene = row(n, seed=1)
        for b in ([None, 3] if n <= 50 else [3]):
            try:
                cold, warm, r = timed(scene, 12.0, pb.MomentModel(bandwidth=b), repeats if n <= 100 else max(1, repeats // 2))
            except pb.SolveError as error:
                print({"n": n, "bandwidth": b, "failed": str(error)[-200:]}, flush=True)
                continue
            out.append({"n": n, "bandwidth": "full" if b is None else b, "steps": r.steps, "first_call_s": cold, "warm_s": warm,
                        "per_oscillator_step_us": 1e6 * warm / (n * r.steps)})
            print(out[-1], flush=True)
    base = next(o["warm_s"] for o in out if o["n"] == 5 and o["bandwidth"] == "full")
    for o in out:
        o["over_n5_full"] = o["warm_s"] / base
    return out


def fuzz(count: int, budget_s: float = float("inf")) -> dict:
    """The first ``count`` fuzz scenes (or as many as ``budget_s`` seconds allow), one line each
    to ``moments_fuzz.csv`` as they finish."""
    failures, non_finite, worst_books, steps = [], [], 0.0, []
    start = time.perf_counter()
    log = open(RESULTS / "moments_fuzz.csv", "w", newline="")
    out = csv.writer(log)
    out.writerow(["seed", "n", "t1", "outcome", "steps", "wall_s", "message"])
    done = 0
    for seed in range(count):
        if time.perf_counter() - start > budget_s:
            break
        done += 1
        case = pb.random_case(seed)
        tic = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                r = pb.simulate(case.scene, case.t1, model="moments", n_save=2)
            except pb.SolveError as error:
                failures.append({"seed": seed, "error": str(error)[-220:]})
                out.writerow([seed, case.scene.n, case.t1, "refused" if "domain" in str(error) else "failed", "", time.perf_counter() - tic, str(error)[-220:]])
                log.flush()
                continue
        out.writerow([seed, case.scene.n, case.t1, "ok", r.steps, time.perf_counter() - tic, ""])
        log.flush()
        final = np.concatenate([np.ravel(np.asarray(x)) for x in jax.tree_util.tree_leaves(r.state)])
        if not np.all(np.isfinite(final)):
            non_finite.append(seed)
            continue
        put_in = float(np.sum(np.asarray(r.input_work[-1])))
        worst_books = max(worst_books, abs(float(r.balance_error[-1])) / max(put_in, 1e-300))
        steps.append(r.steps)
    log.close()
    return {"scenes": done, "failures": failures, "non_finite": non_finite, "worst_relative_books": worst_books,
            "steps_p50_p90_p99": [float(np.percentile(steps, q)) for q in (50, 90, 99)], "wall_s": time.perf_counter() - start}


def _write(name: str, rows: list[dict]) -> None:
    with open(RESULTS / name, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--fuzz", type=int, default=300)
    parser.add_argument("--fuzz-budget", type=float, default=float("inf"), help="seconds for the fuzz set")
    parser.add_argument("--only", nargs="*", default=["cost", "band", "scaling", "fuzz"])
    args = parser.parse_args()
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "moments_machine.txt").write_text(
        f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, jax {jax.__version__}\n")
    if "cost" in args.only:
        _write("moments_cost.csv", cost(args.repeats))
    if "band" in args.only:
        _write("moments_band.csv", band(args.repeats))
    if "scaling" in args.only:
        _write("moments_scaling.csv", scaling(args.repeats))
    if "fuzz" in args.only:
        result = fuzz(args.fuzz, args.fuzz_budget)
        (RESULTS / "moments_fuzz.json").write_text(json.dumps(result, indent=1))
        print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
