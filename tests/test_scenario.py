"""The scenario field table: defaults, checks and docs/scenario.md from one table; `crtube scenario
show` round trips; named disturbance components; values that could only fail at run time are
refused when the scenario is read."""

from __future__ import annotations

import dataclasses
import json
import math
import textwrap
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from crtube.campaigns import parse
from crtube.cli.main import cli
from crtube.controller import Scenario, disturbances, paper_case, references, scenario, simulate
from crtube.controller.engine import Prepared
from crtube.controller.fields import REQUIRED, SameAs
from crtube.controller.scenario_doc import markdown, toml_value
from crtube.fmu import variables
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]
RESPIRATION = {"kind": "sine", "amplitude": 0.05, "frequency": 0.25, "joints": [1, 2]}
RESPIRATION_TOML = '{ kind = "sine", amplitude = 0.05, frequency = 0.25, joints = [1, 2] }'


def refusal(d: dict | None = None, settings: list[str] = ()) -> str:
    """The one-line message a scenario is refused with."""
    with pytest.raises(ValueError) as exc:
        paper_case(1).with_overrides(list(settings)) if d is None else Scenario.from_dict(d)
    message = str(exc.value)
    assert "\n" not in message
    return message


# ---- one table ----------------------------------------------------------------------------------

def test_docs_scenario_md_is_the_table_written_out():
    """Regenerate with: python -m crtube.controller.scenario_doc > docs/scenario.md"""
    assert (ROOT / "docs" / "scenario.md").read_text() == markdown()


def test_every_field_has_a_type_a_description_and_a_default_its_own_check_accepts():
    for f in scenario.FIELDS:
        assert f.type.name and f.description and f.section and f.name, f
        if f.default is REQUIRED or isinstance(f.default, SameAs):
            continue
        f.check(f.path, f.default)
    Scenario().validate()
    assert scenario.CONTROLLER_DEFAULTS == scenario.defaults_for("controller")


def test_plant_and_model_fields_are_the_fmus_parameter_table():
    for section in ("plant", "model"):
        fields = {k: f for k, f in scenario.BY_SECTION[section].items() if k not in scenario.PLANT_CHOICE_KEYS}
        assert list(fields) == [v.name for v in variables.PLANT_PARAMETERS]
        assert {k: f.unit for k, f in fields.items()} == {v.name: v.unit for v in variables.PLANT_PARAMETERS}
    own = {k: v for k, v in scenario.defaults_for("plant").items() if k not in scenario.PLANT_CHOICE_KEYS}
    model = {k: v for k, v in scenario.defaults_for("model").items() if k not in scenario.PLANT_CHOICE_KEYS}
    assert own == variables.parameter_defaults() == model
    assert scenario.defaults_for("model")["rho_l"] == 0.0  # the design model's own: the paper's lumped model
    assert scenario.MISMATCH_KEYS == tuple(scenario.BY_SECTION["mismatch"])


def test_reference_defaults_come_from_the_table():
    for kind in ("sine", "step_ramp"):
        explicit = references.resolved({"kind": kind})
        assert set(explicit) - {"kind"} == {f.name for f in references.FIELDS if f.kinds and kind in f.kinds}
        a, b = references.build({"kind": kind}), references.build(explicit)
        assert np.array_equal(a.params, b.params) and a.kind == b.kind
    mj = references.resolved({"kind": "min_jerk", "offset": [0.1, 0.2], "stop": [0.3, 0.3], "duration": 1.0})
    assert mj["start"] == [0.1, 0.2] and mj["t0"] == 0.0
    assert Scenario.from_dict({"reference": {}}).reference == {}  # kind defaults to sine


def test_every_field_refuses_a_value_of_the_wrong_type_naming_it():
    for f in scenario.FIELDS:
        bad = {"not": "this"} if f.name != "components" else {"x": 1}
        if f.section == "reference":
            kind = f.kinds[0] if f.kinds else "sine"
            needed = {g.name: [0.3, 0.3] if g.type.name.startswith("[") else ("f.csv" if g.name == "path" else 1.0)
                      for g in references.FIELDS if g.kinds and kind in g.kinds and g.default is REQUIRED}
            needed["components"] = [[0.1, 1.0, 0.0]] if kind == "multisine" else needed.get("components")
            d = {"reference": {k: v for k, v in {"kind": kind, **needed, f.name: bad}.items() if v is not None}}
        elif f.section.startswith("disturbances.components"):
            kind = (f.kinds or ("sine",))[0]
            c = {**RESPIRATION, "kind": kind, f.name: bad}
            if kind in disturbances.STEPS:
                c.pop("frequency")
                c.setdefault("time", 1.0)
            if kind in disturbances.ON_TIP:
                c.pop("joints")
            d = {"disturbances": {"components": {"c": c}}}
        else:
            d = {f.section: {f.name: bad}}
        message = refusal(d)
        assert message.startswith(f.path.replace("NAME", "c")), (f.path, message)


