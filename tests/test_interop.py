"""The parts as other FMI tools see them: the controller FMU (native, and the pythonfmu one behind
--python), the plant and controller co-simulated by a plain fmpy master, the SSP system file in
fmpy's SSP master and, where they are installed, in OMSimulator and fmusim."""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from crtube.controller import Controller, paper_case, references, simulate
from crtube.controller.fmu_export import export_controller, export_system
from crtube.fmu import fmu_path, loader
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

H = 1e-5
STATES = ("theta1", "theta2", "omega1", "omega2")
ROOT = Path(__file__).resolve().parents[1]


def tool(name: str) -> str | None:
    """An outside FMI tool, if this machine has one: on PATH, or where the docs built it."""
    found = shutil.which(name)
    if found:
        return found
    candidate = Path("/opt/interop/bin") / name
    return str(candidate) if candidate.is_file() and os.access(candidate, os.X_OK) else None


@pytest.fixture(scope="module")
def native_fmu(tmp_path_factory):
    return export_controller(tmp_path_factory.mktemp("native"), paper_case(1))


@pytest.fixture(scope="module")
def python_fmu(tmp_path_factory):
    pytest.importorskip("pythonfmu")
    return export_controller(tmp_path_factory.mktemp("ctl"), paper_case(1), python=True)


