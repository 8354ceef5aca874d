"""Work against precision for every contender, on the same problem and the same error measure.

    python -m benchmarks.work_precision [--scenes presets|hard|NAME,...] [--repeats 5]

``--scenes``: ``presets`` (the default: the four presets, 12 s), ``hard`` (every case of
``pb.hard_cases()``, at its own horizon, with a reduced set of contenders and knobs), or a
comma-separated list of preset or hard-case names. Both groups: ``presets,hard``.

For each scene: a reference solution (Dopri8 at rtol 1e-13) confirmed by a second method
(CVODE BDF at rtol 1e-12); then each method across its knob (tolerance, or K for the paper
scheme) with: the relative error of the total collision work at t1, the largest error of the
energies over 25 saved times relative to their largest value, the median wall time of
``repeats`` solves after a warm-up (compile time in its own column), steps, rejected steps and
right-hand-side evaluations (−1 where a library does not report them). Where the reference
collision work is zero (no collision ever happens) the cost tables rank by the energy error.

Results from each run replace that run's scenes in ``benchmarks/results/work_precision.csv``
(rows of other scenes are kept); one ``work_precision_<scene>.png`` per preset.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import os
import platform
import statistics
import time
import warnings
from pathlib import Path

import jax
import numpy as np

import powerbalance as pb

# the paper's §5 scenes (the presets with another excitation are measured in benchmarks/excitation.py)
PAPER_PRESETS = ("reference", "narrow_gap", "soft_contact", "low_contact_damping")

RESULTS = Path(__file__).parent / "results"
CSV = RESULTS / "work_precision.csv"
FIELDS = ["scene", "method", "knob", "work_error", "energy_error", "wall_s", "compile_s", "steps", "rejected",
          "rhs_evaluations", "reference_work", "reference_check"]
TOLS = [1e-3, 1e-5, 1e-7, 1e-9, 1e-11]
# the scheme's options; run() puts them, with the knob's refinement, on a pb.PaperScheme
PAPER = {"solver": "paper", "rates": "model", "phase_drift": 1.0, "phase_update": "phase"}
# A host-loop method whose warm-up solve takes longer than this skips its tighter knobs.
SLOW_S = 30.0

METHODS = {
    # name: (simulate options, knob values)
    "tsit5": ({"solver": "tsit5"}, [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11]),
    "tsit5 PI(0.4,0.3)": ({"solver": "tsit5", "pcoeff": 0.4, "icoeff": 0.3}, TOLS),
    "tsit5 PI(0.3,0.3)": ({"solver": "tsit5", "pcoeff": 0.3, "icoeff": 0.3}, TOLS),
    "tsit5 PI(0.2,0.4)": ({"solver": "tsit5", "pcoeff": 0.2, "icoeff": 0.4}, TOLS),
    "dopri5": ({"solver": "dopri5"}, TOLS),
    "dopri8": ({"solver": "dopri8"}, TOLS),
    "bosh3": ({"solver": "bosh3"}, TOLS[:4]),
    "kvaerno5": ({"solver": "kvaerno5"}, TOLS[:4]),
    "scipy-RK45": ({"solver": "scipy-RK45"}, TOLS[:4]),
    "scipy-DOP853": ({"solver": "scipy-DOP853"}, TOLS),
    "scipy-LSODA": ({"solver": "scipy-LSODA"}, TOLS[:4]),
    "scipy-Radau": ({"solver": "scipy-Radau"}, TOLS[:4]),
    "scipy-BDF": ({"solver": "scipy-BDF"}, TOLS[:4]),
    "cvode-BDF": ({"solver": "cvode-BDF"}, TOLS),
    "cvode-Adams": ({"solver": "cvode-Adams"}, TOLS),
    # the §4 scheme with the model's options (as printed it converges to another model)
    "paper (model options)": (PAPER, [1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024]),
}
# The hard cases: every family once, at three tolerances.
HARD_METHODS = {
    name: (options, [1e-3, 1e-6, 1e-9] if options["solver"] != "paper" else [1, 16, 256])
    for name, (options, _) in METHODS.items()
    if name in ("tsit5", "tsit5 PI(0.3,0.3)", "dopri5", "dopri8", "kvaerno5", "scipy-DOP853", "scipy-LSODA",
                "cvode-BDF", "cvode-Adams", "paper (model options)")
}


@dataclasses.dataclass(frozen=True)
class Problem:
    name: str
    scene: pb.Scene
    t1: float = 12.0
    energy0: tuple[float, ...] | None = None
    methods: dict = dataclasses.field(default_factory=lambda: METHODS)

    @property
    def ts(self) -> np.ndarray:
        return np.linspace(0.0, self.t1, 25)

    def simulate(self, **options) -> pb.Result:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", pb.ValidityWarning)
            return pb.simulate(self.scene, self.t1, ts=self.ts, energy0=self.energy0, **options)


def problems(spec: str) -> list[Problem]:
    presets = {name: Problem(name, pb.preset(name)) for name in PAPER_PRESETS}
    hard = {c.name: Problem(c.name, c.scene, c.t1, c.energy0, HARD_METHODS) for c in pb.hard_cases()}
    chosen: dict[str, Problem] = {}
    for item in spec.split(","):
        group = presets if item == "presets" else hard if item == "hard" else None
        if group is not None:
            chosen.update(group)
        elif item in presets or item in hard:
            chosen[item] = presets.get(item) or hard[item]
        else:
            raise SystemExit(f"--scenes: unknown {item!r}; presets: {', '.join(presets)}; hard: {', '.join(hard)}")
    return list(chosen.values())


def run(problem: Problem, options: dict, knob, repeats: int):
    """The solve at one knob: its result, median wall time of ``repeats`` after a warm-up, and
    the warm-up's extra time (compile) apart."""
    kw = dict(options, max_steps=1_000_000)
    if kw["solver"] == "paper":
        scheme = {k: kw.pop(k) for k in ("rates", "phase_drift", "phase_update") if k in kw}
        kw["solver"] = pb.PaperScheme(refinement=int(knob), **scheme)
    else:
        kw.update(rtol=float(knob), atol=float(knob) * 1e-3)
    start = time.perf_counter()
    first = problem.simulate(**kw)
    jax.block_until_ready(first.state)
    first_s = time.perf_counter() - start
    if first_s > SLOW_S:
        return first, first_s, 0.0, True
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        r = problem.simulate(**kw)
        jax.block_until_ready(r.state)
        times.append(time.perf_counter() - start)
    wall = statistics.median(times)
    return r, wall, max(first_s - wall, 0.0), False


