"""Is the power balance worth computing? Each model against the direct ensemble of the same accuracy.

    python -m benchmarks.equal_accuracy [--bootstrap 400] [--realizations 1000] [--groups presets rows earthquake]

For each group of scenes the accuracy of a model is its typical factor per pair against the
direct ensemble's mean collision work at t1, exp(mean |ln(model/direct)|) over the group's pairs
(the validation benchmark's measure). A direct ensemble of N realisations has an accuracy of its
own: resampling N of the stored realisations (bootstrap, with replacement) and taking the same
factor of their mean against the full ensemble's mean gives its median and 90th percentile for
N = 1, 2, 4, … 128. The model's *equal-accuracy ensemble* is the N whose median factor equals the
model's (log-log interpolation between the grid's points; below N = 1, the extrapolation of
factor − 1 ∝ N^(−1/2), marked as such), and the model is worth computing by the ratio of that
ensemble's cost to its own.

Costs are measured in this process, warm (compiled programs and Numba's kernel loaded; compile
time apart), median of ``--repeats``: the direct simulator per realisation (an ensemble of 64,
CPU and wall time divided by 64), and each model's solve of the scene (``simulate`` over t1 with
its default solver; for stationary scenes also ``steady_state``, whose work at t1 is the
linearised lag's). Groups: the four stationary presets and the 24 generated rows
(``pb.validation_scene``) with their stored ensembles (``benchmarks/direct_ensembles.py``, 2000
realisations × 60 s), and the earthquake-like scenes of ``benchmarks/excitation.py`` (the
Kanai–Tajimi preset, the same under a rise–hold–decay envelope, El Centro's random phases),
simulated here with ``--realizations``. Writes ``benchmarks/results/equal_accuracy.json`` and
``equal_accuracy.md`` (the README's table).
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

from . import direct_ensembles

RESULTS = Path(__file__).parent / "results"
MACHINE = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
SIZES = (1, 2, 4, 8, 16, 32, 64, 128)
MODULATED = pb.RiseHoldDecay(2.0, 8.0, 6.0)


def _quiet(scene, **fields):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return scene.replace(**fields)


def _timed(fn, repeats: int) -> tuple[float, float, object]:
    """(median wall s, median CPU s, last value) after one warm-up call."""
    out = fn()
    walls, cpus = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return float(np.median(walls)), float(np.median(cpus)), out


def factor(ratios: np.ndarray) -> float:
    """exp(mean |ln r|): the typical factor (a ratio ≤ 0 counts as a factor of 10³)."""
    r = np.asarray(ratios, float)
    logs = np.where(r > 0, np.abs(np.log(np.where(r > 0, r, 1.0))), np.log(1e3))
    return float(np.exp(np.mean(logs)))


def _stored(key: str, scene: pb.Scene) -> tuple[np.ndarray, float]:
    data = direct_ensembles.load(key, scene)  # refuses another scene's or another draw's file
    return np.asarray(data["collision_work"], float), float(data["t1"])


def groups(which: list[str], realizations: int) -> dict[str, list[dict]]:
    """Per group, the scenes: name, scene, t1, per-realisation collision work (R, pairs), motion."""
    out: dict[str, list[dict]] = {}
    if "presets" in which:
        out["stationary presets"] = [
            {"name": k, "scene": pb.preset(k), "works": w, "t1": t1, "motion": "auto"}
            for k in direct_ensembles.PRESETS for w, t1 in [_stored(k, pb.preset(k))]]
    if "rows" in which:
        out["generated rows"] = []
        for seed in range(24):
            scene = pb.validation_scene(seed)
            w, t1 = _stored(f"validation_{seed}", scene)
            out["generated rows"].append({"name": f"validation_{seed}", "scene": scene, "works": w, "t1": t1, "motion": "auto"})
    if "earthquake" in which:
        kt = pb.preset("kanai_tajimi")
        cases = [("kanai_tajimi", kt, 60.0, "auto"),
                 ("kanai_tajimi modulated", _quiet(kt, envelope=MODULATED, name="kanai_tajimi_modulated"), 40.0, "auto"),
                 ("el_centro random phases", pb.preset("el_centro"), 40.0, "random")]
        out["earthquake-like"] = []
        for name, scene, t1, motion in cases:
            d = pb.simulate_direct(scene, t1, realizations=realizations, seed=7, progress=False, motion=motion,
                                   amplitudes=direct_ensembles.AMPLITUDES)
            out["earthquake-like"].append({"name": name, "scene": scene, "works": np.asarray(d.collision_work, float), "t1": t1, "motion": motion})
    return out


def ensemble_accuracy(cases: list[dict], bootstrap: int, seed: int = 0) -> dict[int, tuple[float, float]]:
    """For each N of SIZES: (median, p90) over bootstrap draws of the group's typical factor of an
    N-realisation mean against the full mean (pairs with a direct collision)."""
    rng = np.random.default_rng(seed)
    out = {}
    for n in SIZES:
        draws = []
        for _ in range(bootstrap):
            ratios = []
            for c in cases:
                w = c["works"]
                full = w.mean(0)
                pick = rng.integers(0, w.shape[0], n)
                ratios.append((w[pick].mean(0) / np.where(full > 0, full, 1.0))[full > 0])
            draws.append(factor(np.concatenate(ratios)))
        out[n] = (float(np.median(draws)), float(np.percentile(draws, 90)))
    return out


def equal_size(model_factor: float, curve: dict[int, tuple[float, float]], column: int = 0) -> tuple[float, bool]:
    """The N whose ensemble factor equals ``model_factor`` (module docstring), and whether it is an
    extrapolation below N = 1 (True) or beyond the grid (then the largest N, True)."""
    sizes = np.asarray(SIZES, float)
    f = np.asarray([curve[n][column] for n in SIZES])
    if model_factor >= f[0]:
        return float(((f[0] - 1) / max(model_factor - 1, 1e-12)) ** 2), True
    if model_factor <= f[-1]:
        return float(sizes[-1]), True
    k = int(np.flatnonzero(f <= model_factor)[0])
    x0, x1 = np.log(sizes[k - 1]), np.log(sizes[k])
    y0, y1 = np.log(f[k - 1] - 1), np.log(f[k] - 1)
    y = np.log(model_factor - 1)
    return float(np.exp(x0 + (y - y0) * (x1 - x0) / (y1 - y0))), False


def model_runs(case: dict, repeats: int) -> dict[str, dict]:
    """Each model's collision work per pair at t1 and its warm cost."""
    scene, t1 = case["scene"], case["t1"]
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name in ("paper", "moments"):
            try:
                wall, cpu, r = _timed(lambda: pb.simulate(scene, t1, model=name, n_save=2), repeats)
                out[name] = {"work": np.asarray(r.collision_work[-1]), "wall_s": wall, "cpu_s": cpu}
            except pb.SolveError as error:
                out[name] = {"error": str(error)[:200]}
        if scene.stationary or (scene.record is None and isinstance(scene.envelope, pb.Stationary)):
            try:
                wall, cpu, s = _timed(lambda: pb.steady_state(scene), repeats)
                out["steady"] = {"work": np.asarray(s.work(t1)["collision"]), "wall_s": wall, "cpu_s": cpu}
            except pb.SolveError as error:
                out["steady"] = {"error": str(error)[:200]}
    return out


