"""Benchmark: the first ``crossdomain demo`` (empty numba cache) and a later one, as a user runs them.

    python benchmarks/demo_first_run.py [--small]

Runs ``crossdomain demo --no-progress --out DIR`` twice in fresh processes: first with
``NUMBA_CACHE_DIR`` pointing at a new empty folder (every kernel compiles), then again with that
folder filled (every kernel loads). Prints, per run, the wall-clock seconds, the CPU seconds of
the demo and its warm-up child (user + sys, from ``RUSAGE_CHILDREN``), CPU / cores (the wall a
perfectly parallel run could reach) and the demo's own stage timings; then the checks of issue 13:
the first run within 60 s on 2 cores and no slower later run than the first. Wall-clock figures
need an otherwise idle machine; the CPU figures hold on a loaded one.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: The issue's target for the first demo on 2 cores (seconds, wall clock).
FIRST_RUN_TARGET_S = 60.0


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_demo(cache: Path, out: Path, small: bool) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    cmd = [sys.executable, "-c", "import sys; from crossdomain.cli.main import main; sys.exit(main())",
           "demo", "--no-progress", "--out", str(out)] + (["--small"] if small else [])
    cpu0, t0 = _children_cpu(), time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
    stages = json.loads((out / "run.json").read_text()).get("timings_s", {})
    return {"wall_s": wall, "cpu_s": cpu, "stages": stages}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", action="store_true",
                    help="the reduced demo (a quick look; the target is for the full one)")
    args = ap.parse_args()
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    work = Path(tempfile.mkdtemp(prefix="crossdomain-demo-bench-"))
    try:
        cache = work / "numba"
        cache.mkdir()
        results = {"first (empty cache)": run_demo(cache, work / "first", args.small),
                   "later (cache filled)": run_demo(cache, work / "later", args.small)}
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"crossdomain demo{' --small' if args.small else ''} on {cores} cores")
    for name, r in results.items():
        stages = ", ".join(f"{k} {v:.1f}" for k, v in r["stages"].items())
        print(f"  {name:22s} wall {r['wall_s']:6.1f} s   CPU {r['cpu_s']:6.1f} s   CPU / {cores} cores "
              f"{r['cpu_s'] / cores:5.1f} s   stages (wall s): {stages}")
    first, later = results["first (empty cache)"], results["later (cache filled)"]
    print(f"  first / target {FIRST_RUN_TARGET_S:.0f} s: {first['wall_s'] / FIRST_RUN_TARGET_S:.2f}")
    print(f"  compile CPU (first - later): {first['cpu_s'] - later['cpu_s']:.1f} s")
    if not args.small:
        print(f"check: first run within {FIRST_RUN_TARGET_S:.0f} s wall on {cores} cores: "
              f"{first['wall_s'] <= FIRST_RUN_TARGET_S}")
    print(f"check: later run faster than the first: {later['wall_s'] < first['wall_s']}")


if __name__ == "__main__":
    main()
