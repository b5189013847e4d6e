"""Running a campaign: plan, execute, record, resume. The CLI is a thin layer over this."""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
from crtube.controller.status import Status

from . import dask_executor, executor, identity, spec
from .store import Store, flatten, now
from .task import Task

EXECUTORS = ("local", "dask")


@dataclass
class Outcome:
    total: int
    counts: dict            # status -> runs
    skipped: int            # already in the journal when this call started
    out: Path
    runs: pd.DataFrame

    def exit_code(self, strict: bool = False) -> int:
        bad = sum(n for s, n in self.counts.items() if not Status(s).completed)
        if strict:
            bad += self.counts.get(Status.tube_violated, 0)
        return 1 if bad else 0


def _ids(campaign: spec.Campaign) -> list[str]:
    ids: list[str] = []
    first: dict[str, int] = {}
    for run in campaign.runs:
        rid = identity.run_id(run.scenario)
        if rid in first:
            raise spec.CampaignError(f"grid: runs {first[rid]} and {run.index} are the same scenario")
        first[rid] = run.index
        ids.append(rid)
    return ids


def plan(campaign: spec.Campaign) -> pd.DataFrame:
    """The expanded runs, without running anything: index, run_id and the swept axes."""
    ids = _ids(campaign)
    rows = [{"index": r.index, "run_id": rid, **{k: _show(v) for k, v in r.axes.items()}}
            for r, rid in zip(campaign.runs, ids, strict=True)]
    return pd.DataFrame(rows, columns=["index", "run_id", *campaign.axes])


def _show(v):
    return v if isinstance(v, (int, float, str, bool)) else str(v)


def _row(run: spec.Run, rid: str, outcome: dict, campaign: spec.Campaign) -> dict:
    row = {"run_id": rid, "index": run.index, "status": outcome["status"], "message": outcome["message"],
           "wall_time": outcome["wall_time"], "worker_pid": outcome["pid"], "noise_seed": identity.noise_seed(rid),
           "crtube_version": identity.versions()["crtube"], "fmu_checksum": identity.fmu_checksum(),
           "code_checksum": identity.code_checksum(), "campaign": campaign.name}
    flatten("", identity.scenario_key(run.scenario), row)
    metrics = {k: v for k, v in outcome["metrics"].items() if k != "wall_time"}
    row.update(metrics)
    return row


def run(campaign: spec.Campaign, out: str | Path, *, workers: int | None = None, executor_name: str = "local",
        scheduler: str | None = None, retry_failed: bool = False, progress=None) -> Outcome:
    """Run every run of ``campaign`` not yet recorded in ``out`` and consolidate the dataset.

    ``progress(done, failed, total, eta_seconds)`` is called as runs finish."""
    if executor_name not in EXECUTORS:
        raise ValueError(f"--executor: {executor_name!r} is not one of {', '.join(EXECUTORS)}")
    if workers is not None and workers < 1:
        raise ValueError(f"--workers: {workers} must be >= 1")
    if scheduler and executor_name != "dask":
        raise ValueError("--scheduler: only with --executor dask")
    ids = _ids(campaign)
    campaign_id = hashlib.sha256("\n".join(sorted(ids)).encode()).hexdigest()
    store = Store(Path(out))
    manifest = {"name": campaign.name, "description": campaign.description, "campaign_id": campaign_id,
                "runs": len(ids), "axes": campaign.axes, "versions": identity.versions(),
                "fmu_checksum": identity.fmu_checksum(), "code_checksum": identity.code_checksum(),
                "started": now(), "finished": None, "counts": {}}
    store.check_or_create(campaign_id, campaign.source, manifest)
    done = store.finished()
    if retry_failed:
        again = [rid for rid, row in done.items() if not Status(row["status"]).completed]
        store.forget(again)
        for rid in again:
            del done[rid]
    by_id = dict(zip(ids, campaign.runs, strict=True))
    tasks = [Task(r.index, rid, r.scenario, campaign.record, campaign.timeout) for rid, r in by_id.items()
             if rid not in done]
    expected = (identity.fmu_checksum(), identity.code_checksum())
    if executor_name == "dask":
        outcomes = dask_executor.run_dask(tasks, scheduler=scheduler, workers=workers, expected=expected)
    else:
        outcomes = executor.run_local(tasks, workers=workers, expected=expected)
    started, finished, failed = time.monotonic(), 0, 0
    try:
        for o in outcomes if tasks else ():
            series = o.pop("timeseries", None)
            store.record(_row(by_id[o["run_id"]], o["run_id"], o, campaign), series)
            finished += 1
            failed += not Status(o["status"]).completed
            if progress:
                rate = (time.monotonic() - started) / finished
                progress(finished, failed, len(tasks), rate * (len(tasks) - finished))
    finally:
        df = store.consolidate() if store.finished() else pd.DataFrame()
        counts = df["status"].value_counts().to_dict() if len(df) else {}
        m = store.manifest() or manifest
        m.update(finished=now(), counts=counts, recorded=len(df))
        store.write_manifest(m)
    return Outcome(len(ids), counts, len(ids) - len(tasks), store.out, df)


def status(out: str | Path) -> dict:
    store = Store(Path(out))
    m = store.manifest()
    if m is None:
        raise ValueError(f"DIR: {out} holds no crtube campaign (no manifest.json)")
    rows = store.finished()
    counts: dict = {}
    for row in rows.values():
        counts[row["status"]] = counts.get(row["status"], 0) + 1
    return {"name": m["name"], "runs": m["runs"], "recorded": len(rows), "missing": m["runs"] - len(rows),
            "counts": counts, "started": m["started"], "finished": m.get("finished")}


def read_runs(out: str | Path) -> pd.DataFrame:
    return pd.read_parquet(Path(out) / "runs.parquet")
