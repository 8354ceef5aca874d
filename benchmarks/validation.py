"""How accurate is the power balance? Both models against direct time-history ensembles.

    python -m benchmarks.validation [--realizations 2000] [--t1 60] [--seed 0] [--scenes 24] [--no-diagnostics]

1. Both models (``model="paper"``, ``model="moments"``) on the four presets and on ``--scenes``
   rows of ``pb.validation_scene`` against the stored direct ensembles of
   ``benchmarks/direct_ensembles.py`` (computed there first where missing: 2000 realisations of
   60 s per scene): collision work per pair, totals, internal work, the
   typical factor exp(mean |ln(model/direct)|) and the trends of §5.2–5.4. Writes
   ``benchmarks/results/validation_models.json`` and ``.csv`` and ``docs/validation_models.png``.
2. Unless ``--no-diagnostics``: for each preset, ``pb.validate`` with each model (per-collision
   diagnostics), and for the reference the two options of the direct simulator (the contact
   without the no-tension cut, as OpenSees' ViscoelasticGap; the contact on absolute
   displacements). Writes ``benchmarks/results/validation.json`` and ``docs/validation.png``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import platform
import time
import warnings
from pathlib import Path

import jax
import numpy as np

import powerbalance as pb

from . import direct_ensembles

RESULTS = Path(__file__).parent / "results"
DOCS = Path(__file__).parent.parent / "docs"
PRESETS = ("reference", "narrow_gap", "soft_contact", "low_contact_damping")
# The paper's variations, each from the scene it modifies.
TRENDS = (
    ("§5.2 gap 0.1 → 0.01 m", "reference", "narrow_gap"),
    ("§5.3 contact stiffness 100 → 20 N/m", "narrow_gap", "soft_contact"),
    ("§5.4 contact loss factor 1 → 0.1", "soft_contact", "low_contact_damping"),
)


MODELS = ("paper", "moments")
# A pair whose direct mean's 95 % interval is wider than this share of the mean is "unresolved"
# (too few collisions in the ensemble to tell a ratio): listed, and counted apart.
RESOLVED = 0.2


def model_run(scene: pb.Scene, t1: float, ts: np.ndarray, model) -> tuple[pb.Result, float]:
    """One solve of ``model`` on the direct ensemble's saved times, and its warm wall time."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pb.ValidityWarning)
        pb.simulate(scene, t1, ts=ts, model=model, width_check=False)
        start = time.perf_counter()
        result = pb.simulate(scene, t1, ts=ts, model=model, width_check=False)
        jax.block_until_ready(result.state)
    return result, time.perf_counter() - start


