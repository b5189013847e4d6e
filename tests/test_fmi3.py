"""The plant in FMI 3.0: built from the same C physics and instance as the FMI 2.0 FMU."""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from crtube.fmu import build, fmu_path, loader
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

STATES = ("theta1", "theta2", "omega1", "omega2")


@pytest.fixture(scope="module")
def fmu3(tmp_path_factory):
    return build.build_fmu(tmp_path_factory.mktemp("fmi3"), fmi_version=3)


def test_fmi3_fmu_validates_and_carries_its_build_description(fmu3):
    assert validate_fmu(str(fmu3)) == []
    md = read_model_description(str(fmu3))
    assert md.fmiVersion == "3.0" and md.modelExchange and md.coSimulation
    assert md.instantiationToken == read_model_description(str(fmu_path())).guid
    assert [d.variable.name for d in md.derivatives] == [f"der({s})" for s in STATES]
    config = md.buildConfigurations[0]
    assert config.sourceFileSets[0].sourceFiles == list(build.c_sources(3))
    with zipfile.ZipFile(fmu3) as zf:
        fileset = ET.fromstring(zf.read("sources/buildDescription.xml")).find(".//SourceFileSet")
    assert fileset.get("compilerOptions") == "-ffp-contract=off"  # clang's -ffp-contract=fast beats the pragma


def test_every_fmi3_function_is_exported(fmu3, tmp_path):
    import fmpy
    header = (Path(fmpy.__file__).parent / "c-code" / "fmi3Functions.h").read_text()
    names = set(re.findall(r"#define (fmi3\w+)\s+fmi3FullName", header))
    assert len(names) == 75
    unzipped = Path(extract(str(fmu3), str(tmp_path)))
    lib = next((unzipped / "binaries").glob("*/ContinuumRobot.*"))
    nm = shutil.which("nm")
    if nm:
        out = subprocess.run([nm, "-D", "--defined-only", str(lib)], capture_output=True, text=True, check=True).stdout
        assert {line.split()[-1] for line in out.splitlines() if " T " in line} == names
    else:
        import ctypes
        dll = ctypes.CDLL(str(lib))
        assert all(hasattr(dll, n) for n in names)


def _run_cs3(path: Path, steps=300, h=1e-3, messages=None):
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU3Slave(guid=md.instantiationToken, unzipDirectory=extract(str(path)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plant3")
    log = None if messages is None else (lambda env, status, cat, msg: messages.append((status, cat.decode(),
                                                                                         msg.decode())))
    fmu.instantiate(loggingOn=True, logMessage=log)
    fmu.enterInitializationMode(startTime=0.0)
    fmu.setFloat64([vr["theta1"], vr["max_step"]], [0.3, 1e-4])
    fmu.exitInitializationMode()
    out = []
    for k in range(steps):
        fmu.setFloat64([vr["tau1"], vr["tau2"]], [0.4 * math.cos(7 * k * h), -0.1])
        fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
        out.append(fmu.getFloat64([vr[s] for s in STATES]))
    return np.array(out), fmu, vr


def _run_cs2(steps=300, h=1e-3):
    vr = loader.value_references()
    fmu = loader.instantiate("CoSimulation", instance_name="plant2")
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([vr["theta1"], vr["max_step"]], [0.3, 1e-4])
    fmu.exitInitializationMode()
    out = []
    for k in range(steps):
        fmu.setReal([vr["tau1"], vr["tau2"]], [0.4 * math.cos(7 * k * h), -0.1])
        fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
        out.append(fmu.getReal([vr[s] for s in STATES]))
    fmu.terminate()
    fmu.freeInstance()
    return np.array(out)


def test_fmi3_cosimulation_gives_the_fmi2_trajectories(fmu3):
    got, fmu, _ = _run_cs3(fmu3)
    fmu.terminate()
    fmu.freeInstance()
    ref = _run_cs2()
    assert np.abs(got - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max())


def test_fmi3_model_exchange_gives_the_fmi2_trajectories(fmu3):
    kw = {"fmi_type": "ModelExchange", "stop_time": 0.3, "start_values": {"theta1": 0.3, "omega2": -1.0},
          "output_interval": 1e-3, "relative_tolerance": 1e-10, "output": list(STATES)}
    a, b = simulate_fmu(str(fmu3), **kw), simulate_fmu(str(fmu_path()), **kw)
    for s in STATES:
        assert np.abs(a[s] - b[s]).max() <= 1e-12 * max(1.0, np.abs(b[s]).max())


def test_fmi3_state_serialization_and_bad_input(fmu3):
    messages = []
    _, fmu, vr = _run_cs3(fmu3, steps=20, messages=messages)
    state = fmu.getFMUState()
    blob = fmu.serializeFMUState(state)
    fmu.doStep(currentCommunicationPoint=0.02, communicationStepSize=1e-3)
    ahead = fmu.getFloat64([vr[s] for s in STATES])
    fmu.setFMUState(fmu.deserializeFMUState(blob))
    fmu.doStep(currentCommunicationPoint=0.02, communicationStepSize=1e-3)
    assert fmu.getFloat64([vr[s] for s in STATES]) == ahead
    with pytest.raises(FMICallException) as exc:
        fmu.setFloat64([vr["tau1"]], [math.nan])
    assert exc.value.status == 3 and messages[-1][1:] == ("logStatusError",
                                                          "fmi3SetFloat64: tau1 = nan is not finite; value left unchanged")
    with pytest.raises(FMICallException):
        fmu.enterStepMode()
    assert "not supported" in messages[-1][2]
    fmu.terminate()
    fmu.freeInstance()


def test_fmpy_rebuilds_the_fmi3_binary_from_its_build_description(fmu3, tmp_path, monkeypatch):
    from fmpy.build import build_platform_binary
    monkeypatch.setenv("PATH", str(Path(sys.executable).parent) + ":" + __import__("os").environ["PATH"])
    unzipped = Path(extract(str(fmu3), str(tmp_path / "u")))
    shutil.rmtree(unzipped / "binaries")
    (tmp_path / "b").mkdir()
    build_platform_binary(unzipped, build_dir=tmp_path / "b")
    rebuilt = tmp_path / "rebuilt.fmu"
    shutil.make_archive(str(rebuilt.with_suffix("")), "zip", unzipped)
    rebuilt.with_suffix(".zip").rename(rebuilt)
    got, fmu, _ = _run_cs3(rebuilt)
    fmu.terminate()
    fmu.freeInstance()
    np.testing.assert_allclose(got, _run_cs2(), rtol=1e-13, atol=1e-15)


def test_cli_builds_fmi3(tmp_path):
    from click.testing import CliRunner
    from crtube.cli.main import cli
    out = CliRunner().invoke(cli, ["fmu", "build", "--out", str(tmp_path), "--fmi-version", "3"])
    assert out.exit_code == 0, out.output
    assert read_model_description(str(tmp_path / "ContinuumRobot.fmu")).fmiVersion == "3.0"
