"""Total collision work at 12 s against the gap of pair 1 from 0.005 to 0.3 m (the reference
scene otherwise), with its derivative by autodiff and the slope of the curve itself.

    python -m benchmarks.gap_sweep

writes ``benchmarks/results/gap_sweep.csv`` and ``docs/gap_sweep.png``.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

import powerbalance as pb

ROOT = Path(__file__).resolve().parents[1]


def sweep(gaps: np.ndarray, t1: float = 12.0) -> tuple[np.ndarray, np.ndarray]:
    """(total collision work, its derivative by autodiff) at each gap of pair 1."""
    ref = pb.preset("reference")
    work, slope = [], []
    for g in gaps:
        sens = pb.sensitivity(ref.replace(gap=[float(g), 0.1, 0.1, 0.1]), t1, of="total_collision_work", wrt="gap")
        work.append(float(sens.value))
        slope.append(float(sens.jacobian["gap"][0]))
    return np.array(work), np.array(slope)


def main() -> None:
    gaps = np.geomspace(0.005, 0.3, 161)
    work, slope = sweep(gaps)
    curve = np.gradient(work, gaps)
    (ROOT / "benchmarks" / "results").mkdir(exist_ok=True)
    with (ROOT / "benchmarks" / "results" / "gap_sweep.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["gap", "total_collision_work", "d_work_d_gap_autodiff", "d_work_d_gap_curve_slope"])
        w.writerows(zip(gaps, work, slope, curve))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 7), sharex=True, constrained_layout=True)
    a.plot(gaps, work, "k-")
    a.set_ylabel("total collision work at 12 s (J)")
    a.set_title("reference scene, gap of pair 1 varied (the others 0.1 m)")
    b.plot(gaps, slope, "b-", lw=2, label="autodiff (pb.sensitivity)")
    b.plot(gaps, curve, "r.", ms=4, label="slope of the curve above (np.gradient)")
    b.axhline(0, color="k", lw=0.5)
    b.set_ylabel("d(total collision work)/d(gap 1) (J/m)")
    b.set_xlabel("gap of pair 1 (m)")
    b.set_xscale("log")
    b.legend()
    for ax in (a, b):
        ax.grid(alpha=0.3)
    fig.savefig(ROOT / "docs" / "gap_sweep.png", dpi=110)
    rel = np.abs(slope - curve) / np.max(np.abs(slope))
    knee = int(np.argmax(np.abs(np.diff(slope))))  # where pair 1's collisions stop by t1
    away = np.ones_like(rel, bool)
    away[[0, -1]] = False
    away[max(knee - 2, 0): knee + 4] = False
    print(f"max |autodiff - curve slope| / max |slope|, away from the ends and the knee: {rel[away].max():.2e}")
    print(f"knee between {gaps[knee]:.4f} and {gaps[knee + 1]:.4f} m: slope {slope[knee]:.3f} -> {slope[knee + 1]:.3f} J/m")
    print(f"collision work: {work.min():.4f} J at {gaps[work.argmin()]:.4f} m, {work.max():.4f} J at {gaps[work.argmax()]:.4f} m")


if __name__ == "__main__":
    main()
