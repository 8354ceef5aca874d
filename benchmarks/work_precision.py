"""Work against precision for every contender, on the same problem and the same error measure.

    python -m benchmarks.work_precision [--scenes reference,narrow_gap,...] [--repeats 5]

For each scene (default: the reference): a reference solution (Dopri8 at rtol 1e-13, checked
against scipy's Radau at rtol 1e-12); then each method across its knob (tolerance, or K for the
paper scheme) with: the relative error of the total collision work at t1 = 12 s, the largest
relative error of the energies over 25 saved times, the median wall time of ``repeats`` solves
after a warm-up (compile time in its own column), steps and right-hand-side evaluations.
Writes ``benchmarks/results/work_precision.csv`` and ``benchmarks/results/work_precision_<scene>.png``.
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import statistics
import time
from pathlib import Path

import jax
import numpy as np

import powerbalance as pb

RESULTS = Path(__file__).parent / "results"
T1 = 12.0
TS = np.linspace(0.0, T1, 25)

METHODS = {
    # name: (simulate options, knob values)
    "tsit5": ({"solver": "tsit5"}, [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11]),
    "dopri5": ({"solver": "dopri5"}, [1e-3, 1e-5, 1e-7, 1e-9, 1e-11]),
    "dopri8": ({"solver": "dopri8"}, [1e-3, 1e-5, 1e-7, 1e-9, 1e-11]),
    "bosh3": ({"solver": "bosh3"}, [1e-3, 1e-5, 1e-7, 1e-9]),
    "kvaerno5": ({"solver": "kvaerno5"}, [1e-3, 1e-5, 1e-7, 1e-9]),
    "scipy-RK45": ({"solver": "scipy-RK45"}, [1e-3, 1e-5, 1e-7, 1e-9]),
    "scipy-DOP853": ({"solver": "scipy-DOP853"}, [1e-3, 1e-5, 1e-7, 1e-9, 1e-11]),
    "scipy-LSODA": ({"solver": "scipy-LSODA"}, [1e-3, 1e-5, 1e-7, 1e-9]),
    "scipy-Radau": ({"solver": "scipy-Radau"}, [1e-3, 1e-5, 1e-7, 1e-9]),
    "scipy-BDF": ({"solver": "scipy-BDF"}, [1e-3, 1e-5, 1e-7, 1e-9]),
    # the §4 scheme with the model's options (as printed it converges to another model)
    "paper (model options)": ({"solver": "paper", "rates": "model", "phase_drift": 1.0, "phase_update": "phase"},
                              [1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024]),
}


def run(scene: pb.Scene, options: dict, knob, repeats: int):
    kw = dict(options)
    if kw["solver"] == "paper":
        kw["refinement"] = int(knob)
    else:
        kw.update(rtol=float(knob), atol=float(knob) * 1e-3)
    start = time.perf_counter()
    first = pb.simulate(scene, T1, ts=TS, max_steps=1_000_000, **kw)
    jax.block_until_ready(first.state)
    first_s = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        r = pb.simulate(scene, T1, ts=TS, max_steps=1_000_000, **kw)
        jax.block_until_ready(r.state)
        times.append(time.perf_counter() - start)
    wall = statistics.median(times)
    return r, wall, max(first_s - wall, 0.0)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--scenes", default="reference")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    RESULTS.mkdir(exist_ok=True)
    rows = []
    for name in args.scenes.split(","):
        scene = pb.preset(name)
        ref = pb.simulate(scene, T1, ts=TS, solver="dopri8", rtol=1e-13, atol=1e-16, max_steps=1_000_000)
        check = pb.simulate(scene, T1, ts=TS, solver="scipy-Radau", rtol=1e-12, atol=1e-15)
        w_ref = float(ref.total_collision_work[-1])
        e_ref = np.asarray(ref.energy)
        agreement = abs(float(check.total_collision_work[-1]) - w_ref) / w_ref
        print(f"{name}: reference collision work {w_ref:.12g} J; Radau rtol 1e-12 agrees to {agreement:.1e}")
        for method, (options, knobs) in METHODS.items():
            for knob in knobs:
                try:
                    r, wall, compile_s = run(scene, options, knob, args.repeats if not method.startswith("scipy") else 3)
                except pb.SolveError as e:
                    print(f"  {method} {knob}: {e}")
                    continue
                err_w = abs(float(r.total_collision_work[-1]) - w_ref) / w_ref
                err_e = float(np.max(np.abs(np.asarray(r.energy) - e_ref)) / np.max(np.abs(e_ref)))
                rows.append({"scene": name, "method": method, "knob": knob, "work_error": err_w, "energy_error": err_e,
                             "wall_s": wall, "compile_s": compile_s, "steps": r.steps, "rhs_evaluations": r.rhs_evaluations,
                             "reference_check": agreement})
                print(f"  {method:<22} {knob:<8g} err {err_w:.2e}  energy err {err_e:.2e}  {wall * 1e3:8.2f} ms  "
                      f"compile {compile_s:.1f} s  steps {r.steps}")
        plot(name, [r for r in rows if r["scene"] == name])
    with (RESULTS / "work_precision.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    for name in dict.fromkeys(r["scene"] for r in rows):
        print(f"\n{name}\n" + cost_table([r for r in rows if r["scene"] == name]))
    (RESULTS / "work_precision_machine.txt").write_text(
        f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, jax {jax.__version__}\n")


def plot(scene: str, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5.5), constrained_layout=True)
    colours = plt.cm.tab20(np.linspace(0, 1, 20))
    for i, method in enumerate(dict.fromkeys(r["method"] for r in rows)):
        pts = [(r["wall_s"], max(r["work_error"], 1e-16)) for r in rows if r["method"] == method]
        ax.loglog(*zip(*pts), "os^vD<>"[i % 7] + ("-" if i < 7 else "--"), ms=4, color=colours[(2 * i) % 20],
                  label=method)
    ax.set_xlabel("wall time per solve (s, median, compile excluded)")
    ax.set_ylabel("relative error of total collision work at 12 s")
    ax.set_title(f"{scene}: work against precision")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.savefig(RESULTS / f"work_precision_{scene}.png", dpi=110)
    plt.close(fig)


def cost_table(rows: list[dict], targets=(1e-3, 1e-6, 1e-9)) -> str:
    """Markdown: per method, the least wall time at which the collision-work error is within
    each target (— where no setting reached it)."""
    lines = ["| method | " + " | ".join(f"≤ {t:g}" for t in targets) + " |", "|" + " --- |" * (len(targets) + 1)]
    for method in dict.fromkeys(r["method"] for r in rows):
        cells = []
        for t in targets:
            ok = [r for r in rows if r["method"] == method and r["work_error"] <= t]
            best = min(ok, key=lambda r: r["wall_s"]) if ok else None
            cells.append(f"{best['wall_s'] * 1e3:.1f} ms ({best['knob']:g})" if best else "—")
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
