"""The stationary solve of the second-moment model (``pb.steady_state``): its cost and its reach.

    python -m benchmarks.steady [--only cost scaling fuzz] [--fuzz 154] [--repeats 5]

- ``cost``: on each stationary preset, in one process, warm (compile apart, reported alone),
  median of ``--repeats``: ``steady_state``, the moments model's ``simulate`` over 60 s, the
  paper model's, and one direct realisation of 60 s (Numba's kernel, warm); the stationary powers
  against the integration's, and the linearised lag's work at 60 s against it.
- ``scaling``: rows of n = 10, 50, 200, 500 at bandwidth 2 (the cost per oscillator of a solve,
  and its iterations).
- ``fuzz``: the first ``--fuzz`` scenes of ``pb.random_case`` (the paper model's fuzz set):
  whether the stationary solve finds the root, beside the outcome of the 60 s moments integration
  stored in ``moments_fuzz.csv`` (ok, or refused: left its domain).

Writes ``benchmarks/results/steady_cost.csv``, ``steady_scaling.csv``, ``steady_fuzz.csv`` and
``steady.json`` (summary, machine).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import time
import warnings
from pathlib import Path

import jax
import numpy as np

import powerbalance as pb

RESULTS = Path(__file__).parent / "results"
MACHINE = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
PRESETS = ("reference", "narrow_gap", "soft_contact", "low_contact_damping", "kanai_tajimi")


def _timed(fn, repeats: int) -> tuple[float, float, float, object]:
    """(first call s, median warm wall s, median warm CPU s, value)."""
    t = time.perf_counter()
    out = fn()
    first = time.perf_counter() - t
    walls, cpus = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        jax.block_until_ready(jax.tree_util.tree_leaves(out))
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return first, float(np.median(walls)), float(np.median(cpus)), out


def cost(repeats: int) -> list[dict]:
    rows = []
    for name in PRESETS:
        scene = pb.preset(name)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            f_s, w_s, c_s, s = _timed(lambda: pb.steady_state(scene), repeats)
            f_m, w_m, c_m, r = _timed(lambda: pb.simulate(scene, 60.0, model="moments", n_save=2), repeats)
            f_p, w_p, c_p, _ = _timed(lambda: pb.simulate(scene, 60.0, n_save=2), repeats)
            f_d, w_d, c_d, _ = _timed(lambda: pb.simulate_direct(scene, 60.0, realizations=1, progress=False), repeats)
        work = np.asarray(r.collision_work[-1])
        lagged = np.asarray(s.work(60.0)["collision"])
        row = {
            "scene": name, "iterations": int(s.iterations), "rejected": int(s.rejected),
            "steady_first_s": f_s, "steady_wall_ms": 1e3 * w_s, "steady_cpu_ms": 1e3 * c_s,
            "moments_60s_wall_ms": 1e3 * w_m, "moments_60s_cpu_ms": 1e3 * c_m, "moments_steps": int(r.steps),
            "paper_60s_wall_ms": 1e3 * w_p, "paper_60s_cpu_ms": 1e3 * c_p,
            "direct_1x60s_wall_ms": 1e3 * w_d, "direct_1x60s_cpu_ms": 1e3 * c_d,
            "moments_over_steady_cpu": c_m / c_s, "steady_over_direct_cpu": c_s / c_d, "steady_over_paper_cpu": c_s / c_p,
            "lag_work_60s_max_rel_error": float(np.max(np.abs(lagged / work - 1))),
            "books_relative": abs(float(s.balance_error)) / float(np.sum(s.input_power)),
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def _row(n: int) -> pb.Scene:
    rng = np.random.default_rng(n)
    return pb.Scene(mass=rng.uniform(0.8, 1.2, n), stiffness=rng.uniform(8.0, 14.0, n), loss_factor=0.1, gap=0.02,
                    contact_stiffness=300.0, contact_loss_factor=0.8, psd=0.1, band=[0.0, 5.0], wave_speed=2.0, name=f"row {n}")


def scaling(repeats: int) -> list[dict]:
    rows = []
    for n in (10, 50, 200, 500):
        scene = _row(n)
        first, wall, cpu, s = _timed(lambda: pb.steady_state(scene, model=pb.MomentModel(bandwidth=2)), repeats)
        row = {"n": n, "bandwidth": 2, "iterations": int(s.iterations), "first_s": first, "wall_ms": 1e3 * wall,
               "cpu_ms": 1e3 * cpu, "cpu_ms_per_oscillator": 1e3 * cpu / n}
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def fuzz(count: int) -> dict:
    stored = {}
    with open(RESULTS / "moments_fuzz.csv") as f:
        for row in csv.DictReader(f):
            stored[int(row["seed"])] = row["outcome"]
    rows = []
    for seed in range(count):
        case = pb.random_case(seed)
        tic = time.perf_counter()
        row = {"seed": seed, "n": case.scene.n, "integration": stored.get(seed, ""), "steady": "ok", "iterations": "", "books": "", "message": ""}
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                s = pb.steady_state(case.scene)
            values = np.concatenate([np.ravel(np.asarray(s.collision_power)), np.ravel(np.asarray(s.internal_power))])
            row["iterations"] = int(s.iterations)
            row["books"] = abs(float(s.balance_error)) / float(np.sum(s.input_power))
            if not np.all(np.isfinite(values)):
                row["steady"] = "non-finite"
        except pb.SolveError as error:
            row["steady"] = "no root"
            row["message"] = str(error)[:240]
        row["wall_s"] = time.perf_counter() - tic
        rows.append(row)
        print(json.dumps(row), flush=True)
    with open(RESULTS / "steady_fuzz.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    table: dict[str, dict[str, int]] = {}
    for r in rows:
        table.setdefault(r["integration"] or "not stored", {}).setdefault(r["steady"], 0)
        table[r["integration"] or "not stored"][r["steady"]] += 1
    books = [r["books"] for r in rows if r["books"] != ""]
    return {"scenes": len(rows), "integration_vs_steady": table, "worst_books": max(books) if books else None,
            "non_finite": sum(r["steady"] == "non-finite" for r in rows)}


def _write(name: str, rows: list[dict]) -> None:
    with open(RESULTS / name, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=["cost", "scaling", "fuzz"])
    parser.add_argument("--fuzz", type=int, default=154)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    path = RESULTS / "steady.json"
    summary = json.loads(path.read_text()) if path.exists() else {}
    summary["machine"] = MACHINE
    if "cost" in args.only:
        rows = cost(args.repeats)
        _write("steady_cost.csv", rows)
        summary["cost"] = rows
    if "scaling" in args.only:
        rows = scaling(args.repeats)
        _write("steady_scaling.csv", rows)
        summary["scaling"] = rows
    if "fuzz" in args.only:
        summary["fuzz"] = fuzz(args.fuzz)
        print(json.dumps(summary["fuzz"], indent=1))
    path.write_text(json.dumps(summary, indent=1) + "\n")


if __name__ == "__main__":
    main()
