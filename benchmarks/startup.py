"""A new user's first answers: each command in a new process, cold (empty compilation cache) and
warm (the cache the cold run left: JAX's compiled programs and, in its ``programs/``, the
command line's exported traced solves, ``powerbalance._analysis._exported``), split into import, tracing, XLA compilation (or loading from
the cache) and the rest (running, printing), against the trivial jitted JAX program and
``import jax`` measured in the same run.

    python -m benchmarks.startup [--repeats 3] [--out benchmarks/results/startup.json]

The split comes from JAX's own monitoring events, recorded inside the process
(``jax.monitoring``: jaxpr tracing, lowering to MLIR, backend compilation, cache loads);
``import`` is ``import powerbalance`` (or ``import jax`` for the baselines: the public names are
imported at first use, so what a command needs beyond them, diffrax, SciPy, Numba, is in "the
rest" with the run and the printing); ``total`` is the process's wall time seen from outside,
interpreter start included. JAX reports the tracing of a program nested in another inside the
outer one's, so where much is nested "the rest" can come out a little below zero (moments, cold).
Each configuration's median
over ``--repeats`` runs, cold runs each in a new cache directory. Numba's cache (the direct
simulator of ``validate``) follows the JAX cache: empty when cold, warm when warm.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

COMMANDS = {
    "run": ["run"],
    "run --model moments": ["run", "--model", "moments"],
    "sensitivity": ["sensitivity"],
    "validate --realizations 8": ["validate", "--realizations", "8"],
    "sweep --vary gap=0.01:0.2:16": ["sweep", "--vary", "gap=0.01:0.2:16"],
    "separation": ["separation"],
    "steady": ["steady"],
}

# Run inside the measured process: the split of its time, as JSON on the last line of stdout.
_PROBE = r"""
import json, sys, time
t0 = time.perf_counter()
spent = {"trace": 0.0, "lower": 0.0, "compile": 0.0, "cache_load": 0.0}
def listener(event, duration, **kwargs):
    if event.endswith("jaxpr_trace_duration"):
        spent["trace"] += duration
    elif event.endswith("jaxpr_to_mlir_module_duration"):
        spent["lower"] += duration
    elif event.endswith("backend_compile_duration"):  # includes a cache hit's retrieval
        spent["compile"] += duration
    elif event.endswith("cache_retrieval_time_sec"):
        spent["cache_load"] += duration
mode = sys.argv[1]
if mode == "import-jax":
    import jax
    spent["import"] = time.perf_counter() - t0
elif mode == "trivial":
    import jax
    spent["import"] = time.perf_counter() - t0
    jax.monitoring.register_event_duration_secs_listener(listener)
    jax.jit(lambda x: x + 1)(1.0).block_until_ready()
elif mode == "second-solve":
    import statistics
    import powerbalance as pb
    spent["import"] = time.perf_counter() - t0
    scene = pb.preset("reference")
    pb.simulate(scene, 12.0)
    times = []
    for k in range(21):
        start = time.perf_counter()
        pb.simulate(scene.replace(gap=0.05 + 0.005 * k), 12.0).collision_work.block_until_ready()
        times.append(time.perf_counter() - start)
    spent["second_solve"] = statistics.median(times)
elif mode in ("sweep-128", "loop-128"):
    import numpy as np
    import powerbalance as pb
    spent["import"] = time.perf_counter() - t0
    scene, gaps = pb.preset("reference"), np.linspace(0.01, 0.3, 128)
    if mode == "sweep-128":
        work = pb.sweep(scene, 12.0, gap=gaps, progress=False).collision_work.values
    else:
        work = np.stack([np.asarray(pb.simulate(scene.replace(gap=g), 12.0, n_save=2).collision_work[-1]) for g in gaps])
    spent["work_checksum"] = float(np.sum(work))
else:
    import jax
    jax.monitoring.register_event_duration_secs_listener(listener)
    import powerbalance
    spent["import"] = time.perf_counter() - t0
    import contextlib, io
    from powerbalance._cli import main
    with contextlib.redirect_stdout(io.StringIO()):
        code = main(sys.argv[2:])
    if code != 0:
        raise SystemExit(f"exit {code}")
