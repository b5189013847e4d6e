"""Campaign throughput on 1 and 2 local workers, in one process, and the per-run overhead.

    python benchmarks/campaign_throughput.py [--runs 8] [--duration 10]
    python benchmarks/campaign_throughput.py --law robust --h 1e-3 --runs 200   # a 1 kHz controller

A fixed campaign (paper case 1, ``--law`` (default the proposed law) at ``--h``, ``--runs``
replicates (sim.seed) of ``--duration`` seconds, 1 ms records) runs once per worker count into
a fresh folder. Printed: runs/s for each, the scaling
ratio, the workers' fixed start-up (spawn, import, compile; once per campaign), and the per-run
overhead outside the simulation (IPC, journal and Parquet writes) as a fraction of a run.
It also measures the machine's own ceiling: the same runs in two independent processes,
without crtube's pool, against one process alone (two busy cores are not twice one).
"""

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from crtube.campaigns import parse, run

CAMPAIGN = """
[base]
reference = {{ kind = "sine", offset = [0.2, 0.3], amplitude = 1.0, omega = 2.0 }}
controller = {{ law = "{law}" }}
[base.sim]
duration = {duration}
h = {h}
record_every = 1e-3
[grid]
"sim.seed" = {{ range = [0, {last}, 1] }}
"""


def measure(workers: int, runs: int, duration: float, law: str = "proposed", h: float = 1e-5) -> dict:
    c = parse(__import__("tomllib").loads(CAMPAIGN.format(duration=duration, last=runs - 1, law=law, h=h)))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        out = run(c, Path(tmp) / "out", workers=workers)
        wall = time.perf_counter() - t0
    assert out.exit_code() == 0, out.counts
    sim = out.runs["wall_time"]
    return {"wall": wall, "rate": runs / wall, "sim_mean": sim.mean(), "sim_total": sim.sum()}


SOLO = """
import time
from crtube.controller import paper_case, simulate
sc = paper_case(1).with_overrides(["sim.duration={duration}", 'controller.law="{law}"', "sim.h={h}"])
simulate(sc, duration=0.01)
t0 = time.perf_counter()
for _ in range({runs}):
    simulate(sc)
print(time.perf_counter() - t0)
"""


def ceiling(runs: int, duration: float, law: str, h: float) -> float:
    """Throughput of two independent processes over one, each running ``runs`` runs."""
    code = SOLO.format(duration=duration, runs=runs, law=law, h=h)
    one = float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True) for _ in range(2)]
    both = max(float(p.communicate()[0]) for p in procs)
    return 2 * one / both


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--law", default="proposed")
    ap.add_argument("--h", type=float, default=1e-5)
    args = ap.parse_args()
    kw = {"law": args.law, "h": args.h}
    one = measure(1, args.runs, args.duration, **kw)
    two = measure(2, args.runs, args.duration, **kw)
    for n, m in ((1, one), (2, two)):
        print(f"{n} worker{'s' if n > 1 else ' '}: {m['rate']:.3f} runs/s ({args.runs} runs in {m['wall']:.2f} s; "
              f"a run simulates in {m['sim_mean']:.3f} s)")
    limit = ceiling(max(2, args.runs // 4), args.duration, **kw)
    print(f"scaling 2/1 workers : {two['rate'] / one['rate']:.2f}x "
          f"(this machine's ceiling, two bare processes: {limit:.2f}x)")
    # one worker: campaign wall = start-up + sum over runs of (simulation + overhead outside it)
    startup_and_overhead = one["wall"] - one["sim_total"]
    short = measure(1, 2, args.duration, **kw)
    per_run = (startup_and_overhead - (short["wall"] - short["sim_total"])) / (args.runs - 2)
    startup = startup_and_overhead - per_run * args.runs
    print(f"worker start-up     : {startup:.2f} s per campaign (spawn, import, compile)")
    print(f"per-run overhead    : {per_run * 1e3:.1f} ms = {100 * per_run / one['sim_mean']:.1f} % of a run")


if __name__ == "__main__":
    main()
