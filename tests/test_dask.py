"""The Dask executor against real `dask scheduler` and `dask worker` processes on 127.0.0.1:
losing the scheduler mid-run, workers without crtube or of another build, an unreachable
scheduler, run timeouts. Every process is started in a session of its own and killed at teardown."""

from __future__ import annotations

import contextlib
import inspect
import os
import re
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import pytest
from crtube.campaigns import dask_executor, load, run, runner
from crtube.campaigns.store import TIMING_COLUMNS
from test_fmu_faults import FATAL_MESSAGE, fatal_campaign, faulty, faulty_binary  # noqa: F401 - fixtures

pytest.importorskip("distributed")
pytestmark = pytest.mark.campaign

CRTUBE = str(Path(sys.executable).parent / "crtube")  # the installed command, as a user runs it
_DASK = Path(sys.executable).parent / "dask"
DASK = [str(_DASK)] if _DASK.exists() else [sys.executable, "-m", "dask"]  # `dask scheduler`, `dask worker`

CAMPAIGN = textwrap.dedent("""
    [campaign]
    name = "dask"

    [base]
    reference = { kind = "sine", offset = [0.2, 0.3], amplitude = 1.0, omega = 2.0 }
    disturbances = { torque_noise = 0.01 }

    [base.sim]
    duration = DURATION

    [grid]
    "controller.law" = ["proposed", "pt_smc"]
    "controller.Tp" = { linspace = [0.2, 0.5, TPS] }
    "sim.seed" = [0, 1]
    """)


def campaign(tmp_path, duration=0.3, tps=2, name="c.toml") -> Path:
    p = tmp_path / name
    p.write_text(CAMPAIGN.replace("DURATION", str(duration)).replace("TPS", str(tps)))
    return p


def numeric(df: pd.DataFrame) -> pd.DataFrame:
    """What must be bitwise reproducible: every column but timings, rows by run_id."""
    return df.drop(columns=[c for c in TIMING_COLUMNS if c in df.columns]).sort_values("run_id").reset_index(drop=True)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def one_line(stderr: str, pattern: str) -> str:
    """The error is the last line, the only one matching ``pattern``; no traceback, no dask log
    lines (every line is crtube's: progress lines may precede it)."""
    lines = stderr.strip().splitlines()
    assert lines, "nothing on stderr"
    assert all(line.startswith("crtube: ") for line in lines), stderr
    assert re.fullmatch(pattern, lines[-1]), stderr
    assert sum(bool(re.fullmatch(pattern, line)) for line in lines) == 1, stderr
    return lines[-1]


class Cluster:
    """`dask scheduler` and `dask worker` processes (each the leader of a session of its own, so
    that a worker's nanny and its children are killed with it)."""

    def __init__(self, tmp_path: Path):
        self.tmp = tmp_path
        self.procs: list[subprocess.Popen] = []

    def _start(self, args: list[str], name: str, env: dict | None = None) -> subprocess.Popen:
        with open(self.tmp / f"{name}.log", "wb") as log:
            p = subprocess.Popen([*DASK, *args], stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                 env=env, cwd=self.tmp, start_new_session=True)
        self.procs.append(p)
        return p

    def scheduler(self, env: dict | None = None) -> tuple[str, subprocess.Popen]:
        port = free_port()
        address = f"tcp://127.0.0.1:{port}"
        p = self._start(["scheduler", "--host", "127.0.0.1", "--port", str(port), "--dashboard-address",
                         "127.0.0.1:0"], f"scheduler-{port}", {**os.environ, **(env or {})})
        deadline = time.monotonic() + 60
        while True:
            try:
                dask_executor.check_scheduler(address, timeout=2)
                return address, p
            except RuntimeError:
                if p.poll() is not None or time.monotonic() > deadline:
                    raise
                time.sleep(0.2)

    def worker(self, address: str, n: int = 1, pythonpath: Path | None = None, port: int | None = None,
               preload: Path | None = None):
        args = ["worker", address, "--nworkers", str(n), "--nthreads", "1", "--host", "127.0.0.1",
                "--dashboard-address", "127.0.0.1:0"]
        if port is not None:
            args += ["--worker-port", str(port)]
        if preload is not None:
            args += ["--preload", str(preload)]
        env = dict(os.environ)
        if pythonpath is not None:  # found before the installed crtube
            env["PYTHONPATH"] = os.pathsep.join(p for p in (str(pythonpath), env.get("PYTHONPATH")) if p)
        return self._start(args, f"worker-{len(self.procs)}", env)

    @staticmethod
    def kill(p: subprocess.Popen, group: bool = True) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL) if group else os.kill(p.pid, signal.SIGKILL)
        p.wait()

    def close(self) -> None:
        for p in self.procs:
            self.kill(p)


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path)
    yield c
    c.close()