def in_fresh_process(fn, *args):
    """Run fn(*args) in a new interpreter. pythonfmu 0.7's binary supports one instance per
    process lifetime: a second one, live or after a free, crashes (NTNU-IHB/PythonFMU#228, #213)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    with ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn")) as pool:
        return pool.submit(fn, *args).result()


def _controller(fmu_path, name="ctl"):
    md = read_model_description(str(fmu_path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu_path)), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=name)
    fmu.instantiate()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}


def _plant():
    pv = loader.value_references()
    fmu = loader.instantiate("CoSimulation", instance_name="plant")
    _restart_plant(fmu, pv)
    return fmu, pv


def _restart_plant(fmu, pv):
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([pv["max_step"]], [H])
    fmu.exitInitializationMode()


def _free(*fmus):
    for fmu in fmus:  # while the interpreter is alive: pythonfmu releases its Python objects here
        fmu.terminate()
        fmu.freeInstance()


def _start(ctl, cv, x0):
    ctl.setupExperiment(startTime=0.0)
    ctl.enterInitializationMode()
    ctl.setReal([cv[n] for n in STATES], list(x0))
    ctl.exitInitializationMode()


def _master(plant, pv, ctl, cv, steps, record_every=100, k0=0):
    """Master order at t_k: set theta_k -> read tau_k -> plant step -> controller step."""
    rows = []
    S = [pv[n] for n in STATES]
    for k in range(k0, k0 + steps + 1):
        t = k * H
        x = plant.getReal(S)
        ctl.setReal([cv[n] for n in STATES], x)
        tau = ctl.getReal([cv["tau1"], cv["tau2"]])
        if k % record_every == 0:
            rows.append([t, *x, *tau])
        if k == k0 + steps:
            break
        plant.setReal([pv["tau1"], pv["tau2"]], tau)
        plant.doStep(currentCommunicationPoint=t, communicationStepSize=H)
        ctl.doStep(currentCommunicationPoint=t, communicationStepSize=H)
    return np.array(rows)


def _cosimulate(fmu_path, steps):
    ctl, cv = _controller(fmu_path)
    p, pv = _plant()
    _start(ctl, cv, p.getReal([pv[n] for n in STATES]))
    got = _master(p, pv, ctl, cv, steps=steps)
    _free(ctl, p)
    return got


def _matches_crtube(got, steps):
    ref = simulate(paper_case(1).with_overrides(['sim.interface="CoSimulation"']), duration=steps * H).to_pandas()
    for j, col in enumerate(("t", *STATES, "u1", "u2")):
        a = ref[col].to_numpy()[:len(got)]
        assert np.abs(a - got[:, j]).max() <= 1e-9 * max(1.0, np.abs(a).max()), col


def test_native_controller_in_a_plain_fmpy_master_matches_crtube_simulate(native_fmu):
    _matches_crtube(_cosimulate(native_fmu, 3000), 3000)


# ---- the pythonfmu controller FMU (--python) ---------------------------------------------------------

def test_python_controller_fmu_validates_with_units_and_a_stable_guid(python_fmu, tmp_path):
    assert validate_fmu(str(python_fmu)) == []
    md = read_model_description(str(python_fmu))
    names = {v.name: v for v in md.modelVariables}
    assert all(names[n].causality == "input" for n in STATES + ("yr1", "dyr1", "ddyr2"))
    assert all(names[n].causality == "output" for n in ("tau1", "tau2", "e1", "b_lo1", "s2", "violated"))
    assert names["Tp"].causality == "parameter" and names["neurons"].type == "Integer"
    assert names["q0_auto"].type == "Boolean" and names["q0_1"].unit == "1"
    assert all(v.unit for v in md.modelVariables if v.type == "Real"), [v.name for v in md.modelVariables
                                                                         if v.type == "Real" and not v.unit]
    assert names["theta1"].unit == "rad" and names["tau1"].unit == "N.m"
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert md.coSimulation.canBeInstantiatedOnlyOncePerProcess
    other = export_controller(tmp_path, paper_case(1).with_overrides(["controller.Tp=0.3"]), python=True)
    assert read_model_description(str(other)).guid == md.guid  # not the time of the export


def test_plant_and_python_controller_fmus_in_a_plain_fmpy_master_match_crtube_simulate(python_fmu):
    _matches_crtube(in_fresh_process(_cosimulate, python_fmu, 3000), 3000)


def _init_mode_outputs(fmu_path, q0_auto):
    ctl, cv = _controller(fmu_path)
    ctl.setupExperiment(startTime=0.0)
    ctl.enterInitializationMode()
    ctl.setBoolean([cv["q0_auto"]], [q0_auto])
    ctl.setReal([cv["theta1"], cv["theta2"]], [0.45, -0.1])
    before = ctl.getReal([cv["tau1"], cv["tau2"], cv["b_lo1"], cv["b_hi2"]])
    ctl.exitInitializationMode()
    after = ctl.getReal([cv["tau1"], cv["tau2"], cv["b_lo1"], cv["b_hi2"]])
    _free(ctl)
    return before, after


def test_python_controller_outputs_in_initialization_mode_and_q0_auto(python_fmu, native_fmu):
    """Reading the outputs in initialization mode is allowed (they are initial unknowns), and
    q0 = "auto" is decided at exitInitializationMode: both FMUs give the same values."""
    before, after = in_fresh_process(_init_mode_outputs, python_fmu, True)
    assert before == after
    assert _init_mode_outputs(native_fmu, True) == (before, after)


@pytest.mark.parametrize("law", ["robust", "robust_flex"])
def test_python_controller_outputs_are_the_loop_s_torques_for_the_observer_laws(law):
    """The torque read at each communication point (before doStep learns) is the one crtube's loop
    applies there, for the laws whose step first takes the sample into an observer: the look is the
    sampled step, not a step of length 0 (which robust_flex refuses with a non-finite torque)."""
    pytest.importorskip("pythonfmu")
    from crtube.controller.fmu_slave import CrtubeControllerBase
    h = 1e-3
    sc = paper_case(1).with_overrides([f"controller.law={law!r}", f"sim.h={h}", f"sim.record_every={h}"])
    rec = simulate(sc, duration=0.05).to_pandas()

    class Slave(CrtubeControllerBase):
        SCENARIO = sc.to_dict()
    slave = Slave(instance_name="ctl")  # the slave's Python side, in this process: no binary, no instance limit
    slave.setup_experiment(0.0)
    slave.theta1, slave.theta2 = rec.theta1[0], rec.theta2[0]
    slave.exit_initialization_mode()
    for k in range(len(rec) - 1):
        slave.theta1, slave.theta2, slave.omega1, slave.omega2 = (rec[n][k] for n in STATES)
        slave._cache = None  # the inputs' setters do this in an FMU
        out = slave._outputs()
        assert (out["tau1"], out["tau2"]) == (rec.u1[k], rec.u2[k]), k
        slave.do_step(k * h, h)


def _state_round_trips(fmu_path):
    ctl, cv = _controller(fmu_path)
    p, pv = _plant()
    x0 = p.getReal([pv[n] for n in STATES])
    _start(ctl, cv, x0)
    first = _master(p, pv, ctl, cv, steps=500)
    c_state, p_state = ctl.getFMUstate(), p.getFMUstate()
    ahead = _master(p, pv, ctl, cv, steps=300, k0=500)
    ctl.setFMUstate(c_state)
    p.setFMUstate(p_state)
    again = _master(p, pv, ctl, cv, steps=300, k0=500)
    blob = ctl.serializeFMUstate(c_state)
    _master(p, pv, ctl, cv, steps=100, k0=800)  # move on, then come back through the bytes
    ctl.setFMUstate(ctl.deSerializeFMUstate(blob))
    p.setFMUstate(p_state)
    through_bytes = _master(p, pv, ctl, cv, steps=300, k0=500)
    ctl.reset()
    p.reset()
    _restart_plant(p, pv)
    _start(ctl, cv, x0)
    after_reset = _master(p, pv, ctl, cv, steps=500)
    _free(ctl, p)
    return first, ahead, again, through_bytes, after_reset


@pytest.mark.parametrize("which", ("native", "python"))
def test_controller_state_round_trips_and_reset_restarts(which, request):
    path = request.getfixturevalue(f"{which}_fmu")
    run = _state_round_trips(path) if which == "native" else in_fresh_process(_state_round_trips, path)
    first, ahead, again, through_bytes, after_reset = run
    assert np.array_equal(again, ahead)
    assert np.array_equal(through_bytes, ahead)
    assert np.array_equal(after_reset, first)


def _torques(fmu_path, reference_inputs, steps=50):
    ctl, cv = _controller(fmu_path)
    p, pv = _plant()
    x0 = p.getReal([pv[n] for n in STATES])
    ref = references.build(paper_case(1).reference)
    names = [cv[n] for n in ("yr1", "yr2", "dyr1", "dyr2", "ddyr1", "ddyr2")]
    ctl.setupExperiment(startTime=0.0)
    ctl.enterInitializationMode()
    ctl.setBoolean([cv["use_reference_inputs"]], [reference_inputs])
    ctl.setReal([cv[n] for n in STATES], list(x0))
    ctl.setReal(names, [v for a in ref(0.0) for v in a])
    ctl.exitInitializationMode()
    out = []
    for k in range(steps):
        if reference_inputs:
            ctl.setReal(names, [v for a in ref(k * H) for v in a])
        out.append(ctl.getReal([cv["tau1"], cv["tau2"]]))
        ctl.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
    _free(ctl, p)
    return out


def test_reference_through_the_inputs(python_fmu, native_fmu):
    """use_reference_inputs: the master feeds y_r; fed the scenario's own sine it changes nothing,
    and the two FMUs give the same torques."""
    inside = in_fresh_process(_torques, python_fmu, False)
    assert in_fresh_process(_torques, python_fmu, True) == inside
    native = np.array(_torques(native_fmu, True))
    assert np.abs(native - np.array(inside)).max() <= 1e-12 * max(1.0, np.abs(native).max())


# ---- the system file ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def system_file(tmp_path_factory):
    return export_system(tmp_path_factory.mktemp("ssp"), paper_case(1))


def test_system_file_validates_and_its_connectors_match_the_fmus(system_file):
    import xml.etree.ElementTree as ET

    from fmpy.ssp.ssd import read_ssd
    ssd = read_ssd(str(system_file), validate=True)  # SSP 1.0 XML schema, shipped with fmpy
    assert [c.name for c in ssd.system.elements] == ["plant", "controller"]
    with zipfile.ZipFile(system_file) as zf:
        tmp = Path(tempfile.mkdtemp())
        zf.extractall(tmp)
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
          "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"}
    for comp in root.iterfind("ssd:System/ssd:Elements/ssd:Component", ns):
        md = read_model_description(str(tmp / comp.get("source")))
        variables = {v.name: v for v in md.modelVariables}
        for conn in comp.iterfind("ssd:Connectors/ssd:Connector", ns):
            v = variables[conn.get("name")]
            assert v.causality == conn.get("kind"), (comp.get("name"), v.name)
            assert v.unit == conn.find("ssc:Real", ns).get("unit"), (comp.get("name"), v.name)  # OMSimulator checks
    master = root.find("ssd:System/ssd:Annotations/ssc:Annotation/oms:Annotations/oms:SimulationInformation/"
                       "oms:FixedStepMaster", ns)
    assert master is not None and float(master.get("stepSize")) == H
    ends = {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections}
    assert ("plant", "theta1", "controller", "theta1") in ends and ("controller", "tau2", "plant", "tau2") in ends


def test_fmpy_runs_the_system_file(system_file):
    """fmpy's own SSP master is a Jacobi one (every FMU steps, then outputs are exchanged), so
    the torque lags one step behind crtube's order; the loop still follows crtube simulate."""
    from fmpy.ssp.simulation import simulate_ssp
    r = simulate_ssp(str(system_file), stop_time=0.02, step_size=H)
    ref = simulate(paper_case(1), duration=0.02).to_pandas()
    for col in ("theta1", "theta2"):
        got = np.interp(ref.t.to_numpy(), r["time"] + H, r[f"plant.{col}"])  # recorded after each step
        assert np.abs(got - ref[col].to_numpy()).max() < 2e-4


