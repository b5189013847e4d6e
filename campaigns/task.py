"""What every executor takes and gives: a ``Task`` in, a ``RunOutcome`` out, and the
``Executor`` protocol between them; ``run_task`` is one run inside a worker, the same
``simulate`` as ever.

Used by every executor (local pool, Dask), so a run gives the same numbers wherever it runs.
"""

from __future__ import annotations

import errno
import os
import time
import traceback
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

from crtube.controller.status import Status

from . import identity
from .store import SeriesFile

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
    inputs: dict | None = None    # identity.inputs the run id was made with (None: not checked)


@dataclass(frozen=True)
class RunOutcome:
    """How one run ended, as an executor yields it. ``pid``, ``wall_time`` and the checksums are
    None for a run that never reported back (its worker was killed, or stopped at its timeout)
    and for a campaign cell refused before it ran."""
    run_id: str
    index: int
    status: Status
    message: str
    metrics: dict = field(default_factory=dict)  # the run's metrics (controller.metrics.METRICS), t_reached, small_signal_rho, force_scale
    wall_time: float | None = None               # [s] the run took in its worker
    pid: int | None = None                       # of the worker
    fmu_checksum: str | None = None              # the build the worker ran
    code_checksum: str | None = None
    law: dict | None = None                      # the plug-in law's identity the worker found (None: built-in)
    law_path: str | None = None                  # how the law ran (Result.law_path)
    series: SeriesFile | None = None             # its time series, already in OUT (None: no record)
    inputs: dict | None = None                   # identity.inputs as the worker found them around the run
    fault: str | None = None                     # the environment's fault that stopped the run (not a result)


class Executor(Protocol):
    """Runs tasks somewhere and yields their outcomes as they finish, each run's time series
    already written into the campaign's store. What it cannot turn into an outcome (a worker of
    another build, a lost cluster, a full disk) it raises, and the campaign stops."""

    def run(self, tasks: Sequence[Task]) -> Iterator[RunOutcome]: ...


def run_task(task: Task) -> tuple[RunOutcome, list | None]:
    """The run's outcome and, if the task records, its time series encoded as a Parquet file,
    in the pieces ``Result.parquet_pieces`` gives (``series`` is left for whoever writes it). Never raises: an exception inside the run is a
    ``failed`` outcome with its message, and one that is the environment's fault (environment_fault)
    says so in ``fault``: such an outcome is never journaled."""
    from crtube.controller import simulate
    from crtube.controller.analyze import predictions
    started = time.perf_counter()
    data = law = law_path = fault = None
    ran = False
    metrics: dict = {}
    # the files the run reads, hashed before and after it: one edited meanwhile is not what the run id names
    inputs = identity.inputs(task.scenario)
    try:
        law = identity.law_identity(task.scenario)
        if task.inputs is not None and inputs != task.inputs:
            status, message = Status.failed, "its input files are not those it was planned with"
        elif law != task.law:  # another version of the plug-in, on another host: not the run it names
            status = Status.failed
            message = f"this worker's plug-in law is {_show(law)}, the run was planned with {_show(task.law)}"
        else:
            ran = True
            predicted = predictions(task.scenario)  # made before the run
            result = simulate(task.scenario, timeout=task.timeout)
            status, message, law_path = result.status, result.message, result.law_path
            metrics = {**result.metrics(), "small_signal_rho": predicted.rho, "force_scale": predicted.force_scale}
            data = result.parquet_pieces() if task.record else None
    except Exception as exc:  # noqa: BLE001 -- a run that raises is recorded, never dropped
        last = traceback.extract_tb(exc.__traceback__)[-1]
        status, metrics, law_path, data = Status.failed, {}, None, None
        message = f"{type(exc).__name__}: {exc} (at {os.path.basename(last.filename)}:{last.lineno})"
        fault = environment_fault(exc)
    if ran:  # after the run, also one that raised (a table read half-written): what it read, unless edited meanwhile
        inputs = identity.inputs(task.scenario)
    return RunOutcome(task.run_id, task.index, status, message, metrics, time.perf_counter() - started, os.getpid(),
                      identity.fmu_checksum(), identity.code_checksum(), law, law_path, inputs=inputs,
                      fault=fault), data


# what a full, read-only or unreadable disk, or an exhausted process, raises: not the run's doing
ENVIRONMENT_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EIO,
                                errno.EMFILE, errno.ENFILE})


def environment_fault(exc: BaseException) -> str | None:
    """The one line for an exception that is the fault of crtube's environment (its cache or
    temporary space full or unwritable, a module that cannot be imported, its own build failing),
    never a result of the run; None for anything else."""
    from crtube.fmu import BuildError, FMUNotAvailable
    if isinstance(exc, ImportError):
        return f"crtube: a worker cannot import {exc.name or 'a module'} ({exc})"
    if isinstance(exc, (BuildError, FMUNotAvailable)):
        return str(exc) if str(exc).startswith("crtube:") else f"crtube: {exc}"
    if isinstance(exc, OSError) and exc.errno in ENVIRONMENT_ERRNOS:
        return f"crtube: error: {exc.filename + ': ' if exc.filename else ''}{exc.strerror or exc}"
    return None


def _show(law: dict | None) -> str:
    return "none" if law is None else f"{law['law']} {law['law_version']} from {law['package']} {law['package_version']}"


def failed(task: Task, status: Status, message: str) -> RunOutcome:
    """The outcome of a run that never reported back (worker killed, timeout)."""
    return RunOutcome(task.run_id, task.index, status, message)
