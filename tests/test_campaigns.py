"""Campaigns: parsing and refusal, identity, executors, resume after a kill, the written schema."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from crtube.campaigns import executor, identity, load, parse, plan, run, status
from crtube.campaigns.store import TIMING_COLUMNS
from crtube.campaigns.task import Task
from crtube.cli.main import cli
from crtube.controller import simulate
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]

SMALL = textwrap.dedent("""
    [campaign]
    name = "small"

    [base]
    reference = { kind = "sine", offset = [0.2, 0.3], amplitude = 1.0, omega = 2.0 }
    disturbances = { torque_noise = 0.01 }

    [base.sim]
    duration = 0.3

    [grid]
    "controller.law" = ["proposed", "pt_smc"]
    "controller.Tp" = { linspace = [0.2, 0.3, 2] }
    "sim.seed" = [0, 1]
    """)


def write(tmp_path, text, name="c.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def numeric(df: pd.DataFrame) -> pd.DataFrame:
    """What must be bitwise reproducible: every column but timings, rows by run_id."""
    return df.drop(columns=[c for c in TIMING_COLUMNS if c in df.columns]).sort_values("run_id").reset_index(drop=True)


def series(out: Path) -> dict:
    return {p.parent.name: pd.read_parquet(p) for p in sorted((out / "timeseries").glob("run_id=*/part-0.parquet"))}


# ---- spec ---------------------------------------------------------------------------------------

def test_expansion_counts_grid_zip_and_ranges(tmp_path):
    c = load(write(tmp_path, SMALL + '\n[zip]\n"controller.q_inf" = [0.01, 0.02]\n"controller.alpha" = [1.0, 2.0]\n'))
    assert len(c.runs) == 2 * 2 * 2 * 2
    assert c.axes == ["controller.law", "controller.Tp", "sim.seed", "controller.q_inf", "controller.alpha"]
    assert {r.scenario.controller["Tp"] for r in c.runs} == {0.2, 0.3}
    assert {(r.scenario.controller["q_inf"], r.scenario.controller["alpha"]) for r in c.runs} == {(0.01, 1.0),
                                                                                                   (0.02, 2.0)}
    r = parse({"grid": {"controller.sigma": {"logspace": [0.5, 2.0, 3]}, "sim.seed": {"range": [0, 4, 2]},
                        "controller.alpha": {"random": {"low": 0.5, "high": 2.0, "n": 4, "seed": 7}}}})
    assert len(r.runs) == 3 * 3 * 4
    assert sorted({x.scenario.controller["sigma"] for x in r.runs}) == pytest.approx([0.5, 1.0, 2.0])
    again = parse({"grid": {"controller.alpha": {"random": {"low": 0.5, "high": 2.0, "n": 4, "seed": 7}}}})
    assert [x.scenario.controller["alpha"] for x in again.runs] == [x.scenario.controller["alpha"] for x in r.runs[:4]]


@pytest.mark.parametrize("text,message", [
    ('[grid]\n"controller.Tpp" = [0.2]\n', "controller.Tpp: unknown field"),
    ('[grid]\n"controller.Tp" = ["fast"]\n', "controller.Tp: expected a number, got 'fast'"),
    ('[grid]\n"controller.Tp" = [0.0]\n', "controller.Tp: 0.0 must be > 0"),
    ('[base.sim]\nh = 0.5\n', "sim.h: 0.5 must be smaller than controller.Tp"),
    ('[grid]\n"initial.theta" = [[0.9, 0.0]]\n', "e1(0) = 0.7 rad is outside the tube"),
    ('[grid]\n"plant.m1" = [-0.01]\n', "plant.m1: -0.01 must be > 0"),
    ('[grid]\n"controller.Tp" = []\n', "grid.controller.Tp: empty list of values"),
    ('[zip]\n"controller.Tp" = [0.2, 0.3]\n"controller.Tc" = [0.2]\n', "zip: every zipped axis needs the same"),
    ('[campaign]\nnmae = "x"\n', "campaign.nmae: unknown field"),
    ('[bogus]\n', "bogus: unknown section"),
    ('[base.reference]\nkind = "table"\npath = "missing.csv"\n', "reference.path: "),
    ('[grid]\n"controller.Tp" = {linspace = [0.2, 0.3]}\n', "grid.controller.Tp.linspace: expected [start, stop, n]"),
    ('[grid]\n"controller.law" = ["proposed", "proposed"]\n', "grid: runs 0 and 1 are the same scenario"),
])
def test_bad_campaigns_are_refused_naming_the_key_and_writing_nothing(tmp_path, text, message):
    path = write(tmp_path, text)
    out = tmp_path / "out"
    result = CliRunner().invoke(cli, ["campaign", "run", str(path), "--out", str(out)])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.output
    assert not out.exists()


def test_missing_campaign_file_is_bad_input(tmp_path):
    result = CliRunner().invoke(cli, ["campaign", "plan", str(tmp_path / "nope.toml")])
    assert result.exit_code == 2 and "does not exist" in result.output


def test_a_table_reference_resolves_beside_the_file_and_its_content_is_its_identity(tmp_path):
    t = np.linspace(0, 1, 101)
    pd.DataFrame({"t": t, "y_r1": 0.2 + 0.1 * t, "y_r2": 0.3 + 0.1 * t}).to_csv(tmp_path / "ref.csv", index=False)
    text = '[base.reference]\nkind = "table"\npath = "ref.csv"\n'
    c = load(write(tmp_path, text))
    rid = identity.run_id(c.runs[0].scenario)
    (tmp_path / "ref.csv").write_text((tmp_path / "ref.csv").read_text().replace("0.2,", "0.2000001,", 1))
    assert identity.run_id(load(write(tmp_path, text)).runs[0].scenario) != rid


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.recursive(st.none() | st.booleans() | st.integers(-5, 5) | st.floats(allow_nan=True) | st.text(max_size=8),
                    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(
                        st.sampled_from(["campaign", "base", "grid", "zip", "controller", "sim", "reference", "kind",
                                         "controller.Tp", "sim.h", "initial.theta", "linspace", "random", "name",
                                         "Tp", "h", "law", "x"]), inner, max_size=4),
                    max_leaves=12))
def test_random_malformed_campaigns_never_raise_anything_but_a_campaign_error(data):
    try:
        parse(data if isinstance(data, dict) else {"grid": data})
    except ValueError:
        pass  # CampaignError or a scenario's ValueError: both name the field


# ---- execution ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def small_reference(tmp_path_factory):
    """The small campaign on one worker: the dataset every other way of running must equal."""
    tmp = tmp_path_factory.mktemp("ref")
    c = load(write(tmp, SMALL))
    out = run(c, tmp / "out", workers=1)
    assert out.exit_code() == 0 and out.total == 8
    return numeric(out.runs), series(tmp / "out")


@pytest.mark.campaign
def test_two_workers_give_bitwise_the_same_dataset(tmp_path, small_reference):
    c = load(write(tmp_path, SMALL))
    out = run(c, tmp_path / "out", workers=2)
    pd.testing.assert_frame_equal(numeric(out.runs), small_reference[0])
    got = series(tmp_path / "out")
    assert got.keys() == small_reference[1].keys()
    for k in got:
        pd.testing.assert_frame_equal(got[k], small_reference[1][k])
    assert out.runs["worker_pid"].nunique() == 2


def test_a_runs_noise_is_its_scenarios_own_and_a_seed_axis_replicates_it(tmp_path, small_reference):
    # the campaign seeds no noise of its own: each cell is simulate() of its scenario, bit for bit,
    # so two builds, or two laws, of one cell draw the same noise, and only sim.seed changes it
    rows = small_reference[0].set_index("run_id")
    for r in load(write(tmp_path, SMALL)).runs:
        alone = simulate(r.scenario).metrics()
        row = rows.loc[identity.run_id(r.scenario)]
        shared = [k for k in alone if k in row]
        assert len(shared) > 10
        assert all(row[k] == alone[k] or (pd.isna(row[k]) and pd.isna(alone[k])) for k in shared), r.index
    by_cell = rows.groupby(["controller.law", "controller.Tp"])["torque_tv_1"].nunique()
    assert (by_cell == 2).all()


@pytest.mark.campaign
def test_dask_local_cluster_gives_bitwise_the_same_dataset(tmp_path, small_reference):
    pytest.importorskip("dask.distributed")
    c = load(write(tmp_path, SMALL))
    out = run(c, tmp_path / "out", workers=2, executor_name="dask")
    pd.testing.assert_frame_equal(numeric(out.runs), small_reference[0])
    for k, v in series(tmp_path / "out").items():
        pd.testing.assert_frame_equal(v, small_reference[1][k])


RESUMABLE = SMALL.replace('"sim.seed" = [0, 1]', '"sim.seed" = { range = [0, 9, 1] }').replace("duration = 0.3",
                                                                                                 "duration = 1.0")


@pytest.mark.campaign
def test_resume_after_kill_9_of_the_coordinator_equals_an_uninterrupted_run(tmp_path):
    """40 runs: the coordinator and its worker are killed after the third is journaled."""
    path = write(tmp_path, RESUMABLE)
    reference = run(load(path), tmp_path / "uninterrupted", workers=1)
    out = tmp_path / "out"
    crtube = str(Path(sys.executable).parent / "crtube")  # the installed command, as a user runs it
    cmd = [crtube, "campaign", "run", str(path), "--out", str(out), "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None and len(list(out.glob("journal/*.json"))) < 3:
        time.sleep(0.01)
    assert proc.poll() is None, f"the campaign ended before it could be killed: {proc.stderr.read()[-500:]}"
    os.killpg(proc.pid, signal.SIGKILL)  # the coordinator and its worker, mid-campaign
    proc.wait()
    recorded = len(list((out / "journal").glob("*.json")))
    assert 3 <= recorded < 40, f"{recorded} runs were recorded before the kill"
    result = CliRunner().invoke(cli, ["campaign", "run", str(path), "--out", str(out), "--workers", "1"])
    assert result.exit_code == reference.exit_code(), result.output  # (some noisy runs diverge: a result)
    assert f"({recorded} already recorded)" in result.output
    pd.testing.assert_frame_equal(numeric(pd.read_parquet(out / "runs.parquet")), numeric(reference.runs))
    expected = series(tmp_path / "uninterrupted")
    got = series(out)
    assert got.keys() == expected.keys()
    for k, v in got.items():
        pd.testing.assert_frame_equal(v, expected[k])


def _tasks(n=3, duration=0.2):
    c = parse({"base": {"sim": {"duration": duration}}, "grid": {"sim.seed": list(range(n))}})
    return [Task(r.index, identity.run_id(r.scenario), r.scenario, False) for r in c.runs]


@pytest.mark.campaign
def test_a_killed_worker_costs_one_retried_run():
    tasks = _tasks(4)
    killed = []

    def kill_once(pid, task):
        if task.index == 1 and not killed:
            killed.append(pid)
            os.kill(pid, signal.SIGKILL)

    outcomes = list(executor.LocalExecutor(workers=2, on_start=kill_once).run(tasks))
    assert killed
    assert sorted(o.index for o in outcomes) == [0, 1, 2, 3]
    assert all(o.status == "ok" for o in outcomes)


@pytest.mark.campaign
def test_a_run_that_kills_two_workers_is_recorded_as_failed():
    tasks = _tasks(3)

    def kill(pid, task):
        if task.index == 2:
            os.kill(pid, signal.SIGKILL)

    outcomes = {o.index: o for o in executor.LocalExecutor(workers=2, on_start=kill).run(tasks)}
    assert outcomes[2].status == "failed" and "killed a worker 2 times" in outcomes[2].message
    assert outcomes[0].status == outcomes[1].status == "ok"


@pytest.mark.campaign
def test_a_run_over_the_timeout_is_stopped_and_recorded(tmp_path):
    text = '[campaign]\ntimeout = 1.0\n[base.sim]\nduration = 60.0\nh = 1e-5\nmethod = "fmpy"\n'
    out = tmp_path / "out"
    result = CliRunner().invoke(cli, ["campaign", "run", str(write(tmp_path, text)), "--out", str(out)])
    assert result.exit_code == 1, result.output
    runs = pd.read_parquet(out / "runs.parquet")
    assert runs.status.tolist() == ["timeout"] and "time budget ran out (1 s)" in runs.message[0]


@pytest.mark.campaign
def test_a_fresh_workers_compilation_does_not_count_against_the_timeout(tmp_path, monkeypatch):
    """Workers with an empty compiled-code cache compile for seconds before their first loop."""
    monkeypatch.setenv("CRTUBE_CACHE_DIR", str(tmp_path / "cache"))
    text = '[campaign]\ntimeout = 2.0\n[base.sim]\nduration = 0.05\n[grid]\n"sim.seed" = [0, 1, 2, 3]\n'
    out = run(load(write(tmp_path, text)), tmp_path / "out", workers=2)
    assert out.counts == {"ok": 4}, out.runs[["status", "message"]]


@pytest.mark.campaign
def test_failed_runs_are_recorded_and_retried_on_request(tmp_path):
    text = ('[base.sim]\nduration = 0.2\n[grid]\n"disturbances.steps" = [[], [[1, 0.1, 1e4]]]\n'
            '[base.disturbances]\nu_max = 1.0\n')
    path, out = write(tmp_path, text), tmp_path / "out"
    first = CliRunner().invoke(cli, ["campaign", "run", str(path), "--out", str(out)])
    assert first.exit_code == 1 and "1 diverged, 1 tube_violated" in first.output
    again = CliRunner().invoke(cli, ["campaign", "run", str(path), "--out", str(out), "--retry-failed"])
    assert again.exit_code == 1 and "(1 already recorded)" in again.output


@pytest.mark.campaign
def test_an_output_folder_of_another_campaign_is_refused(tmp_path, small_reference):
    out = tmp_path / "out"
    run(load(write(tmp_path, '[base.sim]\nduration = 0.1\n')), out, workers=1)
    result = CliRunner().invoke(cli, ["campaign", "run", str(write(tmp_path, SMALL, "small.toml")), "--out", str(out)])
    assert result.exit_code == 2 and "holds another campaign" in result.output


@pytest.mark.campaign
def test_plan_status_and_report(tmp_path, small_reference):
    path = write(tmp_path, SMALL)
    shown = CliRunner().invoke(cli, ["campaign", "plan", str(path)])
    assert shown.exit_code == 0 and shown.output.startswith("small: 8 runs over 3 axes")
    assert len(plan(load(path))) == 8
    out = tmp_path / "out"
    run(load(path), out, workers=2)
    st_ = CliRunner().invoke(cli, ["campaign", "status", str(out)])
    assert "8/8 runs recorded" in st_.output
    js = CliRunner().invoke(cli, ["campaign", "status", str(out), "--json"])
    assert js.exit_code == 0, js.output
    assert json.loads(js.output) == json.loads(json.dumps(status(out)))
    assert json.loads(js.output)["recorded"] == 8 and sum(json.loads(js.output)["counts"].values()) == 8
    rep = CliRunner().invoke(cli, ["campaign", "report", str(out), "--overlay", small_reference[0].run_id[0][:8]])
    assert rep.exit_code == 0, rep.output
    assert (out / "report" / "settling_time.png").stat().st_size > 5000  # both joints
    assert (out / "report" / "overlay.png").is_file() and (out / "report" / "summary.csv").is_file()


def _documented(section: str):
    text = (ROOT / "docs" / "results.md").read_text().split(f"## {section}", 1)[1].split("\n## ", 1)[0]
    names = set(re.findall(r"^\| `([^`]+)` \|", text, re.MULTILINE))
    patterns = [re.compile(p) for p in re.findall(r"^\| pattern `([^`]+)` \|", text, re.MULTILINE)]
    return names, patterns


@pytest.mark.campaign
@pytest.mark.parametrize("section", ["runs.parquet", "timeseries"])
def test_the_written_schema_is_the_documented_one(section, small_reference):
    names, patterns = _documented(section)
    if section == "runs.parquet":
        columns = set(small_reference[0].columns) | set(TIMING_COLUMNS)
    else:
        columns = set(next(iter(small_reference[1].values())).columns)
    assert names <= columns, names - columns
    undocumented = {c for c in columns if c not in names and not any(p.fullmatch(c) for p in patterns)}
    assert undocumented == set()


@pytest.mark.campaign
def test_convergence_campaign_reports_first_order_against_the_continuous_run(tmp_path):
    text = (ROOT / "campaigns" / "convergence.toml").read_text().replace("[base]", "[base.sim]\nduration = 1.0\n\n[base]")
    out = tmp_path / "out"
    result = run(load(write(tmp_path, text)), out, workers=2)
    assert result.exit_code() == 0
    from crtube.campaigns import report
    r = report.report(out)
    assert (out / "report" / "convergence.png").is_file()
    d = r.table["max_dtheta_vs_continuous"].dropna()
    h = np.array([idx[1] for idx in d.index])
    ratio = d.to_numpy() / h  # first order: the error over h is the same for every h (7.8 over the first second)
    assert ratio.max() / ratio.min() < 1.1 and np.all((ratio > 5) & (ratio < 10)), dict(zip(h, ratio, strict=True))


def test_shipped_campaigns_expand():
    expected = {"paper": 18, "convergence": 7, "robustness/amplitude_frequency": 280, "robustness/mismatch": 200,
                "robustness/noise_delay": 128, "robustness/actuator_limit": 48, "robustness/quick": 24, "fidelity": 96,
                "optimality": 6, "robustness/bench": 126, "robustness/bench_rod": 576}
    shipped = sorted(p for p in (ROOT / "campaigns").rglob("*.toml"))
    assert {str(p.relative_to(ROOT / "campaigns").with_suffix("")) for p in shipped} == set(expected)
    for path in shipped:
        assert len(load(path).runs) == expected[str(path.relative_to(ROOT / "campaigns").with_suffix(""))], path


@pytest.mark.campaign
def test_the_fidelity_campaign_finds_what_docs_rod_plant_md_says(tmp_path):
    """On the damped rod with its disks (N = 5, 10, 20) and the ideal torque source both laws at
    their defaults diverge within three control periods, with either design model; the paper's law
    is refused at h = 1e-3; on the tendon drive the robust law holds the tube at h = 1e-4 on every N
    (docs/rod-plant.md, "The fidelity campaign"). The campaign's other 66 cells are left out: they
    take most of its 25 minutes."""
    campaign = load(ROOT / "campaigns" / "fidelity.toml")
    ideal = [r for r in campaign.runs if r.zip_label == "ideal"]
    drive = [r for r in campaign.runs if r.zip_label == "tendon drive" and r.axes["controller.law"] == "robust"
             and r.axes["sim.h"] == 1e-4]
    assert (len(ideal), len(drive)) == (24, 6)
    campaign.runs = ideal + drive
    runs = run(campaign, tmp_path / "out", workers=2).runs
    on_drive = runs["drive.model"] == "tendon"
    refused = runs[runs.status == "refused"]
    assert len(refused) == 6 and set(refused["controller.law"]) == {"proposed"} and set(refused["sim.h"]) == {1e-3}
    diverged = runs[(runs.status == "diverged") & ~on_drive]
    assert len(diverged) == 18 and (diverged.t_reached <= 3 * diverged["sim.h"] + 1e-12).all()
    assert (runs[on_drive].status == "ok").all() and on_drive.sum() == 6
