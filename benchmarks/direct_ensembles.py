"""Direct time-history ensembles of the validation scenes, computed once and kept compact.

    python -m benchmarks.direct_ensembles [--realizations 2000] [--t1 60] [--seed 0] [--scenes 24] [--compare OLD_DIR]
    python -m benchmarks.direct_ensembles --heldout 16 [--realizations 1000]

The validation benchmark (``benchmarks/validation.py``) compares both power-balance models with
these ensembles; each takes seconds to minutes (the step is 1/50 of the shortest contact
period), the models milliseconds, so the ensembles are stored and the models re-run against
them. For each scene (the four presets at 1000 realisations, ``pb.validation_scene(seed)`` for
seeds 0 … scenes−1, each at ``realizations``) it writes ``benchmarks/results/direct/<scene>.npz``:
the per-realisation works at t1, the steady (second-half) collision work and contact onsets,
the steady second moments of the base-relative state z = (u, u̇) over realisations and times,
the ensemble-mean energy history, and the scene's values (so a stale file is detected).

``--heldout N``: instead, the held-out set ``heldout_<seed>`` = ``pb.validation_scene(seed)`` for
seeds ``HELDOUT_SEEDS`` … + N − 1, rows that no model choice was made on (reported apart by
``benchmarks/inputs.py``).

``--compare OLD_DIR``: after computing, compare each new ensemble with the one of the same key in
``OLD_DIR`` (e.g. a copy of the files before a change of the simulator): per pair the mean
collision work, the z-score of the difference over both standard errors, and whether the new mean
lies inside the old mean's 95 % interval; per scene the total collision and internal work the
same way. Writes ``benchmarks/results/direct_ensembles_check.csv``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import powerbalance as pb

DIRECT = Path(__file__).parent / "results" / "direct"
PRESETS = ("reference", "narrow_gap", "soft_contact", "low_contact_damping")
HELDOUT_SEEDS = 1000  # the held-out rows' first seed: none of them was looked at while choosing a model
# the ensembles' draw: a Gaussian process (docs/model.md § 14.3); stored in each file and checked on load
AMPLITUDES = "gaussian"


def scene_values(scene: pb.Scene) -> np.ndarray:
    """Every number of the scene, flat (to check that a stored ensemble is of this scene)."""
    return np.concatenate([np.ravel(np.asarray(getattr(scene, f), float)) for f in (
        "mass", "stiffness", "loss_factor", "gap", "contact_stiffness", "contact_loss_factor", "psd", "band", "wave_speed")])


def scenes(count: int) -> dict[str, pb.Scene]:
    out = {name: pb.preset(name) for name in PRESETS}
    out.update({f"validation_{s}": pb.validation_scene(s) for s in range(count)})
    return out


def heldout(count: int) -> dict[str, pb.Scene]:
    return {f"heldout_{s}": pb.validation_scene(s) for s in range(HELDOUT_SEEDS, HELDOUT_SEEDS + count)}


def store(key: str, scene: pb.Scene, t1: float, realizations: int, seed: int) -> Path:
    tic = time.perf_counter()
    d = pb.simulate_direct(scene, t1, realizations=realizations, seed=seed, progress=False, amplitudes=AMPLITUDES)
    ts = np.asarray(d.ts)
    late = ts >= 0.5 * t1
    u, v = np.asarray(d.displacement)[:, late], np.asarray(d.velocity)[:, late]
    z = np.concatenate([u, v], axis=-1)  # (R, T', 2n)
    second_moment = np.einsum("rti,rtj->ij", z, z) / (z.shape[0] * z.shape[1])
    energy = np.asarray(d.energy)
    path = DIRECT / f"{key}.npz"
    np.savez_compressed(
        path, scene=scene_values(scene), t1=t1, seed=seed, dt=d.dt, ts=ts,
        collision_work=np.asarray(d.collision_work), internal_work=np.asarray(d.internal_work),
        input_work=np.asarray(d.input_work), contact_input_work=np.asarray(d.contact_input_work),
        late_collision_work=np.asarray(d.contacts.late_collision_work), late_onsets=np.asarray(d.contacts.late_onsets),
        steady_energy=np.mean(energy[:, late], axis=1), mean_energy=energy.mean(axis=0),
        second_moment=second_moment, books_defect=np.asarray(d.relative_books_defect),
        wall_time=d.wall_time, compile_time=d.compile_time, amplitudes=d.amplitudes,
    )
    print(f"{key}: n = {scene.n}, dt = {d.dt:.3g} s, {realizations} x {t1:g} s in {time.perf_counter() - tic:.1f} s", flush=True)
    return path


def load(key: str, scene: pb.Scene) -> dict[str, np.ndarray]:
    """The stored ensemble of ``scene``; an error if it is missing or of another scene."""
    path = DIRECT / f"{key}.npz"
    if not path.exists():
        raise FileNotFoundError(f"{path}: run python -m benchmarks.direct_ensembles first")
    data = dict(np.load(path))
    if not np.allclose(data["scene"], scene_values(scene), rtol=1e-12, atol=0):
        raise ValueError(f"{path}: stored for other scene values; rerun python -m benchmarks.direct_ensembles")
    if str(data.get("amplitudes", "fixed")) != AMPLITUDES:
        raise ValueError(f"{path}: drawn with amplitudes={str(data.get('amplitudes', 'fixed'))!r}, not {AMPLITUDES!r}; "
                         "rerun python -m benchmarks.direct_ensembles")
    return data


def compare(old_dir: Path, keys: list[str]) -> list[dict]:
    """Rows of the ``--compare`` table (module docstring)."""
    import csv
    import math

    rows = []
    for key in keys:
        old, new = dict(np.load(old_dir / f"{key}.npz")), dict(np.load(DIRECT / f"{key}.npz"))
        quantities = {f"pair {j + 1}": lambda d, j=j: d["collision_work"][:, j] for j in range(old["collision_work"].shape[1])}
        quantities["total collision"] = lambda d: d["collision_work"].sum(-1)
        quantities["total internal"] = lambda d: d["internal_work"].sum(-1)
        for name, get in quantities.items():
            a, b = get(old), get(new)
            se_a, se_b = a.std(ddof=1) / math.sqrt(a.size), b.std(ddof=1) / math.sqrt(b.size)
            z = (b.mean() - a.mean()) / math.hypot(se_a, se_b) if se_a + se_b > 0 else 0.0
            rows.append({"scene": key, "quantity": name, "old_mean": a.mean(), "old_ci95": 1.96 * se_a, "old_n": a.size,
                         "new_mean": b.mean(), "new_ci95": 1.96 * se_b, "new_n": b.size, "z": z,
                         "inside_old_interval": abs(b.mean() - a.mean()) <= 1.96 * se_a})
    with open(Path(__file__).parent / "results" / "direct_ensembles_check.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    zs = np.array([r["z"] for r in rows])
    inside = np.mean([r["inside_old_interval"] for r in rows])
    print(f"{len(rows)} means: {inside:.0%} inside the old 95 % interval; |z| < 1.96 for {np.mean(np.abs(zs) < 1.96):.0%}; "
          f"mean z {zs.mean():+.2f}, largest |z| {np.abs(zs).max():.2f}")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--realizations", type=int, default=2000)
    parser.add_argument("--t1", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenes", type=int, default=24)
    parser.add_argument("--only", nargs="*", default=None, help="keys to (re)compute")
    parser.add_argument("--compare", type=Path, default=None, help="a folder of earlier ensembles to compare with")
    parser.add_argument("--heldout", type=int, default=0, help="compute the held-out set of this many rows instead")
    args = parser.parse_args()
    DIRECT.mkdir(parents=True, exist_ok=True)
    keys = []
    for key, scene in (heldout(args.heldout) if args.heldout else scenes(args.scenes)).items():
        if args.only is not None and key not in args.only:
            continue
        store(key, scene, args.t1, args.realizations, args.seed)
        keys.append(key)
    if args.compare is not None:
        compare(args.compare, keys)


if __name__ == "__main__":
    main()
