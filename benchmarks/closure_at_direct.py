"""The second-moment model's right-hand side at the direct runs' own moments: which part of a
closure is wrong, without the model's feedback on its own moments.

    python -m benchmarks.closure_at_direct [--realizations 200] [--scenes reference weak_alone ...]
                                           [--variants-only] [--name closure_at_direct]

For each stationary scene: ``--realizations`` direct realisations of 60 s saved at every step (the
fixed draw, ``amplitudes="fixed"``, as ``benchmarks/contact_statistics.py``), and over the
stationary second half the full second moment E[zᵣzₛᵀ] and mean E[zᵣ] of z = (u, u̇), the contact
rate, the mean onset energy ½m_iV² and the collision power of each pair. That state is given to
each model variant (``MomentModel(impact=..., crossing=...)``), and per pair its impact rate, mean
impact energy and collision power are divided by the direct ones. If a closure were right, each
ratio would be 1 and the model's rate of change of the moments at the direct state would vanish
(the direct moments are stationary): the relative velocity's variance residual
(d/dt Var ẋ)/Var ẋ (1/s) is reported per pair, where a closure's error shows before the model's
own moments move to balance it, and the impacts' part of d/dt E[xẋ] against the direct contacts'
(minus the free row's rate there). Of the direct runs alone: the share of the pairs just below the
gap that are arriving, the contacts' parting speed over their arrival speed, and the relative
motion's energy H around the barrier's (its tail above the barrier against the exponential of a
Gaussian motion), and the arrivals in clumps (within ``CLUMP`` periods of the pair's previous one)
against those after a longer wait, each group's mean V² over the Gaussian conditional flux's. The
scenes ``"weak_alone FIELD=VALUE"`` are the pair alone with one property
changed (``eta`` the loss factor, ``eta_c`` the contact's, ``gap``, ``k`` the two stiffnesses).

``--variants-only`` recomputes the model columns from the stored direct moments (no direct run):
what a new closure is checked with first.

Writes ``benchmarks/results/<--name>.json`` and ``.md`` (default ``closure_at_direct``).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
import warnings
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np

import powerbalance as pb

from powerbalance._models._moments import flip, relative_block

from .contact_statistics import scene_named, stationary_half

RESULTS = Path(__file__).parent / "results"
MACHINE = f"{platform.machine()}, {__import__('os').cpu_count()} cores, Python {platform.python_version()}"
VARIANTS = {
    "free, symmetric (default)": dict(impact="free", crossing="symmetric"),
    "restoring, symmetric": dict(impact="restoring", crossing="symmetric"),
    "free, departing": dict(impact="free", crossing="departing"),
    "restoring, departing": dict(impact="restoring", crossing="departing"),
    "contact, symmetric": dict(impact="contact", crossing="symmetric"),
    "contact, departing": dict(impact="contact", crossing="departing"),
}
SCENES = ["reference", "reference_pair", "weak_alone", "weak_beside_strong", "narrow_gap", "soft_contact", "low_contact_damping",
          "weak_alone eta=0.05", "weak_alone eta=0.2", "weak_alone eta_c=0.3", "weak_alone eta_c=3", "weak_alone gap=0.05",
          "weak_alone gap=0.15", "weak_alone k=14,10", "weak_alone k=12,10", "weak_alone k=10,12", "weak_alone k=12,14"]
# an arrival within CLUMP periods 2π/ω̄ of the pair's previous one is in a clump (ω̄ the pair's mean natural frequency)
CLUMP = 1.5
# the pair alone with one property changed (what sets the relative motion's energy above the barrier)
_CHANGES = {"eta": "loss_factor", "eta_c": "contact_loss_factor", "gap": "gap", "k": "stiffness"}


def scene_of(name: str) -> pb.Scene:
    """``benchmarks.contact_statistics``' scenes, and ``"weak_alone FIELD=VALUE[,VALUE]"``."""
    base, _, change = name.partition(" ")
    scene = scene_named(base)
    if not change:
        return scene
    key, _, value = change.partition("=")
    values = [float(x) for x in value.split(",")]
    field = _CHANGES[key]
    size = np.asarray(getattr(scene, field)).size
    return scene.replace(**{field: np.asarray(values if len(values) == size else values * size)}, name=name.replace(" ", "_"))


