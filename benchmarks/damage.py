"""Damage that changes the row (``docs/model.md`` § 14): both models against the direct
ensembles on degrading scenes, the cost of degradation, and the books on a fuzz set.

    python -m benchmarks.damage [--only validation failure cost fuzz] [--realizations 1000] [--fuzz 40] [--repeats 5]

- ``validation``: nine degrading scenes — the ``rc_frames`` preset (30 s), the four presets of §5
  and ``kanai_tajimi`` with the degradation of :func:`scaled_damage` (60 s), and three validation
  rows (60 s). For each, ``--realizations`` direct realisations with the same laws, and the two
  models: the mean damage index per oscillator and per contact against the ensemble mean, the
  typical factor exp(mean |ln(model/direct)|) of the collision work per pair with degradation and
  without (the same model, the same ensemble size), the released work, and failure: the fraction
  of realisations in which each element fails by t1, the ensemble's median failure time, and the
  model's (the time its mean damage index reaches 1).
  Its direct runs draw fixed spectral amplitudes (``amplitudes="fixed"``), the draw of the
  stored results.
- ``failure``: the same nine scenes, ``--realizations`` direct realisations with Gaussian
  amplitudes (``simulate_direct(..., amplitudes="gaussian")``, the default draw: a Gaussian
  process; fixed amplitudes make the spread of the work too small) against the moments
  model's failure probability by t1 (``Result.failure_probability``, from its mean and
  ``work_variance``) and its coefficient of variation of the work, per oscillator and contact;
  beside them the fixed-amplitude fractions of ``validation``.
- ``cost``: warm medians of ``--repeats`` in one process (compile apart, the two solves
  alternated): each model's solve of a degrading scene against the same scene without damage
  (CPU time).
- ``fuzz``: the first ``--fuzz`` scenes of ``pb.random_case`` with a random degradation
  (:func:`random_damage`): both models' books relative to the input, failures, non-finite values.

Writes ``benchmarks/results/damage_validation.json``, ``damage_failure.json``, ``damage_cost.json``, ``damage_fuzz.csv``
(row by row) and ``damage.md`` (the tables, with the machine).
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
ROWS = (0, 1, 2)


def scaled_damage(scene: pb.Scene, t1: float) -> pb.Damage:
    """A degradation sized to the scene: the undamaged moments model's works at t1, W_int and W_c,
    set each law's reference work (W/2) and each capacity (W: an element near failure at t1).
    Stiffnesses fall towards 0.7 (oscillators) and 0.5 (contacts), loss factors grow 1.5×."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = pb.simulate(scene, t1, model="moments", n_save=2)
    w_int = np.asarray(r.internal_work[-1])
    w_c = np.maximum(np.asarray(r.collision_work[-1]), 1e-6 * float(np.max(w_int)))
    return pb.Damage(stiffness=pb.ExponentialLaw(0.3, w_int / 2), loss_factor=pb.ExponentialLaw(-0.5, w_int / 2),
                     contact_stiffness=pb.ExponentialLaw(0.5, w_c / 2), contact_loss_factor=pb.ExponentialLaw(-0.5, w_c / 2),
                     capacity=w_int, contact_capacity=w_c)


