"""Which statistic of the contacts the second-moment model gets wrong: per pair, the direct
histories' stationary statistics against the model's stationary state, factor by factor.

    python -m benchmarks.contact_statistics [--realizations 200] [--scenes reference narrow_gap ...] [--name STEM]

The direct runs draw fixed spectral amplitudes (``amplitudes="fixed"``): the draw the stored
results were measured with (the simulator's default is now a Gaussian process, ``docs/model.md``
§ 14.3; the means, which these statistics are, are the same).

For each stationary scene: ``--realizations`` direct realisations of 60 s saved at every step
(the default ``relative`` displacements, so a contact is δ = u_r − u_{r+1} − Δ > 0 in the saved
states, the same onsets the simulator counts), statistics over the second half (stationary); the
model's from ``pb.steady_state`` with ``MomentModel(impact="free")`` (the default) and
``impact="restoring"``. Per pair: the contact rate, the relative displacement's standard deviation
σ_δ and mean, the neighbours' displacement correlation ρ = Corr(u_r, u_{r+1}), the relative
velocity's σ_δ̇, the kinetic energy of the relative motion at onset (½m_iV² per contact), the
collision work per contact and its fraction of the onset energy, and the collision power; per
oscillator σ_u. Also, for the direct runs: Rice's rate from their own Gaussian moments (what a
Gaussian closure of the right moments would give), the density of δ just below the gap against
the Gaussian's, the rate the model's closures give with their own moments (the Gaussian cut at the
gap, the default; the soft-barrier Gibbs density of ``closure="soft"``, and its density at the
gap), the excess kurtosis of δ, and the fraction of contacts that follow the last one before δ has
gone 0.3σ_δ back out (re-contacts, "chatter").

``--closures-only`` recomputes the closures' columns from the direct moments stored in the JSON
(no direct run): what a new closure is checked with first.

The scene ``reference_pair`` is the reference row's first two oscillators alone (a pair with no
other neighbour), to tell the impact closure's error from the row's; ``weak_alone`` and
``weak_beside_strong`` are the reference's pair of k = 14 and 12 N/m alone and beside a softer
third oscillator that takes most of the collisions (``benchmarks/shared_oscillator.py``).

Writes ``benchmarks/results/<--name>.json`` and ``.md`` (default ``contact_statistics``).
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
from powerbalance._models._moments import truncated_density

RESULTS = Path(__file__).parent / "results"
MACHINE = f"{platform.machine()}, {__import__('os').cpu_count()} cores, Python {platform.python_version()}"
T1 = 60.0


def scene_named(name: str) -> pb.Scene:
    if name == "reference_pair":
        s = pb.preset("reference")
        keep = lambda x, k: np.asarray(x)[:k]  # noqa: E731
        return pb.Scene(mass=keep(s.mass, 2), stiffness=keep(s.stiffness, 2), loss_factor=keep(s.loss_factor, 2),
                        gap=keep(s.gap, 1), contact_stiffness=keep(s.contact_stiffness, 1),
                        contact_loss_factor=keep(s.contact_loss_factor, 1), psd=s.psd, band=s.band,
                        wave_speed=s.wave_speed, name="reference_pair")
    if name in ("weak_alone", "weak_beside_strong"):
        # the reference's pair of k = 14 and 12 N/m, alone and with a softer neighbour (k = 10) whose
        # contact with the shared oscillator takes most of the collision work
        # (benchmarks/shared_oscillator.py: the model's excess on such a weak pair)
        from .shared_oscillator import row

        return row([14, 12] if name == "weak_alone" else [14, 12, 10]).replace(name=name)
    return pb.preset(name)


def stationary_half(scene: pb.Scene, realizations: int):
    """``realizations`` direct runs of 60 s saved at every step (the fixed draw): the result, the
    displacements and velocities of the second half (realisation, step, oscillator), the step and
    each pair's interaction mass m_i."""
    d = pb.simulate_direct(scene, T1, realizations=realizations, save_every=1, progress=False, amplitudes="fixed")
    ts = np.asarray(d.ts)
    late = ts >= T1 / 2
    u, v = np.asarray(d.displacement)[:, late], np.asarray(d.velocity)[:, late]
    m = np.asarray(scene.mass)
    return d, u, v, float(ts[1] - ts[0]), 1.0 / (1.0 / m[:-1] + 1.0 / m[1:])