def direct_cost(case: dict, repeats: int, size: int = 64) -> tuple[float, float]:
    """(wall s, CPU s) per realisation, warm, in an ensemble of ``size``."""
    scene, t1 = case["scene"], case["t1"]
    wall, cpu, _ = _timed(lambda: pb.simulate_direct(scene, t1, realizations=size, seed=1, progress=False, motion=case["motion"],
                                                    amplitudes=direct_ensembles.AMPLITUDES), repeats)
    return wall / size, cpu / size


def run(which: list[str], bootstrap: int, realizations: int, repeats: int) -> dict:
    result = {"machine": MACHINE, "bootstrap": bootstrap, "sizes": list(SIZES), "groups": {}}
    for group, cases in groups(which, realizations).items():
        tic = time.perf_counter()
        curve = ensemble_accuracy(cases, bootstrap)
        per_model: dict[str, dict] = {}
        direct_wall, direct_cpu = [], []
        runs = []
        for c in cases:
            runs.append(model_runs(c, repeats))
            w, cpu = direct_cost(c, repeats)
            direct_wall.append(w)
            direct_cpu.append(cpu)
        for name in ("paper", "moments", "steady"):
            if not all(name in r for r in runs):
                continue  # a model that does not apply to every scene of the group (steady: stationary only)
            ratios, wall, cpu, failed = [], [], [], []
            for c, r in zip(cases, runs):
                m = r.get(name, {})
                if "work" not in m:
                    failed.append(c["name"])
                    continue
                full = c["works"].mean(0)
                ratios.append((m["work"] / np.where(full > 0, full, 1.0))[full > 0])
                wall.append(m["wall_s"])
                cpu.append(m["cpu_s"])
            if not ratios:
                per_model[name] = {"failed": failed}
                continue
            f = factor(np.concatenate(ratios))
            n_eq, extrapolated = equal_size(f, curve)
            n_eq90, _ = equal_size(f, curve, column=1)
            model_cpu, model_wall = float(np.median(cpu)), float(np.median(wall))
            per_model[name] = {
                "factor": f, "equal_realizations": n_eq, "extrapolated": extrapolated, "equal_realizations_p90": n_eq90,
                "model_cpu_s": model_cpu, "model_wall_s": model_wall,
                "ensemble_cpu_s": n_eq * float(np.median(direct_cpu)), "ensemble_wall_s": n_eq * float(np.median(direct_wall)),
                "cheaper_cpu": n_eq * float(np.median(direct_cpu)) / model_cpu,
                "cheaper_wall": n_eq * float(np.median(direct_wall)) / model_wall,
                "realizations_per_solve_cpu": model_cpu / float(np.median(direct_cpu)),
                "failed": failed,
            }
        result["groups"][group] = {
            "scenes": [c["name"] for c in cases], "t1_s": sorted({c["t1"] for c in cases}),
            "ensemble_factor": {str(n): {"median": curve[n][0], "p90": curve[n][1]} for n in SIZES},
            "direct_cpu_s_per_realization": float(np.median(direct_cpu)),
            "direct_wall_s_per_realization": float(np.median(direct_wall)),
            "models": per_model,
        }
        print(group, json.dumps(result["groups"][group], indent=1), f"[{time.perf_counter() - tic:.0f} s]", flush=True)
    return result