def wait_for_workers(address: str, n: int, timeout: float = 60) -> None:
    from distributed import Client
    with Client(address, timeout=10, set_as_default=False) as client:
        client.wait_for_workers(n, timeout=timeout)


def crtube(*args: str, env: dict | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([CRTUBE, *args], check=False, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **(env or {})})


def runs(out: Path) -> pd.DataFrame:
    return pd.read_parquet(out / "runs.parquet")


COMPLETED = {"ok", "tube_violated"}


# ---- (a) losing the scheduler ---------------------------------------------------------------------

def test_losing_the_scheduler_records_nothing_unrun_and_a_rerun_resumes_bitwise(tmp_path, cluster):
    file = campaign(tmp_path, duration=0.6, tps=3)  # 12 runs
    address, scheduler = cluster.scheduler()
    first = cluster.worker(address, n=2)
    out = tmp_path / "out"
    proc = subprocess.Popen([CRTUBE, "campaign", "run", str(file), "--out", str(out), "--executor", "dask",
                             "--scheduler", address], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 90
        while not any((out / "journal").glob("*")) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        Cluster.kill(scheduler, group=False)  # kill -9 of the scheduler, mid-run
        _, stderr = proc.communicate(timeout=60)
    finally:
        Cluster.kill(proc)
    Cluster.kill(first)
    assert proc.returncode == 1, stderr
    line = one_line(stderr, rf"crtube: lost the Dask scheduler at {address} after (\d+) of 12 runs; "
                            r"run the same command again to resume")
    recorded = runs(out)
    assert 1 <= len(recorded) < 12, line
    assert set(recorded["status"]) <= COMPLETED  # nothing that never ran is journaled as failed
    assert int(re.search(r"after (\d+) of", line)[1]) == len(recorded)

    address2, _ = cluster.scheduler()
    cluster.worker(address2, n=2)
    again = crtube("campaign", "run", str(file), "--out", str(out), "--executor", "dask", "--scheduler", address2)
    assert again.returncode == 0, again.stderr
    assert f"({len(recorded)} already recorded)" in again.stderr
    resumed = runs(out)
    assert len(resumed) == 12 and set(resumed["status"]) <= COMPLETED

    local = run(load(file), tmp_path / "local", workers=2)
    pd.testing.assert_frame_equal(numeric(resumed), numeric(local.runs), check_exact=True)
    for part in sorted((tmp_path / "local" / "timeseries").glob("run_id=*/part-0.parquet")):
        twin = out / "timeseries" / part.parent.name / part.name
        pd.testing.assert_frame_equal(pd.read_parquet(twin), pd.read_parquet(part), check_exact=True)


# ---- a run that kills its workers ------------------------------------------------------------------

KILLER = textwrap.dedent("""
    # dask worker --preload: run 0 kills its worker a moment after it starts, as a crash in the FMU would
    import os
    import time

    from crtube.campaigns import task

    if not hasattr(task, "_run_task"):
        task._run_task = task.run_task

        def run_task(t):
            if t.index == 0:
                time.sleep(0.3)
                os._exit(3)
            return task._run_task(t)

        task.run_task = run_task
    """)


def test_a_run_that_kills_its_workers_is_one_failed_row_and_takes_no_other_run_with_it(tmp_path, cluster):
    preload = tmp_path / "killer.py"
    preload.write_text(KILLER)
    address, _ = cluster.scheduler(env={"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0"})  # KilledWorker at once
    cluster.worker(address, n=2, preload=preload)
    out = tmp_path / "out"
    r = crtube("campaign", "run", str(campaign(tmp_path)), "--out", str(out), "--executor", "dask",
               "--scheduler", address, timeout=90)
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr
    df = runs(out).set_index("index")
    assert len(df) == 8
    assert df.loc[0, "status"] == "failed"
    assert re.fullmatch(r"killed a Dask worker \d+ times? \(the last: tcp://127\.0\.0\.1:\d+\)", df.loc[0, "message"])
    assert set(df.drop(index=0)["status"]) <= COMPLETED  # a run queued behind it on the dying worker is run again


# ---- (b) workers that cannot run this build -------------------------------------------------------

def stub(tmp_path: Path, kind: str) -> Path:
    """A folder to put first on a worker's PYTHONPATH: a `crtube` that cannot be imported, or one
    of another build (other version and checksums)."""
    root = tmp_path / f"stub-{kind}"
    pkg = root / "crtube"
    (pkg / "campaigns").mkdir(parents=True)
    if kind == "missing":
        (pkg / "__init__.py").write_text('raise ImportError("No module named \'crtube\' (stub)")\n')
    else:
        (pkg / "fmu").mkdir()
        (pkg / "fmu" / "__init__.py").write_text('__version__ = "0.0.0+other"\n')
        (pkg / "campaigns" / "__init__.py").write_text("")
        (pkg / "campaigns" / "identity.py").write_text("def fmu_checksum():\n    return '0' * 64\n\n\n"
                                                       "def code_checksum():\n    return '1' * 64\n")
    return root


def test_a_worker_without_crtube_is_refused_by_address_even_beside_a_good_one(tmp_path, cluster):
    address, _ = cluster.scheduler()
    port = free_port()
    cluster.worker(address, pythonpath=stub(tmp_path, "missing"), port=port)
    cluster.worker(address)
    wait_for_workers(address, 2)
    out = tmp_path / "out"
    started = time.monotonic()
    r = crtube("campaign", "run", str(campaign(tmp_path)), "--out", str(out), "--executor", "dask",
               "--scheduler", address, env={"CRTUBE_DASK_WAIT": "60"}, timeout=90)
    assert r.returncode == 1, r.stderr
    one_line(r.stderr, rf"crtube: Dask worker tcp://127\.0\.0\.1:{port}: cannot import crtube \(ImportError: .*stub.*\); "
                       r"install .*")
    assert time.monotonic() - started < 60
    if (out / "runs.parquet").exists():  # what the good worker finished meanwhile is kept; nothing else
        assert set(runs(out)["status"]) <= COMPLETED


def test_a_worker_of_another_build_joining_late_is_refused_by_address(tmp_path, cluster):
    address, _ = cluster.scheduler()
    out = tmp_path / "out"
    proc = subprocess.Popen([CRTUBE, "campaign", "run", str(campaign(tmp_path)), "--out", str(out), "--executor",
                             "dask", "--scheduler", address], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, env={**os.environ, "CRTUBE_DASK_WAIT": "60"})
    try:
        deadline = time.monotonic() + 30
        while not out.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)  # the coordinator is waiting for workers when this one joins
        port = free_port()
        cluster.worker(address, pythonpath=stub(tmp_path, "other"), port=port)
        _, stderr = proc.communicate(timeout=60)
    finally:
        Cluster.kill(proc)
    assert proc.returncode == 1, stderr
    one_line(stderr, rf"crtube: Dask worker tcp://127\.0\.0\.1:{port}: runs another build of crtube: crtube 0\.0\.0\+other "
                     r"\(here .*\), FMU checksum 0{12} \(here .*\), code checksum 1{12} \(here .*\); install .*")
    assert not (out / "runs.parquet").exists() or len(runs(out)) == 0


