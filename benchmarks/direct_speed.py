"""The direct simulator's cost: per realisation against N and n, its floor, a lean reference, the
JAX Newmark path it replaced, a convergence table, and 1000 × 60 s from a new process.

    python -m benchmarks.direct_speed [--only cost size convergence cold] [--repeats 3]

Every run draws fixed spectral amplitudes (``amplitudes="fixed"``), the draw of the stored
results (the simulator's default is now a Gaussian process; its draw costs the same FFTs).

- ``cost``: the reference row over 60 s, N = 1, 8, 128, 1000 realisations: wall and CPU time per
  realisation (median of ``--repeats`` after a warm-up; Numba's compile or cache load apart), for
  ``pb.simulate_direct`` (split Newmark, Numba), the lean reference below, and the JAX Newmark
  path (``integrator="newmark"``, 30 fixed-point iterations, the simulator before; N ≤ 128 only,
  it takes 50 ms a realisation), all in this process. The floor: the counted flops of one bare
  step (``FLOPS_PER_STEP``) times the steps, plus 2.5 L log₂ L per real FFT of length L and base,
  at the machine's measured dgemm rate.
- The lean reference: the same step with nothing booked but the works, the ground motion of one
  real inverse FFT per realisation that every base reads shifted by a whole number of steps (the
  delay rounded to the grid), no contact statistics, no saved states. It is what the simulator
  would cost if it kept nothing but the answer.
- ``size``: n = 5, 50, 500 (the reference stiffnesses repeated), N = 64, 60 s.
- ``convergence``: the reference row, 200 realisations of 30 s, the same realisations at every
  step: the split step at dt, dt/2, dt/4 and the JAX Newmark path at dt, dt/2 against the split
  step at dt/8 (ensemble-mean collision work per pair and total, internal work).
- ``cold``: 1000 × 60 s of the reference row in a new Python process, wall time of the call
  (compile or cache load included) with Numba's cache empty and then warm.

Writes ``benchmarks/results/direct_speed.csv``, ``direct_size.csv``, ``direct_convergence.csv``,
``direct_speed.json`` and ``direct_speed_machine.txt``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from numba import njit

import powerbalance as pb
from powerbalance._direct import default_time_step, time_grid
from powerbalance._direct._ground_motion import arrival_delays, band_amplitudes, band_frequencies, realization_rng, record_length
from powerbalance._direct._kernel import implicit_step, predicted_force
from powerbalance._direct._simulate import _split_constants

from .scaling import reference_row

RESULTS = Path(__file__).parent / "results"
T1 = 60.0
# the bare split step (the lean loop below): per oscillator 28 (load, closed-form acceleration,
# update, two works), per contact 16 (predicted penetration and rate, force) + 7 (its work)
FLOPS_PER_STEP = {"oscillator": 28, "contact": 23}


@njit(cache=True, nogil=True)
def _lean_loop(record, shift, mass, stiffness, damping, gap, k_c, c_c, cap, dt, steps):
    """The bare split step (the simulator's own step functions) over one realisation: base r
    reads ``record`` ``shift[r]`` samples late; returns the input, damper and collision work."""
    n = mass.size
    p = n - 1
    u = np.zeros(n)
    v = np.zeros(n)
    a = np.zeros(n)
    fb = np.zeros(n)
    F = np.zeros(p)
    F1 = np.zeros(p)
    d = -gap.copy()
    w_in = w_d = w_c = 0.0
    for r in range(n):
        fb[r] = -mass[r] * record[max(0 - shift[r], 0)]
        a[r] = fb[r] / mass[r]
    for step in range(1, steps + 1):
        for j in range(p):
            F1[j] = predicted_force(u[j] - u[j + 1], v[j] - v[j + 1], a[j] - a[j + 1], gap[j], 0.0, 0.0, dt,
                                    k_c[j], c_c[j], cap[j], True)
        for r in range(n):
            fb1 = -mass[r] * record[max(step - shift[r], 0)]
            load = fb1 - (F1[r] if r < p else 0.0) + (F1[r - 1] if r > 0 else 0.0)
            a1, u1, v1 = implicit_step(mass[r], stiffness[r], damping[r], u[r], v[r], a[r], load, dt)
            w_in += 0.5 * (fb[r] + fb1) * (u1 - u[r])
            w_d += 0.5 * damping[r] * (v[r] + v1) * (u1 - u[r])
            u[r], v[r], a[r], fb[r] = u1, v1, a1, fb1
        for j in range(p):
            d1 = u[j] - u[j + 1] - gap[j]
            w_c += 0.5 * (F[j] + F1[j]) * (d1 - d[j])
            d[j] = d1
            F[j] = F1[j]
    return w_in, w_d, w_c


def lean_ensemble(scene: pb.Scene, t1: float, realizations: int, seed: int = 0):
    """The lean reference (module docstring): (R, 3) works of each realisation."""
    from concurrent.futures import ThreadPoolExecutor

    from scipy import fft

    dt_max = default_time_step(scene)
    dt, steps = time_grid(t1, dt_max, 1)
    shift = np.rint(np.asarray(arrival_delays(scene)) / dt).astype(np.int64)
    length = record_length(steps, dt, float(shift[-1] * dt))
    amplitude = band_amplitudes(scene.psd, scene.band, length, dt)
    keep = np.flatnonzero(amplitude > 0)
    mass, stiffness, damping, gap, k_c, c_c, cap, _, _, _ = _split_constants(scene, dt, "no_tension")

    def one(i):
        c = np.zeros(length // 2 + 1, dtype=complex)
        c[keep] = (0.5 * length) * amplitude[keep] * np.exp(2j * np.pi * realization_rng(seed, i).uniform(size=keep.size))
        record = fft.irfft(c, n=length)
        return _lean_loop(record, shift, mass, stiffness, damping, gap, k_c, c_c, cap, dt, steps)

    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        return np.array(list(pool.map(one, range(realizations))))


def dgemm_rate() -> float:
    """The machine's float64 matrix-multiply rate (flop/s), median of five 1000² products."""
    a = np.random.default_rng(0).standard_normal((1000, 1000))
    a @ a
    times = []
    for _ in range(5):
        tic = time.perf_counter()
        a @ a
        times.append(time.perf_counter() - tic)
    return 2e9 / statistics.median(times)


def floor_per_realisation(scene: pb.Scene, t1: float, rate: float) -> float:
    """Seconds per realisation at ``rate`` flop/s: the bare steps and one real FFT per base."""
    dt, steps = time_grid(t1, default_time_step(scene), 1)
    length = record_length(steps, dt, float(np.max(arrival_delays(scene))))
    per_step = FLOPS_PER_STEP["oscillator"] * scene.n + FLOPS_PER_STEP["contact"] * (scene.n - 1)
    return (per_step * steps + scene.n * 2.5 * length * math.log2(length)) / rate


def _timed(call, repeats: int) -> tuple[float, float]:
    """(wall, CPU) medians of ``repeats`` calls after one warm-up."""
    call()
    walls, cpus = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        call()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return statistics.median(walls), statistics.median(cpus)


def _write_csv(name: str, rows: list[dict]) -> None:
    RESULTS.mkdir(exist_ok=True)
    with open(RESULTS / name, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def cost(repeats: int) -> list[dict]:
    scene = pb.preset("reference")
    rate = dgemm_rate()
    floor = floor_per_realisation(scene, T1, rate)
    rows = []
    for count in (1, 8, 128, 1000):
        project = _timed(lambda: pb.simulate_direct(scene, T1, realizations=count, progress=False, amplitudes="fixed"), repeats)
        lean = _timed(lambda: lean_ensemble(scene, T1, count), repeats)
        newmark = (_timed(lambda: pb.simulate_direct(scene, T1, realizations=count, progress=False, amplitudes="fixed", integrator="newmark"), 1)
                   if count <= 128 else (math.nan, math.nan))
        row = {"realizations": count, "wall_ms": 1e3 * project[0] / count, "cpu_ms": 1e3 * project[1] / count,
               "lean_wall_ms": 1e3 * lean[0] / count, "lean_cpu_ms": 1e3 * lean[1] / count,
               "newmark_wall_ms": 1e3 * newmark[0] / count, "newmark_cpu_ms": 1e3 * newmark[1] / count,
               "floor_ms": 1e3 * floor, "over_lean_cpu": project[1] / lean[1], "over_floor_cpu": project[1] / count / floor,
               "newmark_over_project_cpu": newmark[1] / project[1]}
        print({k: round(v, 4) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
        rows.append(row)
    _write_csv("direct_speed.csv", rows)
    return rows


def size(repeats: int) -> list[dict]:
    rows = []
    for n in (5, 50, 500):
        scene = reference_row(n)
        wall, cpu = _timed(lambda: pb.simulate_direct(scene, T1, realizations=64, progress=False, amplitudes="fixed"), repeats)
        row = {"n": n, "realizations": 64, "wall_ms_per_realization": 1e3 * wall / 64, "cpu_ms_per_realization": 1e3 * cpu / 64,
               "cpu_us_per_oscillator_step": 1e6 * cpu / 64 / n / time_grid(T1, default_time_step(scene), 1)[1]}
        print(row, flush=True)
        rows.append(row)
    _write_csv("direct_size.csv", rows)
    return rows


def convergence() -> list[dict]:
    scene, t1, count = pb.preset("reference"), 30.0, 200
    dt0 = default_time_step(scene)
    ref = pb.simulate_direct(scene, t1, realizations=count, dt=dt0 / 8, progress=False, amplitudes="fixed")
    c_ref, total_ref = np.asarray(ref.collision_work).mean(0), np.asarray(ref.collision_work).sum(-1)
    internal_ref = np.asarray(ref.internal_work).sum(-1).mean()
    rows = []
    for integrator, refine in (("split", 1), ("split", 2), ("split", 4), ("newmark", 1), ("newmark", 2)):
        tic = time.perf_counter()
        d = pb.simulate_direct(scene, t1, realizations=count, dt=dt0 / refine, progress=False, amplitudes="fixed", integrator=integrator)
        c = np.asarray(d.collision_work)
        paired = c.sum(-1) - total_ref
        row = {"integrator": integrator, "dt": d.dt, "refine": refine,
               **{f"pair_{j + 1}_error_pct": 100 * (c.mean(0)[j] / c_ref[j] - 1) for j in range(scene.n - 1)},
               "total_error_pct": 100 * (c.sum(-1).mean() / total_ref.mean() - 1),
               "total_paired_se_pct": 100 * paired.std(ddof=1) / math.sqrt(count) / total_ref.mean(),
               "internal_error_pct": 100 * (np.asarray(d.internal_work).sum(-1).mean() / internal_ref - 1),
               "books": float(np.max(np.abs(d.relative_books_defect))), "seconds": time.perf_counter() - tic}
        print({k: round(v, 4) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
        rows.append(row)
    _write_csv("direct_convergence.csv", rows)
    return rows


COLD = """
import time
tic = time.perf_counter()
import powerbalance as pb
imported = time.perf_counter()
d = pb.simulate_direct(pb.preset("reference"), 60.0, realizations=1000, progress=False, amplitudes="fixed")
done = time.perf_counter()
print(imported - tic, done - imported, d.compile_time)
"""


def cold() -> dict:
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for label in ("empty cache", "warm cache"):
            text = subprocess.run([sys.executable, "-c", COLD], env=env, capture_output=True, text=True, check=True).stdout
            imported, call, compiled = (float(x) for x in text.split())
            out[label] = {"import_s": imported, "call_s": call, "compile_or_load_s": compiled}
            print(label, out[label], flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=["cost", "size", "convergence", "cold"])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    summary = {}
    path = RESULTS / "direct_speed.json"
    if path.exists():
        summary = json.loads(path.read_text())
    if "cost" in args.only:
        summary["cost"] = cost(args.repeats)
        summary["dgemm_gflops"] = dgemm_rate() / 1e9
    if "size" in args.only:
        summary["size"] = size(args.repeats)
    if "convergence" in args.only:
        summary["convergence"] = convergence()
    if "cold" in args.only:
        summary["1000 x 60 s, new process"] = cold()
    RESULTS.mkdir(exist_ok=True)
    path.write_text(json.dumps(summary, indent=1))
    (RESULTS / "direct_speed_machine.txt").write_text(
        f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, numba "
        f"{__import__('numba').__version__}, numpy {np.__version__}\n")


if __name__ == "__main__":
    main()
