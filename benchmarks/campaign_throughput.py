"""Campaign throughput on local workers, against the machine's own ceilings measured alongside.

    python benchmarks/campaign_throughput.py [--runs 16] [--duration 10] [--repeat 1]
    python benchmarks/campaign_throughput.py --law robust --h 1e-3 --runs 100   # a 1 kHz controller

A fixed campaign (paper case 1, ``--law`` (default the proposed law) at ``--h``, ``--runs``
replicates (sim.seed) of ``--duration`` seconds, 1 ms records) runs into a fresh folder on 1
and on 2 workers. Two ceilings are measured in the same repetition, because this machine's
speed changes by the minute:

- bare: the same work without crtube's pool: two bare processes, each simulating its half of
  the runs and encoding every record as Parquet, and nothing else;
- loop only: runs/s if a worker did nothing but the compiled loop (1 / the median loop time,
  times the workers), from the per-run costs below.

Printed for each repetition:

- runs/s of the campaign as a user sees it (worker start-up included), and in steady state
  (from its first finished run to its last), beside the ceilings;
- the per-run costs, each the median over the runs, measured in this process one run after
  the other: the loop, the rest of ``simulate``, the Parquet encoding (and, alternating with
  it on the same record, the encoding crtube used before: snappy, statistics on every column,
  a pandas Series per column), writing the series and its SHA-256 (a worker's part; and,
  alternating with it, as crtube wrote it before: in one write()), the
  outcome's trip through a pipe, and the coordinator's part: the journal entry, and the waits
  for a sync when the disk falls behind (the mean, not the median: they come now and then);
- what a run costs outside the loop, as a multiple of the loop.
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

import pyarrow as pa
import pyarrow.parquet as pq
from crtube.campaigns import identity, parse, run
from crtube.campaigns.store import Store, flatten
from crtube.campaigns.task import RunOutcome, Task, run_task
from crtube.fmu.checksum import sha256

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


def encode_before(result, metadata) -> bytes:
    """The record as crtube encoded it before (snappy, statistics on every column, a Series per
    column), for the comparison in the same process."""
    table = pa.table({c: result.series[c].to_numpy() for c in result.series.columns})
    buf = io.BytesIO()
    pq.write_table(table.replace_schema_metadata(metadata), buf, use_dictionary=False)
    return buf.getvalue()


def write_before(path: Path, data) -> str:
    """The series written as crtube wrote it before: in one write() (hashed as today)."""
    with open(path, "wb") as f:
        f.write(data)
    return sha256(data)


PIECES = ("loop", "rest of simulate", "Parquet encoding", "series write + SHA-256 (worker)",
          "pipe: outcome with series size and hash", "journal entry (+ waiting for a sync)")
WORKER = PIECES[:4]
BEFORE = "Parquet encoding as before"
BEFORE_WRITE = "series write + SHA-256 as before"


def breakdown(runs: int, duration: float, law: str, h: float) -> dict[str, float]:
    """Median seconds per run of each piece of a campaign run, measured one after the other here."""
    from crtube.controller import engine
    from crtube.controller.simulate import run as simulate_prepared
    c = campaign(runs, duration, law, h)
    tasks = [Task(r.index, identity.run_id(r.scenario), r.scenario, True) for r in c.runs]
    run_task(tasks[0])
    pieces: dict[str, list[float]] = {k: [] for k in (*PIECES, BEFORE, BEFORE_WRITE)}
    pipe = Pipe()
    with tempfile.TemporaryDirectory() as tmp:
        store = Store(Path(tmp))
        store.create("", {"name": "benchmark"})
        for t in tasks:
            t0 = time.perf_counter()
            result = simulate_prepared(engine.Prepared(t.scenario, identity.noise_seed(t.run_id)), "fast")
            t1 = time.perf_counter()
            data = result.parquet_bytes()
            t2 = time.perf_counter()
            series = store.write_series(t.run_id, data)
            t3 = time.perf_counter()
            metadata = result._table().schema.metadata
            t_before = time.perf_counter()
            encode_before(result, metadata)
            before = time.perf_counter() - t_before
            t_before = time.perf_counter()
            write_before(Path(tmp) / f"{t.run_id}.parquet", data)
            before_write = time.perf_counter() - t_before
            outcome = RunOutcome(t.run_id, t.index, result.status, result.message, result.metrics(), t2 - t0,
                                 os.getpid(), identity.fmu_checksum(), identity.code_checksum(), None,
                                 result.law_path, series)
            pieces["pipe: outcome with series size and hash"].append(pipe.cost(outcome))
            row = {"run_id": t.run_id, "status": str(outcome.status), **outcome.metrics}
            flatten("", identity.scenario_key(t.scenario), row)  # a journal entry carries the scenario
            t4 = time.perf_counter()
            store.record(row, series)
            t5 = time.perf_counter()
            loop = result.metrics()["wall_time"]
            for k, v in (("loop", loop), ("rest of simulate", t1 - t0 - loop), ("Parquet encoding", t2 - t1),
                         (BEFORE, before), ("series write + SHA-256 (worker)", t3 - t2),
                         (BEFORE_WRITE, before_write),
                         ("journal entry (+ waiting for a sync)", t5 - t4)):
                pieces[k].append(v)
        store.sync()
    pipe.close()
    # a wait for a sync comes now and then: its cost per run is the mean
    return {k: (statistics.fmean if "sync" in k else statistics.median)(v) for k, v in pieces.items()}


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
        pieces = breakdown(**kw)
        loop_only = 1 / pieces["loop"]
        print(f"loop only, 2 workers: {2 * loop_only:7.2f} runs/s (1 worker {loop_only:.2f}: a worker that did "
              "nothing but the loop)")
        print(f"bare, 2 processes   : {ceiling:7.2f} runs/s (simulate and encode, no pool)")
        for n, m in ((1, one), (2, two)):
            print(f"{n} worker{'s' if n > 1 else ' '}           : {m['rate']:7.2f} runs/s overall "
                  f"({args.runs} runs in {m['wall']:.2f} s), {m['steady']:7.2f} runs/s steady "
                  f"({m['steady'] / (n * loop_only):.2f}x loop only)")
        print(f"2 workers / bare    : {two['steady'] / ceiling:.2f}x steady, {two['rate'] / ceiling:.2f}x overall; "
              f"2/1 workers {two['steady'] / one['steady']:.2f}x steady")
        print(f"-- per run, median of {args.runs} (one process, one run after the other; {load()})")
        for k in (*PIECES[:3], BEFORE, PIECES[3], BEFORE_WRITE, *PIECES[4:]):
            print(f"{k:40s}: {pieces[k] * 1e3:6.2f} ms")
        worker = sum(pieces[k] for k in WORKER)
        outside = worker - pieces["loop"] + pieces["journal entry (+ waiting for a sync)"]
        print(f"{'a worker, per run':40s}: {worker * 1e3:6.2f} ms: 2 workers at most {2 / worker:.1f} runs/s")
        print(f"{'outside the loop (worker + journal)':40s}: {outside * 1e3:6.2f} ms = "
              f"{outside / pieces['loop']:.2f}x the loop")


if __name__ == "__main__":
    main()
