"""Campaign throughput on local workers, against the machine's own ceiling measured alongside.

    python benchmarks/campaign_throughput.py [--runs 16] [--duration 10] [--repeat 1]
    python benchmarks/campaign_throughput.py --law robust --h 1e-3 --runs 100   # a 1 kHz controller

A fixed campaign (paper case 1, ``--law`` (default the proposed law) at ``--h``, ``--runs``
replicates (sim.seed) of ``--duration`` seconds, 1 ms records) runs into a fresh folder on 1
and on 2 workers. The baseline, measured in the same invocation just before because this
machine's speed changes by the minute, is the same work without crtube's pool: two bare
processes, each simulating its half of the runs and encoding every record as Parquet, and
nothing else. Printed for each repetition:

- runs/s of the campaign as a user sees it (worker start-up included), and in steady state
  (from its first finished run to its last);
- the ratio of the steady 2-worker rate to the bare baseline: what the pool, the store and
  the coordinator cost (1.0 would be free);
- the per-run costs, each the median over the runs, measured in this process: the loop, the
  rest of ``simulate``, the Parquet encoding, writing the series and its SHA-256 (a worker's
  part), the outcome's trip through a pipe (as it is now, and as it was with the record inside
  it), and the coordinator's part: the journal entry and its share of the file system's sync
  (one per batch of runs: the mean, not the median).
"""

import argparse
import io
import multiprocessing as mp
import os
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

from crtube.campaigns import identity, parse, run
from crtube.campaigns.store import Store, flatten
from crtube.campaigns.task import Task, run_task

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

# One bare process: the runs' simulations and Parquet encodings, timed after a warm-up run.
BARE = """
import sys, time, tomllib
from crtube.campaigns import identity, parse
from crtube.campaigns.task import Task, run_task
c = parse(tomllib.loads(sys.argv[2]))
tasks = [Task(r.index, identity.run_id(r.scenario), r.scenario, True) for r in c.runs]
run_task(tasks[0])
t0 = time.perf_counter()
for t in tasks[int(sys.argv[1])::2]:
    run_task(t)
print(time.perf_counter() - t0)
"""


def campaign(runs: int, duration: float, law: str, h: float):
    return parse(tomllib.loads(CAMPAIGN.format(duration=duration, last=runs - 1, law=law, h=h)))


def measure(workers: int, runs: int, duration: float, law: str, h: float) -> dict:
    """The campaign on ``workers`` processes: runs/s overall and from its first finished run to its last."""
    c = campaign(runs, duration, law, h)
    finished: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        out = run(c, Path(tmp) / "out", workers=workers, progress=lambda *_: finished.append(time.perf_counter()))
        wall = time.perf_counter() - t0
    assert out.exit_code() == 0, out.counts
    return {"rate": runs / wall, "steady": (runs - 1) / (finished[-1] - finished[0]), "wall": wall}


def bare(runs: int, duration: float, law: str, h: float) -> float:
    """runs/s of two bare processes running the same work, each its half."""
    text = CAMPAIGN.format(duration=duration, last=runs - 1, law=law, h=h)
    procs = [subprocess.Popen([sys.executable, "-c", BARE, str(i), text], stdout=subprocess.PIPE, text=True)
             for i in range(2)]
    return runs / max(float(p.communicate()[0]) for p in procs)


def _echo(conn) -> None:
    """In a child process: acknowledge every message received, until None."""
    while conn.recv() is not None:
        conn.send(b"")


class Pipe:
    """A worker's pipe to the coordinator: what carrying one message costs, both ends' pickling
    included, as one round trip minus that of an empty message."""

    def __init__(self):
        self.conn, child = mp.get_context("spawn").Pipe()
        self.proc = mp.get_context("spawn").Process(target=_echo, args=(child,), daemon=True)
        self.proc.start()
        self.empty = statistics.median(self._trip(b"") for _ in range(50))

    def _trip(self, message) -> float:
        t0 = time.perf_counter()
        self.conn.send(message)
        self.conn.recv()
        return time.perf_counter() - t0

    def cost(self, message) -> float:
        return self._trip(message) - self.empty

    def close(self) -> None:
        self.conn.send(None)
        self.proc.join()


