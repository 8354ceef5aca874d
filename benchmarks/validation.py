"""How accurate is the power balance? The four presets against direct time-history ensembles.

    python -m benchmarks.validation [--realizations 1000] [--t1 60] [--seed 0]

For each preset: ``pb.validate`` (the model against ``realizations`` direct simulations from
rest over [0, t1]); for the reference also the two options of the direct simulator (the contact
without the no-tension cut, as OpenSees' ViscoelasticGap; the contact on absolute
displacements). Writes ``benchmarks/results/validation.json`` (every comparison, the trends of
§5.2–5.4 and the costs), ``docs/validation.png`` and prints the README's tables.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import jax

import powerbalance as pb

RESULTS = Path(__file__).parent / "results"
DOCS = Path(__file__).parent.parent / "docs"
PRESETS = ("reference", "narrow_gap", "soft_contact", "low_contact_damping")
# The paper's variations, each from the scene it modifies.
TRENDS = (
    ("§5.2 gap 0.1 → 0.01 m", "reference", "narrow_gap"),
    ("§5.3 contact stiffness 100 → 20 N/m", "narrow_gap", "soft_contact"),
    ("§5.4 contact loss factor 1 → 0.1", "soft_contact", "low_contact_damping"),
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--realizations", type=int, default=1000)
    parser.add_argument("--t1", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    runs = {}
    for name in PRESETS:
        runs[name] = pb.validate(pb.preset(name), args.t1, args.realizations, args.seed, progress=False)
        print(f"{name}: direct {runs[name].direct_wall_s:.1f} s (+{runs[name].direct_compile_s:.1f} s compile), "
              f"model {runs[name].model_wall_s * 1e3:.1f} ms")
    ref = pb.preset("reference")
    options = {
        "viscoelastic_gap": pb.validate(ref, args.t1, args.realizations, args.seed, contact_law="viscoelastic_gap", progress=False),
        "absolute": pb.validate(ref, args.t1, args.realizations, args.seed, displacements="absolute", progress=False),
    }
    trends = {}
    for label, before, after in TRENDS:
        trends[label] = {key: pb.trend(runs[before], runs[after], key) for key in ("total_collision_work", "total_internal_work")}
    payload = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, jax {jax.__version__}",
        "realizations": args.realizations,
        "t1": args.t1,
        "seed": args.seed,
        "presets": {name: v.summary() for name, v in runs.items()},
        "reference_options": {name: v.summary() for name, v in options.items()},
        "trends": trends,
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "validation.json").write_text(json.dumps(payload, indent=1))
    pb.plot_validation(runs, DOCS / "validation.png")
    print(accuracy_table(runs))
    print(trend_table(trends))
    print(option_table(runs["reference"], options))
    print(diagnostic_table(runs))


def _pm(c: pb.Comparison, i: int, digits: int = 3) -> str:
    return f"{c.mean[i]:.{digits}g} ± {c.ci[i]:.1g}"


def accuracy_table(runs: dict[str, pb.Validation]) -> str:
    lines = ["| scene | quantity | direct (mean ± 95% CI) | power balance | ratio |", "| --- | --- | --- | --- | --- |"]
    for name, v in runs.items():
        cw, iw = v.work["collision_work"], v.work["internal_work"]
        for label, c in (("collision work, pairs 1–4", cw), ("internal work, oscillators 1–5", iw)):
            lines.append(f"| {name} | {label} (J) | {', '.join(_pm(c, i) for i in range(c.mean.size))} | "
                         f"{', '.join(f'{x:.3g}' for x in c.model)} | {', '.join(f'{x:.2f}' for x in c.ratio)} |")
        for label, key in (("total collision work", "total_collision_work"), ("total internal work", "total_internal_work")):
            c = v.work[key]
            lines.append(f"| {name} | **{label}** (J) | {_pm(c, 0)} | {c.model[0]:.3g} | **{c.ratio[0]:.2f}** |")
    return "\n".join(lines)


def trend_table(trends: dict) -> str:
    lines = ["| variation | quantity | direct ratio (95% CI) | power balance ratio | same direction |", "| --- | --- | --- | --- | --- |"]
    for label, by_key in trends.items():
        for key, t in by_key.items():
            lines.append(f"| {label} | {key.replace('_', ' ')} | {t['direct_ratio']:.3f} ± {t['direct_ci95']:.3f} | "
                         f"{t['model_ratio']:.3f} | { {True: 'yes', False: '**no**', None: 'no direct change'}[t['same_direction']] } |")
    return "\n".join(lines)


def option_table(base: pb.Validation, options: dict[str, pb.Validation]) -> str:
    lines = ["| direct simulator | total collision work (J) | total internal work (J) | change of collision work |", "| --- | --- | --- | --- |"]
    w0 = base.work["total_collision_work"].mean[0]
    for label, v in {"no-tension contact, relative displacements (default)": base, **options}.items():
        c, i = v.work["total_collision_work"], v.work["total_internal_work"]
        lines.append(f"| {label} | {_pm(c, 0)} | {_pm(i, 0)} | {c.mean[0] / w0 - 1:+.1%} |")
    return "\n".join(lines)


def diagnostic_table(runs: dict[str, pb.Validation]) -> str:
    lines = ["| scene | per collision, pairs 1–4 | direct | power balance | ratio |", "| --- | --- | --- | --- | --- |"]
    for name, v in runs.items():
        for c in v.diagnostics.values():
            lines.append(f"| {name} | {c.name} ({c.unit}) | {', '.join(f'{x:.3g}' for x in c.mean)} | "
                         f"{', '.join(f'{x:.3g}' for x in c.model)} | {', '.join(f'{x:.2f}' for x in c.ratio)} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
