"""Earthquake-like excitation: input power, the direct simulator under each spectrum, cost, and
both models against the direct ensembles under filtered, modulated and recorded motion.

    python -m benchmarks.excitation [--only input|direct|cost|validation] [--realizations 1000]
                                    [--baseline-tree DIR]

Every direct run draws fixed spectral amplitudes (``amplitudes="fixed"``), the draw the stored
results were measured with (the simulator's default is now a Gaussian process, ``docs/model.md``
§ 14.3; ``benchmarks/inputs.py`` has the earthquake-like validation on Gaussian draws).

1. ``input``: the power balance's stationary input power (the Gauss–Legendre quadrature of
   ``pb.stationary_input_power``) and eq. (2) read at the oscillator's frequency, m G(fᵣ)/4,
   against SciPy's adaptive ``quad`` of cᵣ∫G ω²|Hᵣ|² df, on Kanai–Tajimi spectra over a grid of
   loss factors η and ground damping ζ_g: the worst relative error over oscillator frequencies
   fᵣ/f_g ∈ [0.2, 3]. ``results/excitation_input_power.csv``.
2. ``direct``: the direct ensemble's mean input power W_in(t1)/t1 out of contact (the reference row,
   gaps of 100 m) under white, Kanai–Tajimi, Clough–Penzien and El Centro's Welch spectrum, against
   the exact stationary input power. ``results/excitation_direct.csv``.
3. ``cost``: wall times (compile apart) of direct runs of 1000 realisations of the reference row
   over El Centro's 31.16 s at one time step: white noise, the record's random-phase ensemble and
   the record itself; and, with ``--baseline-tree`` (a checkout of the commit before this
   excitation work), a warm white-noise power-balance solve in both trees, alternating.
   ``results/excitation_cost.json``.
4. ``validation``: ``pb.validate`` of both models on ``kanai_tajimi`` (60 s), on it under a
   rise–hold–decay envelope (40 s) and on ``el_centro`` (40 s), one direct ensemble per scene.
   ``results/excitation_validation.json``, ``docs/history_*.png``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import platform
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.integrate import quad

import powerbalance as pb

RESULTS = Path(__file__).parent / "results"
DOCS = Path(__file__).parent.parent / "docs"
MACHINE = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
MODULATED = pb.RiseHoldDecay(2.0, 8.0, 6.0)


def _quiet(scene, **fields):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pb.ValidityWarning)
        return scene.replace(**fields)


def _write_csv(name: str, rows: list[dict]) -> list[dict]:
    with open(RESULTS / name, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return rows


def _kt(f, fg, zg):
    r2 = (f / fg) ** 2
    return (1 + 4 * zg * zg * r2) / ((1 - r2) ** 2 + 4 * zg * zg * r2)


def exact_power(w0, eta, shape, lo, hi, breaks=()):
    """cᵣ∫ G ω²|H|² df per unit mass and level (SciPy quad), c/m = ηω₀."""
    rate = eta * w0

    def f(x):
        w = 2 * math.pi * x
        return rate * shape(x) * w * w / ((w0 * w0 - w * w) ** 2 + (w * rate) ** 2)

    f0 = w0 / (2 * math.pi)
    points = sorted(p for p in [f0 * (1 - eta), f0, f0 * (1 + eta), *breaks] if lo < p < hi)
    return quad(f, lo, hi, points=points, limit=2000, epsabs=0, epsrel=1e-12)[0]


def input_table() -> list[dict]:
    fg, band = 2.5, (0.0, 25.0)
    ratios = np.linspace(0.2, 3.0, 57)
    rows = []
    for zg in (0.1, 0.2, 0.3, 0.6, 1.0):
        for eta in (0.02, 0.05, 0.1, 0.2, 0.4):
            stiffness = (2 * math.pi * fg * ratios) ** 2
            scene = pb.Scene(mass=1.0, stiffness=stiffness, loss_factor=eta, gap=1.0, contact_stiffness=1.0,
                             contact_loss_factor=0.0, psd=1.0, band=band, wave_speed=1.0,
                             spectrum=pb.KanaiTajimi(fg, zg), name="input")
            ours = np.asarray(pb.stationary_input_power(scene))
            resonant = np.asarray(pb.resonant_input_power(scene))
            exact = np.array([exact_power(math.sqrt(k), eta, lambda x: _kt(x, fg, zg), *band,
                                          breaks=[fg * (1 + s * zg * 4.0**j) for s in (-1, 1) for j in range(4)] + [fg])
                              for k in stiffness])
            quad_err, res_err = np.abs(ours / exact - 1), np.abs(resonant / exact - 1)
            rows.append({"ground_damping": zg, "loss_factor": eta, "quadrature_error": float(quad_err.max()),
                         "resonant_error": float(res_err.max()),
                         "resonant_worst_ratio": float(ratios[np.argmax(res_err)])})
            print(f"ζg {zg:4.2f} η {eta:4.2f}: quadrature {quad_err.max():.2e}, eq. (2) at fᵣ {res_err.max():.4f}", flush=True)
    return _write_csv("excitation_input_power.csv", rows)


def spectra() -> dict[str, pb.Scene]:
    ref = _quiet(pb.preset("reference"), gap=100.0, band=[0.0, 10.0])
    el = pb.preset("el_centro")
    return {
        "white": ref,
        "kanai-tajimi": _quiet(ref, spectrum=pb.KanaiTajimi(2.5, 0.6), psd=0.091384),
        "clough-penzien": _quiet(ref, spectrum=pb.CloughPenzien(2.5, 0.6, 0.25, 0.6), psd=0.091384),
        "table (El Centro Welch)": _quiet(ref, spectrum=el.spectrum, psd=1.0),
    }


def direct_input(realizations: int) -> list[dict]:
    rows, t1 = [], 30.0
    for name, scene in spectra().items():
        d = pb.simulate_direct(scene, t1, realizations=realizations, progress=False, amplitudes="fixed")
        mean, ci = pb.mean_and_ci(np.asarray(d.input_work) / t1)
        exact = np.asarray(pb.stationary_input_power(scene))
        ratio = np.asarray(mean) / exact
        rows.append({"spectrum": name, "realizations": realizations, "t1_s": t1,
                     "worst_ratio_minus_1": float(np.max(np.abs(ratio - 1))),
                     "ratios": ";".join(f"{x:.4f}" for x in ratio),
                     "ci95_relative": ";".join(f"{x:.4f}" for x in np.asarray(ci) / exact),
                     "wall_s": d.wall_time})
        print(f"{name}: direct/exact {np.round(ratio, 4)} ± {np.round(np.asarray(ci) / exact, 4)} ({d.wall_time:.1f} s)", flush=True)
    return _write_csv("excitation_direct.csv", rows)


_SOLVE = """
import json, statistics, time, jax, powerbalance as pb
s = pb.preset("reference")
for _ in range(3):
    jax.block_until_ready(pb.simulate(s, 12.0).state)
