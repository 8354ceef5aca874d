"""Where the second-moment model's inner-pair excess comes from: short rows built from the
reference's oscillators, each pair's collision work against a direct ensemble.

    python -m benchmarks.shared_oscillator [--realizations 400]

Every row takes the reference's values (m = 1, η = 0.1, Δ = 0.1 m, k_c = 100 N/m, η_c = 1, white
noise 0.1 over 0–5 Hz, wave speed 1 m/s) but its stiffnesses, which are the rows' names
("14,12,10": three oscillators of k = 14, 12, 10 N/m). Pairs alone, the same pairs with a
neighbour on either side, the neighbour's contact switched off (a gap of 10 m), no wave delay,
a stiff contact, and the reference row itself. The direct ensembles are ``--realizations``
Gaussian realisations of 60 s (seed 11, the simulator's default draw); the model is
``pb.simulate(..., model="moments")`` at 60 s. Per pair: model/direct, the direct mean and its
95 % half-width over the mean.

Writes ``benchmarks/results/shared_oscillator.json`` and ``shared_oscillator.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
import warnings
from pathlib import Path

import numpy as np

import powerbalance as pb

RESULTS = Path(__file__).parent / "results"


def row(stiffness, gap=0.1, wave_speed=1.0, contact_stiffness=100.0) -> pb.Scene:
    n = len(stiffness)
    return pb.Scene(mass=np.ones(n), stiffness=np.asarray(stiffness, float), loss_factor=0.1, gap=gap,
                    contact_stiffness=contact_stiffness, contact_loss_factor=1.0, psd=0.1, band=[0.0, 5.0],
                    wave_speed=wave_speed, n=n, name="row")


ROWS = {
    "10,14": row([10, 14]),
    "14,12": row([14, 12]),
    "12,10": row([12, 10]),
    "10,20": row([10, 20]),
    "10,14,12": row([10, 14, 12]),
    "14,12,10": row([14, 12, 10]),
    "14,12,10 (gap 2-3 10 m)": row([14, 12, 10], gap=[0.1, 10.0]),
    "14,12,10 (no wave delay)": row([14, 12, 10], wave_speed=1e6),
    "14,12,10 (k_c = 10^4)": row([14, 12, 10], contact_stiffness=1e4),
    "14,12,8": row([14, 12, 8]),
    "14,12,16": row([14, 12, 16]),
    "10,12,14": row([10, 12, 14]),
    "14,12,14": row([14, 12, 14]),
    "12,14,12": row([12, 14, 12]),
    "reference": row([10, 14, 12, 10, 14]),
}


def measure(realizations: int) -> dict:
    out = {}
    for name, scene in ROWS.items():
        tic = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", pb.ValidityWarning)
            d = pb.simulate_direct(scene, 60.0, realizations, seed=11, progress=False)
            model = np.asarray(pb.simulate(scene, 60.0, model="moments", n_save=2).collision_work[-1])
        w = np.asarray(d.collision_work)
        mean = w.mean(0)
        ci = 1.96 * w.std(0, ddof=1) / np.sqrt(w.shape[0])
        out[name] = {"direct": mean.tolist(), "ci95": ci.tolist(), "model": model.tolist(), "amplitudes": d.amplitudes}
        ratio = np.where(mean > 0, model / np.where(mean > 0, mean, 1.0), np.nan)
        print(f"{name}: model/direct {np.round(ratio, 3).tolist()} ({time.perf_counter() - tic:.1f} s)", flush=True)
    return out


def table(rows: dict) -> str:
    lines = ["| row (stiffnesses, N/m) | pair | model / direct | direct (J) | ± 95 % |", "| --- | --- | ---: | ---: | ---: |"]
    for name, r in rows.items():
        for p, (m, d, c) in enumerate(zip(r["model"], r["direct"], r["ci95"])):
            ratio = f"{m / d:.2f}" if d > 0 else "—"
            lines.append(f"| {name if p == 0 else ''} | {p + 1}-{p + 2} | {ratio} | {d:.4g} | {c / d if d > 0 else float('nan'):.0%} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--realizations", type=int, default=400)
    args = parser.parse_args()
    rows = measure(args.realizations)
    RESULTS.mkdir(exist_ok=True)
    machine = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    (RESULTS / "shared_oscillator.json").write_text(json.dumps({"machine": machine, "realizations": args.realizations,
                                                                 "date": time.strftime("%Y-%m-%d"), "rows": rows}, indent=1))
    (RESULTS / "shared_oscillator.md").write_text(table(rows) + "\n")
    print(table(rows))


if __name__ == "__main__":
    main()