def _read_csv(path: Path):
    import pandas as pd
    df = pd.read_csv(path)
    df.columns = [c.strip().strip('"') for c in df.columns]
    return df


def test_omsimulator_runs_the_system_file_like_crtube(system_file, tmp_path):
    """OMSimulator's fixed-step master ("oms-ma") sets every input from the outputs before the
    components step (Gauss-Seidel along the feedthrough: plant -> controller -> plant), which is
    crtube's order; it sums its time t += h, so the steps' instants differ from k h by rounding,
    and its CSV holds 12 digits. Within 1e-9 rad of crtube simulate."""
    oms = tool("OMSimulator")
    if oms is None:
        pytest.skip("OMSimulator is not installed")
    out = tmp_path / "oms.csv"
    proc = subprocess.run([oms, str(system_file), "--stopTime=0.2", f"--resultFile={out}", f"--tempDir={tmp_path}"],
                          capture_output=True, text=True, timeout=300, check=False, cwd=tmp_path)
    assert proc.returncode == 0 and "warning" not in proc.stdout, proc.stdout[-2000:]
    df = _read_csv(out)
    ref = simulate(paper_case(1).with_overrides([f"sim.record_every={H}"]), duration=0.2).to_pandas()
    k = np.rint(df["time"].to_numpy() / H).astype(int)  # the step each row is at (its time drifts from k h)
    for col in ("theta1", "theta2"):
        got = df[f"ContinuumRobotLoop.loop.plant.{col}"].to_numpy()
        assert np.abs(got - ref[col].to_numpy()[k]).max() <= 1e-9, col


