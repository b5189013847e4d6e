"""Start-up: what a new process pays before its first control step, with and without the
compiled-code cache.

    python benchmarks/startup.py [--repeat 3]

Prints the wall time of `crtube simulate --case paper1 --set sim.duration=0.01` in a fresh
process with an empty cache (it compiles) and again with that cache (it loads), a campaign
worker's start-up (spawn, import, checksums, first 0.01 s run) both ways, and each as a ratio
to the same machine's bare `python -c "import numba, fmpy"` measured in this run (the machines
are noisy: compare ratios).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CRTUBE = str(Path(sys.executable).parent / "crtube")


def wall(cmd: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    return time.perf_counter() - t0


def worker_startup(env: dict) -> float:
    """Spawn one campaign worker, run one 0.01 s run, until its outcome is back."""
    code = ("import time, os; t0 = time.perf_counter()\n"
            "from crtube.campaigns import executor, identity\n"
            "from crtube.campaigns.task import Task\n"
            "from crtube.controller import paper_case\n"
            "sc = paper_case(1).with_overrides(['sim.duration=0.01'])\n"
            "out = list(executor.LocalExecutor(workers=1).run([Task(0, identity.run_id(sc), sc, False)]))\n"
            "assert out[0].status == 'ok', out\n"
            "print(time.perf_counter() - t0)")
    res = subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True)
    return float(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rows: dict[str, list[float]] = {k: [] for k in ("python -c 'import numba, fmpy'", "simulate, empty cache",
                                                    "simulate, cached", "worker, empty cache", "worker, cached")}
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as cache:
            env = {**os.environ, "CRTUBE_CACHE_DIR": cache}
            rows["python -c 'import numba, fmpy'"].append(wall([sys.executable, "-c", "import numba, fmpy"], env))
            sim = [CRTUBE, "simulate", "--case", "paper1", "--set", "sim.duration=0.01"]
            rows["simulate, empty cache"].append(wall(sim, env))
            rows["simulate, cached"].append(wall(sim, env))
        with tempfile.TemporaryDirectory() as cache:
            env = {**os.environ, "CRTUBE_CACHE_DIR": cache}
            rows["worker, empty cache"].append(worker_startup(env))
            rows["worker, cached"].append(worker_startup(env))
    base = statistics.median(rows["python -c 'import numba, fmpy'"])
    for name, values in rows.items():
        m = statistics.median(values)
        print(f"{name:32s} median {m:6.2f} s  (min {min(values):5.2f}, max {max(values):5.2f})  {m / base:5.1f}x")


if __name__ == "__main__":
    main()