@pytest.mark.parametrize("setting,message", [
    ("controller.Tp=-1", "controller.Tp: -1 must be > 0"),
    ("controller.eps_min=0.5", "controller.eps_min: 0.5 must be < 0.5"),
    ("controller.neurons=65", "controller.neurons: 65 must be <= 64"),
    ("controller.neurons=2.5", "controller.neurons: expected a whole number, got 2.5"),
    ("controller.q0=[1, -1]", "controller.q0[1]: -1 must be > 0"),
    ("sim.substeps=0", "sim.substeps: 0 must be >= 1"),
    ("sim.seed=inf", "sim.seed: inf is not finite"),
    ("disturbances.u_max=-inf", "disturbances.u_max: -inf is not finite"),
    ("disturbances.sines=[[3, 0.1, 1.0, 0.0]]", "disturbances.sines[0][0]: joint 3 is not 1 or 2"),
    ("initial.theta=[0.1]", "initial.theta: expected a list of 2 numbers"),
    ("plant.mounting=3", "plant.mounting: 3 must be a whole number from 0 to 2"),
    ("mismatch.E=1e308", "plant.E: inf is not finite"),
    ("reference.omega=nan", "reference.omega: nan is not finite"),
    ("controller.Tp=1" + "0" * 400, "controller.Tp: a whole number of 1329 bits is out of range"),
])
def test_bad_values_are_refused_in_one_line_naming_the_field(setting, message):
    assert refusal(settings=[setting]).startswith(message)


def test_a_default_can_depend_on_the_law(monkeypatch):
    tp = scenario.BY_SECTION["controller"]["Tp"]
    monkeypatch.setitem(scenario.BY_SECTION["controller"], "Tp", dataclasses.replace(tp, by_law={"no_rl": 0.5}))
    assert scenario.defaults_for("controller", "no_rl")["Tp"] == 0.5
    assert scenario.defaults_for("controller")["Tp"] == 0.25
    assert Scenario.from_dict({"controller": {"law": "no_rl"}}).controller["Tp"] == 0.5
    # a field at the old law's default follows the new law; one set keeps its value
    assert paper_case(1).with_overrides(['controller.law="no_rl"']).controller["Tp"] == 0.5
    assert paper_case(1).with_overrides(['controller.law="no_rl"', "controller.Tp=0.3"]).controller["Tp"] == 0.3
    assert paper_case(1).with_overrides(["controller.Tp=0.3"]).with_overrides(['controller.law="no_rl"']) \
        .controller["Tp"] == 0.3


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(
    st.sampled_from([*scenario.SECTIONS, "name", "x"]),
    st.dictionaries(st.sampled_from([*{f.name for f in scenario.FIELDS}, "respiration", "x"]),
                    st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=4),
                                 lambda inner: st.lists(inner, max_size=3) | st.dictionaries(
                                     st.sampled_from(["kind", "amplitude", "joints", "time", "x"]), inner, max_size=3),
                                 max_leaves=8), max_size=4) | st.integers(),
    max_size=4))
def test_random_scenarios_are_accepted_or_refused_with_a_value_error(d):
    try:
        Scenario.from_dict(d)
    except ValueError as exc:
        assert "\n" not in str(exc)


# ---- values that would only fail at run time ----------------------------------------------------

@pytest.mark.parametrize("settings,key", [
    (["sim.record_every=1e300"], "sim.record_every"),
    (["sim.duration=1e300"], "sim.duration"),
    (["sim.h=1e-300"], "sim.duration"),
    (["sim.substeps=100000"], "sim.substeps"),
    (["disturbances.delay_steps=1e15"], "disturbances.delay_steps"),
    (["sim.duration=200", "sim.record_every=1", "disturbances.delay_steps=10000001"], "disturbances.delay_steps"),
    (["disturbances.noise_dt=1e-300", "disturbances.torque_noise=0.01"], "disturbances.noise_dt"),
    (["disturbances.meas_noise_dt=1e-300", "disturbances.theta_noise=0.01"], "disturbances.meas_noise_dt"),
    (["disturbances.meas_noise_dt=1e-300", "disturbances.omega_noise=0.01"], "disturbances.meas_noise_dt"),
    ([f"sim.seed={2**64}"], "sim.seed"),
    ([f"sim.seed={2**63}"], "sim.seed"),
    (["sim.duration=100", "sim.record_every=1e-5"], "sim.record_every"),
])
def test_what_a_run_could_not_take_is_refused_when_read(settings, key):
    assert refusal(settings=settings).startswith(f"{key}: ")


