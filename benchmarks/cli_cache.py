"""The first answer of ``powerbalance run`` in a fresh process, with and without the persistent
compilation cache.

    python -m benchmarks.cli_cache [--repeats 2]

Each run is a new process (``python -m powerbalance run``, the reference scene, 12 s), timed from
its start to its exit. Without the cache (``--no-cache``) every run traces and compiles; with a
new, empty cache the first run compiles and stores, the next ones load. Also timed: a process
that only imports the package (the floor no cache can lower). Writes
``benchmarks/results/cli_cache.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RESULTS = Path(__file__).parent / "results"


def timed(args: list[str], env: dict) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, *args], env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    env = dict(os.environ)
    out: dict = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"}
    out["import_only_s"] = [timed(["-c", "import powerbalance._cli"], env) for _ in range(args.repeats)]
    out["no_cache_s"] = [timed(["-m", "powerbalance", "run", "--no-cache"], env) for _ in range(args.repeats)]
    with tempfile.TemporaryDirectory() as cache:
        env["POWERBALANCE_CACHE"] = cache
        out["cache_first_s"] = timed(["-m", "powerbalance", "run"], env)
        out["cache_next_s"] = [timed(["-m", "powerbalance", "run"], env) for _ in range(args.repeats)]
        out["cache_bytes"] = sum(p.stat().st_size for p in Path(cache).rglob("*") if p.is_file())
    out["speedup_second_over_first"] = out["cache_first_s"] / min(out["cache_next_s"])
    print(json.dumps(out, indent=1))
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "cli_cache.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