def _held_torques(fmu_path, sc, steps, running_sum):
    """The controller FMU's torques at a held state, its master's clock k h, or a running sum
    stepped by the differences of its instants (as OMSimulator does: steps a few ulps apart)."""
    h = sc.sim["h"]
    ctl, cv = _controller(fmu_path)
    _start(ctl, cv, [0.01, 0.0, 0.0, 0.0])
    out, t = [], 0.0
    for k in range(steps):
        out.append(ctl.getReal([cv["tau1"], cv["tau2"]]))
        if running_sum:
            ctl.doStep(currentCommunicationPoint=t, communicationStepSize=(t + h) - t)
            t += h
        else:
            ctl.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
    _free(ctl)
    return np.array(out)


@pytest.mark.parametrize("which,law,h", [("native", "robust", 1e-3), ("native", "proposed", 5e-4),
                                         ("python", "proposed", 5e-4)])
def test_a_master_that_sums_its_time_gets_crtubes_torques(which, law, h, tmp_path):
    """The gain reaches its cap at 0.249 s and Tp at 0.25 s, both on the grid: a master
    whose clock is t += h (OMSimulator) lands ulps off them, and still gets, bit for bit, the
    torques of crtube's Controller at k h. (The pythonfmu FMU's outputs take the robust law's
    continuous form, so it is checked with the proposed law.)"""
    if which == "python":
        pytest.importorskip("pythonfmu")
    sc = paper_case(1).with_overrides([f'controller.law="{law}"', f"sim.h={h}", "initial.theta=[0.01, 0.0]"])
    fmu = export_controller(tmp_path, sc, python=which == "python")
    cap, steps = round(0.249 / h), round(0.3 / h)
    t = 0.0
    for _ in range(cap):
        t += h
    assert t != cap * h  # the running sum is off the grid where the gain is capped
    ctl, ref = Controller(sc), references.build(sc.reference)
    want = np.array([ctl.step(k * h, [0.01, 0.0], [0.0, 0.0], *ref(k * h), h, True) for k in range(steps)])
    run = (lambda *a: _held_torques(*a)) if which == "native" else (lambda *a: in_fresh_process(_held_torques, *a))
    assert np.array_equal(run(fmu, sc, steps, True), want)
    if which == "native":
        assert np.array_equal(run(fmu, sc, steps, False), want)


BENT = ["initial.theta=[0.3, 0.2]", "initial.omega=[0.1, -0.1]", "plant.mounting=1", 'controller.q0="auto"',
        "disturbances.u_max=20.0"]