def paired_ratio(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """mean(y)/mean(x) and the half-width of its 95 % interval from paired realisations (the
    delta method of ``pb.trend``)."""
    r = float(y.mean() / x.mean())
    return r, 1.959963984540054 * r * float(np.std(y / y.mean() - x / x.mean(), ddof=1)) / math.sqrt(x.size)


def compare_models(count: int, t1: float, seed: int, realizations: int, models=MODELS) -> dict:
    """Every scene (presets and ``count`` generated rows) with both models against its stored
    direct ensemble (computed where missing)."""
    rows = {}
    for key, scene in direct_ensembles.scenes(count).items():
        try:
            d = direct_ensembles.load(key, scene)
        except (FileNotFoundError, ValueError):
            direct_ensembles.DIRECT.mkdir(parents=True, exist_ok=True)
            direct_ensembles.store(key, scene, t1, realizations, seed)
            d = direct_ensembles.load(key, scene)
        cw, iw = d["collision_work"], d["internal_work"]
        mean, ci = pb.mean_and_ci(cw)
        entry = {
            "n": scene.n, "realizations": int(cw.shape[0]), "direct_collision_work": mean.tolist(),
            "direct_ci95": ci.tolist(), "direct_total": float(cw.sum(1).mean()),
            "direct_internal": float(iw.sum(1).mean()), "direct_wall_s": float(d["wall_time"]),
            "resolved": ((mean > 0) & (ci <= RESOLVED * mean)).tolist(), "samples_total": cw.sum(1),
            "samples_internal": iw.sum(1), "models": {},
        }
        for name in models:
            result, wall = model_run(scene, float(d["t1"]), d["ts"], name)
            w = np.asarray(result.collision_work[-1])
            entry["models"][name] = {
                # no ratio (None) on a pair the direct ensemble never saw collide
                "collision_work": w.tolist(), "total": float(w.sum()),
                "ratio": [float(a / b) if b > 0 else None for a, b in zip(w, mean)],
                "total_ratio": float(w.sum() / entry["direct_total"]),
                "internal_ratio": float(np.sum(np.asarray(result.internal_work[-1])) / entry["direct_internal"]),
                "steps": result.steps, "wall_s": wall,
            }
        rows[key] = entry
    return rows


def summarise(rows: dict, models=MODELS) -> dict:
    """The issue's figures per model: typical factor over all pairs (and resolved pairs), the
    share within 20 % and 2×, totals and internal work ranges, and the three trends."""
    out = {}
    for name in models:
        ratios = np.concatenate([np.asarray(r["models"][name]["ratio"], dtype=float) for r in rows.values()])
        resolved = np.concatenate([r["resolved"] for r in rows.values()])
        direct = np.concatenate([r["direct_collision_work"] for r in rows.values()])
        # Pairs without a single direct collision have no ratio; counted apart ("no_direct").
        collided = direct > 0
        signed = np.where(ratios > 0, ratios, np.nan)
        totals = np.array([r["models"][name]["total_ratio"] for r in rows.values()])
        internal = np.array([r["models"][name]["internal_ratio"] for r in rows.values()])
        factor = lambda x: float(np.exp(np.nanmean(np.abs(np.log(x)))))  # noqa: E731
        ratios = signed[collided]
        resolved = resolved[collided]
        trends = {}
        for label, before, after in TRENDS:
            direct, spread = paired_ratio(rows[before]["samples_total"], rows[after]["samples_total"])
            model = rows[after]["models"][name]["total"] / rows[before]["models"][name]["total"]
            trends[label] = {"direct_ratio": direct, "direct_ci95": spread, "model_ratio": model,
                             "same_direction": bool(np.sign(direct - 1) == np.sign(model - 1)),
                             "within_30_percent": bool(abs(model - 1) <= 1.3 * abs(direct - 1) and abs(model - 1) >= 0.7 * abs(direct - 1))}
        out[name] = {
            "pairs": int(ratios.size), "resolved_pairs": int(resolved.sum()), "no_direct": int((~collided).sum()),
            "non_positive": int(np.sum(~np.isfinite(ratios))),
            "factor": factor(ratios), "factor_resolved": factor(ratios[resolved]),
            "median_ratio": float(np.nanmedian(ratios)), "min_ratio": float(np.nanmin(ratios)), "max_ratio": float(np.nanmax(ratios)),
            "within_20_percent": int(np.sum(np.abs(np.log(ratios)) <= np.log(1.2))),
            "within_2x": int(np.sum(np.abs(np.log(ratios)) <= np.log(2.0))),
            "totals_min": float(totals.min()), "totals_max": float(totals.max()),
            "totals_within_20_percent": int(np.sum(np.abs(totals - 1) <= 0.2)), "scenes": int(totals.size),
            "internal_min": float(internal.min()), "internal_max": float(internal.max()),
            "internal_within_5_percent": int(np.sum(np.abs(internal - 1) <= 0.05)),
            "median_wall_s": float(np.median([r["models"][name]["wall_s"] for r in rows.values()])),
            "median_steps": float(np.median([r["models"][name]["steps"] for r in rows.values()])),
            "trends": trends,
        }
    return out


def summary_table(summary: dict) -> str:
    lines = ["| | paper model | second-moment model | target |", "| --- | --- | --- | --- |"]
    p, m = summary["paper"], summary["moments"]
    row = lambda label, f, target: lines.append(f"| {label} | {f(p)} | {f(m)} | {target} |")  # noqa: E731
    row("collision work per pair: typical factor (all pairs with a direct collision)", lambda s: f"{s['factor']:.2f} ({s['pairs']} pairs" + (f"; {s['non_positive']} ≤ 0" if s["non_positive"] else "") + ")", "≤ 1.25")
    row("typical factor, resolved pairs (95% CI < 20%)", lambda s: f"{s['factor_resolved']:.2f} ({s['resolved_pairs']})", "")
    row("ratio range (median)", lambda s: f"{s['min_ratio']:.2f}–{s['max_ratio']:.2f} ({s['median_ratio']:.2f})", "")
    row("pairs within 20% / within 2×", lambda s: f"{s['within_20_percent']} / {s['within_2x']}", f"— / all {p['pairs']}")
    row("total collision work, ratio range", lambda s: f"{s['totals_min']:.2f}–{s['totals_max']:.2f} ({s['totals_within_20_percent']} of {s['scenes']} within 20%)", "within 20%")
    row("total internal work, ratio range", lambda s: f"{s['internal_min']:.3f}–{s['internal_max']:.3f} ({s['internal_within_5_percent']} of {s['scenes']} within 5%)", "within 5%")
    for label in p["trends"]:
        d = p["trends"][label]
        row(f"{label} (direct {d['direct_ratio']:.3f} ± {d['direct_ci95']:.3f})",
            lambda s, label=label: f"{s['trends'][label]['model_ratio']:.3f}" + ("" if s["trends"][label]["same_direction"] else " (**wrong direction**)"),
            "direction, within 30%")
    row("median solve (60 s), steps", lambda s: f"{s['median_wall_s'] * 1e3:.1f} ms, {s['median_steps']:.0f}", "")
    return "\n".join(lines)


def scene_table(rows: dict) -> str:
    lines = ["| scene | n | direct total (J) | paper: total ratio | moments: total ratio | moments: per-pair ratios | internal (moments) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for key, r in rows.items():
        pairs = ", ".join(("—" if x is None else f"{x:.2f}") + ("" if ok else "*") for x, ok in zip(r["models"]["moments"]["ratio"], r["resolved"]))
        lines.append(f"| {key} | {r['n']} | {r['direct_total']:.3g} | {r['models']['paper']['total_ratio']:.2f} | "
                     f"{r['models']['moments']['total_ratio']:.2f} | {pairs} | {r['models']['moments']['internal_ratio']:.3f} |")
    return "\n".join(lines)


def plot_models(rows: dict, path: Path) -> None:
    """Per pair, model / direct collision work of both models (log scale), scenes along x."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 3.8), constrained_layout=True, gridspec_kw={"width_ratios": [3, 1]})
    lo, hi = 1e-2, 1e3  # ratios beyond are drawn at the edge as triangles
    for i, (key, r) in enumerate(rows.items()):
        for name, colour, dx in (("paper", "C0", -0.15), ("moments", "C3", 0.15)):
            ratio = np.asarray(r["models"][name]["ratio"], dtype=float)
            inside = (ratio >= lo) & (ratio <= hi)
            ax.plot(np.full(int(inside.sum()), i + dx), ratio[inside], "o", ms=3.5, color=colour, alpha=0.8,
                    label=("paper model" if name == "paper" else "second-moment model") if i == 0 else None)
            for edge, marker in ((lo, "v"), (hi, "^")):
                out = (ratio < lo) if edge == lo else (ratio > hi)
                ax.plot(np.full(int(out.sum()), i + dx), np.full(int(out.sum()), edge), marker, ms=5, color=colour)
    ax.axhspan(1 / 1.25, 1.25, color="0.85", zorder=0)
    ax.axhline(1.0, color="0.4", lw=0.8)
    ax.set_yscale("log")
    ax.set_ylim(lo / 1.5, hi * 1.5)
    ax.set_xticks(range(len(rows)))
    ax.set_xticklabels([k.replace("validation_", "v") for k in rows], rotation=90, fontsize=7)
    ax.set_ylabel("collision work per pair, model / direct")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y", which="both")
    for name, colour in (("paper", "C0"), ("moments", "C3")):
        tot = [r["models"][name]["total_ratio"] for r in rows.values()]
        bx.plot([r["direct_total"] for r in rows.values()], tot, "o", ms=4, color=colour)
    bx.axhspan(0.8, 1.2, color="0.85", zorder=0)
    bx.set_xscale("log")
    bx.set_yscale("log")
    bx.set_xlabel("direct total collision work (J)")
    bx.set_ylabel("total, model / direct")
    bx.grid(alpha=0.3, which="both")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--realizations", type=int, default=2000, help="per scene, stored ensembles and diagnostics")
    parser.add_argument("--t1", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenes", type=int, default=24)
    parser.add_argument("--no-diagnostics", action="store_true")
    args = parser.parse_args()
    machine = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, jax {jax.__version__}"
    rows = compare_models(args.scenes, args.t1, args.seed, args.realizations)
    summary = summarise(rows)
    RESULTS.mkdir(exist_ok=True)
    stored = {k: {f: v for f, v in r.items() if not f.startswith("samples")} for k, r in rows.items()}
    (RESULTS / "validation_models.json").write_text(json.dumps({"machine": machine, "summary": summary, "scenes": stored}, indent=1))
    with open(RESULTS / "validation_models.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["scene", "pair", "direct_mean", "direct_ci95", "resolved", "paper", "moments"])
        for key, r in rows.items():
            for i in range(len(r["direct_collision_work"])):
                w.writerow([key, i + 1, r["direct_collision_work"][i], r["direct_ci95"][i], r["resolved"][i],
                            r["models"]["paper"]["collision_work"][i], r["models"]["moments"]["collision_work"][i]])
    plot_models(rows, DOCS / "validation_models.png")
    print(summary_table(summary))
    print()
    print(scene_table(rows))
    if args.no_diagnostics:
        return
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
