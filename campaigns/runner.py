"""Running a campaign: plan, execute, record, resume, extend. The CLI is a thin layer over this.

An output folder belongs to one campaign (its name and ``record`` setting) and one build of
crtube and the FMU (unless ``new_build`` adds another). Within that, the campaign file may
change: runs whose scenario is unchanged are reused, new ones run, and runs that dropped out
leave runs.parquet (their time series stay on disk; ``status`` lists them as orphaned).
"""

from __future__ import annotations

import errno
import os
import platform
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
from crtube.controller.metrics import METRICS
from crtube.controller.status import Status
from crtube.controller.units import scenario_units

from . import dask_executor, executor, identity, optimum, spec
from .choices import EXECUTORS
from .eta import Eta
from .store import Store, flatten, now
from .task import Executor, RunOutcome, Task

# Why a new OUT cannot be made that is the user's to fix (exit 2): a read-only file system, no
# permission, a file in its path
_NOT_CREATABLE = (errno.EROFS, errno.EACCES, errno.EPERM, errno.ENOTDIR, errno.EEXIST)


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


def _key(run: spec.Run):
    return run.scenario if run.scenario is not None else run.tables


@dataclass(frozen=True)
class _Planned:
    """A run's identity, fixed when the campaign is planned: its inputs' checksums (identity.inputs)
    are read once, and the run id and scenario id are made from them."""
    run_id: str
    scenario_id: str
    inputs: dict


def _identify(campaign: spec.Campaign) -> list[_Planned]:
    planned: list[_Planned] = []
    first: dict[str, int] = {}
    memo: dict = {}
    for run in campaign.runs:
        checksums = identity.inputs(run.scenario, memo) if run.scenario is not None else {}
        rid = identity.run_id(_key(run), checksums)
        if rid in first:
            raise spec.CampaignError(f"grid: runs {first[rid]} and {run.index} are the same scenario")
        first[rid] = run.index
        planned.append(_Planned(rid, identity.scenario_id(_key(run), checksums), checksums))
    return planned


def _ids(campaign: spec.Campaign) -> list[str]:
    return [p.run_id for p in _identify(campaign)]


def plan(campaign: spec.Campaign) -> pd.DataFrame:
    """The expanded runs, without running anything: index, run_id, the swept axes and, for a
    cell kept though refused (campaign.keep_refused), why."""
    ids = _ids(campaign)
    rows = [{"index": r.index, "run_id": rid, **{k: _show(v) for k, v in r.axes.items()},
             **({"refused": r.refused} if r.refused else {})}
            for r, rid in zip(campaign.runs, ids, strict=True)]
    extra = ["refused"] if any(r.refused for r in campaign.runs) else []
    return pd.DataFrame(rows, columns=["index", "run_id", *campaign.axes, *extra])


def _show(v):
    return v if isinstance(v, (int, float, str, bool)) else str(v)


def _row(run: spec.Run, planned: _Planned, outcome: RunOutcome, campaign: spec.Campaign) -> dict:
    """The run's journal entry; its scenario as it was planned (the files it read by the checksums
    it was planned with, which the worker found again around the run)."""
    status = Status(outcome.status)
    metrics = outcome.metrics
    row = {"run_id": outcome.run_id, "scenario_id": planned.scenario_id, "index": run.index,
           "status": str(status), "valid": status.completed, "message": " ".join(str(outcome.message).split()),
           "t_reached": metrics.get("t_reached"), "t_first_violation": metrics.get("t_first_violation"),
           "wall_time": outcome.wall_time, "worker_pid": outcome.pid,
           "crtube_version": identity.versions()["crtube"],
           "fmu_checksum": identity.fmu_checksum(), "code_checksum": identity.code_checksum(),
           "campaign": campaign.name, "zip": run.zip_label, "small_signal_rho": metrics.get("small_signal_rho"),
           "force_scale": metrics.get("force_scale"),
           **_law_columns(outcome)}
    flatten("", run.tables if run.scenario is None else identity.scenario_key(run.scenario, planned.inputs), row)
    # a run that did not complete reports no metric: none of them would describe it
    row.update({k: metrics.get(k) if status.completed else None for k in METRICS})
    return row


def _law_columns(outcome: RunOutcome) -> dict:
    """Which law produced the run, as the worker reported it: a plug-in's package and versions."""
    law = outcome.law or {}
    return {"law_path": outcome.law_path, "law_package": law.get("package"),
            "law_package_version": law.get("package_version"), "law_version": law.get("law_version")}


def _check_budget(campaign: spec.Campaign) -> None:
    if not campaign.record:
        return
    for r in campaign.runs:
        size = r.scenario.record_bytes() if r.scenario is not None else 0
        if size > campaign.max_record_bytes:
            raise spec.CampaignError(
                f"campaign.max_record_bytes: run {r.index} would write {size / 2**20:.0f} MiB of time series, more "
                f"than {campaign.max_record_bytes / 2**20:.0f} MiB; raise sim.record_every or max_record_bytes")