times = []
for _ in range(15):
    t = time.perf_counter(); jax.block_until_ready(pb.simulate(s, 12.0).state); times.append(time.perf_counter() - t)
print(json.dumps(statistics.median(times)))
"""


def cost(realizations: int, baseline: str | None) -> dict:
    el = pb.preset("el_centro")
    t1 = el.record.duration
    white = _quiet(pb.preset("reference"), band=[0.0, 10.0])
    dt = pb._direct.default_time_step(el)
    out: dict = {"machine": MACHINE, "t1_s": t1, "dt_s": dt, "realizations": realizations}
    runs = {"white": lambda: pb.simulate_direct(white, t1, realizations=realizations, dt=dt, progress=False, amplitudes="fixed"),
            "record random phases": lambda: pb.simulate_direct(el, t1, realizations=realizations, dt=dt, progress=False, amplitudes="fixed", motion="random"),
            "record itself (1 run)": lambda: pb.simulate_direct(el, t1, dt=dt, progress=False, amplitudes="fixed")}
    for _ in range(2):  # second round: compile cached, wall times comparable
        for name, run in runs.items():
            d = run()
            out[f"{name} wall_s"] = d.wall_time
    out["random phases / white"] = out["record random phases wall_s"] / out["white wall_s"]
    print(json.dumps(out, indent=1), flush=True)
    if baseline:
        here = str(Path(__file__).parent.parent)
        trees = {"this": here, "baseline": baseline}
        medians: dict[str, list] = {k: [] for k in trees}
        for _ in range(3):
            for name, tree in trees.items():
                env = dict(os.environ, PYTHONPATH=tree)
                res = subprocess.run([sys.executable, "-c", _SOLVE], env=env, cwd=tree, capture_output=True, text=True, check=True)
                medians[name].append(json.loads(res.stdout.strip().splitlines()[-1]))
        out["white solve median_s"] = {k: float(np.median(v)) for k, v in medians.items()}
        out["white solve this / baseline"] = out["white solve median_s"]["this"] / out["white solve median_s"]["baseline"]
        out["baseline_tree"] = baseline
        print(json.dumps(out["white solve median_s"]), out["white solve this / baseline"], flush=True)
    (RESULTS / "excitation_cost.json").write_text(json.dumps(out, indent=1) + "\n")
    return out


def validation(realizations: int) -> dict:
    kt = pb.preset("kanai_tajimi")
    cases = {"kanai_tajimi": (kt, 60.0), "kanai_tajimi modulated": (_quiet(kt, envelope=MODULATED, name="kanai_tajimi_modulated"), 40.0),
             "el_centro": (pb.preset("el_centro"), 40.0)}
    out: dict = {"machine": MACHINE, "realizations": realizations,
                 "ensembles": {"kanai_tajimi": "random phases of the Kanai–Tajimi spectrum",
                               "kanai_tajimi modulated": "random phases, times the rise–hold–decay envelope (2 s, 8 s, 6 s) at each base's delay",
                               "el_centro": "random phases of the record's Welch spectrum, times the envelope fitted to its Arias intensity; the record itself run once beside"},
                 "cases": {}}
    for name, (scene, t1) in cases.items():
        first = pb.validate(scene, t1, realizations=realizations, progress=False, model="paper", amplitudes="fixed")
        second = pb.validate(scene, t1, model="moments", progress=False, direct=first.direct, record_run=first.record_run)
        case = {"t1_s": t1, "direct_wall_s": first.direct_wall_s}
        for v in (first, second):
            w = v.work
            case[v.model] = {
                "total_collision_work": {"direct": float(w["total_collision_work"].mean[0]), "ci95": float(w["total_collision_work"].ci[0]),
                                         "model": float(w["total_collision_work"].model[0])},
                "total_internal_work": {"direct": float(w["total_internal_work"].mean[0]), "ci95": float(w["total_internal_work"].ci[0]),
                                        "model": float(w["total_internal_work"].model[0])},
                "collision_work_ratio_per_pair": np.asarray(w["collision_work"].ratio).tolist(),
                "model_wall_s": v.model_wall_s,
            }
        if first.record_run is not None:
            case["record_itself"] = {"total_collision_work": float(np.sum(first.record_run.collision_work)),
                                     "total_internal_work": float(np.sum(first.record_run.internal_work))}
        out["cases"][name] = case
        print(name, json.dumps(case, indent=1), flush=True)
        if not scene.stationary:
            pb.plot_history([first, second], DOCS / f"history_{scene.name}.png")
    (RESULTS / "excitation_validation.json").write_text(json.dumps(out, indent=1) + "\n")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=("input", "direct", "cost", "validation"))
    parser.add_argument("--realizations", type=int, default=1000)
    parser.add_argument("--baseline-tree", default=None)
    args = parser.parse_args()
    RESULTS.mkdir(exist_ok=True)
    jobs = {"input": input_table, "direct": lambda: direct_input(args.realizations),
            "cost": lambda: cost(args.realizations, args.baseline_tree), "validation": lambda: validation(args.realizations)}
    for name, job in jobs.items():
        if args.only in (None, name):
            start = time.perf_counter()
            job()
            print(f"[{name}: {time.perf_counter() - start:.0f} s]", flush=True)
    (RESULTS / "excitation_machine.txt").write_text(MACHINE + "\n")


if __name__ == "__main__":
    main()
