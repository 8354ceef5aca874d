"""Pounding probability and required gaps against the direct simulation.

    python -m benchmarks.pounding [--realizations 2000] [--rows 8] [--cost-only] [--validation K]
                                  [--amplitudes gaussian|fixed] [--fractions-only] [--rules-only [--required-only]]
                                  [--isolated-only] [--seed S] [--name STEM] [--holdout [--rules-only]]
                                  [--derivatives-only]

For each scene (the reference and Kanai–Tajimi presets, a modulated Kanai–Tajimi row, El Centro's
random-phase ensemble, and rows with unequal neighbours from ``pb.validation_scene`` with seeds
1000 + k, not used elsewhere):

- **isolated pairs**: only pair r can touch (the other gaps ``FAR`` times the largest relative
  standard deviation: no contact there, and a delay the wave crosses in seconds): the fraction of direct
  realisations with at least one contact by t1 (its 95 % Wilson interval) at six gaps against
  ``pb.pounding_probability`` with both first-passage rules: the rule itself, measured;
- **the whole row**: every gap equal to Δ, six values: the same fractions, now with the
  neighbours' contacts pushing on each pair (which the contact-free model does not see);
- **required gaps**: the gap of pair r (others far) at which the direct fraction crosses 0.1
  and 0.5, by bisection on direct ensembles (``HALVINGS`` halvings of [0.5σ, 6σ]), against
  ``pb.separation`` and the ABS, SRSS and double-difference rules;
- **cost**: ``pb.separation`` of the row against the direct bisection, same process.

The direct ensembles draw a complex Gaussian coefficient per frequency bin (``--amplitudes
gaussian``, the simulator's default: a Gaussian process); ``--amplitudes fixed`` draws fixed
amplitudes with random phases (Shinozuka's form, which spreads too little between realisations:
``docs/model.md`` § 14.3). ``--fractions-only`` leaves out the required gaps' bisections.

Results: ``benchmarks/results/<STEM>.json`` and ``.md``, STEM ``pounding_<amplitudes>`` (or
``pounding_validation_<amplitudes>``) unless ``--name`` gives another: ``pounding_fixed.*``, the
fixed-amplitude draw with the required gaps' bisections (1000 realisations); ``pounding_gaussian.*``,
the Gaussian draw's fractions (2000 realisations, ``--fractions-only --rows 4``);
``pounding_gaussian_required.*``, the Gaussian draw with the bisections (1000 realisations,
``--realizations 1000 --name pounding_gaussian_required``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
import warnings

import numpy as np

import powerbalance as pb

RESULTS = os.path.join(os.path.dirname(__file__), "results")
# halvings of the direct bisection's bracket [0.5σ, 6σ] (σ: the pair's contact-free relative
# displacement at t1): 6 leave it 0.09σ wide, about 3 % of a required gap of 3σ
HALVINGS = 6
# the other gaps of an isolated pair, in units of the largest contact-free relative standard deviation
FAR = 30.0


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return float(centre - half), float(centre + half)


def scenes(rows: int) -> list[tuple[str, pb.Scene, float]]:
    kt = pb.preset("kanai_tajimi")
    out = [
        ("reference", pb.preset("reference"), 60.0),
        ("kanai_tajimi", kt, 40.0),
        ("kanai_tajimi rise-hold-decay", kt.replace(envelope=pb.RiseHoldDecay(rise=2.0, hold=8.0, decay=6.0)), 40.0),
        ("el_centro (random phases)", pb.preset("el_centro"), 40.0),
    ]
    for k in range(rows):
        out.append((f"row {1000 + k}", pb.validation_scene(1000 + k), 60.0))
    return out


# the direct ensembles' draw of random motion (main's --amplitudes) and its seed (main's --seed:
# another seed is an independent draw)
DRAW = {"amplitudes": "gaussian", "seed": 0}


def _ensemble(scene, t1, n):
    # a recorded scene: its random-phase ensemble (the process its fitted spectrum and envelope describe)
    motion = {"motion": "random"} if scene.record is not None else {}
    d = pb.simulate_direct(scene, t1, n, progress=False, **motion, **DRAW)
    return np.asarray(d.contacts.onsets) >= 1


def _isolated(scene, r, gap, far):
    gaps = np.full(scene.n - 1, far)
    gaps[r] = gap
    return scene.replace(gap=gaps.tolist())


def _bisect(scene, t1, r, sigma, far, p, realizations, between=None):
    """The bracket of pair r's gap (others ``far``) at which the direct fraction with a contact
    crosses p: HALVINGS halvings of [0.5σ, 6σ], an ensemble each; and the seconds the ensembles
    took. ``between`` (no arguments) is called after each halving, outside the time counted."""
    lo, hi = 0.5 * sigma, 6.0 * sigma
    seconds = 0.0
    for _ in range(HALVINGS):
        mid = 0.5 * (lo + hi)
        start = time.perf_counter()
        frac = float(_ensemble(_isolated(scene, r, mid, far), t1, realizations)[:, r].mean())
        seconds += time.perf_counter() - start
        lo, hi = (mid, hi) if frac > p else (lo, mid)
        if between is not None:
            between()
    return lo, hi, seconds


def _scale(scene, t1):
    """A gap scale per pair: the contact-free relative displacement's largest standard deviation
    over [0, t1] (with the scene's own delays)."""
    m = pb.pounding_probability(scene, t1).motion
    return np.sqrt(np.max(np.asarray(m.relative_variance), axis=0))


RULES = pb.FIRST_PASSAGE_RULES


def _rules(scene, t1, r) -> dict:
    """Pair r's pounding probability by t1 with every first-passage rule."""
    return {rule: float(pb.pounding_probability(scene, t1, rule=rule).final[r]) for rule in RULES}


def _required(base, t1, p) -> dict:
    """Every pair's required gap at p with every rule."""
    return {rule: np.asarray(pb.separation(base, t1, p, rule=rule).required_gap) for rule in RULES}


def validation_scenes(count: int) -> list[tuple[str, pb.Scene, float]]:
    """The validation set's generated rows (``pb.validation_scene(0 … count − 1)``, the rows the
    models are validated on), 60 s each."""
    return [(f"validation {s}", pb.validation_scene(s), 60.0) for s in range(count)]


def measure(realizations: int, rows: int, chosen=None, whole_rows: bool = True, levels=(0.1, 0.5),
            file: str = "pounding_gaussian.json", done: list | None = None) -> dict:
    """Isolated pairs, whole rows (``whole_rows``) and the required gaps at ``levels`` (none: ());
    the scenes of ``done`` (entries of an earlier run) kept as they are and not measured again.
    The file written after each scene records the run's settings (:func:`_settings`), so that an
    interrupted run can be resumed only with the same ones."""
    out = {"settings": _settings(realizations, whole_rows, levels), "scenes": list(done or [])}
    kept = {e["name"] for e in out["scenes"]}
    for name, scene, t1 in (scenes(rows) if chosen is None else chosen):
        if name in kept:
            continue
        print(name, flush=True)
        sigma = _scale(scene, t1)
        far = FAR * float(np.max(sigma))
        entry = {"name": name, "n": scene.n, "t1": t1, "isolated": [], "row": [], "required": []}
        multipliers = np.array([1.5, 2.0, 2.5, 3.0, 3.5, 4.0])
        # isolated pairs
        for r in range(scene.n - 1):
            for g in multipliers * sigma[r]:
                s = _isolated(scene, r, float(g), far)
                hit = _ensemble(s, t1, realizations)[:, r]
                k = int(hit.sum())
                entry["isolated"].append({"pair": r + 1, "gap": float(g), "direct": k / realizations, "ci": wilson(k, realizations),
                                          **_rules(s, t1, r)})
        # the whole row, every gap the same
        for g in (multipliers * float(np.median(sigma)) if whole_rows else []):
            s = scene.replace(gap=float(g))
            hit = _ensemble(s, t1, realizations)
            for r in range(scene.n - 1):
                k = int(hit[:, r].sum())
                entry["row"].append({"pair": r + 1, "gap": float(g), "direct": k / realizations, "ci": wilson(k, realizations),
                                     **_rules(s, t1, r)})
        # required gaps, isolated pairs: bisection on direct ensembles
        base = scene.replace(gap=np.full(scene.n - 1, far).tolist())
        for p in levels:
            start = time.perf_counter()
            sep = pb.separation(base, t1, p)
            model_s = time.perf_counter() - start
            start = time.perf_counter()
            sep = pb.separation(base, t1, p)
            model_warm_s = time.perf_counter() - start
            by_rule = _required(base, t1, p)
            for r in range(scene.n - 1):
                start = time.perf_counter()
                lo, hi, _ = _bisect(scene, t1, r, sigma[r], far, p, realizations)
                direct_gap = 0.5 * (lo + hi)
                entry["required"].append({
                    "pair": r + 1, "probability": p, "direct": direct_gap, "bracket": [lo, hi],
                    "model": float(sep.required_gap[r]), **{f"model_{k}": float(v[r]) for k, v in by_rule.items()},
                    "abs": float(sep.abs_rule[r]), "srss": float(sep.srss_rule[r]),
                    "double_difference": float(sep.double_difference_rule[r]),
                    "direct_bisection_s": time.perf_counter() - start, "separation_s": model_s, "separation_warm_s": model_warm_s,
                })
        out["scenes"].append(entry)
        _write(out, file)  # what is measured so far survives an interrupted run
    return out


def _write(out: dict, name: str = "pounding_gaussian.json") -> None:
    os.makedirs(RESULTS, exist_ok=True)
    with open(os.path.join(RESULTS, name), "w") as f:
        json.dump(out, f, indent=1)


def summary(out: dict) -> str:
    """Per scene: the largest |P − direct| of each rule over the isolated pairs' gaps and the whole
    rows', how many isolated gaps each rule puts within 0.03 of the direct fraction, the worst
    required gap of the default rule, the code rules' unsafe counts and the cost."""
    if not any(e["row"] or e["required"] for e in out["scenes"]):
        return _isolated_summary(out)
    head = " | ".join(f"isolated: max abs(P − direct), {k}" for k in RULES)
    lines = [f"| scene | {head} | within 0.03 ({' / '.join(RULES)}) | row: max abs, {' / '.join(RULES)} | required gap p = 0.1, worst model/direct | p = 0.5 | ABS unsafe / SRSS unsafe / double diff. unsafe (of pairs × 2) | separation (warm) / direct bisection |",
             "| --- | " + " | ".join("---:" for _ in RULES) + " | ---: | ---: | ---: | ---: | --- | ---: |"]
    total = {k: 0 for k in RULES}
    count = 0
    for e in out["scenes"]:
        iso, row = e["isolated"], e["row"]
        worst = {k: max((abs(x[k] - x["direct"]) for x in iso if k in x), default=float("nan")) for k in RULES}
        within = {k: (sum(abs(x[k] - x["direct"]) <= 0.03 for x in iso if k in x) if any(k in x for x in iso) else "—")
                  for k in RULES}
        for k in RULES:
            total[k] += within[k] if within[k] != "—" else 0
        count += len(iso)
        rows = " / ".join(f"{max((abs(x[k] - x['direct']) for x in row if k in x), default=float('nan')):.3f}" for k in RULES)
        req = e["required"]
        ratio = {p: max((x["model"] / x["direct"] for x in req if x["probability"] == p), key=lambda v: abs(np.log(v)),
                        default=float("nan")) for p in (0.1, 0.5)}
        close = {p: sum(abs(x["model"] / x["direct"] - 1) <= 0.05 for x in req if x["probability"] == p) for p in (0.1, 0.5)}
        ratio_v = {p: max((x["model_vanmarcke"] / x["direct"] for x in req if x["probability"] == p and "model_vanmarcke" in x),
                          key=lambda v: abs(np.log(v)), default=float("nan")) for p in (0.1, 0.5)}
        close_v = {p: sum(abs(x["model_vanmarcke"] / x["direct"] - 1) <= 0.05 for x in req
                          if x["probability"] == p and "model_vanmarcke" in x) for p in (0.1, 0.5)}
        pairs = {p: sum(x["probability"] == p for x in req) for p in (0.1, 0.5)}
        unsafe = {k: sum(x[k] < x["direct"] for x in req) for k in ("abs", "srss", "double_difference")}
        cost = (np.mean([x["separation_warm_s"] for x in req]) / np.sum([x["direct_bisection_s"] for x in req if x["probability"] == 0.1])
                if req else float("nan"))
        lines.append(f"| {e['name']} | " + " | ".join(f"{worst[k]:.3f}" for k in RULES)
                     + f" | {' / '.join(str(within[k]) for k in RULES)} of {len(iso)} | {rows} | "
                     f"{ratio[0.1]:.3f} ({close[0.1]} of {pairs[0.1]} within 5 %; Vanmarcke {ratio_v[0.1]:.3f}, {close_v[0.1]}) | "
                     f"{ratio[0.5]:.3f} ({close[0.5]} of {pairs[0.5]}; Vanmarcke {ratio_v[0.5]:.3f}, {close_v[0.5]}) | "
                     f"{unsafe['abs']} / {unsafe['srss']} / {unsafe['double_difference']} of {len(req)} | {cost:.3g} |")
    lines.append("")
    lines.append("Isolated gaps within 0.03 of the direct fraction, all scenes: "
                 + ", ".join(f"{k} {total[k]} of {count}" for k in RULES) + ".")
    return "\n".join(lines)


def _isolated_summary(out: dict) -> str:
    """The isolated pairs alone (``--isolated-only``): per scene, each rule's largest |P − direct|,
    rms and count within 0.03, and the widest 95 % interval of the direct fractions."""
    lines = [f"| scene | gaps | widest direct 95 % interval (±) | " + " | ".join(f"{k}: within 0.03 / max / rms" for k in RULES) + " |",
             "| --- | ---: | ---: | " + " | ".join("---:" for _ in RULES) + " |"]
    total, count = {k: 0 for k in RULES}, 0
    for e in out["scenes"]:
        iso = e["isolated"]
        count += len(iso)
        half = max(0.5 * (x["ci"][1] - x["ci"][0]) for x in iso)
        cells = []
        for k in RULES:
            err = np.array([x[k] - x["direct"] for x in iso])
            within = int(np.sum(np.abs(err) <= 0.03))
            total[k] += within
            cells.append(f"{within} / {np.max(np.abs(err)):.3f} / {np.sqrt(np.mean(err**2)):.4f}")
        lines.append(f"| {e['name']} | {len(iso)} | {half:.3f} | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append("Isolated gaps within 0.03 of the direct fraction, all scenes: "
                 + ", ".join(f"{k} {total[k]} of {count}" for k in RULES) + ".")
    return "\n".join(lines)


def reevaluate(out: dict, rows: int, validation: int = 0, required_only: bool = False) -> dict:
    """The model columns of stored results recomputed with every rule (the direct fractions and
    bisections kept), and the code rules from the default rule's peaks: what a new rule is
    measured with, without new direct ensembles.
    ``required_only``: the required gaps alone, by the default rule (a stored ``model`` of an
    entry without rule columns was Vanmarcke's, kept as ``model_vanmarcke``)."""
    known = {name: (scene, t1) for name, scene, t1 in scenes(rows) + validation_scenes(validation)}
    for e in out["scenes"]:
        print(e["name"], flush=True)
        scene, t1 = known[e["name"]]
        far = FAR * float(np.max(_scale(scene, t1)))
        for x in ([] if required_only else e["isolated"]):
            x.update(_rules(_isolated(scene, x["pair"] - 1, x["gap"], far), t1, x["pair"] - 1))
        for x in ([] if required_only else e["row"]):
            x.update(_rules(scene.replace(gap=x["gap"]), t1, x["pair"] - 1))
        base = scene.replace(gap=np.full(scene.n - 1, far).tolist())
        for p in sorted({x["probability"] for x in e["required"]}):
            if required_only:
                for x in e["required"]:
                    x.setdefault("model_vanmarcke", x["model"])
                by_rule = {RULES[0]: np.asarray(pb.separation(base, t1, p).required_gap)}
            else:
                by_rule = _required(base, t1, p)
            sep = pb.separation(base, t1, p)  # the code rules: from the default rule's peaks
            for x in e["required"]:
                if x["probability"] == p:
                    r = x["pair"] - 1
                    x.update({f"model_{k}": float(v[r]) for k, v in by_rule.items()})
                    x["model"] = x[f"model_{RULES[0]}"]
                    x.update({"abs": float(sep.abs_rule[r]), "srss": float(sep.srss_rule[r]),
                              "double_difference": float(sep.double_difference_rule[r])})
    return out


# the rules the cost side times: the default, the integral equation with Rice's joint rate alone, Vanmarcke's
COST_RULES = ("integral", "madsen_krenk", "vanmarcke")


def measure_cost(realizations: int, rows: int) -> dict:
    """The cost side alone: per scene, ``pb.separation`` at p = 0.1 (first call, then the median
    of warm ones) against the direct bisection of every pair (HALVINGS halvings of
    ``realizations`` each), same process. The warm calls (one per rule) are made between the
    bisection's halvings, so that both sides are timed under the same load of this shared
    machine (its load drifts over the minute a bisection takes: measured apart, a warm median
    moved 1.5x between runs)."""
    out = {"scenes": []}
    for name, scene, t1 in scenes(rows):
        sigma = _scale(scene, t1)
        far = FAR * float(np.max(sigma))
        base = scene.replace(gap=np.full(scene.n - 1, far).tolist())
        first, warm, found = {}, {rule: [] for rule in COST_RULES}, {}
        for rule in COST_RULES:
            start = time.perf_counter()
            found[rule] = pb.separation(base, t1, 0.1, rule=rule)
            first[rule] = time.perf_counter() - start

        def between():
            for rule in COST_RULES:
                start = time.perf_counter()
                pb.separation(base, t1, 0.1, rule=rule)
                warm[rule].append(time.perf_counter() - start)

        sep = found[RULES[0]]
        direct_s, gaps = 0.0, []
        for r in range(scene.n - 1):
            lo, hi, seconds = _bisect(scene, t1, r, sigma[r], far, 0.1, realizations, between)
            direct_s += seconds
            gaps.append([float(sep.required_gap[r]), 0.5 * (lo + hi)])
        median = {rule: float(np.median(v)) for rule, v in warm.items()}
        entry = {"name": name, "n": scene.n, "t1": t1, "separation_first_s": first[RULES[0]],
                 "separation_warm_s": median[RULES[0]], "separation_warm_all_s": warm[RULES[0]],
                 "direct_bisection_s": direct_s, "ratio": median[RULES[0]] / direct_s, "gaps_model_direct": gaps,
                 **{f"{rule}_{k}": v for rule in COST_RULES[1:] for k, v in
                    (("first_s", first[rule]), ("warm_s", median[rule]), ("ratio", median[rule] / direct_s))}}
        print(entry["name"], f"{entry['separation_warm_s']:.3g} s against {direct_s:.3g} s: {entry['ratio']:.3g} ("
              + ", ".join(f"{rule} {entry[rule + '_ratio']:.3g}" for rule in COST_RULES[1:]) + ")", flush=True)
        out["scenes"].append(entry)
    return out


# Held-out rows for the first-passage closure: rows the rules were never chosen on (1007 has n = 2)
HOLDOUT_ROWS = (1006, 1008, 1009, 1010)
HOLDOUT_MULTIPLIERS = (1.5, 2.0, 2.5, 3.0)


def _holdout_rules(scene, t1, r) -> dict:
    """Pair r's probability by both integral-equation closures (the held-out check's columns)."""
    return {rule: float(pb.pounding_probability(scene, t1, rule=rule).final[r]) for rule in HOLDOUT_RULES}


# the held-out check's rule columns: the integral equation with either closure
HOLDOUT_RULES = ("integral", "madsen_krenk")


def measure_holdout(realizations: int = 4000, seed: int = 3, t1: float = 60.0) -> dict:
    """The integral rule against Gaussian direct ensembles (``realizations``, ``seed``) on rows
    the rules were never chosen on (``HOLDOUT_ROWS``): every pair isolated in turn (the other gaps
    far) at ``HOLDOUT_MULTIPLIERS`` times its σ, the fraction with a contact by ``t1``, its Wilson
    interval and the probability by each of ``HOLDOUT_RULES``."""
    DRAW.update(amplitudes="gaussian", seed=seed)
    out = {"settings": {"realizations": realizations, "seed": seed, "amplitudes": "gaussian", "t1": t1,
                        "rows": list(HOLDOUT_ROWS), "multipliers": list(HOLDOUT_MULTIPLIERS)}, "gaps": []}
    for row in HOLDOUT_ROWS:
        scene = pb.validation_scene(row)
        sigma = _scale(scene, t1)
        far = FAR * float(np.max(sigma))
        for r in range(scene.n - 1):
            for mult in HOLDOUT_MULTIPLIERS:
                gap = float(mult * sigma[r])
                s = _isolated(scene, r, gap, far)
                k = int(_ensemble(s, t1, realizations)[:, r].sum())
                entry = {"row": row, "pair": r + 1, "mult": mult, "sigma": float(sigma[r]), "gap": gap, "k": k,
                         "n": realizations, "direct": k / realizations, "ci": wilson(k, realizations), **_holdout_rules(s, t1, r)}
                print(json.dumps(entry), flush=True)
                out["gaps"].append(entry)
    return out


def reevaluate_holdout(out: dict) -> dict:
    """The held-out check's rule columns recomputed on its stored direct fractions (``--holdout
    --rules-only``): the same rows, σ and gaps, no new ensembles."""
    t1 = out["settings"]["t1"]
    for row in out["settings"]["rows"]:
        scene = pb.validation_scene(row)
        far = FAR * float(np.max(_scale(scene, t1)))
        for g in (g for g in out["gaps"] if g["row"] == row):
            g.update(_holdout_rules(_isolated(scene, g["pair"] - 1, g["gap"], far), t1, g["pair"] - 1))
    return out


def _holdout_summary(out: dict) -> str:
    st = out["settings"]
    rules = [k for k in HOLDOUT_RULES if all(k in g for g in out["gaps"])]
    lines = [f"Held-out rows {', '.join(map(str, st['rows']))} (every pair isolated at {', '.join(map(str, st['multipliers']))} σ; "
             f"{st['realizations']} Gaussian direct realisations, seed {st['seed']}, {st['t1']:g} s):", ""]
    for k in rules:
        e = np.array([g[k] - g["direct"] for g in out["gaps"]])
        inside = sum(g["ci"][0] <= g[k] <= g["ci"][1] for g in out["gaps"])
        lines.append(f"- `{k}`: within 0.03 on {int(np.sum(np.abs(e) <= 0.03))} of {e.size}, largest |error| "
                     f"{np.max(np.abs(e)):.4f}, rms {np.sqrt(np.mean(e ** 2)):.4f}, mean {np.mean(e):+.4f}, "
                     f"inside the direct 95 % interval on {inside}.")
    lines += ["", "| row | pair | gap / σ | gap (m) | direct (95 %) | " + " | ".join(f"{k} | error" for k in rules) + " |",
              "| --- | ---: | ---: | ---: | --- | " + " | ".join("---: | ---:" for _ in rules) + " |"]
    lines += [f"| {g['row']} | {g['pair']} | {g['mult']:g} | {g['gap']:.4f} | {g['direct']:.4f} ({g['ci'][0]:.4f}–{g['ci'][1]:.4f}) | "
              + " | ".join(f"{g[k]:.4f} | {g[k] - g['direct']:+.4f}" for k in rules) + " |" for g in out["gaps"]]
    return "\n".join(lines)


DERIVATIVE_FIELDS = ("mass", "stiffness", "loss_factor", "wave_speed")


def measure_derivatives(repeats: int = 7) -> dict:
    """The cost of the required gaps' derivatives (``pb.separation(..., wrt=DERIVATIVE_FIELDS)``)
    against the separation alone, per preset scene and rule: first calls (compile included) and
    the medians of ``repeats`` warm calls, the two alternated in one process."""
    out = {"fields": list(DERIVATIVE_FIELDS), "repeats": repeats, "scenes": []}
    for name, scene, t1 in scenes(0):
        for rule in ("integral", "vanmarcke"):
            first = {}
            for key, wrt in (("plain", None), ("wrt", DERIVATIVE_FIELDS)):
                start = time.perf_counter()
                pb.separation(scene, t1, 0.1, rule=rule, wrt=wrt)
                first[key] = time.perf_counter() - start
            warm = {"plain": [], "wrt": []}
            for _ in range(repeats):
                for key, wrt in (("plain", None), ("wrt", DERIVATIVE_FIELDS)):
                    start = time.perf_counter()
                    pb.separation(scene, t1, 0.1, rule=rule, wrt=wrt)
                    warm[key].append(time.perf_counter() - start)
            median = {k: float(np.median(v)) for k, v in warm.items()}
            entry = {"name": name, "rule": rule, "t1": t1, "first_plain_s": first["plain"], "first_wrt_s": first["wrt"],
                     "warm_plain_s": median["plain"], "warm_wrt_s": median["wrt"], "ratio": median["wrt"] / median["plain"]}
            print(json.dumps(entry), flush=True)
            out["scenes"].append(entry)
    return out


def _settings(realizations: int, whole_rows: bool, levels) -> dict:
    """What a stored run of :func:`measure` was measured with: every setting its entries depend on."""
    return {"realizations": realizations, "amplitudes": DRAW["amplitudes"], "seed": DRAW["seed"],
            "whole_rows": bool(whole_rows), "levels": [float(p) for p in levels]}


def _resumed(stem: str, settings: dict) -> dict:
    """``stem``'s stored results (empty where there are none), to be kept by a resumed run with
    ``settings``: refused where the file records other settings, or does not record them all."""
    path = os.path.join(RESULTS, f"{stem}.json")
    if not os.path.exists(path):
        return {"scenes": []}
    with open(path) as f:
        stored = json.load(f)
    recorded = stored.get("settings", {})
    for key, value in settings.items():
        if key not in recorded:
            raise SystemExit(f"--resume: {path} does not record its {key}; measure it again without --resume")
        if recorded[key] != value:
            raise SystemExit(f"--resume: {path} holds {key} = {recorded[key]!r}, this run {value!r}")
    return stored


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--realizations", type=int, default=2000)
    parser.add_argument("--rows", type=int, default=8)
    parser.add_argument("--validation", type=int, default=0, metavar="K",
                        help="instead, the validation set's rows 0 … K-1: isolated pairs and the required gap at p = 0.1 "
                             "(results/pounding_validation_<amplitudes>.{json,md})")
    parser.add_argument("--amplitudes", choices=["gaussian", "fixed"], default="gaussian",
                        help="the direct ensembles' draw (results/pounding_<amplitudes>.*)")
    parser.add_argument("--fractions-only", action="store_true", help="leave out the required gaps' bisections")
    parser.add_argument("--isolated-only", action="store_true", help="the isolated pairs alone (no whole rows, no bisections)")
    parser.add_argument("--seed", type=int, default=0, help="the direct ensembles' seed (another: an independent draw)")
    parser.add_argument("--name", default=None, help="the results' file stem (default pounding_<amplitudes>)")
    parser.add_argument("--rules-only", action="store_true",
                        help="recompute the model columns of the stored results (every rule) without new direct ensembles")
    parser.add_argument("--required-only", action="store_true", help="with --rules-only: the required gaps alone, default rule")
    parser.add_argument("--resume", action="store_true",
                        help="keep the scenes already in the results' file (an interrupted run's) and measure the rest "
                             "with the same settings")
    parser.add_argument("--cost-only", action="store_true",
                        help="only separation against the direct bisection (results/pounding_cost.{json,md})")
    parser.add_argument("--holdout", action="store_true",
                        help="only the integral rules on held-out rows (HOLDOUT_ROWS), 4000 Gaussian realisations a gap, "
                             "seed 3 (results/pounding_holdout.{json,md}); with --rules-only, their columns recomputed on "
                             "the stored fractions")
    parser.add_argument("--derivatives-only", action="store_true",
                        help="only the cost of separation's derivatives (wrt=) against separation alone "
                             "(results/pounding_derivatives.{json,md})")
    args = parser.parse_args()
    if args.resume and (args.rules_only or args.validation or args.cost_only):
        parser.error("--resume: only a measuring run (no --rules-only, --validation or --cost-only) can be resumed")
    DRAW.update(amplitudes=args.amplitudes, seed=args.seed)
    suffix = f"_{args.amplitudes}"
    levels = () if args.fractions_only or args.isolated_only else (0.1, 0.5)
    warnings.simplefilter("ignore", pb.ValidityWarning)
    start = time.perf_counter()
    if args.rules_only and args.holdout:
        with open(os.path.join(RESULTS, "pounding_holdout.json")) as f:
            out = reevaluate_holdout(json.load(f))
        out["rules_machine"] = {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version()}
        out["rules_wall_s"] = time.perf_counter() - start
        _write(out, "pounding_holdout.json")
        text = _holdout_summary(out)
        with open(os.path.join(RESULTS, "pounding_holdout.md"), "w") as f:
            f.write(text + "\n")
        print(text)
        return
    if args.rules_only:
        stem = args.name or ("pounding_validation" if args.validation else "pounding") + suffix
        with open(os.path.join(RESULTS, f"{stem}.json")) as f:
            stored = json.load(f)
        out = reevaluate(stored, args.rows, args.validation, args.required_only)
        out["rules_machine"] = {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version()}
        out["rules_wall_s"] = time.perf_counter() - start
        _write(out, f"{stem}.json")
        text = summary(out)
        with open(os.path.join(RESULTS, f"{stem}.md"), "w") as f:
            f.write(text + "\n")
        print(text)
        return
    if args.validation:
        stem = args.name or "pounding_validation" + suffix
        out = measure(args.realizations, 0, validation_scenes(args.validation), whole_rows=False, levels=levels[:1],
                      file=f"{stem}.json")
        text = summary(out)
    elif args.holdout:
        stem = "pounding_holdout"
        out = measure_holdout()
        text = _holdout_summary(out)
    elif args.derivatives_only:
        stem = "pounding_derivatives"
        out = measure_derivatives()
        lines = [f"d(required gap)/d({', '.join(out['fields'])}) of every pair against the separation alone; warm: medians of "
                 f"{out['repeats']}, alternated in one process ({platform.machine()}, {os.cpu_count()} cores, shared; "
                 f"Python {platform.python_version()})", "",
                 "| scene | rule | t1 (s) | separation, warm (s) | with derivatives, warm (s) | ratio | first calls (s): alone / with (its separation already compiled) |",
                 "| --- | --- | ---: | ---: | ---: | ---: | --- |"]
        lines += [f"| {e['name']} | {e['rule']} | {e['t1']:g} | {e['warm_plain_s']:.3g} | {e['warm_wrt_s']:.3g} | {e['ratio']:.2f} | "
                  f"{e['first_plain_s']:.3g} / {e['first_wrt_s']:.3g} |" for e in out["scenes"]]
        text = "\n".join(lines)
    elif args.cost_only:
        stem = "pounding_cost"
        out = measure_cost(args.realizations, args.rows)
        lines = ["| scene | n | separation (integral), warm (s) | first call (s) | madsen_krenk, warm (s) | Vanmarcke, warm (s) | "
                 "direct bisection, all pairs (s) | ratio, integral | ratio, madsen_krenk | ratio, Vanmarcke |",
                 "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        lines += [f"| {e['name']} | {e['n']} | {e['separation_warm_s']:.3g} | {e['separation_first_s']:.3g} | {e['madsen_krenk_warm_s']:.3g} | "
                  f"{e['vanmarcke_warm_s']:.3g} | {e['direct_bisection_s']:.3g} | {e['ratio']:.3g} | {e['madsen_krenk_ratio']:.3g} | "
                  f"{e['vanmarcke_ratio']:.3g} |" for e in out["scenes"]]
        text = "\n".join(lines)
    else:
        stem = args.name or "pounding" + suffix
        whole_rows = not args.isolated_only
        stored = _resumed(stem, _settings(args.realizations, whole_rows, levels)) if args.resume else {"scenes": []}
        out = measure(args.realizations, args.rows, levels=levels, file=f"{stem}.json", whole_rows=whole_rows,
                      done=stored["scenes"])
        text = summary(out)
        if stored["scenes"]:  # what the earlier run recorded of itself, beside this one's
            out["resumed_after"] = [e["name"] for e in stored["scenes"]]
            out["earlier"] = {k: v for k, v in stored.items() if k not in ("scenes", "settings")}
    out["machine"] = {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version()}
    out["realizations"] = args.realizations
    out["amplitudes"] = args.amplitudes
    out["seed"] = args.seed
    out["wall_s"] = time.perf_counter() - start
    _write(out, f"{stem}.json")
    with open(os.path.join(RESULTS, f"{stem}.md"), "w") as f:
        f.write(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
