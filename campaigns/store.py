"""The output folder of a campaign (schema: docs/results.md).

    OUT/campaign.toml          a copy of the input
    OUT/manifest.json          provenance: builds, versions, platform, axes, invocations, counts
    OUT/journal/<run_id>.json  one durable entry per finished run (written before it is counted)
    OUT/timeseries/run_id=<id>/part-0.parquet   the run's record (a Parquet dataset by run_id)
    OUT/runs.parquet           one row per run of the campaign, consolidated from the journal
    OUT/.lock                  held by the one process running the campaign

Every file is written to a temporary name and renamed, so a kill at any moment leaves either the
old file or the new one. A run is finished once its journal entry is written, after its time
series: from then on a kill -9 of any process cannot lose it (the kernel holds what write()
returned). Against a power failure or an operating-system crash, the folder's file system is
synced (syncfs) so that at most SYNC_RUNS journaled runs are ever unsynced, a run journaled
SYNC_SECONDS or more after the last sync started starts one at once, and the campaign's end waits
for the last: such a crash can cost the runs journaled since the last sync, which then run again.
The syncs run in a thread of their own, so that the coordinator goes on handing out runs while
the disk catches up (a sync of a busy file system can take tens of milliseconds); it waits for
one only when SYNC_RUNS runs would otherwise be unsynced. It never passes off a damaged run as
finished: resuming removes the temporary files a kill left, reads the journal, and checks each time series
it skips against the size and SHA-256 its journal entry recorded.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import json
import os
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from crtube.controller.metrics import METRICS
from crtube.controller.status import Status
from crtube.controller.units import with_units
from crtube.fmu.atomic_write import replacing, write_bytes
from crtube.fmu.checksum import file_sha256, sha256_writing

if TYPE_CHECKING:
    import pyarrow as pa

# One sync of the whole file system per batch: one syncfs costs what two fsyncs do (a 3 MB
# series and its entry, ~8 ms here), and a batch of four runs costs little more than one.
SYNC_RUNS = 8        # the most runs journaled and not yet synced: what a power failure can cost
SYNC_SECONDS = 0.1   # [s] a run journaled this long after the last sync started starts one at once
WRITE_PIECE = 1 << 18  # [bytes] a time series in one buffer is written and hashed this much at a time
TIMING_COLUMNS = ("wall_time", "worker_pid")  # how long and where: excluded when results are compared
# what a journal entry's status can be (an optimal-control problem's ``infeasible`` is never a run's)
RUN_STATUSES = frozenset(str(s) for s in Status) - {str(Status.infeasible)}
# The columns every runs.parquet has, whatever the runs' outcomes: (kind, unit).
RUN_COLUMNS: dict[str, tuple[str, str]] = {
    "run_id": ("str", ""), "scenario_id": ("str", ""), "index": ("int", "1"), "status": ("str", ""),
    "valid": ("bool", ""), "message": ("str", ""), "t_reached": ("float", "s"),
    "t_first_violation": ("float", "s"), "wall_time": ("float", "s"),
    "worker_pid": ("int", "1"), "crtube_version": ("str", ""),
    "fmu_checksum": ("str", ""), "code_checksum": ("str", ""), "campaign": ("str", ""), "zip": ("str", ""),
    "law_path": ("str", ""), "law_package": ("str", ""), "law_package_version": ("str", ""), "law_version": ("str", ""),
    # crtube analyze's spectral radius of the run's sampled loop, computed before it ran (nan: not
    # analysable), and the factor on its sinusoidal disturbances at which the error reaches the wall
    "small_signal_rho": ("float", "1"), "force_scale": ("float", "1"),
    **METRICS,
}


@dataclass(frozen=True)
class SeriesFile:
    """A run's time series as it lies in OUT: what its journal entry records to check it by."""
    size: int    # [bytes]
    sha256: str  # of the file's content


class FolderInUse(ValueError):
    """Another process holds the output folder's lock."""


_SYNCFS = getattr(ctypes.CDLL(None, use_errno=True), "syncfs", None)  # Linux