def errors(r: pb.Result, w_ref: float, e_ref: np.ndarray) -> tuple[float, float]:
    e_scale = max(float(np.max(np.abs(e_ref))), 1e-300)
    err_e = float(np.max(np.abs(np.asarray(r.energy) - e_ref)) / e_scale)
    err_w = abs(float(r.total_collision_work[-1]) - w_ref) / w_ref if w_ref > 0 else float("nan")
    return err_w, err_e


def benchmark(problem: Problem, repeats: int) -> list[dict]:
    ref = problem.simulate(solver="dopri8", rtol=1e-13, atol=1e-16, max_steps=10_000_000)
    check = problem.simulate(solver="cvode-BDF", rtol=1e-12, atol=1e-15, max_steps=10_000_000)
    w_ref = float(ref.total_collision_work[-1])
    e_ref = np.asarray(ref.energy)
    agreement = max(x for x in errors(check, w_ref, e_ref) if np.isfinite(x))
    print(f"{problem.name}: reference collision work {w_ref:.12g} J; CVODE BDF rtol 1e-12 agrees to {agreement:.1e}")
    rows = []
    for method, (options, knobs) in problem.methods.items():
        host = options["solver"].startswith(("scipy", "cvode"))
        for knob in knobs:
            try:
                r, wall, compile_s, slow = run(problem, options, knob, 3 if host else repeats)
            except pb.SolveError as e:
                print(f"  {method} {knob}: {e}")
                continue
            err_w, err_e = errors(r, w_ref, e_ref)
            rows.append({"scene": problem.name, "method": method, "knob": knob, "work_error": err_w,
                         "energy_error": err_e, "wall_s": wall, "compile_s": compile_s, "steps": r.steps,
                         "rejected": r.rejected_steps, "rhs_evaluations": r.rhs_evaluations,
                         "reference_work": w_ref, "reference_check": agreement})
            print(f"  {method:<22} {knob:<8g} err {err_w:.2e}  energy err {err_e:.2e}  {wall * 1e3:9.2f} ms  "
                  f"compile {compile_s:.1f} s  steps {r.steps} rejected {r.rejected_steps}" + ("  (slow: one run)" if slow else ""))
            if slow:
                break
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", default="presets")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    RESULTS.mkdir(exist_ok=True)
    chosen = problems(args.scenes)
    rows = [row for p in chosen for row in benchmark(p, args.repeats)]
    names = {p.name for p in chosen}
    kept = []
    if CSV.exists():
        with CSV.open() as f:
            kept = [r for r in csv.DictReader(f) if r["scene"] not in names]
    with CSV.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS, restval="")
        w.writeheader()
        w.writerows(kept + rows)
    presets = set(PAPER_PRESETS)
    for p in chosen:
        mine = [r for r in rows if r["scene"] == p.name]
        if p.name in presets:
            plot(p.name, mine)
        print(f"\n{p.name}\n" + cost_table(mine))
    print("\n" + scene_table([r for r in rows]))
    (RESULTS / "work_precision_machine.txt").write_text(
        f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, jax {jax.__version__}\n")


def plot(scene: str, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 6), constrained_layout=True)
    methods = list(dict.fromkeys(r["method"] for r in rows))
    colours = plt.cm.tab20(np.linspace(0, 1, 20))
    for i, method in enumerate(methods):
        pts = [(r["wall_s"], max(r["work_error"], 1e-16)) for r in rows if r["method"] == method]
        ax.loglog(*zip(*pts), "os^vD<>p"[i % 8] + ("-" if i < 8 else "--"), ms=4, color=colours[i % 20],
                  label=method)
    ax.set_xlabel("wall time per solve (s, median, compile excluded)")
    ax.set_ylabel("relative error of total collision work at 12 s")
    ax.set_title(f"{scene}: work against precision")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=2)
    fig.savefig(RESULTS / f"work_precision_{scene}.png", dpi=110)
    plt.close(fig)