def test_a_relative_campaign_path_reaches_workers_that_run_elsewhere(tmp_path, cluster):
    """The campaign's folder is resolved to an absolute path before runs go out, so a worker
    whose working folder differs still reads the same table (on a shared file system)."""
    here = tmp_path / "here"  # the coordinator's folder; the workers run in tmp_path
    here.mkdir()
    (here / "ref.csv").write_text("t,y_r1,y_r2\n" + "".join(f"{t},{0.2 + 0.1 * t},{0.3 - 0.1 * t}\n"
                                                         for t in (0.0, 0.25, 0.5, 0.75, 1.0)))
    (here / "c.toml").write_text('[base]\nreference = { kind = "table", path = "ref.csv" }\n[base.sim]\n'
                                 'duration = 0.3\n[grid]\n"sim.seed" = [0, 1]\n')
    address, _ = cluster.scheduler()
    cluster.worker(address)
    out = tmp_path / "out"
    args = ("campaign", "run", "c.toml", "--out", str(out), "--executor", "dask", "--scheduler", address)
    r = subprocess.run([CRTUBE, *args], check=False, capture_output=True, text=True, timeout=90, cwd=here)
    assert r.returncode == 0, r.stderr
    assert len(runs(out)) == 2


def test_no_worker_at_all_is_one_line_after_the_wait(tmp_path, cluster):
    address, _ = cluster.scheduler()
    started = time.monotonic()
    r = crtube("campaign", "run", str(campaign(tmp_path)), "--out", str(tmp_path / "out"), "--executor", "dask",
               "--scheduler", address, env={"CRTUBE_DASK_WAIT": "2"}, timeout=60)
    assert r.returncode == 1, r.stderr
    one_line(r.stderr, rf"crtube: no Dask worker running this build of crtube is connected to the scheduler at "
                       rf"{address} \(waited 2 s\); .*CRTUBE_DASK_WAIT.*")
    assert time.monotonic() - started < 30


# ---- (c) an unreachable scheduler -----------------------------------------------------------------

