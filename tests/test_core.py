"""The core's single mechanisms: named layouts, one status mapping on every path, one scenario
loader and dotted-path setter, and compiled code cached per build."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import crtube
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from crtube.campaigns import parse
from crtube.campaigns.runner import EXECUTORS
from crtube.cli.main import cli
from crtube.controller import Result, Scenario, law, paper_case, scenario
from crtube.controller.engine import Prepared
from crtube.controller.layouts import ModelParam, Param, record_columns
from crtube.controller.simulate import run
from crtube.controller.status import Status
from crtube.fmu import build, variables
from crtube.fmu.checksum import SUBPACKAGES, code_checksum, package_dirs

METHODS = ("fast", "fmpy", "continuous")
ROOT = Path(__file__).resolve().parents[1]


# ---- layouts --------------------------------------------------------------------------------

def test_the_model_layout_is_the_fmus_parameter_table():
    assert [p.name for p in ModelParam] == [v.name for v in variables.PLANT_PARAMETERS]
    assert list(ModelParam) == list(range(len(ModelParam)))


def test_the_parameter_layout_holds_every_controller_field():
    resolved = {"law", "boundary", "q0_1", "q0_2", "sign_1", "sign_2"}  # fields made from others
    # robust_flex's delay, filter lag, gains and observer, made by its bandwidth rule (docs/controller.md),
    # the sensor filter's two terms, and the tendon drive's T_a it inverts and the torque a pair
    # delivers (with drive.model = "tendon", else 0)
    resolved |= {"flex_delay", "flex_lag", "flex_mu", "flex_gamma", "flex_l1", "flex_l2", "flex_l3", "flex_drive",
                 "flex_pair", "flex_lag2"}
    # params: a plug-in law's own vector; fmu*: the controller FMU's, which keeps its own
    fields = set(scenario.CONTROLLER_DEFAULTS) - {"q0", "params", "fmu", "fmu_map", "fmu_parameters"}
    assert set(Param.__members__) == fields | resolved
    assert list(Param) == list(range(len(Param)))
    cp = paper_case(3).controller_vector()
    assert cp[Param.Tp] == 0.5 and cp[Param.Tc] == 0.5 and cp[Param.law] == law.Law.proposed


def test_record_columns_follow_the_layouts():
    cols = record_columns(2)
    assert cols[:9] == ("t", "yr1", "yr2", "dyr1", "dyr2", "theta1", "theta2", "omega1", "omega2")
    assert cols[9:9 + len(law.MONITOR)] == law.MONITOR
    assert cols[-8:] == ("Wa_0_1", "Wa_0_2", "Wa_1_1", "Wa_1_2", "Wc_0_1", "Wc_0_2", "Wc_1_1", "Wc_1_2")


# ---- one fault, one status, on every path ---------------------------------------------------

def _prepared(settings: list[str], steps=None) -> Prepared:
    prep = Prepared(paper_case(1).with_overrides(["sim.duration=0.2", "sim.h=1e-4", *settings]))
    if steps is not None:
        # a programmatic caller can hand the loop what no scenario file passes: a NaN torque
        prep.dist = prep.dist._replace(steps=np.array(steps, dtype=float))
    return prep


@pytest.mark.parametrize("method", METHODS)
def test_a_state_that_runs_away_is_diverged_on_every_path(method):
    r = run(_prepared(["disturbances.steps=[[1, 0.1, 1e4]]", "disturbances.u_max=1.0"]), method)
    assert r.status == Status.diverged and "diverged at t = 0.1" in r.message, r.message
    assert not r.status.completed and "\n" not in r.message


@pytest.mark.parametrize("method", METHODS)
def test_an_input_the_fmu_refuses_is_failed_on_every_path(method):
    r = run(_prepared([], steps=[[2, 0.05, np.nan]]), method)
    assert r.status == Status.failed and "the plant FMU returned an error at t = 0.05" in r.message, r.message
    assert np.isfinite(r.to_pandas()[["u1", "u2"]]).all().all()


def test_the_cli_exit_code_follows_the_status(tmp_path):
    ok = CliRunner().invoke(cli, ["simulate", "--case", "paper1", "--set", "sim.duration=0.01"])
    bad = CliRunner().invoke(cli, ["simulate", "--case", "paper1", "--set", "sim.duration=0.2", "--set",
                                   "disturbances.steps=[[1, 0.1, 1e4]]", "--set", "disturbances.u_max=1.0"])
    assert ok.exit_code == 0 and "crtube: ok:" in ok.output
    assert bad.exit_code == 1 and "crtube: diverged:" in bad.output


def _command(*path: str):
    command = cli
    for part in path:
        command = command.commands[part]
    return command


def _param(path: tuple[str, ...], name: str):
    return next(p for p in _command(*path).params if p.name == name)


def test_the_cli_mirrors_the_api_its_scenario_source_and_its_tables():
    for path in (("simulate",), ("scenario", "show"), ("fmu", "export-controller"), ("fmu", "export-system")):
        assert {p.name for p in _command(*path).params} >= {"scenario_file", "case", "law_name", "settings"}, path
    assert tuple(_param(("simulate",), "method").type.choices) == scenario.METHODS
    assert tuple(_param(("simulate",), "case").type.choices) == tuple(f"paper{n}" for n in scenario.PAPER_CASES)
    assert tuple(_param(("campaign", "run"), "executor_name").type.choices) == EXECUTORS
    assert tuple(_param(("fmu", "build"), "fmi_version").type.choices) == tuple(map(str, build.FMI_VERSIONS))
    assert tuple(_param(("fmu", "build"), "model").type.choices) == scenario.BY_SECTION["plant"]["model"].choices
    assert _command("campaign", "report").name == "report"


@pytest.mark.parametrize("args, field", [(["simulate", "--case", "paper4"], "'--case'"),
                                         (["campaign", "run", "c.toml", "--out", "o", "--executor", "k8s"], "'--executor'"),
                                         (["simulate", "--bogus"], "'--bogus'"), (["nope"], "'nope'")])
def test_what_click_refuses_is_one_line_naming_the_field_and_exit_2(args, field):
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 2 and res.output.startswith("crtube: error: ") and res.output.count("\n") == 1, res.output
    assert field in res.output


# ---- one scenario loader, one dotted-path setter --------------------------------------------

def test_a_scenario_file_with_a_table_reference_survives_out(tmp_path):
    t = np.linspace(0.0, 0.05, 11)
    pd.DataFrame({"t": t, "y_r1": 0.2 + 0.1 * t, "y_r2": 0.3 - 0.1 * t}).to_csv(tmp_path / "ref.csv", index=False)
    (tmp_path / "s.toml").write_text('reference = { kind = "table", path = "ref.csv" }\n[sim]\nduration = 0.02\n')
    out = tmp_path / "r.parquet"
    res = CliRunner().invoke(cli, ["simulate", str(tmp_path / "s.toml"), "--out", str(out)])
    assert res.exit_code == 0, res.output
    back = Result.from_parquet(out)
    assert back.scenario.name == "s" and Path(back.scenario.base_dir) == tmp_path.resolve()
    assert back.scenario == Scenario.load(tmp_path / "s.toml")


def test_set_and_campaign_axes_share_one_setter_and_its_errors(tmp_path):
    with pytest.raises(ValueError, match=r"^controller\.Tp\.x: controller\.Tp is not a table"):
        paper_case(1).with_overrides(["controller.Tp.x=1"])
    with pytest.raises(ValueError, match=r"^controller\.Tp\.x: controller\.Tp is not a table"):
        parse({"base": {"controller": {"Tp": 0.3}}, "grid": {"controller.Tp.x": [1]}})
    with pytest.raises(ValueError, match=r"^controller\.nope: unknown field"):
        paper_case(1).with_overrides(["controller.nope=1"])
    with pytest.raises(ValueError, match=r"controller\.nope: unknown field"):
        parse({"grid": {"controller.nope": [1]}})
    # the same setting reaches the same scenario either way
    a = paper_case(1).with_overrides(["disturbances.u_max=2.5"])
    b = parse({"base": {"reference": paper_case(1).reference}, "grid": {"disturbances.u_max": [2.5]}}).runs[0].scenario
    assert a.disturbances == b.disturbances


def test_plant_bounds_come_from_the_fmus_table():
    for name, bad in (("l1", 0.0), ("J2", -1e-9), ("mounting", 3), ("E", -2.1e11)):
        problem = variables.check_parameter(name, bad)
        assert problem
        with pytest.raises(ValueError, match=rf"^plant\.{name}: .* {problem}"):
            Scenario.from_dict({"plant": {name: bad}})


# ---- packaging ------------------------------------------------------------------------------

def test_crtube_and_its_subpackages_come_from_one_install():
    dirs = package_dirs()
    assert len({d.parent for d in dirs}) == 1, dirs  # installed: inside crtube/; editable: the checkout's folders
    assert getattr(crtube, "__file__", None) is None  # a namespace: no folder of a checkout can stand for it
    assert not hasattr(crtube, "setup")


def test_the_code_checksum_is_the_same_for_the_wheels_layout(tmp_path):
    """Installed, the subpackages sit in site-packages/crtube/; editable, they are the checkout's
    folders: the same sources give the same checksum either way."""
    root = tmp_path / "site" / "crtube"
    for name, d in zip(SUBPACKAGES, package_dirs(), strict=True):
        shutil.copytree(d, root / name.split(".")[1], ignore=shutil.ignore_patterns("__pycache__"))
    code = "from crtube.fmu.checksum import code_checksum, package_dirs; print(package_dirs()[0], code_checksum())"
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": str(root.parent)},
                         capture_output=True, text=True, check=True)
    where, checksum = out.stdout.split()
    assert Path(where) == (root / "fmu").resolve()
    assert checksum == code_checksum()


@pytest.mark.slow
@pytest.mark.skipif(not (ROOT / ".git").exists(), reason="not a git checkout")
def test_an_installed_package_records_the_checkout_it_was_built_from(tmp_path):
    """pip install . (not editable) of a checkout with an edited tracked file: the build the
    manifests record names the checkout's commit, dirty. Installed with --target beside this
    interpreter's packages (a venv of its own would not see them)."""
    src, site = tmp_path / "src", tmp_path / "site"
    subprocess.run(["git", "clone", "--quiet", "--no-hardlinks", str(ROOT), str(src)], check=True)
    commit = subprocess.run(["git", "-C", str(src), "rev-parse", "HEAD"], capture_output=True, text=True,
                            check=True).stdout.strip()
    (src / "README.md").write_text((src / "README.md").read_text() + "\nedited\n")
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(site), str(src)],
                   check=True, capture_output=True)
    code = ("import json, crtube.fmu.provenance as p, crtube.campaigns.identity as i; "
            "print(json.dumps([p.__file__, i.build()]))")
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": str(site)}, cwd=tmp_path,
                         capture_output=True, text=True, check=True)
    where, built = json.loads(out.stdout)
    assert Path(where).resolve().is_relative_to(site.resolve())
    assert (built["git_commit"], built["git_dirty"]) == (commit, True)
    assert json.loads((site / "crtube" / "fmu" / "built_from.json").read_text()) == {"git_commit": commit,
                                                                                     "git_dirty": True}


