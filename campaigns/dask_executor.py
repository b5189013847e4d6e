"""The Dask executor: runs sent to a Dask cluster (``crtube[dask]``), outcomes yielded as they
finish; the coordinating process stays the only writer."""

from __future__ import annotations

import os

from crtube.controller.status import Status

from . import task as T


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
            except Exception as exc:  # noqa: BLE001 -- KilledWorker after dask's retries, or whatever the task raised
                yield T.failed(t, Status.failed, f"{type(exc).__name__}: {exc}")
                continue
            if expected and (out["fmu_checksum"], out["code_checksum"]) != tuple(expected):
                raise RuntimeError("crtube: a Dask worker runs another FMU or crtube build than the coordinator "
                                   "(checksums differ); refusing its results")
            yield out
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