def direct_moments(scene: pb.Scene, realizations: int) -> dict:
    """The stationary half's moments and per-pair contact statistics of ``realizations`` direct runs."""
    d, u, v, dt, m_i = stationary_half(scene, realizations)
    n, gap = scene.n, np.asarray(scene.gap)
    z = np.stack([u, v], -1).reshape(-1, n, 2)
    duration = realizations * u.shape[1] * dt
    rate, onset_energy, barrier, energy, arrivals = [], [], [], [], []
    omega = np.sqrt(np.asarray(scene.stiffness) / np.asarray(scene.mass))
    parting = np.asarray(d.contacts.parting_energy).sum(0) / np.asarray(d.contacts.impact_energy_completed).sum(0)
    for r in range(n - 1):
        x, xd = u[:, :, r] - u[:, :, r + 1], v[:, :, r] - v[:, :, r + 1]
        inside = x - gap[r] > 0
        onset = ~inside[:, :-1] & inside[:, 1:]
        speeds = xd[:, :-1][onset]
        rate.append(float(onset.sum() / duration))
        onset_energy.append(float((0.5 * m_i[r] * speeds**2).mean()) if speeds.size else float("nan"))
        # the pairs just below the gap (a band of 0.02σ_x): the arriving share, and the density there
        # times the Gaussian conditional flux ∫₀^∞ V N(V; μ_c, s_c²) dV over the contact rate
        s = np.cov(np.stack([x.ravel(), xd.ravel()]))
        level = gap[r] - x.mean()
        mu_c = xd.mean() + s[0, 1] / s[0, 0] * level
        s_c = math.sqrt(s[1, 1] - s[0, 1] ** 2 / s[0, 0])
        h = 0.02 * math.sqrt(s[0, 0])
        near = (x - gap[r] > -h) & (x - gap[r] <= 0)
        flux = s_c * math.exp(-0.5 * (mu_c / s_c) ** 2) / math.sqrt(2 * math.pi) + mu_c * 0.5 * math.erfc(-mu_c / (s_c * math.sqrt(2)))
        barrier.append({"arriving_share": float((xd[near] > 0).mean()), "parting_ratio": float(math.sqrt(parting[r])),
                        "density_flux_over_rate": float(near.mean() / h * flux / rate[-1])})
        # the arrivals in clumps (within CLUMP periods of the pair's previous one) and the others:
        # their share and their mean V² over the Gaussian conditional flux's E[V²]
        grid = mu_c + s_c * np.linspace(-10.0, 10.0, 4001)
        weight = np.where(grid > 0, grid, 0.0) * np.exp(-0.5 * ((grid - mu_c) / s_c) ** 2)
        gaussian_v2 = float(np.sum(weight * grid**2) / np.sum(weight))
        period = 2 * math.pi / omega[r : r + 2].mean()
        clumped, fresh = [], []
        for k in range(onset.shape[0]):
            steps = np.flatnonzero(onset[k])
            if steps.size > 1:
                v2 = xd[k, steps[1:]] ** 2
                short = np.diff(steps) * dt < CLUMP * period
                clumped.append(v2[short])
                fresh.append(v2[~short])
        clumped, fresh = np.concatenate(clumped or [np.zeros(0)]), np.concatenate(fresh or [np.zeros(0)])
        arrivals.append({"clumped_share": float(clumped.size / max(clumped.size + fresh.size, 1)),
                         "all_over_gaussian": float(np.mean(speeds**2) / gaussian_v2) if speeds.size else float("nan"),
                         "clumped_over_gaussian": float(clumped.mean() / gaussian_v2) if clumped.size else float("nan"),
                         "fresh_over_gaussian": float(fresh.mean() / gaussian_v2) if fresh.size else float("nan")})
        # the relative motion's energy H = ½ẋ² + ½ω_x²(x − μ_x)², ω_x² = Var ẋ/Var x, against the
        # exponential (the Gaussian's) around the barrier's H_b = ½ω_x²(Δ − μ_x)²
        w2 = s[1, 1] / s[0, 0]
        e = 0.5 * xd**2 + 0.5 * w2 * (x - x.mean()) ** 2
        mean_e, hb = float(e.mean()), 0.5 * w2 * level**2
        over = {q: float((e > q * hb).mean() / math.exp(-q * hb / mean_e)) for q in (1.0, 1.5, 2.0, 3.0)}
        energy.append({"barrier_over_mean": hb / mean_e, "tail_over_exponential": {str(q): v for q, v in over.items()},
                       "excess_over_mean": float((e - hb)[e > hb].mean() / mean_e),
                       # a factor exp(−β(H − H_b)/E[H]) above the barrier, fitted at 2H_b
                       "beta": float(-math.log(max(over[2.0], 1e-12)) / (hb / mean_e))})
    return {
        "second_moment": (np.einsum("kra,ksb->rsab", z, z) / z.shape[0]).tolist(),
        "mean": z.mean(0).tolist(),
        "rate": rate, "onset_energy": onset_energy, "barrier": barrier, "energy": energy, "arrivals": arrivals,
        "collision_power": (np.asarray(d.contacts.late_collision_work).sum(0) / duration).tolist(),
    }


