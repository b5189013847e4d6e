"""One campaign run inside a worker: the same ``simulate`` as ever, its outcome as plain data.

Used by every executor (local pool, Dask), so a run gives the same numbers wherever it runs.
"""

from __future__ import annotations

import os
import time
import traceback
from dataclasses import dataclass
from typing import TYPE_CHECKING

from crtube.controller.status import Status

from . import identity

if TYPE_CHECKING:
    from crtube.controller import Scenario


@dataclass
class Task:
    index: int
    run_id: str
    scenario: Scenario
    record: bool
    timeout: float | None = None  # the run's wall-time budget [s], from the start of its loop
    law: dict | None = None       # the plug-in law's identity the run id was made with (None: built-in)


def run_task(task: Task) -> dict:
    """Never raises: an exception inside the run is a ``failed`` outcome with its message."""
    from crtube.controller import simulate
    started = time.perf_counter()
    out = {"run_id": task.run_id, "index": task.index, "pid": os.getpid(), "fmu_checksum": identity.fmu_checksum(),
           "code_checksum": identity.code_checksum()}
    try:
        here = identity.law_identity(task.scenario)
        out["law"] = here
        if here != task.law:  # another version of the plug-in, on another host: not the run it names
            out.update(status=Status.failed, metrics={}, timeseries=None,
                       message=f"this worker's plug-in law is {_show(here)}, the run was planned with {_show(task.law)}")
        else:
            result = simulate(task.scenario, noise_seed=identity.noise_seed(task.run_id), timeout=task.timeout)
            out.update(status=result.status, message=result.message, metrics=result.metrics(),
                       timeseries=_parquet_bytes(result) if task.record else None, law_path=result.law_path)
    except Exception as exc:  # noqa: BLE001 -- a run that raises is recorded, never dropped
        last = traceback.extract_tb(exc.__traceback__)[-1]
        out.update(status=Status.failed, message=f"{type(exc).__name__}: {exc} (at {os.path.basename(last.filename)}:"
                                           f"{last.lineno})", metrics={}, timeseries=None)
    out["wall_time"] = time.perf_counter() - started
    return out


def _show(law: dict | None) -> str:
    return "none" if law is None else f"{law['law']} {law['law_version']} from {law['package']} {law['package_version']}"


def _parquet_bytes(result) -> bytes:
    """The record as a Parquet file, encoded here in the worker: the coordinator, the only
    writer, then only puts bytes on disk (this keeps it from becoming the bottleneck)."""
    import io
    buf = io.BytesIO()
    result.to_parquet(buf)
    return buf.getvalue()


def failed(task: Task, status: Status, message: str) -> dict:
    """The outcome of a run that never reported back (worker killed, timeout)."""
    return {"run_id": task.run_id, "index": task.index, "pid": None, "fmu_checksum": None, "code_checksum": None,
            "status": status, "message": message, "metrics": {}, "timeseries": None, "wall_time": None}
