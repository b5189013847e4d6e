"""Executors: where runs go. Each yields outcomes (dicts of task.run_task) as they finish.

``local`` (the default) is a supervised pool of worker processes. Each worker is one process
that keeps its FMU instance and compiled loop between runs. A worker that dies costs only the
run it had: that run is given to a fresh worker, and a run that kills two workers is recorded
as failed. A run over the per-run timeout has its worker stopped and is recorded as
``timeout``. ``dask`` sends runs to a Dask cluster (``crtube[dask]``). Either way the
coordinating process is the only writer.
"""

from __future__ import annotations

import collections
import multiprocessing as mp
import os
import time
from multiprocessing.connection import wait

from . import task as T

KILLS_BEFORE_FAILED = 2
STARTUP_FAILURES = 3  # workers that die before reporting ready: the installation is broken


def _worker_main(conn) -> None:
    from . import identity
    conn.send(("hello", identity.fmu_checksum(), identity.code_checksum()))
    while True:
        item = conn.recv()
        if item is None:
            return
        conn.send(("done", T.run_task(item)))


class _Worker:
    def __init__(self, ctx):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child,), daemon=True)
        self.proc.start()
        child.close()
        self.task: T.Task | None = None
        self.started = 0.0
        self.ready = False

    def give(self, task: T.Task) -> None:
        self.task, self.started = task, time.monotonic()
        self.conn.send(task)

    def stop(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join()
        self.conn.close()


def run_local(tasks, *, workers: int | None = None, timeout: float | None = None, expected=None, on_start=None):
    """Yield outcomes of ``tasks`` run on ``workers`` processes (default: all cores).

    ``expected`` = (fmu_checksum, code_checksum): a worker reporting others is refused.
    ``on_start(pid, task)`` is called as each run is handed to a worker."""
    ctx = mp.get_context("spawn")  # a clean interpreter per worker: no inherited FMU handles or locks
    pending = collections.deque(tasks)
    n = max(1, min(workers or os.cpu_count() or 1, len(pending)))
    kills: collections.Counter = collections.Counter()
    startup_failures = 0
    pool = [_Worker(ctx) for _ in range(n)]
    try:
        while pending or any(w.task for w in pool):
            for w in pool:
                if w.ready and w.task is None and pending:
                    w.give(pending.popleft())
                    if on_start:
                        on_start(w.proc.pid, w.task)
            waiting = {w.conn: w for w in pool}
            waiting.update({w.proc.sentinel: w for w in pool})
            for ready in wait(list(waiting), timeout=0.2):
                w = waiting[ready]
                if w not in pool:
                    continue  # replaced earlier in this round
                if ready is w.conn:
                    try:
                        msg = w.conn.recv()
                    except (EOFError, OSError):
                        continue  # the sentinel reports the death
                    if msg[0] == "hello":
                        if expected and tuple(msg[1:]) != tuple(expected):
                            raise RuntimeError("crtube: a worker runs another FMU or crtube build than the "
                                               "coordinator (checksums differ); refusing its results")
                        w.ready = True
                    else:
                        w.task = None
                        yield msg[1]
                elif not w.proc.is_alive():
                    dead = w.task
                    code = w.proc.exitcode
                    if not w.ready:
                        startup_failures += 1
                        if startup_failures >= STARTUP_FAILURES:
                            raise RuntimeError(f"crtube: {startup_failures} workers died while starting "
                                               f"(exit code {code}); is crtube installed in this Python?")
                    pool[pool.index(w)] = _Worker(ctx)
                    w.stop()
                    if dead is not None:
                        kills[dead.run_id] += 1
                        if kills[dead.run_id] >= KILLS_BEFORE_FAILED:
                            yield T.failed(dead, "failed", f"killed a worker {kills[dead.run_id]} times "
                                                           f"(last exit code {code})")
                        else:
                            pending.appendleft(dead)  # costs nothing but this run's retry
            if timeout:
                now = time.monotonic()
                for i, w in enumerate(pool):
                    if w.task is not None and now - w.started > timeout:
                        late = w.task
                        w.stop()
                        pool[i] = _Worker(ctx)
                        yield T.failed(late, "timeout", f"stopped after the per-run timeout of {timeout:g} s")
    finally:
        for w in pool:
            try:
                if w.proc.is_alive() and w.task is None:
                    w.conn.send(None)
            except OSError:
                pass
        for w in pool:
            w.proc.join(timeout=2)
            w.stop()


def run_dask(tasks, *, scheduler: str | None = None, workers: int | None = None, expected=None):
    """Yield outcomes from a Dask cluster: ``scheduler`` (tcp://HOST:PORT) or a LocalCluster."""
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise ValueError("--executor dask: dask is not installed (pip install 'crtube[dask]')") from None
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                               dashboard_address=None)
    client = Client(scheduler or cluster)
    try:
        by_future = {client.submit(T.run_task, t, pure=False, key=f"crtube-{t.run_id}"): t for t in tasks}
        for fut in as_completed(by_future):
            t = by_future[fut]
            try:
                out = fut.result()
            except Exception as exc:  # e.g. KilledWorker after dask's own retries
                yield T.failed(t, "failed", f"{type(exc).__name__}: {exc}")
                continue
            if expected and (out["fmu_checksum"], out["code_checksum"]) != tuple(expected):
                raise RuntimeError("crtube: a Dask worker runs another FMU or crtube build than the coordinator "
                                   "(checksums differ); refusing its results")
            yield out
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