def direct_statistics(scene: pb.Scene, realizations: int) -> dict:
    d, u, v, dt, m_i = stationary_half(scene, realizations)
    n, gap = scene.n, np.asarray(scene.gap)
    flat = u.reshape(-1, n) - u.reshape(-1, n).mean(0)
    out = {"sd_u": flat.std(0).tolist(), "pairs": []}
    late_work = np.asarray(d.contacts.late_collision_work)
    for r in range(n - 1):
        delta = u[:, :, r] - u[:, :, r + 1] - gap[r]
        rate_v = v[:, :, r] - v[:, :, r + 1]
        inside = delta > 0
        onset = ~inside[:, :-1] & inside[:, 1:]
        ends = inside[:, :-1] & ~inside[:, 1:]
        count = int(onset.sum())
        duration = realizations * delta.shape[1] * dt
        s_d, m_d, s_v = float(delta.std()), float(delta.mean()), float(rate_v.std())
        speeds = rate_v[:, :-1][onset]
        h = 0.02 * s_d
        density = float(((delta > -h) & (delta <= 0)).mean() / h)
        gauss = math.exp(-0.5 * (m_d / s_d) ** 2) / (math.sqrt(2 * math.pi) * s_d)
        depths = []
        for i in range(realizations):
            on, en = np.flatnonzero(onset[i]), np.flatnonzero(ends[i])
            for e in en:
                later = on[on > e]
                if later.size:
                    depths.append(delta[i, e + 1 : later[0] + 1].min())
        work = float(late_work[:, r].sum())
        onset_energy = float((0.5 * m_i[r] * speeds**2).mean()) if count else float("nan")
        out["pairs"].append({
            "rate": count / duration,
            "rate_rice_own_moments": s_v / (2 * math.pi * s_d) * math.exp(-0.5 * (m_d / s_d) ** 2),
            # the model's closure (the Gaussian cut at the gap, § 11.3) fed the direct runs' own moments
            "rate_truncated_own_moments": float(truncated_density(jnp.asarray(-m_d), jnp.asarray(s_d**2))) * s_v / math.sqrt(2 * math.pi),
            "sd_delta": s_d, "mean_delta": m_d, "sd_delta_dot": s_v,
            "correlation": float((flat[:, r] * flat[:, r + 1]).mean() / (flat[:, r].std() * flat[:, r + 1].std())),
            "density_at_gap_over_gaussian": density / gauss,
            "excess_kurtosis": float(((delta - m_d) ** 4).mean() / s_d**4 - 3.0),
            "recontact_fraction": float((np.asarray(depths) > -0.3 * s_d).mean()) if depths else 0.0,
            "onset_energy": onset_energy,
            "work_per_contact": work / count if count else float("nan"),
            "loss_fraction": work / count / onset_energy if count else float("nan"),
            "collision_power": work / duration,
            "contacts": count,
        })
    return out


def closure_rates(scene: pb.Scene, direct: dict) -> None:
    """Adds to each pair of ``direct`` the soft-barrier closure's rate and density at the gap from
    the direct runs' own moments (σ_δ, mean δ, σ_δ̇), κ of the scene (``barrier_stiffness``)."""
    from powerbalance._models._soft_barrier import gap_density

    kappa = np.asarray(pb.MomentModel(closure="soft").bind(scene).barrier_stiffness())
    for r, dp in enumerate(direct["pairs"]):
        s_d, m_d, s_v = dp["sd_delta"], dp["mean_delta"], dp["sd_delta_dot"]
        soft = float(gap_density(jnp.asarray(-m_d), jnp.asarray(s_d**2), jnp.asarray(kappa[r])))
        gauss = math.exp(-0.5 * (m_d / s_d) ** 2) / (math.sqrt(2 * math.pi) * s_d)
        dp["kappa"] = float(kappa[r])
        dp["rate_soft_own_moments"] = soft * s_v / math.sqrt(2 * math.pi)
        dp["soft_density_over_gaussian"] = soft / gauss