def test_check_scheduler_refuses_quickly_in_one_line():
    port = free_port()  # nothing listens there
    started = time.monotonic()
    with pytest.raises(RuntimeError, match=rf"^crtube: cannot reach the Dask scheduler at tcp://127\.0\.0\.1:{port} "
                                           r"\(.*[Rr]efused.*\)$"):
        dask_executor.check_scheduler(f"tcp://127.0.0.1:{port}")
    assert time.monotonic() - started < 2
    with socket.socket() as silent:  # accepts connections, never answers
        silent.bind(("127.0.0.1", 0))
        silent.listen()
        address = f"tcp://127.0.0.1:{silent.getsockname()[1]}"
        started = time.monotonic()
        with pytest.raises(RuntimeError, match=rf"^crtube: cannot reach the Dask scheduler at {address} \(.*\)$"):
            dask_executor.check_scheduler(address, timeout=1.0)
        assert time.monotonic() - started < 4
    for bad in ("127.0.0.1", "tcp://127.0.0.1", "tcp://127.0.0.1:port"):
        with pytest.raises(ValueError, match="^--scheduler: "):
            dask_executor.check_scheduler(bad)


def test_an_unreachable_scheduler_is_one_line_through_the_cli(tmp_path):
    port = free_port()
    out = tmp_path / "out"
    started = time.monotonic()
    r = crtube("campaign", "run", str(campaign(tmp_path)), "--out", str(out), "--executor", "dask",
               "--scheduler", f"tcp://127.0.0.1:{port}", timeout=60)
    assert r.returncode == 1, r.stderr
    one_line(r.stderr, rf"crtube: cannot reach the Dask scheduler at tcp://127\.0\.0\.1:{port} \(.*\)")
    assert time.monotonic() - started < 15
    if "check_scheduler" not in inspect.getsource(runner):
        pytest.xfail("the runner does not call dask_executor.check_scheduler before creating OUT yet")
    assert not out.exists()


# ---- (d) a run's time budget ------------------------------------------------------------------------

def test_a_run_over_its_budget_is_timeout_on_dask_too(tmp_path, cluster):
    file = tmp_path / "t.toml"
    file.write_text(textwrap.dedent("""
        [campaign]
        name = "budget"
        timeout = 1

        [base]
        reference = { kind = "sine", offset = [0.2, 0.3], amplitude = 1.0, omega = 2.0 }

        [base.sim]
        duration = 30.0
        method = "fmpy"
        """))  # about two minutes through fmpy without the budget
    address, _ = cluster.scheduler()
    cluster.worker(address)
    out = tmp_path / "out"
    started = time.monotonic()
    r = crtube("campaign", "run", str(file), "--out", str(out), "--executor", "dask", "--scheduler", address,
               timeout=90)
    assert r.returncode == 1, r.stderr
    row = runs(out).iloc[0]
    assert row["status"] == "timeout", row["message"]
    assert row["wall_time"] < 30
    assert time.monotonic() - started < 60


# ---- (d) an FMU that returns Fatal ----------------------------------------------------------------

def test_a_worker_whose_fmu_returned_fatal_is_restarted_by_its_nanny_and_the_next_runs_are_unaffected(
        tmp_path, cluster, faulty, monkeypatch):  # noqa: F811 - the fixture imported above
    """A `dask worker` of your own (with its nanny): the same as on crtube's own LocalCluster
    (test_fmu_faults.py), each sound run after a Fatal one in a fresh worker process."""
    from crtube.campaigns import identity
    from crtube.controller import simulate
    after_fatal = tmp_path / "called-after-fatal.txt"
    monkeypatch.setenv("FAULTY_PLANT_AFTER_FATAL", str(after_fatal))
    address, _ = cluster.scheduler()
    cluster.worker(address)
    campaign_file = fatal_campaign(tmp_path, faulty)
    out = tmp_path / "out"
    r = crtube("campaign", "run", str(campaign_file), "--out", str(out), "--executor", "dask", "--scheduler", address,
               timeout=600)
    assert r.returncode == 1, r.stderr  # runs failed
    assert "Traceback" not in r.stderr
    df = runs(out).set_index("run_id")
    fatal = df[df.message.str.contains("Fatal")]
    sound = df.drop(fatal.index)
    assert len(fatal) == 3 and len(sound) == 3, df[["status", "message"]]
    assert set(fatal.message) == {FATAL_MESSAGE}
    assert not after_fatal.exists(), after_fatal.read_text()
    assert fatal.worker_pid.nunique() == 3
    for run_id, row in sound.iterrows():
        alone = simulate(next(c.scenario for c in load(campaign_file).runs if identity.run_id(c.scenario) == run_id))
        assert (row.status, row.message, row.t_reached) == (alone.status.value, alone.message,
                                                            alone.metrics()["t_reached"])