spent["inside"] = time.perf_counter() - t0
spent["compile"] -= spent["cache_load"]
print(json.dumps(spent))
"""


def _one(mode: str, argv: list[str], cache: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("POWERBALANCE_CACHE", "NUMBA_CACHE_DIR", "EQX_ON_ERROR")}
    if cache is None:
        env["POWERBALANCE_CACHE"] = "off"
    else:
        env["POWERBALANCE_CACHE"] = os.path.join(cache, "jax")
        env["NUMBA_CACHE_DIR"] = os.path.join(cache, "numba")
    start = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", _PROBE, mode, *argv], capture_output=True, text=True, env=env)
    total = time.perf_counter() - start
    if out.returncode != 0:
        raise RuntimeError(f"{mode} {' '.join(argv)}: {out.stderr.strip()[-400:]}")
    spent = json.loads(out.stdout.strip().splitlines()[-1])
    spent["total"] = total
    spent["rest"] = spent["inside"] - spent["import"] - spent["trace"] - spent["lower"] - spent["compile"] - spent["cache_load"]
    return spent


def _median(runs: list[dict]) -> dict:
    return {k: statistics.median(r[k] for r in runs) for k in runs[0]}


def measure(repeats: int) -> dict:
    rows = {}
    rows["import jax"] = {"cold": _median([_one("import-jax", [], None) for _ in range(repeats)])}
    rows["trivial jitted program"] = {"cold": _median([_one("trivial", [], None) for _ in range(repeats)])}
    for name, argv in COMMANDS.items():
        cold, warm = [], []
        for _ in range(repeats):
            cache = tempfile.mkdtemp(prefix="pb-startup-")
            try:
                cold.append(_one("command", argv, cache))
                warm.append(_one("command", argv, cache))
            finally:
                shutil.rmtree(cache, ignore_errors=True)
        rows[name] = {"cold": _median(cold), "warm": _median(warm)}
        print(f"{name}: cold {rows[name]['cold']['total']:.2f} s, warm {rows[name]['warm']['total']:.2f} s", file=sys.stderr)
    second = _median([_one("second-solve", [], None) for _ in range(repeats)])["second_solve"]
    base = rows["trivial jitted program"]["cold"]["total"]
    for name, row in rows.items():
        if name == "second solve":
            continue
        for kind in list(row):
            row[kind]["ratio_to_trivial"] = row[kind]["total"] / base
    rows["second solve"] = second
    return rows


def first_sweep(repeats: int) -> dict:
    """The first pb.sweep of 128 gaps of the reference against a loop of pb.simulate over the same
    gaps, each in a new process with no compilation cache, compile included; the two must give
    the same collision work."""
    out = {}
    for mode in ("sweep-128", "loop-128"):
        out[mode] = _median([_one(mode, [], None) for _ in range(repeats)])
        print(f"{mode}: {out[mode]['total']:.2f} s", file=sys.stderr)
    assert abs(out["sweep-128"]["work_checksum"] - out["loop-128"]["work_checksum"]) <= 1e-10 * abs(out["loop-128"]["work_checksum"])
    out["ratio_loop_to_sweep"] = out["loop-128"]["total"] / out["sweep-128"]["total"]
    return out


def table(rows: dict) -> str:
    lines = ["| command | cache | total (s) | × trivial | import | trace + lower | compile | cache load | the rest: imports on first use, run, print |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, row in rows.items():
        if name == "second solve":
            continue
        for kind, r in row.items():
            label = "—" if name in ("import jax", "trivial jitted program") else kind
            lines.append(f"| `{name}` | {label} | {r['total']:.2f} | {r['ratio_to_trivial']:.2f} | {r['import']:.2f} | "
                         f"{r['trace'] + r['lower']:.2f} | {r['compile']:.2f} | {r['cache_load']:.2f} | {r['rest']:.2f} |")
    lines.append(f"\nA second `pb.simulate` of the reference (another gap) in the same process: {1e3 * rows['second solve']:.1f} ms (median of 21).")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "startup.json"))
    parser.add_argument("--part", choices=["all", "commands", "first-sweep"], default="all",
                        help="measure only the commands or only the first sweep against the loop (merged into --out)")
    args = parser.parse_args()
    previous = {}
    if args.part != "all" and os.path.exists(args.out):
        with open(args.out) as f:
            previous = json.load(f)
    rows = measure(args.repeats) if args.part != "first-sweep" else previous["rows"]
    sweep_vs_loop = first_sweep(args.repeats) if args.part != "commands" else previous.get("first_sweep")
    import jax

    result = {
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count(), "python": platform.python_version(), "jax": jax.__version__},
        "repeats": args.repeats,
        "date": time.strftime("%Y-%m-%d"),
        "rows": rows,
        "first_sweep": sweep_vs_loop,
    }
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    md = os.path.splitext(args.out)[0] + ".md"
    text = table(rows)
    if sweep_vs_loop:
        text += (f"\nThe first `pb.sweep` of 128 gaps (new process, no cache, compile included): "
                 f"{sweep_vs_loop['sweep-128']['total']:.2f} s; a loop of `pb.simulate` over the same gaps: "
                 f"{sweep_vs_loop['loop-128']['total']:.2f} s ({sweep_vs_loop['ratio_loop_to_sweep']:.2f}× the sweep).")
    with open(md, "w") as f:
        f.write(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