def _manifest(old: dict | None, campaign: spec.Campaign, ids: list[str], build: dict, new_build: bool,
              argv: list[str], executor_name: str) -> dict:
    """The manifest for this invocation, refusing what would mix provenance."""
    invocation = {"started": now(), "finished": None, "argv": argv, "host": platform.node(),
                  "executor": executor_name, "description": campaign.description, "timeout": campaign.timeout,
                  "overrides": campaign.overrides, "runs": len(ids)}
    if old is None:
        builds = [build]
        invocations = [invocation]
    else:
        if old["name"] != campaign.name:
            raise ValueError(f"--out: it holds another campaign ({old['name']!r}, not {campaign.name!r}); "
                             "choose another folder")
        if old.get("record") != campaign.record:
            raise ValueError(f"campaign.record: the runs in --out were made with record = "
                             f"{str(old.get('record')).lower()}; a campaign keeps one setting")
        builds = list(old.get("builds", []))
        same = [b for b in builds if (b["fmu_checksum"], b["code_checksum"], b.get("plugin_laws", {})) ==
                (build["fmu_checksum"], build["code_checksum"], build["plugin_laws"])]
        if not same:
            if not new_build:
                raise ValueError("--out: its runs were made by another build of crtube, the FMU or a plug-in law "
                                 "(checksums or versions differ); use --new-build to add this build's runs beside "
                                 "them, or another folder")
            builds.append(build)
        invocations = [*old.get("invocations", []), invocation]
    return {"name": campaign.name, "description": campaign.description, "record": campaign.record,
            "runs": len(ids), "axes": campaign.axes, "grid_axes": campaign.grid_axes, "zip_axes": campaign.zip_axes,
            "zip_labels": campaign.zip_labels, "timeout": campaign.timeout, "overrides": campaign.overrides,
            "versions": identity.versions(), "fmu_checksum": build["fmu_checksum"],
            "code_checksum": build["code_checksum"], "builds": builds, "argv": argv, "host": platform.node(),
            "started": invocations[0]["started"], "finished": None, "invocations": invocations,
            "counts": {}, "run_ids": sorted(ids)}


def run(campaign: spec.Campaign, out: str | Path, *, workers: int | None = None, executor_name: str = "local",
        scheduler: str | None = None, retry_failed: bool = False, new_build: bool = False, progress=None,
        notify=None, argv: list[str] | None = None) -> Outcome:
    """Run every run of ``campaign`` not yet recorded in ``out`` and consolidate the dataset.

    ``progress(done, counts, total, eta_seconds)`` is called as runs finish (eta_seconds None
    while unknown, campaigns.eta; counts: status ->
    runs of this call); ``notify(line)`` gets one line for each damaged entry set aside."""
    if executor_name not in EXECUTORS:
        raise ValueError(f"--executor: {executor_name!r} is not one of {', '.join(EXECUTORS)}")
    if workers is not None and workers < 1:
        raise ValueError(f"--workers: {workers} must be >= 1")
    if scheduler and executor_name != "dask":
        raise ValueError("--scheduler: only with --executor dask")
    planned = _identify(campaign)
    ids = [p.run_id for p in planned]
    _check_budget(campaign)
    optima = optimum.plan(campaign)  # None without campaign.optimal
    # once, before any worker starts: a law or FMU that changes its worker's folder must not move OUT
    out = Path(os.path.abspath(out))
    if out.exists() and not (out.is_dir() and os.access(out, os.W_OK | os.X_OK)):
        raise ValueError(f"--out: {out} is not a writable folder")
    if executor_name == "dask" and scheduler:
        dask_executor.check_scheduler(scheduler)  # before anything is written
    if not out.exists():
        try:
            out.mkdir(parents=True)
        except OSError as exc:
            if exc.errno not in _NOT_CREATABLE:
                raise  # a full disk is the file system's failure (exit 1), not bad input
            raise ValueError(f"--out: {out} cannot be created ({exc.strerror})") from None
    store = Store(out)
    with store.locked():
        old = store.manifest()
        if old is None and any(p.name != ".lock" for p in out.iterdir()):
            raise ValueError(f"--out: {out} is not empty and holds no crtube campaign")
        build = identity.build(r.scenario for r in campaign.runs if r.scenario is not None)
        manifest = _manifest(old, campaign, ids, build, new_build, list(argv or sys.argv), executor_name)
        store.create(campaign.source, manifest)
        for line in store.verify():
            if notify:
                notify(line)
        done = store.finished()
        if retry_failed:
            again = [rid for rid in ids if rid in done and not Status(done[rid]["status"]).completed]
            store.forget(again)
            for rid in again:
                del done[rid]
        by_id = {p.run_id: (r, p) for r, p in zip(campaign.runs, planned, strict=True)}
        for rid, (r, p) in by_id.items():
            if r.refused is not None and rid not in done:
                store.record(_row(r, p, RunOutcome(rid, r.index, Status.refused, r.refused), campaign), None)
                done[rid] = {"status": Status.refused}
        tasks = [Task(r.index, rid, r.scenario, campaign.record, spec.run_timeout(campaign, r.scenario),
                      identity.law_identity(r.scenario), p.inputs)
                 for rid, (r, p) in by_id.items() if rid not in done and r.scenario is not None]
        finished, counts = 0, Counter[str]()
        eta = Eta(len(tasks), workers or os.cpu_count() or 1)
        try:
            outcomes = _executor(executor_name, store, workers, scheduler).run(tasks)
            try:
                for o in outcomes:
                    r, p = by_id[o.run_id]
                    if o.fault is not None:  # a rerun, once the cause is fixed, does the run
                        raise EnvironmentFault(f"{o.fault} (running run {r.index}); nothing was recorded for "
                                               "it; run the same command again once that is fixed")
                    _check_inputs(r, p, o)
                    store.record(_row(r, p, o, campaign), o.series)
                    finished += 1
                    counts[str(o.status)] += 1
                    left = eta.update(time.monotonic(), o.pid)
                    if progress:
                        progress(finished, dict(counts), len(tasks), left)
            finally:  # before the dataset is consolidated: workers stopped, their temporary folder removed
                close = getattr(outcomes, "close", None)
                if close is not None:
                    close()
            if optima is not None:  # campaign.timeout = 0: no budget
                optimum.solve(store.out, optima, timeout=campaign.timeout or None, retry_failed=retry_failed,
                              notify=notify)
        finally:
            store.sync()
            df = _consolidate(store, planned, optima)
            m = store.manifest() or manifest
            m["invocations"][-1]["finished"] = now()
            m.update(finished=now(), counts=df["status"].value_counts().to_dict() if len(df) else {},
                     recorded=len(df))
            store.write_manifest(m)
    return Outcome(len(ids), m["counts"], len(ids) - len(tasks), store.out, df)