def test_from_the_repository_root_python_imports_the_installed_package():
    """Python puts its working directory (python -c, python -m) first on sys.path: from the
    repository root the package is still the installed one (in CI a non-editable install), and
    python -m pytest collects there."""
    code = "import json, crtube.campaigns, crtube.cli, crtube.fmu.checksum as c; print(json.dumps(list(map(str, c.package_dirs()))))"
    found = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert json.loads(found.stdout) == [str(d) for d in package_dirs()]
    collected = subprocess.run([sys.executable, "-m", "pytest", "--co", "-q", "-p", "no:cacheprovider",
                                "tests/test_scenario.py"], check=False, cwd=ROOT, capture_output=True, text=True)
    assert collected.returncode == 0, collected.stdout + collected.stderr
    assert re.search(r"^\d+ tests collected", collected.stdout, re.MULTILINE), collected.stdout


# ---- compiled once --------------------------------------------------------------------------

_PROBE = textwrap.dedent("""
    import json, sys
    from crtube.controller import Controller, engine, law, paper_case, simulate
    if sys.argv[1] == "loop":
        simulate(paper_case(1), duration=0.001)
        f = engine.loop
    else:
        f = law.control
    u = Controller(paper_case(1)).step(0.01, [0.25, 0.2], [0.1, -0.1], [0.2, 0.3], [2.0, 2.0], [0.0, 0.0], 1e-5)
    print(json.dumps({"u": list(u), "misses": sum(f.stats.cache_misses.values()),
                      "hits": sum(f.stats.cache_hits.values())}))
    """)


