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
own moments move to balance it.

``--variants-only`` recomputes the model columns from the stored direct moments (no direct run):
what a new closure is checked with first.

Writes ``benchmarks/results/<--name>.json`` and ``.md`` (default ``closure_at_direct``).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
import warnings
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np

import powerbalance as pb

from .contact_statistics import scene_named

RESULTS = Path(__file__).parent / "results"
MACHINE = f"{platform.machine()}, {__import__('os').cpu_count()} cores, Python {platform.python_version()}"
T1 = 60.0
VARIANTS = {
    "free, symmetric (default)": dict(impact="free", crossing="symmetric"),
    "restoring, symmetric": dict(impact="restoring", crossing="symmetric"),
    "free, departing": dict(impact="free", crossing="departing"),
    "restoring, departing": dict(impact="restoring", crossing="departing"),
    "contact, symmetric": dict(impact="contact", crossing="symmetric"),
    "contact, departing": dict(impact="contact", crossing="departing"),
}
SCENES = ["reference", "reference_pair", "weak_alone", "weak_beside_strong", "narrow_gap", "soft_contact", "low_contact_damping"]


def direct_moments(scene: pb.Scene, realizations: int) -> dict:
    """The stationary half's moments and per-pair contact statistics of ``realizations`` direct runs."""
    d = pb.simulate_direct(scene, T1, realizations=realizations, save_every=1, progress=False, amplitudes="fixed")
    ts = np.asarray(d.ts)
    late = ts >= T1 / 2
    u, v = np.asarray(d.displacement)[:, late], np.asarray(d.velocity)[:, late]
    dt = float(ts[1] - ts[0])
    n, gap, m = scene.n, np.asarray(scene.gap), np.asarray(scene.mass)
    m_i = 1.0 / (1.0 / m[:-1] + 1.0 / m[1:])
    z = np.stack([u, v], -1).reshape(-1, n, 2)
    duration = realizations * u.shape[1] * dt
    rate, onset_energy = [], []
    for r in range(n - 1):
        inside = u[:, :, r] - u[:, :, r + 1] - gap[r] > 0
        onset = ~inside[:, :-1] & inside[:, 1:]
        speeds = (v[:, :-1, r] - v[:, :-1, r + 1])[onset]
        rate.append(float(onset.sum() / duration))
        onset_energy.append(float((0.5 * m_i[r] * speeds**2).mean()) if speeds.size else float("nan"))
    return {
        "second_moment": (np.einsum("kra,ksb->rsab", z, z) / z.shape[0]).tolist(),
        "mean": z.mean(0).tolist(),
        "rate": rate, "onset_energy": onset_energy,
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
    rates = np.asarray(bound.vector_field(0.0, state).second_moment)

    def rel(a, r):  # the (x, ẋ) block of pair r from the blocks of a (full or band storage)
        get = (lambda p, q: a[p, q]) if a.ndim == 4 and a.shape[0] == n else (lambda p, q: a[b + q - p, p])
        return get(r, r) + get(r + 1, r + 1) - get(r, r + 1) - get(r + 1, r)

    out = {"rate": [], "impact_energy": [], "collision_power": [], "velocity_variance_residual": []}
    for r in range(n - 1):
        out["rate"].append(float(stats["rate"][r] / direct["rate"][r]))
        out["impact_energy"].append(float(stats["impact"][r] / direct["onset_energy"][r]))
        out["collision_power"].append(float(stats["rate"][r] * stats["work_per_collision"][r] / direct["collision_power"][r]))
        var = rel(full, r)[1, 1] - (mu[r, 1] - mu[r + 1, 1]) ** 2
        out["velocity_variance_residual"].append(float(rel(rates, r)[1, 1] / var))
    return out


def _table(rows: list[dict]) -> str:
    lines = [f"The model's closure at the direct runs' own moments (`benchmarks/closure_at_direct.py`; {MACHINE}). Per pair,",
             "model/direct: impact rate, mean impact energy ½m_iV², collision power; and the model's (d/dt Var ẋ)/Var ẋ",
             "(1/s) at that state, 0 for a right closure. Direct: the stationary half of 60 s runs, saved at every step.", "",
             "| scene | pair | variant | rate | impact energy | collision power | residual (1/s) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for row in rows:
        for r in range(len(row["direct"]["rate"])):
            for name, res in row["variants"].items():
                lines.append(f"| {row['scene']} | {r + 1}–{r + 2} | {name} | {res['rate'][r]:.2f} | {res['impact_energy'][r]:.2f} | "
                             f"{res['collision_power'][r]:.2f} | {res['velocity_variance_residual'][r]:+.3f} |")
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
            rows.append({"scene": name, "realizations": args.realizations, "direct": direct_moments(scene_named(name), args.realizations),
                         "direct_s": time.perf_counter() - tic})
            print(name, f"{rows[-1]['direct_s']:.1f} s", flush=True)
    for row in rows:
        scene = scene_named(row["scene"])
        row["variants"] = {name: at_direct(scene, row["direct"], options) for name, options in VARIANTS.items()}
    RESULTS.mkdir(exist_ok=True)
    path.write_text(json.dumps({"machine": MACHINE, "rows": rows}, indent=1))
    (RESULTS / f"{args.name}.md").write_text(_table(rows))
    print(_table(rows))


if __name__ == "__main__":
    main()