def _executor(name: str, store: Store, workers: int | None, scheduler: str | None) -> Executor:
    expected = (identity.fmu_checksum(), identity.code_checksum())
    if name == "dask":
        return dask_executor.DaskExecutor(store, scheduler=scheduler, workers=workers, expected=expected)
    return executor.LocalExecutor(store, workers=workers, expected=expected)


def _check_inputs(run: spec.Run, planned: _Planned, outcome: RunOutcome) -> None:
    """Refuse to journal a run whose worker read other files than its id was made from."""
    if outcome.pid is None or outcome.inputs == planned.inputs:  # a run that never reported: nothing to check
        return
    found = outcome.inputs or {}
    field = next(f for f in planned.inputs if found.get(f) != planned.inputs[f])
    path, seen = identity.input_paths(run.scenario)[field], found.get(field, "unreadable: not read")
    if seen.startswith("unreadable"):
        now = identity.inputs(run.scenario)[field]
        if not now.startswith("unreadable") and now != planned.inputs[field]:
            seen = now  # rewritten in place while the worker read it: torn there, whole and new here
    if seen.startswith("unreadable"):  # a Dask worker on a host without the file, or a file removed
        why = f"cannot be read where the run ran ({seen.removeprefix('unreadable: ')}; every worker needs the " \
              "campaign's files at the path the coordinator planned with)"
    else:
        why = f"changed since the campaign was planned (SHA-256 {seen[:12]}, planned {planned.inputs[field][:12]})"
    raise InputChanged(f"crtube: run {run.index}: {field} {path} {why}; nothing was recorded for it; run the same "
                       "command again to plan with the files as they are now")


class InputChanged(RuntimeError):
    """A file a run reads was edited while the campaign ran: the run is not journaled."""


class EnvironmentFault(RuntimeError):
    """A run stopped by crtube's environment (task.environment_fault): the run is not journaled."""


def _consolidate(store: Store, planned: list[_Planned], optima: optimum.Plan | None = None) -> pd.DataFrame:
    """runs.parquet: the journal's runs of this campaign's scenarios, under every recorded build,
    with their optima's columns when the campaign has them."""
    wanted = {p.scenario_id for p in planned}
    rows = [r for r in store.finished().values() if r.get("scenario_id") in wanted]
    if optima is not None:
        rows = optimum.annotate(store.out, optima, rows)
    return store.consolidate(rows, scenario_units(rows), optimum.COLUMNS if optima is not None else {}).to_pandas()


def read_runs(out: str | Path) -> pd.DataFrame:
    return pd.read_parquet(Path(out) / "runs.parquet")
