"""The parts as other FMI tools see them: the controller FMU, the plant and controller co-simulated
by a plain fmpy master, the SSP system file."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
from crtube.controller import paper_case, simulate
from crtube.controller.fmu_export import export_controller
from crtube.fmu import loader
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

H = 1e-5
STATES = ("theta1", "theta2", "omega1", "omega2")


@pytest.fixture(scope="module")
def controller_fmu(tmp_path_factory):
    return export_controller(tmp_path_factory.mktemp("ctl"), paper_case(1))


def in_fresh_process(fn, *args):
    """Run fn(*args) in a new interpreter. pythonfmu 0.7's binary supports one instance per
    process lifetime: a second one, live or after a free, crashes (NTNU-IHB/PythonFMU#228, #213)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    with ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn")) as pool:
        return pool.submit(fn, *args).result()


def _controller(fmu_path):
    md = read_model_description(str(fmu_path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu_path)), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="ctl")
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


def test_controller_fmu_validates(controller_fmu):
    assert validate_fmu(str(controller_fmu)) == []
    md = read_model_description(str(controller_fmu))
    names = {v.name: v for v in md.modelVariables}
    assert all(names[n].causality == "input" for n in STATES + ("yr1", "dyr1", "ddyr2"))
    assert all(names[n].causality == "output" for n in ("tau1", "tau2", "e1", "b_lo1", "s2", "violated"))
    assert names["Tp"].causality == "parameter" and names["neurons"].type == "Integer"
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert md.coSimulation.canBeInstantiatedOnlyOncePerProcess


def _cosimulate(fmu_path, steps):
    ctl, cv = _controller(fmu_path)
    p, pv = _plant()
    _start(ctl, cv, p.getReal([pv[n] for n in STATES]))
    got = _master(p, pv, ctl, cv, steps=steps)
    _free(ctl, p)
    return got


def test_plant_and_controller_fmus_in_a_plain_fmpy_master_match_crtube_simulate(controller_fmu):
    got = in_fresh_process(_cosimulate, controller_fmu, 3000)
    ref = simulate(paper_case(1).with_overrides(['sim.interface="CoSimulation"']), duration=3000 * H).to_pandas()
    for j, col in enumerate(("t", *STATES, "u1", "u2")):
        a = ref[col].to_numpy()[:len(got)]
        assert np.abs(a - got[:, j]).max() <= 1e-9 * max(1.0, np.abs(a).max()), col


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


def test_controller_state_round_trips_and_reset_restarts(controller_fmu):
    first, ahead, again, through_bytes, after_reset = in_fresh_process(_state_round_trips, controller_fmu)
    assert np.array_equal(again, ahead)
    assert np.array_equal(through_bytes, ahead)
    assert np.array_equal(after_reset, first)


def _torques(fmu_path, reference_inputs, steps=50):
    from crtube.controller import references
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


def test_reference_through_the_inputs(controller_fmu):
    """use_reference_inputs: the master feeds y_r; fed the scenario's own sine it changes nothing."""
    assert in_fresh_process(_torques, controller_fmu, True) == in_fresh_process(_torques, controller_fmu, False)


@pytest.fixture(scope="module")
def system_file(tmp_path_factory):
    from crtube.controller.fmu_export import export_system
    return export_system(tmp_path_factory.mktemp("ssp"), paper_case(1))


def test_system_file_validates_against_the_ssp_schema_and_names_existing_connectors(system_file):
    import zipfile

    from fmpy.ssp.ssd import read_ssd
    ssd = read_ssd(str(system_file), validate=True)  # SSP 1.0 XML schema, shipped with fmpy
    assert [c.name for c in ssd.system.elements] == ["plant", "controller"]
    with zipfile.ZipFile(system_file) as zf:
        tmp = Path(tempfile.mkdtemp())
        zf.extractall(tmp)
    for comp in ssd.system.elements:
        md = read_model_description(str(tmp / comp.source))
        variables = {v.name: v for v in md.modelVariables}
        for conn in comp.connectors:
            assert conn.name in variables, (comp.name, conn.name)
            assert variables[conn.name].causality == conn.kind, (comp.name, conn.name)
    ends = {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections}
    assert ("plant", "theta1", "controller", "theta1") in ends and ("controller", "tau2", "plant", "tau2") in ends


def _simulate_ssp(path):
    from fmpy.ssp.simulation import simulate_ssp
    r = simulate_ssp(str(path), stop_time=0.02, step_size=H)
    return {name: r[name] for name in r.dtype.names}


def test_fmpy_runs_the_system_file(system_file):
    """fmpy's own SSP master is a Jacobi one (every FMU steps, then outputs are exchanged), so
    the torque lags one step behind crtube's order; the loop still follows crtube simulate."""
    r = in_fresh_process(_simulate_ssp, system_file)
    ref = simulate(paper_case(1), duration=0.02).to_pandas()
    for col in ("theta1", "theta2"):
        got = np.interp(ref.t.to_numpy(), r["time"] + H, r[f"plant.{col}"])  # recorded after each step
        assert np.abs(got - ref[col].to_numpy()).max() < 2e-4


def test_the_fmpy_recipe_in_the_docs_runs(tmp_path):
    import subprocess
    import sys
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, str(root / "docs" / "scripts" / "fmpy_master.py"), str(tmp_path)],
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    worst = float(proc.stdout.rsplit(":", 1)[1])
    assert worst <= 1e-9, proc.stdout