def test_omsimulator_runs_a_bent_hanging_start_like_crtube(tmp_path):
    """The system carries the start state, the mounting and the actuator limit: OMSimulator runs
    the loop crtube simulate runs."""
    oms = tool("OMSimulator")
    if oms is None:
        pytest.skip("OMSimulator is not installed")
    sc = paper_case(1).with_overrides([*BENT, f"sim.record_every={H}"])
    ssp = export_system(tmp_path / "ssp", sc)
    out = tmp_path / "oms.csv"
    proc = subprocess.run([oms, str(ssp), "--stopTime=0.1", f"--resultFile={out}", f"--tempDir={tmp_path}"],
                          capture_output=True, text=True, timeout=300, check=False, cwd=tmp_path)
    assert proc.returncode == 0 and "warning" not in proc.stdout, proc.stdout[-2000:]
    df = _read_csv(out)
    ref = simulate(sc, duration=0.1).to_pandas()
    k = np.rint(df["time"].to_numpy() / H).astype(int)
    assert abs(df["ContinuumRobotLoop.loop.plant.theta1"][0] - 0.3) < 1e-12
    for col in ("theta1", "theta2", "omega1", "omega2"):
        got = df[f"ContinuumRobotLoop.loop.plant.{col}"].to_numpy()
        assert np.abs(got - ref[col].to_numpy()[k]).max() <= 1e-9, col


@pytest.mark.parametrize("setting,field", [
    ("disturbances.sines=[[1, 0.01, 5.0, 0.0]]", "disturbances.sines"),
    ("disturbances.steps=[[2, 0.1, 0.01]]", "disturbances.steps"),
    ("disturbances.delay_steps=2", "disturbances.delay_steps"),
    ("disturbances.theta_noise=1e-4", "disturbances.theta_noise"),
    ("disturbances.torque_noise=1e-3", "disturbances.torque_noise"),
    ('plant.model="rod"', "plant.model"),
])
def test_the_system_file_refuses_what_it_cannot_carry(tmp_path, setting, field):
    from click.testing import CliRunner
    from crtube.cli.main import cli
    out = tmp_path / "ssp"
    r = CliRunner().invoke(cli, ["fmu", "export-system", "--case", "paper1", "--set", setting, "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert len(r.output.splitlines()) == 1 and r.output.startswith(f"crtube: error: {field}: the system file"), \
        r.output
    assert not out.exists() or not any(out.iterdir())


def test_the_step_size_is_an_xs_decimal(tmp_path):
    import re
    ssp = export_system(tmp_path, paper_case(1).with_overrides(["sim.h=1e-5"]))
    with zipfile.ZipFile(ssp) as zf:
        step = re.search(r'stepSize="([^"]*)"', zf.read("SystemStructure.ssd").decode()).group(1)
    assert step == "0.00001" and float(step) == 1e-5


def test_fmusim_runs_the_controller_fmu(native_fmu, tmp_path):
    """fmusim (Reference-FMUs) with the start values only: the controller sees a constant state."""
    fmusim = tool("fmusim")
    if fmusim is None:
        pytest.skip("fmusim is not installed")
    out = tmp_path / "ctl.csv"
    proc = subprocess.run([fmusim, "--interface-type", "cs", "--stop-time", "0.01", "--output-interval", "1e-05",
                           "--start-value", "theta1", "0.01", "--output-file", str(out), str(native_fmu)],
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    df = _read_csv(out)
    sc = paper_case(1).with_overrides(["initial.theta=[0.01, 0.0]"])
    ctl, ref = Controller(sc), references.build(sc.reference)
    want = []
    for k in range(len(df)):
        yr, dyr, ddyr = ref(k * H)
        want.append(ctl.step(k * H, [0.01, 0.0], [0.0, 0.0], yr, dyr, ddyr, H, True))
    got = df[["tau1", "tau2"]].to_numpy()
    assert np.abs(got - np.array(want)).max() <= 1e-12 * max(1.0, np.abs(got).max())


def test_the_fmpy_recipe_in_the_docs_runs(tmp_path):
    import sys
    proc = subprocess.run([sys.executable, str(ROOT / "docs" / "scripts" / "fmpy_master.py"), str(tmp_path)],
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    worst = float(proc.stdout.rsplit(":", 1)[1])
    assert worst <= 1e-9, proc.stdout


def test_plant_fmu_is_the_installed_one(system_file):
    with zipfile.ZipFile(system_file) as zf:
        assert zf.read("resources/ContinuumRobot.fmu") == fmu_path().read_bytes()
