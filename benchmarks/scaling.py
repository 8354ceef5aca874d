"""Large rows: the paper model's default solve on rows of n = 5 … 10⁴ oscillators.

    python -m benchmarks.scaling [--sizes 5,50,500,2000,5000,10000] [--repeats 3]

The row: the reference scene's oscillators (stiffness 10, 14, 12, 10, 14 N/m repeated, mass
1 kg, η = 0.1), its contacts and excitation, n of them; 12 s, two saved times (so that memory
holds only the state and the solver's work arrays). For each n: the first call (trace and
compile), the warm median, steps (accepted, and those of the implicit method of ``"auto"``),
wall time per oscillator-step, its ratio to n = 500's, and the peak resident memory of the
process after the solve. ``--row unequal``: the unequal rows of ``benchmarks.moments.row``, whose
pinned phases send the default solver to its implicit method (banded Rodas5P). Writes
``benchmarks/results/scaling.csv`` (or ``scaling_unequal.csv``) and ``scaling_machine.txt``.
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import resource
import statistics
import time
import warnings
from pathlib import Path

import jax
import numpy as np

import powerbalance as pb

RESULTS = Path(__file__).parent / "results"


def reference_row(n: int) -> pb.Scene:
    ref = pb.preset("reference")
    k = np.resize(np.asarray(ref.stiffness), n)
    return pb.Scene(mass=1.0, stiffness=k, loss_factor=0.1, gap=0.1, contact_stiffness=100.0, contact_loss_factor=1.0,
                    psd=0.1, band=[0.0, 5.0], wave_speed=1.0, name=f"reference row of {n}")


def _write(rows: list[dict], kind: str) -> None:
    """The rows so far, with each one's cost per oscillator-step over n = 500's (or the first's)."""
    base = next((r for r in rows if r["n"] == 500), rows[0])
    out = [{**r, "over_n500": r["per_oscillator_step_us"] / base["per_oscillator_step_us"]} for r in rows]
    RESULTS.mkdir(exist_ok=True)
    with open(RESULTS / ("scaling.csv" if kind == "reference" else "scaling_unequal.csv"), "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(out[0]))
        writer.writeheader()
        writer.writerows(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="5,50,500,2000,5000,10000")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--t1", type=float, default=12.0)
    parser.add_argument("--row", default="reference", choices=["reference", "unequal"],
                        help="reference (default) or unequal (benchmarks.moments.row: masses 0.5-2 kg, stiffnesses 5-30 N/m, "
                             "pinned phases that stiffen the solve); results go to scaling.csv or scaling_unequal.csv")
    args = parser.parse_args()
    rows = []
    for n in [int(v) for v in args.sizes.split(",")]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", pb.ValidityWarning)
            if args.row == "reference":
                scene = reference_row(n)
            else:
                from .moments import row as unequal_row

                scene = unequal_row(n)
            t = time.perf_counter()
            r = pb.simulate(scene, args.t1, n_save=2, width_check=False)
            jax.block_until_ready(r.state)
            first = time.perf_counter() - t
            walls = []
            for _ in range(args.repeats):
                t = time.perf_counter()
                r = pb.simulate(scene, args.t1, n_save=2, width_check=False)
                jax.block_until_ready(r.state)
                walls.append(time.perf_counter() - t)
        warm = statistics.median(walls)
        attempted = r.steps + r.rejected_steps
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # MiB (Linux: kB)
        books = float(abs(r.balance_error[-1]) / np.sum(r.input_work[-1]))
        rows.append({
            "n": n, "first_call_s": first, "warm_s": warm, "steps": r.steps, "rejected": r.rejected_steps,
            "stiff_steps": r.stiff_steps, "per_oscillator_step_us": warm / (n * attempted) * 1e6,
            "peak_rss_mib": rss, "books_relative": books, "total_collision_work_per_pair": float(np.sum(r.collision_work[-1])) / (n - 1),
        })
        _write(rows, args.row)
        print(f"n = {n:>6}: first {first:.2f} s, warm {warm:.3f} s, {r.steps} steps ({r.stiff_steps} implicit), "
              f"{rows[-1]['per_oscillator_step_us']:.3f} us per oscillator-step, peak RSS {rss:.0f} MiB, books {books:.1e}")
    _write(rows, args.row)
    (RESULTS / "scaling_machine.txt").write_text(
        f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, jax {jax.__version__}\n")


if __name__ == "__main__":
    main()