def table(result: dict) -> str:
    lines = [f"Measured on {result['machine']} (warm, compile apart; CPU time); bootstrap of {result['bootstrap']} draws.", "",
             "| group | direct ensemble: typical factor per pair (median) | model | its factor | equal-accuracy ensemble | model cost, in realisations | ensemble / model cost |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for group, g in result["groups"].items():
        curve = ", ".join(f"N = {n}: {g['ensemble_factor'][str(n)]['median']:.3f}" for n in (1, 4, 16, 64))
        first = True
        for name, m in g["models"].items():
            if "factor" not in m:
                lines.append(f"| {group if first else ''} | {curve if first else ''} | {name} | failed on every scene | | | |")
                first = False
                continue
            n_eq = f"{m['equal_realizations']:.2g}" + (" (extrapolated)" if m["extrapolated"] else "")
            fail = f" ({len(m['failed'])} of {len(g['scenes'])} not solved)" if m["failed"] else ""
            lines.append(f"| {group if first else ''} | {curve if first else ''} | {name}{fail} | {m['factor']:.3f} | N = {n_eq} | "
                         f"{m['realizations_per_solve_cpu']:.3g} | {m['cheaper_cpu']:.3g}× |")
            first = False
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bootstrap", type=int, default=400)
    parser.add_argument("--realizations", type=int, default=1000, help="direct realisations of each earthquake-like scene")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--groups", nargs="*", default=["presets", "rows", "earthquake"])
    args = parser.parse_args()
    result = run(args.groups, args.bootstrap, args.realizations, args.repeats)
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / "equal_accuracy.json"
    if path.exists():  # a run of some groups keeps the others' results
        kept = json.loads(path.read_text())
        kept["groups"].update(result["groups"])
        result["groups"] = {g: kept["groups"][g] for g in ("stationary presets", "generated rows", "earthquake-like") if g in kept["groups"]}
    (RESULTS / "equal_accuracy.json").write_text(json.dumps(result, indent=1) + "\n")
    (RESULTS / "equal_accuracy.md").write_text(table(result))
    print(table(result))


if __name__ == "__main__":
    main()