def _probe(cache: Path, what: str, pythonpath: Path | None = None) -> dict:
    env = {**os.environ, "CRTUBE_CACHE_DIR": str(cache)}
    if pythonpath:
        env["PYTHONPATH"] = str(pythonpath)
    out = subprocess.run([sys.executable, "-c", _PROBE, what], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_a_second_process_loads_the_compiled_loop_instead_of_compiling(tmp_path):
    first, second = _probe(tmp_path, "loop"), _probe(tmp_path, "loop")
    assert first["misses"] == 1 and first["hits"] == 0
    assert second["misses"] == 0 and second["hits"] == 1
    assert first["u"] == second["u"]


@pytest.mark.slow
def test_an_edit_to_a_called_function_in_another_file_is_compiled_anew(tmp_path):
    """law.control calls nominal.drift from another file: numba alone would load the stale
    law.control from its cache; the cache keyed by the code checksum does not."""
    site = tmp_path / "site"
    root = site / "crtube"
    for name, d in zip(SUBPACKAGES, package_dirs(), strict=True):
        shutil.copytree(d, root / name.split(".")[1], ignore=shutil.ignore_patterns("__pycache__", "build"))
    cache = tmp_path / "cache"
    before = _probe(cache, "law", site)
    nominal = root / "controller" / "nominal.py"
    text = nominal.read_text()
    old = "return (M22 * r1 - M12 * r2) / det"
    assert old in text
    nominal.write_text(text.replace(old, "return 2.0 * (M22 * r1 - M12 * r2) / det"))
    after = _probe(cache, "law", site)
    assert after["u"] != before["u"]
    assert len(list((cache / "numba").iterdir())) == 2