def model_statistics(scene: pb.Scene, impact: str) -> dict:
    spec = pb.MomentModel(impact=impact)
    st = pb.steady_state(scene, model=spec)
    bound = spec.bind(scene)
    c, mu, b = np.asarray(st.second_moment), np.asarray(st.mean), bound.bandwidth
    n = scene.n

    def block(r, s):  # Cov(z_r, z_s), z = (u, u̇), from the band storage
        return c[b + (s - r), r] - np.outer(mu[r], mu[s])

    state = eqx.tree_at(lambda y: (y.second_moment, y.mean), bound.initial_state(), (st.second_moment, st.mean))
    stats = {k: np.asarray(x) for k, x in bound.pair_statistics(state).items()}
    out = {"sd_u": [float(math.sqrt(block(r, r)[0, 0])) for r in range(n)], "pairs": []}
    for r in range(n - 1):
        rel = block(r, r) + block(r + 1, r + 1) - block(r, r + 1) - block(r, r + 1).T
        rate = float(stats["rate"][r])
        impact_energy, per = float(stats["impact"][r]), float(stats["work_per_collision"][r])
        out["pairs"].append({
            "rate": rate,
            "sd_delta": float(math.sqrt(rel[0, 0])), "mean_delta": float(mu[r, 0] - mu[r + 1, 0] - scene.gap[r]),
            "sd_delta_dot": float(math.sqrt(rel[1, 1])),
            "correlation": float(block(r, r + 1)[0, 0] / math.sqrt(block(r, r)[0, 0] * block(r + 1, r + 1)[0, 0])),
            "onset_energy": impact_energy, "work_per_contact": per, "loss_fraction": per / impact_energy,
            "collision_power": float(st.collision_power[r]),
        })
    return out


RATIOS = ("rate", "sd_delta", "sd_delta_dot", "onset_energy", "loss_fraction", "work_per_contact", "collision_power")


def _table(rows: list[dict]) -> str:
    lines = [f"Direct histories against the second-moment model's stationary state (`benchmarks/contact_statistics.py`; {MACHINE}).",
             "Per pair: model/direct ratios (free impact law, the default; restoring law in brackets), and the neighbours'",
             "displacement correlation ρ = Corr(u_r, u_r+1), direct / free / restoring. Direct statistics over the second",
             "half of 60 s runs, saved at every step.", "",
             "| scene | pair | contacts | " + " | ".join(RATIOS) + " | ρ direct / free / restoring | direct: Rice rate (own moments) / rate | cut-Gaussian rate (own moments) / rate | κ, soft-barrier rate (own moments) / rate | density at gap / Gaussian's: direct, soft barrier | excess kurtosis | re-contacts |",
             "| --- | --- | --- | " + " | ".join("---" for _ in RATIOS) + " | --- | --- | --- | --- | --- | --- | --- |"]
    for row in rows:
        d, f, rs = row["direct"], row["free"], row["restoring"]
        for r, dp in enumerate(d["pairs"]):
            fp, rp = f["pairs"][r], rs["pairs"][r]
            ratios = " | ".join(f"{fp[k] / dp[k]:.2f} ({rp[k] / dp[k]:.2f})" for k in RATIOS)
            lines.append(f"| {row['scene']} | {r + 1}–{r + 2} | {dp['contacts']} | {ratios} | {dp['correlation']:.3f} / "
                         f"{fp['correlation']:.3f} / {rp['correlation']:.3f} | {dp['rate_rice_own_moments'] / dp['rate']:.2f} | "
                         f"{dp['rate_truncated_own_moments'] / dp['rate']:.2f} | {dp['kappa']:.3g}, {dp['rate_soft_own_moments'] / dp['rate']:.2f} | "
                         f"{dp['density_at_gap_over_gaussian']:.2f}, {dp['soft_density_over_gaussian']:.2f} | {dp['excess_kurtosis']:.2f} | {dp['recontact_fraction']:.3f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--realizations", type=int, default=200)
    parser.add_argument("--scenes", nargs="+", default=["reference", "reference_pair", "narrow_gap", "low_contact_damping", "soft_contact"])
    parser.add_argument("--closures-only", action="store_true", help="recompute the closures' columns from the stored JSON")
    parser.add_argument("--name", default="contact_statistics", help="the results' file stem in benchmarks/results/")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")
    if args.closures_only:
        stored = json.loads((RESULTS / f"{args.name}.json").read_text())
        for row in stored["rows"]:
            closure_rates(scene_named(row["scene"]), row["direct"])
        (RESULTS / f"{args.name}.json").write_text(json.dumps(stored, indent=1))
        (RESULTS / f"{args.name}.md").write_text(_table(stored["rows"]))
        print(_table(stored["rows"]))
        return
    rows = []
    for name in args.scenes:
        scene = scene_named(name)
        tic = time.perf_counter()
        row = {"scene": name, "realizations": args.realizations, "direct": direct_statistics(scene, args.realizations)}
        closure_rates(scene, row["direct"])
        for impact in ("free", "restoring"):
            row[impact] = model_statistics(scene, impact)
        row["wall_s"] = time.perf_counter() - tic
        rows.append(row)
        print(name, f"{row['wall_s']:.1f} s", flush=True)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps({"machine": MACHINE, "rows": rows}, indent=1))
    (RESULTS / f"{args.name}.md").write_text(_table(rows))
    print(_table(rows))


if __name__ == "__main__":
    main()
