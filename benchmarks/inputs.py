"""The second-moment model's two inputs (and its two impact laws) against the direct ensembles.

    python -m benchmarks.inputs [--only validation heldout earthquake fuzz cost] [--realizations 1000]
                                [--variants equivalent spectral restoring soft soft_restoring departing
                                            restoring_departing contact contact_departing]

Variants: ``MomentModel(input="equivalent")`` (the constant input term of ``docs/model.md``
§ 11.2), ``input="spectral"`` (the cross-moments of § 11.7), ``impact="restoring"`` (the
equivalent input with the loss per impact of a pair pulled out of its contact by its own springs,
§ 11.3) and ``closure="soft"`` (the equivalent input with the Gibbs density of a contact of finite
stiffness behind the impact rate, § 11.3), and ``soft_restoring``, the two together (the stored
figures of that variant: validation and held-out only); ``departing`` and
``restoring_departing``, the free and the restoring loss with ``crossing="departing"`` (the share
of the pairs at the gap that are arriving), ``contact`` (``impact="contact"``: the restoring
loss and the contact force's impulse as the kick) and ``contact_departing`` (the last four:
validation, held-out and earthquake-like figures). ``--variants`` runs some of them and
merges their figures into the stored ones.

1. ``validation`` and ``heldout``: collision work per pair at 60 s on the 28 scenes of the stored
   direct ensembles (``benchmarks/direct_ensembles.py``), and apart on the 16 held-out rows
   (``--heldout 16`` there, seeds 1000–1015, never looked at while choosing): the typical factor exp(mean |ln(model/direct)|) over
   the resolved pairs (95 % interval within 20 % of the mean), the worst pair, totals within 20 %
   and 10 %.
2. ``earthquake``: the earthquake-like scenes of ``benchmarks/equal_accuracy.py`` (Kanai–Tajimi
   60 s, under a rise–hold–decay envelope 40 s, El Centro's random phases 40 s), ``--realizations``
   direct runs each: per-pair ratios.
3. ``fuzz``: the scenes of ``benchmarks/results/moments_fuzz.csv`` that the equivalent input
   refused, solved with ``input="spectral"`` (what ``input="auto"`` runs on them, after its
   equivalent attempt, which can spend the whole step budget first: 68 s on seed 3): outcome,
   steps, books, the most negative variance.
4. ``cost``: warm wall time and steps of a 60 s solve of the reference with each input (compile
   apart, median of 3, one process).

Writes ``benchmarks/results/moments_inputs.json`` (merging the parts run) and
``moments_inputs_fuzz.csv``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import platform
import statistics
import time
import warnings
from pathlib import Path

import jax
import numpy as np

import powerbalance as pb

from . import direct_ensembles

RESULTS = Path(__file__).parent / "results"
VARIANTS = {
    "equivalent": dict(input="equivalent"),
    "spectral": dict(input="spectral"),
    "restoring": dict(input="equivalent", impact="restoring"),
    "soft": dict(input="equivalent", closure="soft"),
    "soft_restoring": dict(input="equivalent", closure="soft", impact="restoring"),
    "departing": dict(input="equivalent", crossing="departing"),
    "restoring_departing": dict(input="equivalent", impact="restoring", crossing="departing"),
    "contact": dict(input="equivalent", impact="contact"),
    "contact_departing": dict(input="equivalent", impact="contact", crossing="departing"),
}


def _solve(scene, t1, options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pb.ValidityWarning)
        return pb.simulate(scene, t1, model=pb.MomentModel(**options), n_save=2)


def _factor(pairs: list[tuple[float, float]]) -> float:
    return math.exp(float(np.mean([abs(math.log(a / b)) for a, b in pairs])))


def validation(which: str = "validation", names=tuple(VARIANTS)) -> dict:
    """The typical factors on the stored ensembles: the 28 validation scenes, or the held-out rows."""
    scenes = []
    chosen = direct_ensembles.scenes(24) if which == "validation" else direct_ensembles.heldout(16)
    for key, scene in chosen.items():
        d = direct_ensembles.load(key, scene)
        w = d["collision_work"]
        mean = w.mean(0)
        ci = 1.96 * w.std(0, ddof=1) / math.sqrt(w.shape[0])
        row = {"scene": key, "direct": mean.tolist(), "resolved": (ci < 0.2 * mean).tolist()}
        for name in names:
            r = _solve(scene, float(d["t1"]), VARIANTS[name])
            row[name] = np.asarray(r.collision_work[-1]).tolist()
        scenes.append(row)
        print(key, {n: np.round(np.array(row[n]) / mean, 3).tolist() for n in names}, flush=True)
    summary = {}
    for name in names:
        pairs = [(a, b) for row in scenes for a, b, ok in zip(row[name], row["direct"], row["resolved"]) if ok and a > 0]
        totals = [sum(row[name]) / sum(row["direct"]) for row in scenes]
        summary[name] = {
            "typical_factor": _factor(pairs), "worst_pair": math.exp(max(abs(math.log(a / b)) for a, b in pairs)),
            "resolved_pairs": len(pairs), "totals_within_20pct": sum(abs(t - 1) < 0.2 for t in totals),
            "totals_within_10pct": sum(abs(t - 1) < 0.1 for t in totals), "scenes": len(totals),
        }
        print(name, summary[name], flush=True)
    return {"summary": summary, "scenes": scenes}


def earthquake(realizations: int, names=tuple(VARIANTS)) -> dict:
    from .equal_accuracy import groups

    out = {}
    for case in groups(["earthquake"], realizations)["earthquake-like"]:
        w = case["works"]
        mean = w.mean(0)
        row = {"direct": mean.tolist(), "ci95": (1.96 * w.std(0, ddof=1) / math.sqrt(w.shape[0])).tolist(), "t1": case["t1"]}
        for name in names:
            r = _solve(case["scene"], case["t1"], VARIANTS[name])
            row[name] = (np.asarray(r.collision_work[-1]) / mean).tolist()
        out[case["name"]] = row
        print(case["name"], {n: np.round(row[n], 3).tolist() for n in names}, flush=True)
    return out


def fuzz() -> dict:
    refused = [int(r["seed"]) for r in csv.DictReader(open(RESULTS / "moments_fuzz.csv")) if r["outcome"] != "ok"]
    rows = []
    log = open(RESULTS / "moments_inputs_fuzz.csv", "w", newline="")
    writer = None
    for seed in refused:
        case = pb.random_case(seed)
        tic = time.perf_counter()
        try:
            r = _solve(case.scene, case.t1, VARIANTS["spectral"])
            books = abs(float(r.balance_error[-1])) / float(np.sum(r.input_work[-1]))
            worst, _ = r.model.negative_variance(r.state)
            row = {"seed": seed, "n": case.scene.n, "t1": case.t1, "outcome": "ok", "input": r.model.input, "steps": r.steps,
                   "books": books, "worst_variance": worst, "wall_s": time.perf_counter() - tic, "message": ""}
        except pb.SolveError as error:
            row = {"seed": seed, "n": case.scene.n, "t1": case.t1, "outcome": "failed", "input": "", "steps": "",
                   "books": "", "worst_variance": "", "wall_s": time.perf_counter() - tic, "message": str(error)[-200:]}
        rows.append(row)
        print(row, flush=True)
        if writer is None:
            writer = csv.DictWriter(log, fieldnames=list(row))
            writer.writeheader()
        writer.writerow(row)  # one line as each scene finishes: a crash keeps what was done
        log.flush()
    log.close()
    ok = [r for r in rows if r["outcome"] == "ok"]
    return {"refused_by_equivalent": len(rows), "solved": len(ok), "spectral": sum(r["input"] == "spectral" for r in ok),
            "worst_books": max(r["books"] for r in ok) if ok else None,
            "worst_variance": min(r["worst_variance"] for r in ok) if ok else None,
            "steps_p50_max": [statistics.median(r["steps"] for r in ok), max(r["steps"] for r in ok)] if ok else None}


def cost(repeats: int = 3) -> dict:
    scene = pb.preset("reference")
    out = {}
    for name in ("equivalent", "spectral"):
        _solve(scene, 60.0, VARIANTS[name])
        times = []
        for _ in range(repeats):
            tic = time.perf_counter()
            r = _solve(scene, 60.0, VARIANTS[name])
            jax.block_until_ready(r.state)
            times.append(time.perf_counter() - tic)
        size = sum(int(np.size(x)) for x in jax.tree_util.tree_leaves(jax.tree_util.tree_map(lambda a: a[-1], r.state)))
        out[name] = {"warm_s": statistics.median(times), "steps": r.steps, "state_size": size}
    out["spectral_over_equivalent"] = out["spectral"]["warm_s"] / out["equivalent"]["warm_s"]
    print(out, flush=True)
    return out


def _merge(old: dict | None, new: dict, part: str) -> dict:
    """``new`` (some variants) laid over ``old`` (the stored part): per variant in the summary, per
    scene in the rows (matched by name)."""
    if not old:
        return new
    if part in ("validation", "heldout"):
        rows = {r["scene"]: r for r in old["scenes"]}
        for r in new["scenes"]:
            rows.setdefault(r["scene"], {}).update(r)
        return {"summary": {**old["summary"], **new["summary"]}, "scenes": list(rows.values())}
    if part == "earthquake":
        # the variants are stored as ratios to the direct mean: merge only over the same ensemble
        for k, v in new.items():
            if k in old and not np.allclose(old[k]["direct"], v["direct"], rtol=1e-9, atol=0):
                raise ValueError(f"earthquake {k!r}: the direct ensemble differs from the stored one (another "
                                 "--realizations?): run every variant, not --variants")
        return {k: {**old.get(k, {}), **v} for k, v in new.items()}
    return new


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", nargs="*", default=["validation", "heldout", "earthquake", "fuzz", "cost"])
    parser.add_argument("--realizations", type=int, default=1000)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    args = parser.parse_args()
    names = tuple(args.variants)
    path = RESULTS / "moments_inputs.json"
    result = json.loads(path.read_text()) if path.exists() else {}
    result["machine"] = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, jax {jax.__version__}"
    for part in args.only:
        new = {"validation": lambda: validation("validation", names), "fuzz": fuzz, "cost": cost,
               "heldout": lambda: validation("heldout", names), "earthquake": lambda: earthquake(args.realizations, names)}[part]()
        result[part] = _merge(result.get(part), new, part) if names != tuple(VARIANTS) else new
        path.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