def breakdown(runs: int, duration: float, law: str, h: float) -> dict[str, float]:
    """Median seconds per run of each piece of a campaign run, measured one after the other here."""
    from crtube.controller import engine
    from crtube.controller.simulate import run as simulate_prepared
    c = campaign(runs, duration, law, h)
    tasks = [Task(r.index, identity.run_id(r.scenario), r.scenario, True) for r in c.runs]
    run_task(tasks[0])
    pieces: dict[str, list[float]] = {k: [] for k in (
        "loop", "rest of simulate", "Parquet encoding", "series write + SHA-256 (worker)",
        "pipe: outcome with series size and hash", "pipe: outcome with the record (before)",
        "journal entry + its share of a syncfs")}
    pipe = Pipe()
    with tempfile.TemporaryDirectory() as tmp:
        store = Store(Path(tmp))
        store.create("", {"name": "benchmark"})
        for t in tasks:
            t0 = time.perf_counter()
            result = simulate_prepared(engine.Prepared(t.scenario, identity.noise_seed(t.run_id)), "fast")
            t1 = time.perf_counter()
            buf = io.BytesIO()
            result.to_parquet(buf)
            data = buf.getvalue()
            t2 = time.perf_counter()
            series = store.write_series(t.run_id, data)
            t3 = time.perf_counter()
            outcome = {"run_id": t.run_id, "status": str(result.status), "message": result.message,
                       "metrics": result.metrics(), "pid": os.getpid(), "wall_time": t2 - t0}
            pieces["pipe: outcome with series size and hash"].append(pipe.cost({**outcome, "series": series}))
            pieces["pipe: outcome with the record (before)"].append(pipe.cost({**outcome, "timeseries": data}))
            row = {"run_id": t.run_id, "status": outcome["status"], **outcome["metrics"]}
            flatten("", identity.scenario_key(t.scenario), row)  # a journal entry carries the scenario
            t4 = time.perf_counter()
            store.record(row, series)
            t5 = time.perf_counter()
            loop = result.metrics()["wall_time"]
            for k, v in (("loop", loop), ("rest of simulate", t1 - t0 - loop), ("Parquet encoding", t2 - t1),
                         ("series write + SHA-256 (worker)", t3 - t2), ("journal entry + its share of a syncfs", t5 - t4)):
                pieces[k].append(v)
    pipe.close()
    # a sync comes once per batch of runs: its cost per run is the mean
    return {k: (statistics.fmean if "syncfs" in k else statistics.median)(v) for k, v in pieces.items()}


def load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--law", default="proposed")
    ap.add_argument("--h", type=float, default=1e-5)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    kw = {"runs": args.runs, "duration": args.duration, "law": args.law, "h": args.h}
    measure(2, 2, args.duration, args.law, args.h)  # a fresh build compiles its loop once: not counted
    for i in range(args.repeat):
        print(f"-- repetition {i + 1} of {args.repeat} ({load()})")
        ceiling = bare(**kw)
        one = measure(1, **kw)
        two = measure(2, **kw)
        print(f"bare, 2 processes   : {ceiling:7.2f} runs/s (the baseline: simulate and encode, no pool)")
        for n, m in ((1, one), (2, two)):
            print(f"{n} worker{'s' if n > 1 else ' '}           : {m['rate']:7.2f} runs/s overall "
                  f"({args.runs} runs in {m['wall']:.2f} s), {m['steady']:7.2f} runs/s steady")
        print(f"2 workers / bare    : {two['steady'] / ceiling:.2f}x steady, {two['rate'] / ceiling:.2f}x overall; "
              f"2/1 workers {two['steady'] / one['steady']:.2f}x steady")
    print(f"-- per run, median of {args.runs} (one process, one run after the other; {load()})")
    pieces = breakdown(**kw)
    for k, v in pieces.items():
        print(f"{k:40s}: {v * 1e3:6.2f} ms")
    worker = sum(pieces[k] for k in ("loop", "rest of simulate", "Parquet encoding",
                                     "series write + SHA-256 (worker)"))
    coordinator = pieces["pipe: outcome with series size and hash"] + pieces["journal entry + its share of a syncfs"]
    print(f"{'a worker, per run':40s}: {worker * 1e3:6.2f} ms ({100 * (1 - pieces['loop'] / worker):.0f} % outside "
          f"the loop): 2 workers at most {2 / worker:.1f} runs/s")
    print(f"{'the coordinator, per run (mostly waiting)':40s}: {coordinator * 1e3:6.2f} ms, while the workers run on")

if __name__ == "__main__":
    main()