def test_the_limits_themselves_are_accepted():
    paper_case(1).with_overrides([f"sim.seed={2**63 - 1}"])
    paper_case(1).with_overrides(["sim.duration=1e4", "sim.record_every=1.0"])  # 1e9 steps
    paper_case(1).with_overrides(["disturbances.noise_dt=1e-300"])  # no torque noise: no samples drawn
    big = paper_case(1).with_overrides(["sim.duration=40", "sim.record_every=1e-5"])
    assert big.record_bytes() <= scenario.MAX_RECORD_BYTES < 2 * big.record_bytes()


def test_the_limits_are_refused_at_plan_time(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(textwrap.dedent("""
        [base.reference]
        kind = "sine"
        [grid]
        "sim.record_every" = [1e-3, 1e300]
        """))
    res = CliRunner().invoke(cli, ["campaign", "plan", str(path)])
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1 and "sim.record_every" in res.output


@pytest.mark.parametrize("settings", [[], ["sim.record_every=0.0123", "sim.h=1e-4"], ["controller.neurons=12",
                                                                                     "sim.duration=0.5"]])
def test_record_bytes_is_what_the_loop_allocates(settings):
    sc = paper_case(1).with_overrides(settings)
    assert sc.record_bytes() == Prepared(sc).record().nbytes


# ---- named disturbance components ---------------------------------------------------------------

def test_components_are_rows_of_the_sines_and_steps_arrays():
    named = paper_case(1).with_overrides([
        f"disturbances.components.respiration={RESPIRATION_TOML}",
        'disturbances.components.push={kind = "step", amplitude = -0.2, time = 0.1, joints = [2]}',
        "disturbances.sines=[[1, 0.01, 3.0, 0.5]]"])
    assert named.disturbances["components"]["respiration"]["phase"] == 0.0
    sines = "[[1, 0.01, 3.0, 0.5], [1, 0.05, 0.25, 0.0], [2, 0.05, 0.25, 0.0]]"
    rows = paper_case(1).with_overrides([f"disturbances.sines={sines}", "disturbances.steps=[[2, 0.1, -0.2]]"])
    a, b = (disturbances.build(sc.disturbances, sc.sim["seed"], 1.0) for sc in (named, rows))
    assert np.array_equal(a.sines, b.sines) and np.array_equal(a.steps, b.steps)
    ra = simulate(named, duration=0.2).to_pandas()
    rb = simulate(rows, duration=0.2).to_pandas()
    assert ra.equals(rb) and ra["d2"].iloc[-1] != 0.0


def test_the_order_components_are_written_in_does_not_change_the_run():
    one = {"a": RESPIRATION, "b": {**RESPIRATION, "amplitude": 0.03, "frequency": 1.7}}
    two = dict(reversed(one.items()))
    build = [disturbances.build(Scenario.from_dict({"disturbances": {"components": c}}).disturbances, 0, 1.0)
             for c in (one, two)]
    assert np.array_equal(build[0].sines, build[1].sines)


def test_a_campaign_sweeps_a_components_field():
    base = {"reference": paper_case(1).reference, "sim": {"duration": 0.5},
            "disturbances": {"components": {"respiration": RESPIRATION}}}
    c = parse({"base": base, "grid": {"disturbances.components.respiration.amplitude": [0.0, 0.01, 0.05]}})
    assert [r.scenario.disturbances["components"]["respiration"]["amplitude"] for r in c.runs] == [0.0, 0.01, 0.05]
    # a misspelt name makes a component of its own, which lacks its kind
    with pytest.raises(ValueError, match=r"disturbances\.components\.respiraton\.kind: missing"):
        parse({"base": base, "grid": {"disturbances.components.respiraton.amplitude": [0.01]}})
    with pytest.raises(ValueError, match=r"disturbances\.components\.respiration\.time: unknown field for kind"):
        parse({"base": base, "grid": {"disturbances.components.respiration.time": [1.0]}})


# ---- crtube scenario show -----------------------------------------------------------------------

def _shown(tmp_path: Path, args: list[str], name="shown.toml") -> Path:
    res = CliRunner().invoke(cli, ["scenario", "show", *args])
    assert res.exit_code == 0, res.output
    path = tmp_path / name
    path.write_text(res.stdout)
    return path


@pytest.mark.parametrize("args", [
    ["--case", "paper1"], ["--case", "paper2"], ["--case", "paper3", "--controller", "pt_smc"],
    ["--case", "paper1", "--set", 'controller.q0="auto"', "--set", "initial.theta=[0.5, 0.1]",
     "--set", "disturbances.u_max=2.5", "--set", "plant.m1=0.02", "--set", "mismatch.E=0.99",
     "--set", "model.b1=0.001", "--set", f"disturbances.components.respiration={RESPIRATION_TOML}",
     "--set", "disturbances.steps=[[1, 0.5, 0.1]]", "--set", "sim.seed=12345678901234"],
    ["--case", "paper1", "--set", 'controller.boundary="funnel"', "--set", "controller.q0=[0.5, 0.75]"],
    ["--case", "paper2", "--set", 'reference.kind="min_jerk"', "--set", "reference.stop=[0.4, 0.4]",
     "--set", "reference.duration=1.0", "--set", "reference.t0=0.1"],
])
def test_show_prints_toml_that_reads_back_to_the_same_scenario(tmp_path, args):
    path = _shown(tmp_path, args)
    back = Scenario.load(path)
    sc = paper_case(int(args[1][-1]))
    rest = args[2:]
    law = [rest[i + 1] for i in range(len(rest)) if rest[i] == "--controller"]
    sets = [rest[i + 1] for i in range(len(rest)) if rest[i] == "--set"]
    sc = sc.with_overrides([*([f'controller.law="{law[0]}"'] if law else []), *sets])
    assert back.to_dict() == sc.to_dict()
    assert dataclasses.replace(back, base_dir=None) == sc


def test_a_shown_scenario_runs_as_the_case_does(tmp_path):
    path = _shown(tmp_path, ["--case", "paper1", "--set", "sim.duration=0.05"])
    direct = CliRunner().invoke(cli, ["simulate", "--case", "paper1", "--set", "sim.duration=0.05", "--metrics", "-"])
    shown = CliRunner().invoke(cli, ["simulate", str(path), "--metrics", "-"])
    assert direct.exit_code == shown.exit_code == 0, shown.output
    a, b = json.loads(direct.stdout), json.loads(shown.stdout)
    a.pop("wall_time"), b.pop("wall_time")
    assert a == b


def test_show_of_a_table_reference_writes_a_path_that_works_anywhere(tmp_path):
    t = np.linspace(0.0, 0.05, 11)
    pd.DataFrame({"t": t, "y_r1": 0.2 + t, "y_r2": 0.3 - t}).to_csv(tmp_path / "ref.csv", index=False)
    (tmp_path / "s.toml").write_text('name = "a \\"quoted\\" name é"\nreference = { kind = "table", path = "ref.csv" }\n'
                                     "[sim]\nduration = 0.02\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    back = Scenario.load(_shown(elsewhere, [str(tmp_path / "s.toml")]))
    original = Scenario.load(tmp_path / "s.toml")
    assert Path(back.reference["path"]) == (tmp_path / "ref.csv").resolve()
    assert back.name == original.name == 'a "quoted" name é'
    assert {**back.to_dict(), "reference": None} == {**original.to_dict(), "reference": None}
    assert np.array_equal(references.build(back.reference).coeffs,
                          references.build(original.reference, original.base_dir).coeffs)


def test_a_scenario_files_overrides_apply_before_it_is_checked(tmp_path):
    """--controller and --set change a FILE's tables before anything is checked, as a campaign's --set
    its [base]: a file the proposed law refuses at h = 1 ms is taken once the law or h is changed."""
    f = tmp_path / "resp_1khz.toml"
    f.write_text('[controller]\nlaw = "proposed"\n\n[sim]\nh = 1e-3\n')
    bad = CliRunner().invoke(cli, ["scenario", "show", str(f)])
    assert bad.exit_code == 2 and bad.output.startswith("crtube: error: sim.h: ") and bad.output.count("\n") == 1
    for args, setting, law, h in ((["--controller", "robust"], 'controller.law="robust"', "robust", 1e-3),
                                  (["--set", 'controller.law="robust"'], 'controller.law="robust"', "robust", 1e-3),
                                  (["--set", "sim.h=1e-4"], "sim.h=1e-4", "proposed", 1e-4)):
        shown = Scenario.load(_shown(tmp_path, [str(f), *args]))
        assert (shown.controller["law"], shown.sim["h"]) == (law, h), args
        assert shown == Scenario.load(f, [setting])  # the API's own rule
    with pytest.raises(ValueError, match=r"^sim\.h: "):
        Scenario.load(f)


def test_show_refuses_bad_input_in_one_line():
    res = CliRunner().invoke(cli, ["scenario", "show", "--case", "paper1", "--set", "sim.seed=-1"])
    assert res.exit_code == 2 and res.output.strip() == "crtube: error: sim.seed: -1 must be >= 0"
    res = CliRunner().invoke(cli, ["scenario", "show"])
    assert res.exit_code == 2 and "give either a scenario file or --case" in res.output


@given(st.recursive(st.booleans() | st.integers(-2**63, 2**63 - 1) | st.floats(allow_nan=False) | st.text(),
                    lambda inner: st.lists(inner, max_size=4), max_leaves=10))
def test_toml_values_read_back_as_the_same_value_and_type(v):
    back = tomllib.loads(f"v = {toml_value(v)}")["v"]
    assert back == v and json.dumps(back) == json.dumps(v)
    assert math.isnan(tomllib.loads(f"v = {toml_value(math.nan)}")["v"])


# ---- validation reads and checks, it never builds or writes ----------------------------------------

def test_validation_evaluates_in_plain_python_what_the_loop_evaluates_compiled(tmp_path):
    """jit.interpreted: the reference and the tube bounds validation checks are the compiled ones'
    numbers, to the bit."""
    from crtube.controller import law
    from crtube.controller.jit import interpreted
    t = np.linspace(0.0, 2.0, 9)
    pd.DataFrame({"t": t, "y_r1": 0.2 + np.sin(t), "y_r2": 0.3 - t * t}).to_csv(tmp_path / "ref.csv", index=False)
    specs = [paper_case(1).reference, paper_case(2).reference,
             {"kind": "multisine", "offset": [0.1, 0.2], "components": [[0.1, 1.0, 0.3], [0.05, 3.0, 0.0]]},
             {"kind": "min_jerk", "offset": [0.1, 0.2], "stop": [0.3, 0.3], "duration": 1.0},
             {"kind": "table", "path": "ref.csv"}]
    for spec in specs:
        ref = references.build(references.resolved(spec), str(tmp_path))
        for t in (0.0, 0.3, 1.7, 2.5, 9.0):
            assert all(np.array_equal(a, b) for a, b in zip(ref(t), ref.plain()(t), strict=True)), (spec, t)
    for sc in (paper_case(1), paper_case(3).with_overrides(['controller.boundary="funnel"', 'controller.q0="auto"'])):
        cp = sc.controller_vector()
        for i in (0, 1):
            for t in (0.0, 0.1, 0.4, 2.0):
                assert law.bounds(cp, i, t) == interpreted(law.bounds)(cp, i, t)


NO_SIDE_EFFECTS = """
import os, sys
from pathlib import Path
from crtube.campaigns import load, plan
from crtube.controller import paper_case

def snapshot():
    return sorted(str(p.relative_to(root)) + ("/" if p.is_dir() else "") for root in roots for p in root.rglob("*"))

roots = [Path(os.environ["CRTUBE_CACHE_DIR"]), Path(os.environ["TMPDIR"])]
before = snapshot()  # numba makes its cache folders, empty, when crtube is imported
sc = paper_case(1).with_overrides(['plant.model="rod"', "plant.segments=3", 'controller.law="robust"'])
sc.validate()
assert len(plan(load(sys.argv[1]))) == 4
after = snapshot()
assert after == before, sorted(set(after) ^ set(before))
assert not any(p.is_file() for root in roots for p in root.rglob("*")), snapshot()
"""


def test_validating_a_rod_scenario_and_planning_its_campaign_build_and_write_nothing(tmp_path):
    """No compilation (C or numba), no FMU extraction, no cache write: the rod FMU is built when a
    run is prepared, not while its scenario is checked or its campaign planned."""
    import os
    import subprocess
    import sys
    campaign = tmp_path / "rod.toml"
    campaign.write_text(textwrap.dedent("""\
        [campaign]
        name = "rod-plan"
        [base]
        reference = { kind = "sine", offset = [0.2, 0.3], amplitude = 1.0, omega = 2.0 }
        [base.plant]
        model = "rod"
        [grid]
        "controller.law" = ["proposed", "robust"]
        "plant.segments" = [2, 4]
        """))
    (tmp_path / "cache").mkdir()
    (tmp_path / "tmp").mkdir()
    env = {**os.environ, "CRTUBE_CACHE_DIR": str(tmp_path / "cache"), "TMPDIR": str(tmp_path / "tmp")}
    proc = subprocess.run([sys.executable, "-c", NO_SIDE_EFFECTS, str(campaign)], env=env, capture_output=True,
                          text=True, cwd=tmp_path, check=False)
    assert proc.returncode == 0, proc.stderr
