"""Sweeps: ``pb.sweep`` against a loop of ``pb.simulate`` on the same scenes, in one process.

    python -m benchmarks.sweeps [--side 100] [--fuzz 300] [--repeats 40]

1. Overhead of one warm ``pb.simulate`` of the reference scene over its jitted solve (the
   compiled program called directly with its arguments ready), interleaved medians.
2. The reference grid: gap 5 mm … 30 cm (linear) × contact stiffness 10 … 10⁴ N/m (log),
   ``side`` × ``side`` scenes. The loop: ``pb.simulate`` on each (scenes built beforehand, the
   width check off, so that both do the same solves); the sweep at several chunk sizes and
   orders. Compile time apart (each configuration warmed on a small sweep first). Imbalance: the
   chunks' lanes × their slowest lane's steps over the sum of the lanes' steps.
3. The robustness fuzz set: the first ``fuzz`` cases of ``pb.random_case`` with n = 5 (their own
   horizons, 5 … 100 s), the loop against the sweep (pilot order).
4. Dask: the reference grid's first 1024 scenes on a ``LocalCluster`` of 2 worker processes
   against the local sweep; the Datasets compared value by value.

Writes ``benchmarks/results/sweeps.json``, ``sweeps.csv``, ``sweeps_machine.txt`` and the
heatmap ``docs/sweep_reference.png`` (the grid's collision work per pair).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import statistics
import time
import warnings
from pathlib import Path

import jax
import numpy as np

import powerbalance as pb
from powerbalance._analysis._program import config_of, scene_values, solve_scene, widths_of

RESULTS = Path(__file__).parent / "results"
DOCS = Path(__file__).parent.parent / "docs"
REF = pb.preset("reference")


def overhead(repeats: int) -> dict:
    spec = pb.PaperModel()
    config = config_of(spec, REF.n, "auto", pb.step_budget(REF, 12.0, "auto"))
    args = (scene_values(REF), widths_of(spec), np.linspace(0.0, 12.0, 241), np.float64(1e-8), np.float64(1e-12), None, None)
    jitted = lambda: jax.block_until_ready(solve_scene(*args, config=config))  # noqa: E731
    full = lambda: jax.block_until_ready(pb.simulate(REF).state)  # noqa: E731
    jitted(), full()
    a, b = [], []
    for _ in range(repeats):
        t = time.perf_counter(); full(); a.append(time.perf_counter() - t)  # noqa: E702
        t = time.perf_counter(); jitted(); b.append(time.perf_counter() - t)  # noqa: E702
    out = {"simulate_s": statistics.median(a), "jitted_s": statistics.median(b)}
    out["ratio"] = out["simulate_s"] / out["jitted_s"]
    print(f"overhead: simulate {out['simulate_s'] * 1e3:.2f} ms, jitted solve {out['jitted_s'] * 1e3:.2f} ms, ratio {out['ratio']:.3f}")
    return out


def loop(scenes, t1s) -> tuple[float, list]:
    start = time.perf_counter()
    results = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pb.ValidityWarning)
        for s, t1 in zip(scenes, t1s):
            try:
                r = pb.simulate(s, t1, width_check=False)
                results.append(np.asarray(r.collision_work[-1]))
            except pb.SolveError:
                results.append(None)
    return time.perf_counter() - start, results


def timed_sweep(label: str, warm: dict, run: dict) -> tuple[float, "object"]:
    """Warm the configuration (compile) on ``warm``, then time ``run``."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pb.ValidityWarning)
        t = time.perf_counter()
        pb.sweep(**warm, progress=False)
        compile_s = time.perf_counter() - t
        ds = pb.sweep(**run, progress=False)
    print(f"  {label}: {ds.attrs['scenes_per_s']:.1f} scenes/s, imbalance {ds.attrs['imbalance']:.3f}, "
          f"pilot {ds.attrs['pilot_wall_time_s']:.2f} s of {ds.attrs['wall_time_s']:.2f} s (warm-up incl. compile {compile_s:.1f} s)")
    return compile_s, ds


def run_entry(chunk: int, order: str, ds, compile_s: float, loop_rate: float, difference: float) -> dict:
    """One sweep configuration's row of the results."""
    a = ds.attrs
    return {
        "chunk_size": chunk, "order": order, "scenes_per_s": a["scenes_per_s"], "speedup": a["scenes_per_s"] / loop_rate,
        "imbalance": a["imbalance"], "wall_s": a["wall_time_s"], "pilot_s": a["pilot_wall_time_s"],
        "warmup_with_compile_s": compile_s, "failed": int((ds.status != 0).sum()), "max_rel_diff_vs_loop": difference,
    }


def agreement(ds_values, loop_values) -> float:
    worst = 0.0
    for a, b in zip(ds_values, loop_values):
        if b is None or not np.all(np.isfinite(a)):
            continue
        scale = max(float(np.max(np.abs(b))), 1e-300)
        worst = max(worst, float(np.max(np.abs(a - b))) / scale)
    return worst