def at_direct(scene: pb.Scene, direct: dict, options: dict) -> dict:
    """The model ``MomentModel(**options)`` at the direct moments: per pair its rate, impact energy
    and collision power over the direct ones, and the residual (d/dt Var ẋ)/Var ẋ."""
    bound = pb.MomentModel(input="equivalent", **options).bind(scene)
    n, b = scene.n, bound.bandwidth
    full, mu = np.asarray(direct["second_moment"]), np.asarray(direct["mean"])
    band = np.zeros((2 * b + 1, n, 2, 2))
    for k in range(-b, b + 1):
        for r in range(max(0, -k), min(n, n - k)):
            band[b + k, r] = full[r, r + k]
    state = eqx.tree_at(lambda y: (y.second_moment, y.mean), bound.initial_state(), (jnp.asarray(band), jnp.asarray(mu)))
    stats = {k: np.asarray(x) for k, x in bound.pair_statistics(state).items()}
    field = bound.vector_field(0.0, state)
    rates, mean_rates = np.asarray(field.second_moment), np.asarray(field.mean)
    m = 0.5 * (jnp.asarray(band) + flip(jnp.asarray(band), b))
    free = bound._free_rate(m) + bound.input_term  # the contact-free row's rate (stationary input)
    # the (x, ẋ) blocks of each pair: of the direct moments, of the model's rates and of the free row's
    moments, model_rates, free_rates = (np.asarray(relative_block(jnp.asarray(a), b)) for a in (band, rates, free))

    out = {"rate": [], "impact_energy": [], "collision_power": [], "velocity_variance_residual": [], "displacement_kick": []}
    for r in range(n - 1):
        out["rate"].append(float(stats["rate"][r] / direct["rate"][r]))
        out["impact_energy"].append(float(stats["impact"][r] / direct["onset_energy"][r]))
        out["collision_power"].append(float(stats["rate"][r] * stats["work_per_collision"][r] / direct["collision_power"][r]))
        dmu = mu[r, 1] - mu[r + 1, 1]
        var = moments[r, 1, 1] - dmu**2
        d_var = model_rates[r, 1, 1] - 2 * dmu * (mean_rates[r, 1] - mean_rates[r + 1, 1])  # d/dt Var ẋ
        out["velocity_variance_residual"].append(float(d_var / var))
        # the impacts' part of d/dt E[xẋ] over the direct contacts' (minus the free row's rate with
        # the equivalent input at the direct moments: within 1e-4 of zero in a contact-free check)
        kick, true = model_rates[r, 0, 1] - free_rates[r, 0, 1], -free_rates[r, 0, 1]
        out["displacement_kick"].append(float(kick / true))
    return out


