"""Accuracy tables (no timings): the regularisation widths and the paper scheme's refinement.

    python -m benchmarks.convergence

writes ``benchmarks/results/regularisation.csv`` (width, total collision work at 12 s, per
preset) and ``benchmarks/results/paper_convergence.csv`` (K, steps, error of the total
collision work against a Dopri8 rtol 1e-11 solve, for the printed scheme and with the model's
options), and prints both as Markdown.
"""

from __future__ import annotations

import csv
import platform
from pathlib import Path

import numpy as np

import powerbalance as pb

# the paper's §5 scenes (the presets with another excitation are measured in benchmarks/excitation.py)
PAPER_PRESETS = ("reference", "narrow_gap", "soft_contact", "low_contact_damping")

RESULTS = Path(__file__).parent / "results"
T1 = 12.0
TIGHT = dict(solver="dopri8", rtol=1e-11, atol=1e-14, n_save=2)


def total(r: pb.Result) -> float:
    return float(r.total_collision_work[-1])


# Below a phase width of about 1e-7 the pinned phases make the problem stiff: explicit solvers
# spend any step budget, so those rows use the implicit Kvaerno5 at a looser tolerance.
STIFF = dict(solver="kvaerno5", rtol=1e-7, atol=1e-10, n_save=2)


def regularisation_table() -> list[dict]:
    rows = []
    defaults = pb.Regularisation()
    sweeps = {
        "onset_width": [1e-3, 1e-4, 1e-5, 1e-6],
        "phase_width": [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9],
        "energy_floor": [1e-6, 1e-7, 1e-8, 1e-9],
    }
    for field, values in sweeps.items():
        for w in values:
            reg = pb.Regularisation(**{field: w})
            options = STIFF if field == "phase_width" and w < 1e-7 else TIGHT
            row = {"width": field, "value": w, "solver": options["solver"]}
            for name in PAPER_PRESETS:
                try:
                    row[name] = total(pb.simulate(pb.preset(name), T1, model=pb.PaperModel(reg), max_steps=300_000, **options))
                except pb.SolveError:
                    row[name] = "did not finish"
            rows.append(row)
    return rows


def paper_table() -> list[dict]:
    rows = []
    for name in PAPER_PRESETS:
        scene = pb.preset(name)
        exact = total(pb.simulate(scene, T1, **TIGHT))
        for k in [2**i for i in range(11)]:
            printed = pb.simulate(scene, T1, solver=pb.PaperScheme(refinement=k), n_save=2)
            model = pb.simulate(scene, T1, solver=pb.PaperScheme(refinement=k, rates="model", phase_drift=1.0, phase_update="phase"),
                                n_save=2)
            rows.append({
                "scene": name, "K": k, "steps": printed.steps, "exact": exact,
                "printed_error": (total(printed) - exact) / exact,
                "printed_books_defect": float(printed.balance_error[-1]) / float(printed.input_work[-1].sum()),
                "model_options_error": (total(model) - exact) / exact,
            })
    return rows


def write(rows: list[dict], path: Path) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def markdown(rows: list[dict], fmt: str = "{:.7g}") -> str:
    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + " |", "|" + " --- |" * len(keys)]
    for r in rows:
        lines.append("| " + " | ".join(fmt.format(v) if isinstance(v, float) else str(v) for v in r.values()) + " |")
    return "\n".join(lines)


def main() -> None:
    RESULTS.mkdir(exist_ok=True)
    machine = f"{platform.machine()}, {platform.processor() or 'cpu'}, Python {platform.python_version()}"
    reg = regularisation_table()
    write(reg, RESULTS / "regularisation.csv")
    paper = paper_table()
    write(paper, RESULTS / "paper_convergence.csv")
    (RESULTS / "convergence_machine.txt").write_text(machine + "\n")
    print(markdown(reg))
    print()
    print(markdown(paper, "{:.3e}"))


if __name__ == "__main__":
    main()