def _warm(sub: dict) -> None:
    """On a Dask worker: compile the chunk of ``sub`` (a sweep of one chunk)."""
    import warnings as w

    import powerbalance as pb_

    with w.catch_warnings():
        w.simplefilter("ignore")
        pb_.sweep(**{**sub, "gap": sub["gap"][:2], "contact_stiffness": sub["contact_stiffness"][: sub["chunk_size"] // 2]}, progress=False)


def dask_comparison(gaps, stiffnesses) -> dict:
    """The grid's first 32 x 32 scenes on a LocalCluster of 2 worker processes against the local sweep."""
    from dask.distributed import Client, LocalCluster

    sub = dict(scene=REF, gap=gaps[:32], contact_stiffness=stiffnesses[:32], chunk_size=128)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        local = pb.sweep(**sub, progress=False)
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, Client(cluster) as client:
            t = time.perf_counter()
            client.run(_warm, sub)  # every worker compiles the chunk once
            warm_s = time.perf_counter() - t
            remote = pb.sweep(**sub, client=client, progress=False)
    differ = [v for v in local.data_vars if not np.array_equal(local[v].values, remote[v].values, equal_nan=True)]
    out = {
        "scenes": 1024, "workers": 2, "local_scenes_per_s": local.attrs["scenes_per_s"], "dask_scenes_per_s": remote.attrs["scenes_per_s"],
        "speedup": remote.attrs["scenes_per_s"] / local.attrs["scenes_per_s"], "identical": not differ, "differ": differ, "worker_warmup_s": warm_s,
    }
    print(f"dask: 2 workers {out['dask_scenes_per_s']:.1f} scenes/s against local {out['local_scenes_per_s']:.1f}; identical: {not differ} {differ}")
    return out


def agreement_detail(lanes: int = 400, seed: int = 0) -> dict:
    """How far the stored grid sweep (``sweep_reference.nc``) is from ``pb.simulate`` lane by lane,
    on ``lanes`` random scenes of the grid, against how far ``pb.simulate`` itself moves when the
    scene's gap moves by one part in 10¹⁵ (the solve's own sensitivity to round-off)."""
    import xarray as xr

    ds = xr.open_dataset(RESULTS / "sweep_reference.nc", engine="h5netcdf")
    rng = np.random.default_rng(seed)
    shape = ds.total_collision_work.shape
    picks = rng.choice(shape[0] * shape[1], size=lanes, replace=False)
    sweep_vs_simulate, ulp = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pb.ValidityWarning)
        for flat in picks:
            i, j = np.unravel_index(flat, shape)
            g, k = float(ds.gap[i]), float(ds.contact_stiffness[j])
            w = ds.collision_work.isel(gap=i, contact_stiffness=j).values
            a = np.asarray(pb.simulate(REF.replace(gap=g, contact_stiffness=k), width_check=False).collision_work[-1])
            b = np.asarray(pb.simulate(REF.replace(gap=g * (1 + 1e-15), contact_stiffness=k), width_check=False).collision_work[-1])
            scale = max(float(np.max(np.abs(a))), 1e-300)
            sweep_vs_simulate.append(float(np.max(np.abs(w - a))) / scale)
            ulp.append(float(np.max(np.abs(b - a))) / scale)
    d, u = np.array(sweep_vs_simulate), np.array(ulp)
    out = {
        "lanes": lanes, "within_1e-10": int(np.sum(d <= 1e-10)), "identical": int(np.sum(d == 0)), "max": float(d.max()),
        "median": float(np.median(d)), "ulp_gap_within_1e-10": int(np.sum(u <= 1e-10)), "ulp_gap_max": float(u.max()),
        "ulp_gap_median": float(np.median(u)),
    }
    print(f"agreement on {lanes} lanes: {out['identical']} identical, {out['within_1e-10']} within 1e-10, max {out['max']:.2e}; "
          f"simulate at gap(1 + 1e-15): {out['ulp_gap_within_1e-10']} within 1e-10, max {out['ulp_gap_max']:.2e}")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--side", type=int, default=100, help="grid side (default 100: 10^4 scenes)")
    parser.add_argument("--fuzz", type=int, default=300, help="fuzz scenes with n = 5 (default 300)")
    parser.add_argument("--repeats", type=int, default=40)
    parser.add_argument("--chunks", default="32,128,512", help="chunk sizes compared (pilot order)")
    parser.add_argument("--skip-dask", action="store_true")
    parser.add_argument("--only-dask", action="store_true", help="rerun the Dask comparison alone (merged into sweeps.json)")
    parser.add_argument("--only-agreement", action="store_true", help="rerun the lane-by-lane agreement alone (merged into sweeps.json)")
    args = parser.parse_args()
    RESULTS.mkdir(exist_ok=True)
    summary: dict = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, jax {jax.__version__}"}
    rows = []
    gaps = np.linspace(0.005, 0.3, args.side)
    stiffnesses = np.geomspace(10.0, 1e4, args.side)
    if args.only_agreement:
        summary = {**json.loads((RESULTS / "sweeps.json").read_text()), "machine": summary["machine"]}
        summary["agreement"] = agreement_detail()
        (RESULTS / "sweeps.json").write_text(json.dumps(summary, indent=1))
        return
    if args.only_dask:
        summary = {**json.loads((RESULTS / "sweeps.json").read_text()), "machine": summary["machine"]}
        summary["dask"] = dask_comparison(gaps, stiffnesses)
        (RESULTS / "sweeps.json").write_text(json.dumps(summary, indent=1))
        return
    summary["overhead"] = overhead(args.repeats)

    # -- the reference grid ---------------------------------------------------------------------
    scenes = [REF.replace(gap=g, contact_stiffness=k) for g in gaps for k in stiffnesses]
    print(f"reference grid: {len(scenes)} scenes")
    pb.simulate(scenes[0], width_check=False)  # compile
    loop_s, loop_values = loop(scenes, [12.0] * len(scenes))
    loop_rate = len(scenes) / loop_s
    print(f"  loop of pb.simulate: {loop_rate:.1f} scenes/s ({loop_s:.1f} s)")
    grid = {"side": args.side, "scenes": len(scenes), "loop_scenes_per_s": loop_rate, "runs": []}
    best = None
    variants = [(int(c), "pilot") for c in args.chunks.split(",")]
    middle = variants[len(variants) // 2][0]
    variants += [(middle, "given"), (middle, "gap")]
    for chunk, order in variants:
        warm = dict(scene=REF, gap=gaps[:2], contact_stiffness=stiffnesses[: max(1, chunk // 2)], chunk_size=chunk, order="given")
        run = dict(scene=REF, gap=gaps, contact_stiffness=stiffnesses, chunk_size=chunk, order=order)
        compile_s, ds = timed_sweep(f"sweep chunk {chunk}, order {order}", warm, run)
        values = ds.collision_work.values.reshape(len(scenes), -1)
        entry = run_entry(chunk, order, ds, compile_s, loop_rate, agreement(values, loop_values))
        grid["runs"].append(entry)
        rows.append({"set": "reference grid", **entry, "loop_scenes_per_s": loop_rate})
        if best is None or entry["scenes_per_s"] > best[0]["scenes_per_s"]:
            best = (entry, ds)
    summary["reference_grid"] = grid
    pb.plot_sweep(best[1], DOCS / "sweep_reference.png")
    best[1].to_netcdf(RESULTS / "sweep_reference.nc", engine="h5netcdf")
    summary["agreement"] = agreement_detail()

    # -- the fuzz set ---------------------------------------------------------------------------
    cases = []
    seed = 0
    while len(cases) < args.fuzz:
        case = pb.random_case(seed)
        if case.scene.n == 5:
            cases.append(case)
        seed += 1
    fuzz_scenes = [c.scene for c in cases]
    fuzz_t1 = [float(c.t1) for c in cases]
    print(f"fuzz set: {len(cases)} scenes with n = 5 (seeds 0..{seed - 1}), horizons {min(fuzz_t1):.3g}..{max(fuzz_t1):.3g} s")
    loop_s, loop_values = loop(fuzz_scenes, fuzz_t1)
    fuzz_loop_rate = len(cases) / loop_s
    print(f"  loop of pb.simulate: {fuzz_loop_rate:.2f} scenes/s ({loop_s:.1f} s)")
    fuzz = {"scenes": len(cases), "seeds": [0, seed - 1], "loop_scenes_per_s": fuzz_loop_rate, "loop_failures": sum(v is None for v in loop_values), "runs": []}
    for chunk, order in [(32, "pilot"), (32, "given")]:
        warm = dict(scene=fuzz_scenes[:chunk], t1=fuzz_t1[:chunk], chunk_size=chunk, order="given")
        run = dict(scene=fuzz_scenes, t1=fuzz_t1, chunk_size=chunk, order=order)
        compile_s, ds = timed_sweep(f"fuzz sweep chunk {chunk}, order {order}", warm, run)
        values = ds.collision_work.values
        entry = run_entry(chunk, order, ds, compile_s, fuzz_loop_rate, agreement(values, loop_values))
        fuzz["runs"].append(entry)
        rows.append({"set": "fuzz n=5", **entry, "loop_scenes_per_s": fuzz_loop_rate})
    summary["fuzz"] = fuzz

    if not args.skip_dask:
        summary["dask"] = dask_comparison(gaps, stiffnesses)

    (RESULTS / "sweeps.json").write_text(json.dumps(summary, indent=1))
    with open(RESULTS / "sweeps.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    (RESULTS / "sweeps_machine.txt").write_text(summary["machine"] + "\n")


if __name__ == "__main__":
    main()