def cost_table(rows: list[dict], targets=(1e-3, 1e-6, 1e-9)) -> str:
    """Markdown: per method, the least wall time at which the error (of collision work, or of
    the energies where no collision happens) is within each target (— where no knob reached it)."""
    measure = "work_error" if rows and float(rows[0]["reference_work"]) > 0 else "energy_error"
    lines = [f"| method ({measure.replace('_', ' ')}) | " + " | ".join(f"≤ {t:g}" for t in targets) + " |",
             "|" + " --- |" * (len(targets) + 1)]
    for method in dict.fromkeys(r["method"] for r in rows):
        cells = []
        for t in targets:
            ok = [r for r in rows if r["method"] == method and float(r[measure]) <= t]
            best = min(ok, key=lambda r: float(r["wall_s"])) if ok else None
            cells.append(_cell(best) if best else "—")
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _cell(row: dict) -> str:
    return f"{float(row['wall_s']) * 1e3:.1f} ms ({float(row['knob']):g})"


def scene_table(rows: list[dict], target: float = 1e-6) -> str:
    """Markdown, one line per scene: the default solver's least time to ``target``, the fastest
    method to it, and the paper scheme's error at K = 1."""
    lines = [f"| scene | measure | tsit5 to ≤ {target:g} | fastest to ≤ {target:g} | paper scheme at K = 1 |",
             "| --- | --- | --- | --- | --- |"]
    for scene in dict.fromkeys(r["scene"] for r in rows):
        mine = [r for r in rows if r["scene"] == scene]
        measure = "work_error" if float(mine[0]["reference_work"]) > 0 else "energy_error"
        ok = [r for r in mine if float(r[measure]) <= target]
        tsit5 = [r for r in ok if r["method"] == "tsit5"]
        best = min(ok, key=lambda r: float(r["wall_s"])) if ok else None
        k1 = [r for r in mine if r["method"].startswith("paper") and float(r["knob"]) == 1]
        paper = f"{float(k1[0][measure]):.1e}" if k1 else "—"
        default = _cell(min(tsit5, key=lambda r: float(r["wall_s"]))) if tsit5 else "—"
        fastest = f"{best['method']} {_cell(best)}" if best else "—"
        lines.append(f"| {scene} | {measure.split('_')[0]} | {default} | {fastest} | {paper} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
