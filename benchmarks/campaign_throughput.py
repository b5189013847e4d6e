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
- the per-run costs, each the median over the runs of its wall time [and its CPU time: on a
  loaded machine the wall time of a long piece is inflated more than that of a short one],
  measured in this process one run after the other: the loop (engine.loop itself), the rest
  of ``simulate``, the Parquet encoding and writing the series with its SHA-256 (a worker's
  part), and, alternating with them on the same record, what crtube did before (the record
  as a pandas data frame, pyarrow's writer, the file written from memory and then hashed); the
  outcome's trip through a pipe, and the coordinator's part: the journal entry, and the waits
  for a sync when the disk falls behind (the mean, not the median: they come now and then);
- what a run costs outside the loop, as a multiple of the loop, by wall and by CPU time, and
  the same with what crtube did before in place of the encoding and the write.
"""

import argparse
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
from crtube.campaigns.store import WRITE_PIECE, Store, flatten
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


def encode_before(frame, metadata) -> bytes:
    """The record as crtube encoded it before, for the comparison in the same process: pyarrow's
    writer (snappy, statistics for t) on the frame's columns."""
    schema = pa.schema([pa.field(c, pa.float64(), nullable=False) for c in frame.columns])
    table = pa.table([frame[c].to_numpy() for c in frame.columns], schema=schema)
    buf = pa.BufferOutputStream()
    pq.write_table(table.replace_schema_metadata(metadata), buf, use_dictionary=False, compression="snappy",
                   write_statistics=["t"], write_batch_size=1 << 16)
    return buf.getvalue()


def write_before(path: Path, data) -> str:
    """The series written as crtube wrote it before: the whole file in memory, written in
    pieces, then hashed."""
    view = memoryview(data).cast("B")
    with open(path, "wb") as f:
        f.writelines(view[at:at + WRITE_PIECE] for at in range(0, len(view), WRITE_PIECE))
    return sha256(data)


PIECES = ("loop", "rest of simulate", "Parquet encoding", "series write + SHA-256 (worker)",
          "pipe: outcome with series size and hash", "journal entry (+ waiting for a sync)")
WORKER = PIECES[:4]
BEFORE_FRAME = "the record as a data frame (as before)"
BEFORE = "Parquet encoding by pyarrow (as before)"
BEFORE_WRITE = "write, then SHA-256 (as before)"


class _Clock:
    """Wall and CPU time since the last call."""

    def __init__(self):
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def __call__(self) -> tuple[float, float]:
        wall, cpu = time.perf_counter(), time.process_time()
        lap = (wall - self.wall, cpu - self.cpu)
        self.wall, self.cpu = wall, cpu
        return lap


def breakdown(runs: int, duration: float, law: str, h: float) -> dict[str, tuple[float, float]]:
    """Per run, the median (wall, CPU) seconds of each piece of a campaign run, measured one
    after the other here. The loop is engine.loop itself: what ``simulate`` does before and
    after it counts as the rest of simulate."""
    from crtube.controller import engine
    from crtube.controller.simulate import run as simulate_prepared
    c = campaign(runs, duration, law, h)
    tasks = [Task(r.index, identity.run_id(r.scenario), r.scenario, True) for r in c.runs]
    run_task(tasks[0])
    pieces: dict[str, list[tuple[float, float]]] = {k: [] for k in (*PIECES, BEFORE_FRAME, BEFORE, BEFORE_WRITE)}
    pipe = Pipe()
    loop = engine.loop
    laps: list[tuple[float, float]] = []

    def timed_loop(*args):
        clock = _Clock()
        try:
            return loop(*args)
        finally:
            laps.append(clock())

    engine.loop = timed_loop
    try:
        with tempfile.TemporaryDirectory() as tmp:
            store = Store(Path(tmp))
            store.create("", {"name": "benchmark"})
            for t in tasks:
                clock = _Clock()
                result = simulate_prepared(engine.Prepared(t.scenario), "fast")
                simulated = clock()
                data = result.parquet_pieces()
                encoded = clock()
                series = store.write_series(t.run_id, data)
                written = clock()
                metadata = pq.read_schema(pa.BufferReader(b"".join(data))).metadata
                clock()
                frame = result.series
                framed = clock()
                before = encode_before(frame, metadata)
                encoded_before = clock()
                write_before(Path(tmp) / f"{t.run_id}.parquet", before)
                written_before = clock()
                outcome = RunOutcome(t.run_id, t.index, result.status, result.message, result.metrics(),
                                     simulated[0] + encoded[0], os.getpid(), identity.fmu_checksum(),
                                     identity.code_checksum(), None, result.law_path, series)
                pieces["pipe: outcome with series size and hash"].append((pipe.cost(outcome), float("nan")))
                row = {"run_id": t.run_id, "status": str(outcome.status), **outcome.metrics}
                flatten("", identity.scenario_key(t.scenario), row)  # a journal entry carries the scenario
                clock()
                store.record(row, series)
                journaled = clock()
                rest = (simulated[0] - laps[-1][0], simulated[1] - laps[-1][1])
                for k, v in (("loop", laps[-1]), ("rest of simulate", rest), ("Parquet encoding", encoded),
                             (BEFORE_FRAME, framed), (BEFORE, encoded_before),
                             ("series write + SHA-256 (worker)", written), (BEFORE_WRITE, written_before),
                             ("journal entry (+ waiting for a sync)", journaled)):
                    pieces[k].append(v)
            store.sync()
    finally:
        engine.loop = loop
    pipe.close()
    # a wait for a sync comes now and then: its cost per run is the mean
    return {k: tuple((statistics.fmean if "sync" in k else statistics.median)(x[i] for x in v) for i in (0, 1))
            for k, v in pieces.items()}  # type: ignore[misc]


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
        loop_only = 1 / pieces["loop"][0]
        print(f"loop only, 2 workers: {2 * loop_only:7.2f} runs/s (1 worker {loop_only:.2f}: a worker that did "
              "nothing but the loop)")
        print(f"bare, 2 processes   : {ceiling:7.2f} runs/s (simulate and encode, no pool)")
        for n, m in ((1, one), (2, two)):
            print(f"{n} worker{'s' if n > 1 else ' '}           : {m['rate']:7.2f} runs/s overall "
                  f"({args.runs} runs in {m['wall']:.2f} s), {m['steady']:7.2f} runs/s steady "
                  f"({m['steady'] / (n * loop_only):.2f}x loop only)")
        print(f"2 workers / bare    : {two['steady'] / ceiling:.2f}x steady, {two['rate'] / ceiling:.2f}x overall; "
              f"2/1 workers {two['steady'] / one['steady']:.2f}x steady")
        print(f"-- per run, median of {args.runs}, wall [CPU] (one process, one run after the other; {load()})")
        for k in (*PIECES[:3], BEFORE_FRAME, BEFORE, PIECES[3], BEFORE_WRITE, *PIECES[4:]):
            wall, cpu = pieces[k]
            print(f"{k:40s}: {wall * 1e3:6.2f} ms [{cpu * 1e3:6.2f}]")
        for i, clock in enumerate(("wall", "CPU")):
            worker = sum(pieces[k][i] for k in WORKER)
            outside = worker - pieces["loop"][i] + pieces["journal entry (+ waiting for a sync)"][i]
            before = outside + sum(pieces[k][i] for k in (BEFORE_FRAME, BEFORE, BEFORE_WRITE)) \
                - sum(pieces[k][i] for k in ("Parquet encoding", "series write + SHA-256 (worker)"))
            print(f"outside the loop, {clock:4s} (worker + journal): {outside * 1e3:6.2f} ms = "
                  f"{outside / pieces['loop'][i]:.2f}x the loop (as before: {before / pieces['loop'][i]:.2f}x); "
                  f"a worker {worker * 1e3:.2f} ms per run, 2 workers at most {2 / worker:.1f} runs/s")

if __name__ == "__main__":
    main()