def scenes() -> list[tuple[pb.Scene, float]]:
    out = [(pb.preset("rc_frames"), 30.0)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name in PRESETS:
            base = pb.preset(name)
            out.append((base.replace(damage=scaled_damage(base, 60.0)), 60.0))
        for seed in ROWS:
            base = pb.validation_scene(seed)
            out.append((base.replace(damage=scaled_damage(base, 60.0)), 60.0))
    return out


def _factor(model: np.ndarray, direct: np.ndarray) -> float:
    """exp(mean |ln r|) over the pairs the ensemble resolves (a direct mean > 0; a model ratio ≤ 0
    counts as a factor of 10³)."""
    model, direct = np.asarray(model), np.asarray(direct)
    resolved = direct > 0
    r = model[resolved] / direct[resolved]
    r = np.where(r > 0, r, 1e-3)
    return float(np.exp(np.mean(np.abs(np.log(r))))) if r.size else float("nan")


def _failure_times(ts: np.ndarray, index: np.ndarray) -> np.ndarray:
    """(R, m) the first time each realisation's index reaches 1 (inf: not by t1)."""
    above = index >= 1.0
    first = np.argmax(above, axis=1)
    return np.where(above.any(axis=1), ts[first], np.inf)


def validation(realizations: int) -> list[dict]:
    rows = []
    for scene, t1 in scenes():
        tic = time.perf_counter()
        plain = scene.replace(damage=None)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            direct = pb.simulate_direct(scene, t1, realizations, history=True, progress=False, amplitudes="fixed")
            direct0 = pb.simulate_direct(plain, t1, realizations, progress=False, amplitudes="fixed")
            models = {name: (pb.simulate(scene, t1, model=name, n_save=int(t1 * 10) + 1), pb.simulate(plain, t1, model=name, n_save=2))
                      for name in ("moments", "paper")}
        d = scene.damage
        ts = np.asarray(direct.ts)
        d_osc = np.asarray(d.index(direct.work_history["internal"]))  # (R, T, n)
        d_con = np.asarray(d.contact_index(direct.work_history["collision"]))
        fail_osc, fail_con = _failure_times(ts, d_osc), _failure_times(ts, d_con)
        row = {
            "scene": scene.name, "n": scene.n, "t1": t1, "realizations": realizations,
            "direct": {
                "damage_index": np.mean(direct.damage_index, 0).tolist(),
                "contact_damage_index": np.mean(direct.contact_damage_index, 0).tolist(),
                "released_work": np.mean(direct.released_work, 0).tolist(),
                "collision_work": np.mean(direct.collision_work, 0).tolist(),
                "collision_work_undamaged": np.mean(direct0.collision_work, 0).tolist(),
                "failed_fraction": np.mean(np.isfinite(fail_osc), 0).tolist(),
                "contact_failed_fraction": np.mean(np.isfinite(fail_con), 0).tolist(),
                "median_failure_time": np.median(fail_osc, 0).tolist(),
                "contact_median_failure_time": np.median(fail_con, 0).tolist(),
                "books_max_relative": float(np.max(np.abs(np.asarray(direct.relative_books_defect)))),
            },
        }
        for name, (r, r0) in models.items():
            total = float(np.sum(np.asarray(r.input_work[-1])))
            fail = r.failure_time
            osc = np.asarray(r.damage_index[-1]) / np.asarray(row["direct"]["damage_index"])
            con = np.asarray(r.contact_damage_index[-1]) / np.asarray(row["direct"]["contact_damage_index"])
            row[name] = {
                "input": r.model.input if name == "moments" else "",
                "damage_index": np.asarray(r.damage_index[-1]).tolist(),
                "contact_damage_index": np.asarray(r.contact_damage_index[-1]).tolist(),
                "released_work": np.asarray(r.released_work[-1]).tolist(),
                "damage_index_max_rel_error": float(np.max(np.abs(osc - 1))),
                "damage_index_median_rel_error": float(np.median(np.abs(osc - 1))),
                "collision_factor": _factor(np.asarray(r.collision_work[-1]), np.mean(direct.collision_work, 0)),
                "collision_factor_undamaged": _factor(np.asarray(r0.collision_work[-1]), np.mean(direct0.collision_work, 0)),
                "failure_time": [None if np.isnan(x) else float(x) for x in fail["oscillator"]],
                "contact_failure_time": [None if np.isnan(x) else float(x) for x in fail["contact"]],
                "books_max_relative": float(np.max(np.abs(np.asarray(r.balance_error)))) / total,
                "contact_index_ratio": con.tolist(),
            }
        row["wall_s"] = time.perf_counter() - tic
        rows.append(row)
        print(json.dumps({"scene": row["scene"], **{k: {q: row[k][q] for q in ("damage_index_max_rel_error", "collision_factor", "collision_factor_undamaged")} for k in models}}), flush=True)
    return rows


def failure(realizations: int) -> list[dict]:
    rows = []
    fixed = {}
    if (RESULTS / "damage_validation.json").exists():
        fixed = {r["scene"]: r["direct"] for r in json.loads((RESULTS / "damage_validation.json").read_text())["scenes"]}
    for scene, t1 in scenes():
        tic = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            direct = pb.simulate_direct(scene, t1, realizations, progress=False, amplitudes="gaussian")
            r = pb.simulate(scene, t1, model="moments", n_save=int(t1 * 10) + 1)
        d = scene.damage
        row = {"scene": scene.name, "t1": t1, "realizations": realizations}
        p, var = r.failure_probability, r.work_variance
        for kind, work, model_work, capacity in (("oscillator", direct.internal_work, r.internal_work, d.capacity),
                                                 ("contact", direct.collision_work, r.collision_work, d.contact_capacity)):
            w, mean = np.asarray(work), np.asarray(model_work[-1])
            row[kind] = {
                "direct_failed_fraction": np.mean(w >= np.asarray(capacity), 0).tolist(),
                "fixed_amplitude_failed_fraction": fixed.get(scene.name, {}).get(
                    "failed_fraction" if kind == "oscillator" else "contact_failed_fraction"),
                "model_probability": p[kind][-1].tolist(),
                "direct_cv": (w.std(0) / np.where(w.mean(0) > 0, w.mean(0), np.nan)).tolist(),
                "model_cv": (np.sqrt(var[kind][-1]) / np.where(mean > 0, mean, np.nan)).tolist(),
                "direct_mean_index": np.mean(w / np.asarray(capacity), 0).tolist(),
                "model_mean_index": (mean / np.asarray(capacity)).tolist(),
            }
        row["wall_s"] = time.perf_counter() - tic
        rows.append(row)
        print(json.dumps({"scene": scene.name, "max_error": {k: float(np.max(np.abs(np.subtract(row[k]["model_probability"], row[k]["direct_failed_fraction"]))))
                                                            for k in ("oscillator", "contact")}}), flush=True)
    return rows


def _failure_table(rows: list[dict]) -> list[str]:
    lines = ["", "Failure by t1 against Gaussian-amplitude ensembles (`failure`): per element, the moments model's probability / the",
             "direct fraction failed (the fixed-amplitude ensemble's fraction in brackets), and the coefficient of variation of the",
             "work, model / direct:", "",
             "| scene | oscillators: P model / direct (fixed) | cv model / direct | contacts: P model / direct (fixed) | cv model / direct |",
             "| --- | --- | --- | --- | --- |"]
    summary = {"oscillator": [], "contact": []}
    for r in rows:
        cells = []
        for kind in ("oscillator", "contact"):
            k = r[kind]
            fixed = k["fixed_amplitude_failed_fraction"] or [float("nan")] * len(k["model_probability"])
            cells.append(", ".join(f"{m:.2f}/{d:.2f} ({f:.2f})" for m, d, f in zip(k["model_probability"], k["direct_failed_fraction"], fixed)))
            cells.append(", ".join("-" if not (np.isfinite(a) and np.isfinite(b)) else f"{a:.2f}/{b:.2f}" for a, b in zip(k["model_cv"], k["direct_cv"])))
            summary[kind] += list(np.abs(np.subtract(k["model_probability"], k["direct_failed_fraction"])))
        lines.append(f"| {r['scene']} | " + " | ".join(cells) + " |")
    for kind, errors in summary.items():
        e = np.asarray(errors)
        lines.append(f"\n{kind}s: |P − direct fraction| median {np.median(e):.3f}, max {np.max(e):.3f}; within 0.05 on "
                     f"{int(np.sum(e <= 0.05))} of {e.size}, within 0.1 on {int(np.sum(e <= 0.1))}")
    return lines


def _timed_pair(first, second, repeats: int) -> tuple[tuple[float, float], tuple[float, float]]:
    """((median CPU s, median wall s) of ``first``, the same of ``second``): one call each (the
    compile) then ``repeats`` calls of each, alternated, so that the machine's drift falls on both."""
    times = {0: ([], []), 1: ([], [])}
    first(), second()
    for _ in range(repeats):
        for k, fn in enumerate((first, second)):
            c, w = time.process_time(), time.perf_counter()
            out = fn()
            jax.block_until_ready(jax.tree_util.tree_leaves(out.state))
            times[k][0].append(time.process_time() - c)
            times[k][1].append(time.perf_counter() - w)
    return tuple((float(np.median(times[k][0])), float(np.median(times[k][1]))) for k in (0, 1))


def cost(repeats: int) -> list[dict]:
    rows = []
    for scene, t1 in scenes()[:2]:
        plain = scene.replace(damage=None)
        for name in ("moments", "paper"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                (c1, w1), (c0, w0) = _timed_pair(lambda: pb.simulate(scene, t1, model=name, n_save=2),
                                                 lambda: pb.simulate(plain, t1, model=name, n_save=2), repeats)
                steps1 = pb.simulate(scene, t1, model=name, n_save=2).steps
                steps0 = pb.simulate(plain, t1, model=name, n_save=2).steps
            row = {"scene": scene.name, "model": name, "t1": t1, "degrading_cpu_ms": 1e3 * c1, "constant_cpu_ms": 1e3 * c0,
                   "degrading_wall_ms": 1e3 * w1, "constant_wall_ms": 1e3 * w0, "cpu_ratio": c1 / c0,
                   "degrading_steps": int(steps1), "constant_steps": int(steps0), "per_step_ratio": (c1 / steps1) / (c0 / steps0)}
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def random_damage(seed: int, scene: pb.Scene) -> pb.Damage:
    """A random degradation for a fuzz scene: law kinds, losses and reference works drawn from
    ``default_rng(10_000 + seed)``, reference works around the scene's own energy scale."""
    rng = np.random.default_rng(10_000 + seed)
    n = scene.n
    scale = float(np.mean(np.asarray(scene.mass))) * float(scene.psd) * 10.0  # about 40 s of input power mG/4

    def law(size, lowers):
        if rng.random() < 0.5:
            loss = rng.uniform(0.0, 0.8, size) if lowers else rng.uniform(-2.0, 0.5, size)
            return pb.ExponentialLaw(loss, scale * 10 ** rng.uniform(-2, 1, size))
        work = np.cumsum(scale * 10 ** rng.uniform(-2, 0.5, 3))
        factor = np.sort(rng.uniform(0.2, 1.0, 3))[::-1] if lowers else rng.uniform(0.5, 3.0, 3)
        return pb.TabulatedLaw(np.concatenate([[0.0], work]), np.concatenate([[1.0], factor]))

    return pb.Damage(stiffness=law(n, True), loss_factor=law(n, False), contact_stiffness=law(n - 1, True) if n > 1 else None,
                     contact_loss_factor=law(n - 1, False) if n > 1 else None, capacity=scale * 10 ** rng.uniform(-1, 1, n))


FUZZ_FIELDS = ["seed", "n", "model", "outcome", "books", "message"]


def fuzz(count: int) -> dict:
    """Rows written to ``damage_fuzz.csv`` as they finish (a long run stopped early keeps them)."""
    with open(RESULTS / "damage_fuzz.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FUZZ_FIELDS)
        writer.writeheader()
        for seed in range(count):
            case = pb.random_case(seed)
            if case.scene.n < 2:
                continue
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                scene = case.scene.replace(damage=random_damage(seed, case.scene))
            for name in ("paper", "moments"):
                row = {"seed": seed, "n": scene.n, "model": name, "outcome": "ok", "books": "", "message": ""}
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        r = pb.simulate(scene, 40.0, model=name, n_save=9)
                    values = np.concatenate([np.ravel(np.asarray(x)) for x in (r.collision_work, r.internal_work, r.released_work, r.energy)])
                    row["books"] = float(np.max(np.abs(np.asarray(r.balance_error)))) / max(float(np.sum(np.asarray(r.input_work[-1]))), 1e-300)
                    if not np.all(np.isfinite(values)):
                        row["outcome"] = "non-finite"
                except pb.SolveError as error:
                    row["outcome"], row["message"] = "solve error", str(error)[:160]
                writer.writerow(row)
                f.flush()
                print(json.dumps(row), flush=True)
    return fuzz_summary()


def fuzz_summary() -> dict:
    """The fuzz rows on file, per model: solved, solve errors, non-finite, the largest books."""
    with open(RESULTS / "damage_fuzz.csv") as f:
        rows = list(csv.DictReader(f))
    summary = {}
    for name in ("paper", "moments"):
        mine = [r for r in rows if r["model"] == name]
        books = [float(r["books"]) for r in mine if r["outcome"] == "ok"]
        summary[name] = {"scenes": len(mine), "ok": len(books), "solve_errors": sum(r["outcome"] == "solve error" for r in mine),
                         "non_finite": sum(r["outcome"] == "non-finite" for r in mine), "books_max": max(books) if books else None}
    return summary


def _table(validation_rows, cost_rows, fuzz_summary, failure_rows=None) -> str:
    lines = [f"# Damage: the models against the direct ensembles ({MACHINE})", ""]
    if validation_rows:
        lines += ["| scene | t1 (s) | direct mean D per oscillator | moments: max |D/D_direct − 1| | paper: max | "
                  "moments collision factor (= contact D factor), degrading (constant) | paper, degrading (constant) | "
                  "released work, moments / direct |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- |"]
        for r in validation_rows:
            m, p = r["moments"], r["paper"]
            lines.append(f"| {r['scene']} | {r['t1']:g} | {', '.join(f'{x:.3g}' for x in r['direct']['damage_index'])} | "
                         f"{m['damage_index_max_rel_error']:.3f} | {p['damage_index_max_rel_error']:.3f} | "
                         f"{m['collision_factor']:.3f} ({m['collision_factor_undamaged']:.3f}) | "
                         f"{p['collision_factor']:.2f} ({p['collision_factor_undamaged']:.2f}) | "
                         f"{', '.join(f'{a / b:.3g}' for a, b in zip(m['released_work'], r['direct']['released_work']))} |")
        lines += ["", "Failure by t1 (direct fraction failed; direct median failure time; the moments model's time its mean D reaches 1):", ""]
        for r in validation_rows:
            d, m = r["direct"], r["moments"]
            cells = []
            for j, (frac, med, mod) in enumerate(zip(d["failed_fraction"], d["median_failure_time"], m["failure_time"])):
                cells.append(f"{j + 1}: {frac:.2f}, {'-' if not np.isfinite(med) else f'{med:.1f} s'}, {'-' if mod is None else f'{mod:.1f} s'}")
            lines.append(f"- {r['scene']}: " + "; ".join(cells))
    if failure_rows:
        lines += _failure_table(failure_rows)
    if cost_rows:
        lines += ["", "| scene | model | degrading CPU (ms) | constant CPU (ms) | ratio | steps (degrading / constant) | per-step ratio |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        for r in cost_rows:
            lines.append(f"| {r['scene']} | {r['model']} | {r['degrading_cpu_ms']:.1f} | {r['constant_cpu_ms']:.1f} | {r['cpu_ratio']:.2f} | "
                         f"{r['degrading_steps']} / {r['constant_steps']} | {r['per_step_ratio']:.2f} |")
    if fuzz_summary:
        lines += ["", "Fuzz (random_case scenes with a random degradation, 40 s): " + "; ".join(
            f"{k}: {v['ok']} of {v['scenes']} solved, {v['solve_errors']} solve errors, {v['non_finite']} non-finite, books ≤ {v['books_max']:.2g}"
            for k, v in fuzz_summary.items())]
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", default=["validation", "cost", "fuzz"], choices=["validation", "failure", "cost", "fuzz", "table"],
                        help="what to run; 'table' alone rewrites damage.md from the results on file")
    parser.add_argument("--realizations", type=int, default=1000)
    parser.add_argument("--fuzz", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    RESULTS.mkdir(exist_ok=True)
    v = c = f = fr = None
    if "validation" in args.only:
        v = validation(args.realizations)
        (RESULTS / "damage_validation.json").write_text(json.dumps({"machine": MACHINE, "scenes": v}, indent=1))
    if "failure" in args.only:
        fr = failure(args.realizations)
        (RESULTS / "damage_failure.json").write_text(json.dumps({"machine": MACHINE, "scenes": fr}, indent=1))
    if "cost" in args.only:
        c = cost(args.repeats)
        (RESULTS / "damage_cost.json").write_text(json.dumps({"machine": MACHINE, "rows": c}, indent=1))
    if "fuzz" in args.only:
        f = fuzz(args.fuzz)
    if v is None and (RESULTS / "damage_validation.json").exists():
        v = json.loads((RESULTS / "damage_validation.json").read_text())["scenes"]
    if c is None and (RESULTS / "damage_cost.json").exists():
        c = json.loads((RESULTS / "damage_cost.json").read_text())["rows"]
    if f is None and (RESULTS / "damage_fuzz.csv").exists():
        f = fuzz_summary()
    if fr is None and (RESULTS / "damage_failure.json").exists():
        fr = json.loads((RESULTS / "damage_failure.json").read_text())["scenes"]
    (RESULTS / "damage.md").write_text(_table(v, c, f, fr))
    print((RESULTS / "damage.md").read_text())


if __name__ == "__main__":
    main()