def _syncfs(folder: Path) -> None:
    """Put everything written on ``folder``'s file system so far on disk, names included."""
    if _SYNCFS is None:
        os.sync()  # every file system: more than needed, never less
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        if _SYNCFS(fd) != 0:
            err = ctypes.get_errno()
            raise OSError(err, os.strerror(err), str(folder))
    finally:
        os.close(fd)


class _Syncer:
    """Syncs a folder's file system in a thread of its own. Counts are of journaled runs: a sync
    asked for at ``asked`` covers every run journaled until then, as syncfs starts after them."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.changed = threading.Condition()
        self.asked = 0      # runs journaled when the latest sync was asked for
        self.done = 0       # runs covered by the last sync that finished
        self.error: OSError | None = None
        self.thread: threading.Thread | None = None

    def ask(self, journaled: int) -> None:
        with self.changed:
            self._raise()
            self.asked = max(self.asked, journaled)
            if self.thread is None:
                self.thread = threading.Thread(target=self._run, name="crtube-syncfs", daemon=True)
                self.thread.start()
            self.changed.notify_all()

    def wait(self, covered: int) -> None:
        """Until a sync that covers the first ``covered`` runs has finished."""
        with self.changed:
            while self.done < covered and self.error is None:
                self.changed.wait()
            self._raise()

    def _raise(self) -> None:
        if self.error is not None:
            raise self.error  # a failing disk stops the campaign, as a synchronous sync would

    def _run(self) -> None:
        while True:
            with self.changed:
                while self.asked <= self.done:
                    self.changed.wait()
                target = self.asked
            try:
                _syncfs(self.folder)
            except OSError as exc:
                with self.changed:
                    self.error = exc
                    self.changed.notify_all()
                return
            with self.changed:
                self.done = target
                self.changed.notify_all()


def _slices(view: memoryview) -> list[memoryview]:
    """One buffer in pieces: one write() of megabytes costs the kernel more than the same bytes
    in pieces."""
    return [view[at:at + WRITE_PIECE] for at in range(0, len(view), WRITE_PIECE)]


class _Gather:
    """Writes the buffers it is handed to a file, about WRITE_PIECE bytes per writev: a record's
    pieces are a page header of a few bytes before each column."""

    def __init__(self, fd: int):
        self.fd = fd
        self.views: list[memoryview] = []
        self.size = 0

    def __call__(self, view: memoryview) -> None:
        self.views.append(view)
        self.size += view.nbytes
        if self.size >= WRITE_PIECE:
            self.flush()

    def flush(self) -> None:
        views = self.views
        while views:
            written = os.writev(self.fd, views)
            while views and written >= views[0].nbytes:  # a short write leaves the rest for the next writev
                written -= views.pop(0).nbytes
            if written:
                views[0] = views[0][written:]
        self.size = 0


def _json_default(x):
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, Path):
        return str(x)
    raise TypeError(type(x))


def flatten(prefix: str, value, out: dict) -> None:
    """Scenario fields as columns: scalars as they are, short numeric lists element by element
    (initial.theta[0]), anything else as JSON text."""
    if isinstance(value, dict):
        for k, v in value.items():
            flatten(f"{prefix}.{k}" if prefix else k, v, out)
    elif isinstance(value, list) and 0 < len(value) <= 4 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        for i, v in enumerate(value):
            out[f"{prefix}[{i}]"] = v
    elif isinstance(value, list):
        out[prefix] = json.dumps(value)
    else:
        out[prefix] = value


def _scenario_column(values: list) -> pa.Array:
    """A scenario field's column: typed by its values; mixed kinds (q0 = "auto" beside 2.0) as text."""
    import pyarrow as pa
    kinds = {type(v) for v in values if v is not None}
    if str in kinds and len(kinds) > 1:
        values = [None if v is None else str(v) for v in values]
    return pa.array(values)


