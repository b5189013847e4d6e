"""The output folder of a campaign (schema: docs/results.md).

    OUT/campaign.toml          a copy of the input
    OUT/manifest.json          provenance: versions, platform, checksums, axes, start/end, counts
    OUT/journal/<run_id>.json  one durable entry per finished run (written before it is counted)
    OUT/timeseries/run_id=<id>/part-0.parquet   the run's record (a Parquet dataset by run_id)
    OUT/runs.parquet           one row per run, consolidated from the journal, sorted by run_id

Every file is written to a temporary name, flushed and renamed, so a kill at any moment leaves
either the old file or the new one. Resuming reads the journal.
"""

from __future__ import annotations

import json
import math
import os
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd

TIMING_COLUMNS = ("wall_time", "worker_pid")  # how long and where: excluded when results are compared


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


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


class Store:
    def __init__(self, out: Path):
        self.out = Path(out)
        self.journal = self.out / "journal"
        self.series = self.out / "timeseries"

    # ---- the folder as a whole ------------------------------------------------------------

    def manifest(self) -> dict | None:
        p = self.out / "manifest.json"
        return json.loads(p.read_text()) if p.is_file() else None

    def check_or_create(self, campaign_id: str, source: str, manifest: dict) -> None:
        """Refuse a folder that holds another campaign; otherwise create or reuse it."""
        old = self.manifest()
        if old is not None and old.get("campaign_id") != campaign_id:
            raise ValueError(f"--out: {self.out} holds another campaign ({old.get('name')!r}, "
                             f"id {old.get('campaign_id', '?')[:12]}); choose another folder")
        if old is None and self.out.exists() and any(self.out.iterdir()):
            raise ValueError(f"--out: {self.out} is not empty and holds no crtube campaign")
        self.journal.mkdir(parents=True, exist_ok=True)
        self.series.mkdir(exist_ok=True)
        _atomic_write(self.out / "campaign.toml", source.encode())
        if old is None:
            self.write_manifest(manifest)

    def write_manifest(self, manifest: dict) -> None:
        _atomic_write(self.out / "manifest.json", json.dumps(manifest, indent=2, default=_json_default).encode())

    # ---- runs ---------------------------------------------------------------------------

    def finished(self) -> dict[str, dict]:
        """The journal: run_id -> row of every run that finished (whatever its status)."""
        rows = {}
        if self.journal.is_dir():
            for p in self.journal.glob("*.json"):
                try:
                    row = json.loads(p.read_text())
                except (json.JSONDecodeError, OSError):
                    continue  # a torn write cannot happen (atomic rename); be safe anyway
                rows[row["run_id"]] = row
        return rows

    def record(self, row: dict, series: bytes | None) -> None:
        """Make one run durable: its time series (a Parquet file's bytes) first, then its journal entry."""
        rid = row["run_id"]
        if series is not None:
            d = self.series / f"run_id={rid}"
            d.mkdir(exist_ok=True)
            _atomic_write(d / "part-0.parquet", series)
        _atomic_write(self.journal / f"{rid}.json", json.dumps(row, default=_json_default, allow_nan=True).encode())

    def forget(self, run_ids) -> None:
        """Drop runs from the journal (to run them again: --retry-failed)."""
        for rid in run_ids:
            (self.journal / f"{rid}.json").unlink(missing_ok=True)

    def consolidate(self) -> pd.DataFrame:
        rows = sorted(self.finished().values(), key=lambda r: r["run_id"])
        df = pd.DataFrame(rows)
        for col in df.columns:
            kinds = {type(v) for v in df[col] if v is not None and not (isinstance(v, float) and math.isnan(v))}
            if str in kinds and len(kinds) > 1:  # e.g. q0 = "auto" in some runs, 2.0 in others
                df[col] = df[col].map(lambda v: None if v is None else str(v))
        tmp = self.out / f".runs.parquet.tmp{os.getpid()}"
        df.to_parquet(tmp, index=False)
        os.replace(tmp, self.out / "runs.parquet")
        return df


def now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")