def _table(rows: list[dict]) -> str:
    lines = [f"The model's closure at the direct runs' own moments (`benchmarks/closure_at_direct.py`; {MACHINE}). Per pair,",
             "model/direct: impact rate, mean impact energy ½m_iV², collision power, the impacts' part of d/dt E[xẋ]",
             "(the kick on the displacement moment; direct: minus the free row's rate there); and the model's",
             "(d/dt Var ẋ)/Var ẋ (1/s) at that state, 0 for a right closure. Direct: the stationary half of 60 s runs,",
             "saved at every step.", "",
             "| scene | pair | variant | rate | impact energy | collision power | kick on E[xẋ] | residual (1/s) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for row in rows:
        for r in range(len(row["direct"]["rate"])):
            for name, res in row["variants"].items():
                lines.append(f"| {row['scene']} | {r + 1}–{r + 2} | {name} | {res['rate'][r]:.2f} | {res['impact_energy'][r]:.2f} | "
                             f"{res['collision_power'][r]:.2f} | {res['displacement_kick'][r]:.2f} | {res['velocity_variance_residual'][r]:+.3f} |")
    lines += ["", "The direct runs at the gap (a band of 0.02σ_x just below it): the share of the pairs there that are",
              "arriving, the parting speed over the arrival speed (√ of the energies), and the density there times the",
              "Gaussian conditional flux over the contact rate. The relative motion's energy H = ½ẋ² + ½ω_x²(x − μ_x)²",
              "(ω_x² = Var ẋ/Var x) against the exponential exp(−H/E[H]): the barrier's H_b over E[H], P(H > qH_b) over",
              "the exponential's at q = 1, 1.5, 2, 3, the mean excess E[H − H_b | H > H_b]/E[H] (exponential: 1), and",
              "β of a factor exp(−β(H − H_b)/E[H]) above the barrier, fitted at 2H_b.", "",
              "| scene | pair | arriving share | parting ratio | density × flux / rate | H_b/E[H] | P(H > qH_b) / exponential | excess / E[H] | β |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for row in rows:
        for r, (bar, en) in enumerate(zip(row["direct"]["barrier"], row["direct"]["energy"])):
            tail = ", ".join(f"{v:.2f}" for v in en["tail_over_exponential"].values())
            lines.append(f"| {row['scene']} | {r + 1}–{r + 2} | {bar['arriving_share']:.3f} | {bar['parting_ratio']:.2f} | "
                         f"{bar['density_flux_over_rate']:.2f} | {en['barrier_over_mean']:.2f} | {tail} | {en['excess_over_mean']:.2f} | {en['beta']:.2f} |")
    lines += ["", f"The direct arrivals in clumps (within {CLUMP} periods 2π/ω̄ of the pair's previous arrival) and the others",
              "(after a longer wait): the clumps' share, and each group's mean arrival V² over the Gaussian conditional",
              "flux's E[V²] = ∫v³N(v; μ_c, s_c²)dv / ∫vN dv over v > 0 (what every variant's impact energy assumes).", "",
              "| scene | pair | clumped share | all arrivals V² / Gaussian | clumped | after a longer wait |",
              "| --- | --- | --- | --- | --- | --- |"]
    for row in rows:
        for r, a in enumerate(row["direct"].get("arrivals", [])):
            lines.append(f"| {row['scene']} | {r + 1}–{r + 2} | {a['clumped_share']:.2f} | {a['all_over_gaussian']:.3f} | "
                         f"{a['clumped_over_gaussian']:.3f} | {a['fresh_over_gaussian']:.3f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--realizations", type=int, default=200)
    parser.add_argument("--scenes", nargs="+", default=SCENES)
    parser.add_argument("--variants-only", action="store_true", help="recompute the model columns from the stored direct moments")
    parser.add_argument("--name", default="closure_at_direct", help="the results' file stem in benchmarks/results/")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")
    path = RESULTS / f"{args.name}.json"
    if args.variants_only:
        rows = json.loads(path.read_text())["rows"]
    else:
        rows = []
        for name in args.scenes:
            tic = time.perf_counter()
            rows.append({"scene": name, "realizations": args.realizations, "direct": direct_moments(scene_of(name), args.realizations),
                         "direct_s": time.perf_counter() - tic})
            print(name, f"{rows[-1]['direct_s']:.1f} s", flush=True)
    for row in rows:
        scene = scene_of(row["scene"])
        row["variants"] = {name: at_direct(scene, row["direct"], options) for name, options in VARIANTS.items()}
    RESULTS.mkdir(exist_ok=True)
    path.write_text(json.dumps({"machine": MACHINE, "rows": rows}, indent=1))
    (RESULTS / f"{args.name}.md").write_text(_table(rows))
    print(_table(rows))


if __name__ == "__main__":
    main()