class Store:
    def __init__(self, out: Path):
        self.out = Path(out)
        self.journal = self.out / "journal"
        self.series = self.out / "timeseries"
        self.journaled = 0       # runs journaled through this Store
        self.asked = 0           # runs journaled when a sync was last asked for
        self.asked_at = time.monotonic()
        self._syncer: _Syncer | None = None

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_syncer": None}  # a worker's copy writes time series, never syncs

    # ---- the folder as a whole ------------------------------------------------------------

    @contextlib.contextmanager
    def locked(self) -> Iterator[None]:
        """Hold OUT/.lock for the duration: a second run on the same folder is refused."""
        self.out.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.out / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
                raise FolderInUse(f"--out: {self.out} is in use by another crtube campaign run (pid {holder})") \
                    from None
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            yield
        finally:
            os.close(fd)  # releases the lock

    def manifest(self) -> dict | None:
        p = self.out / "manifest.json"
        if not p.is_file():
            return None
        try:
            m = json.loads(p.read_bytes().decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ValueError(f"--out: {p} is not a crtube manifest ({exc})") from None
        if not isinstance(m, dict) or "name" not in m:
            raise ValueError(f"--out: {p} is not a crtube manifest")
        return m

    def create(self, source: str, manifest: dict) -> None:
        self.journal.mkdir(parents=True, exist_ok=True)
        self.series.mkdir(exist_ok=True)
        write_bytes(self.out / "campaign.toml", source.encode(), sync=True)
        self.write_manifest(manifest)

    def write_manifest(self, manifest: dict) -> None:
        write_bytes(self.out / "manifest.json", json.dumps(manifest, indent=2, default=_json_default).encode(),
                    sync=True)

    # ---- runs ---------------------------------------------------------------------------

    def finished(self) -> dict[str, dict]:
        """The journal: run_id -> entry of every run that finished (whatever its status). Entries
        that ``verify`` would set aside are left out."""
        rows = {}
        if self.journal.is_dir():
            for p in sorted(self.journal.glob("*.json")):
                row, _ = self._read_entry(p)
                if row is not None:
                    rows[row["run_id"]] = row
        return rows

    @staticmethod
    def _read_entry(p: Path) -> tuple[dict | None, str]:
        """The journal entry in ``p``, or None and why it is not one (" (...)", or "")."""
        try:
            row = json.loads(p.read_bytes().decode("utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            return None, ""
        if not isinstance(row, dict) or row.get("run_id") != p.stem or "status" not in row:
            return None, ""
        status = row["status"]
        if not isinstance(status, str) or status not in RUN_STATUSES:
            return None, f" (its status {status!r} is none of {', '.join(sorted(RUN_STATUSES))})"
        return row, ""

    def verify(self) -> list[str]:
        """Before a resume: remove the temporary files of writes a kill cut short, set aside
        journal entries that cannot be read, and forget the runs whose time series is missing or
        differs from what their entry recorded (they run again). Returns one line for each entry
        set aside or run forgotten."""
        notes: list[str] = []
        if not self.journal.is_dir():
            return notes
        # nothing else writes while we hold the lock: these are no one's
        for p in [*self.out.glob(".*.tmp*"), *self.journal.glob(".*.tmp*"), *self.series.glob("run_id=*/.*.tmp*")]:
            p.unlink(missing_ok=True)
        for p in sorted(self.journal.glob("*.json")):
            row, why = self._read_entry(p)
            if row is None:
                aside = p.with_name(p.name + ".bad")
                os.replace(p, aside)
                notes.append(f"crtube: {p} is not a journal entry{why}; moved to {aside.name}, its run runs again")
            elif row.get("series_sha256") and not self._series_intact(row):
                p.unlink()
                notes.append(f"crtube: the time series of run {row['run_id']} is damaged; the run runs again")
        return notes

    def _series_intact(self, row: dict) -> bool:
        f = self.series / f"run_id={row['run_id']}" / "part-0.parquet"
        try:
            if f.stat().st_size != row["series_bytes"]:
                return False
            return file_sha256(f) == row["series_sha256"]
        except OSError:
            return False

    def write_series(self, run_id: str, data) -> SeriesFile:
        """Put one run's time series (a Parquet file's bytes, or a list of the buffers that make
        it up, as ``Result.parquet_pieces`` gives them) in place and return what its journal entry
        records of it (the sync after the entry puts both on disk). Local workers call this
        themselves, so only a small row crosses their pipe; the Dask executor calls it in the
        coordinator for the pieces that come back."""
        d = self.series / f"run_id={run_id}"
        d.mkdir(exist_ok=True)
        pieces = data if isinstance(data, list) else _slices(memoryview(data).cast("B"))
        with replacing(d / "part-0.parquet") as tmp, open(tmp, "wb", buffering=0) as f:  # synced with its entry
            gather = _Gather(f.fileno())
            size, digest = sha256_writing(pieces, gather)
            gather.flush()
        return SeriesFile(size, digest)

    def record(self, row: dict, series: SeriesFile | None) -> None:
        """Journal one finished run, whose time series (what ``write_series`` returned, or None
        for a run without one) is already written; sync as the module says."""
        rid = row["run_id"]
        if series is None:
            d = self.series / f"run_id={rid}"
            (d / "part-0.parquet").unlink(missing_ok=True)  # a rerun without a record leaves no stale one
            with contextlib.suppress(OSError):
                d.rmdir()
        row = {**row, "series_bytes": None if series is None else series.size,
               "series_sha256": None if series is None else series.sha256}
        write_bytes(self.journal / f"{rid}.json", json.dumps(row, default=_json_default, allow_nan=True).encode())
        self.journaled += 1
        syncer = self._syncer = self._syncer or _Syncer(self.out)
        # asked for twice as often as SYNC_RUNS needs: the next sync is under way before it is waited for
        if self.journaled - self.asked >= SYNC_RUNS // 2 or time.monotonic() - self.asked_at >= SYNC_SECONDS:
            syncer.ask(self.journaled)
            self.asked, self.asked_at = self.journaled, time.monotonic()
        syncer.wait(self.journaled + 1 - SYNC_RUNS)  # before the run that would be one too many unsynced

    def sync(self) -> None:
        """Put every run journaled so far, and its time series, on disk."""
        if self._syncer is not None and self._syncer.done < self.journaled:
            self._syncer.ask(self.journaled)
            self._syncer.wait(self.journaled)
        self.asked, self.asked_at = self.journaled, time.monotonic()

    def forget(self, run_ids) -> None:
        """Drop runs from the journal (to run them again: --retry-failed)."""
        for rid in run_ids:
            (self.journal / f"{rid}.json").unlink(missing_ok=True)

    def partitions(self) -> set[str]:
        """run_ids that have a time series on disk."""
        return {p.name.removeprefix("run_id=") for p in self.series.glob("run_id=*")} if self.series.is_dir() \
            else set()

    def consolidate(self, rows: list[dict], units: dict[str, str],
                    typed: dict[str, tuple[str, str]] | None = None) -> pa.Table:
        """Write runs.parquet from ``rows`` (journal entries), sorted by run_id, with the fixed
        columns of RUN_COLUMNS and ``typed`` (the same form) typed as documented whatever the
        outcomes, and ``units`` ({column: unit}) on each field and in the schema metadata
        (``units.with_units``)."""
        # pyarrow here, not with the module: reading a folder's state (campaign status) needs none
        import pyarrow as pa
        import pyarrow.parquet as pq
        arrow = {"float": pa.float64(), "int": pa.int64(), "bool": pa.bool_(), "str": pa.string()}
        rows = sorted(rows, key=lambda r: r["run_id"])
        fixed = RUN_COLUMNS | (typed or {})
        columns: dict[str, pa.Array] = {}
        for name, (kind, _) in fixed.items():
            columns[name] = pa.array([r.get(name) for r in rows], type=arrow[kind])
        extra = sorted({k for r in rows for k in r} - set(fixed) - {"series_bytes", "series_sha256"})
        for name in extra:
            columns[name] = _scenario_column([r.get(name) for r in rows])
        table = with_units(pa.table(columns), {name: unit for name, (_, unit) in fixed.items() if unit} | units)
        with replacing(self.out / "runs.parquet") as tmp:
            pq.write_table(table, tmp)
        return table


def now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")
