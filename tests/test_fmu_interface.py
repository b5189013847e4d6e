"""The plant FMU as other FMI tools see it: its XML, its binary and its behaviour on bad input."""

from __future__ import annotations

import ctypes
import math
import re
import shutil
import struct
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from crtube.fmu import build, fmu_path, instantiate, loader, model_description, unzip_dir
from crtube.fmu import variables as V
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

ROOT = Path(__file__).resolve().parents[1]
FMI2_ERROR, FMI2_DISCARD = 3, 2


def test_fmpy_validation_reports_no_problems():
    problems = validate_fmu(str(fmu_path()))
    assert problems == []


def test_variable_table_drives_xml_and_c_header():
    md = model_description()
    table = V.value_references()
    assert [v.name for v in md.modelVariables] == [v.name for v in V.VARIABLES]
    assert {v.name: v.valueReference for v in md.modelVariables} == table
    header = (unzip_dir() / "sources" / build.GENERATED_HEADER).read_text()
    defines = {m[1]: int(m[2]) for m in re.finditer(r"#define VR_(\w+) (\d+)", header)}
    assert defines == {v.c_name: table[v.name] for v in V.VARIABLES}
    assert f'"{md.guid}"' in header
    units = {v.name: v.unit for v in md.modelVariables}
    assert units["theta1"] == "rad" and units["tau1"] == "N.m" and units["E"] == "Pa"
    states = [v for v in md.modelVariables if v.name in V.STATES]
    assert all(v.initial == "exact" and v.causality == "output" and v.nominal for v in states)
    assert [d.variable.name for d in md.derivatives] == [f"der({s})" for s in V.STATES]
    assert md.defaultExperiment.stepSize == "1e-05"
    for iface in (md.modelExchange, md.coSimulation):
        assert iface.canGetAndSetFMUstate and iface.canSerializeFMUstate
        assert not iface.canBeInstantiatedOnlyOncePerProcess


def _fmi2_function_names() -> set[str]:
    import fmpy
    header = (Path(fmpy.__file__).parent / "c-code" / "fmi2Functions.h").read_text()
    return set(re.findall(r"#define (fmi2\w+)\s+fmi2FullName", header))


def test_binary_exports_exactly_the_fmi2_functions():
    lib_path = unzip_dir() / "binaries" / build.binary_dir()[0] / ("ContinuumRobot" + build.binary_dir()[1])
    names = _fmi2_function_names()
    assert len(names) == 44
    lib = ctypes.CDLL(str(lib_path))
    missing = [n for n in names if not hasattr(lib, n)]
    assert missing == []
    nm = shutil.which("nm")
    if nm:  # beside a C compiler there is binutils; without it the presence check above stands alone
        out = subprocess.run([nm, "-D", "--defined-only", str(lib_path)], capture_output=True, text=True,
                             check=True).stdout
        exported = {line.split()[-1] for line in out.splitlines() if " T " in line}
        assert exported == names


def _run_cs(fmu, vr, steps=200, h=1e-3, tau=(0.3, -0.2)):
    out = []
    for k in range(steps):
        fmu.setReal([vr["tau1"], vr["tau2"]], [tau[0] * math.cos(k * h * 7), tau[1]])
        fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
        out.append(fmu.getReal([vr["theta1"], vr["theta2"], vr["omega1"], vr["omega2"]]))
    return np.array(out)


def test_two_instances_in_one_process_stay_independent(plant, vr):
    solo_a = _run_cs(plant("CoSimulation", {"theta1": 0.1}), vr)
    solo_b = _run_cs(plant("CoSimulation", {"theta2": -0.2, "m2": 0.02}), vr, tau=(-0.1, 0.4))
    a, b = plant("CoSimulation", {"theta1": 0.1}), plant("CoSimulation", {"theta2": -0.2, "m2": 0.02})
    out_a, out_b = [], []
    for k in range(200):
        out_a.append(_run_cs_step(a, vr, k))
        out_b.append(_run_cs_step(b, vr, k, tau=(-0.1, 0.4)))
    assert np.array_equal(np.array(out_a), solo_a)
    assert np.array_equal(np.array(out_b), solo_b)
    assert not np.array_equal(solo_a, solo_b)


def _run_cs_step(fmu, vr, k, h=1e-3, tau=(0.3, -0.2)):
    fmu.setReal([vr["tau1"], vr["tau2"]], [tau[0] * math.cos(k * h * 7), tau[1]])
    fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
    return fmu.getReal([vr["theta1"], vr["theta2"], vr["omega1"], vr["omega2"]])


def test_reset_restores_start_values_and_time(plant, vr):
    fmu = plant("CoSimulation", {"theta1": 0.2})
    first = _run_cs(fmu, vr)
    fmu.reset()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    assert fmu.getReal([vr["theta1"], vr["tau1"], vr["l1"], vr["time"]]) == [0.0, 0.0, 0.3, 0.0]
    fmu.setReal([vr["theta1"]], [0.2])
    fmu.exitInitializationMode()
    assert np.array_equal(_run_cs(fmu, vr), first)


def test_fmu_state_get_set_and_serialize_round_trip(plant, vr):
    fmu = plant("CoSimulation", {"theta1": 0.2, "omega2": 1.0})
    _run_cs(fmu, vr, steps=50)
    state = fmu.getFMUstate()
    blob = fmu.serializeFMUstate(state)
    ahead = [_run_cs_step(fmu, vr, k) for k in range(50, 100)]
    fmu.setFMUstate(state)
    assert [_run_cs_step(fmu, vr, k) for k in range(50, 100)] == ahead
    other = plant("CoSimulation")  # a fresh instance takes the serialized state of the first
    restored = other.deSerializeFMUstate(blob)
    other.setFMUstate(restored)
    assert [_run_cs_step(other, vr, k) for k in range(50, 100)] == ahead
    other.freeFMUstate(restored)
    fmu.freeFMUstate(state)


def test_allocates_only_through_callbacks_and_frees_everything(callbacks):
    """1,000 instantiate/free cycles, each also taking and freeing an FMU state."""
    from conftest import fmi2_library
    fmu = instantiate("CoSimulation", callbacks=callbacks.struct)
    fmu.freeInstance()
    lib = fmi2_library(unzip_dir() / "binaries" / build.binary_dir()[0] / ("ContinuumRobot" + build.binary_dir()[1]))
    guid = model_description().guid.encode()
    before = callbacks.allocations
    for k in range(1000):
        c = lib.fmi2Instantiate(f"cycle{k}".encode(), k % 2, guid, b"", ctypes.addressof(callbacks.struct), 0, 0)
        assert c
        state = ctypes.c_void_p()
        assert lib.fmi2GetFMUstate(c, ctypes.byref(state)) == 0
        assert lib.fmi2FreeFMUstate(c, ctypes.byref(state)) == 0
        lib.fmi2FreeInstance(c)
        assert callbacks.outstanding_bytes == 0
    assert callbacks.allocations - before == 3000  # instance, its name, the state: nothing else


def test_model_exchange_call_sequence(plant, vr):
    fmu = plant("ModelExchange", {"theta1": 0.4})
    x, dx, nominal = np.zeros(4), np.zeros(4), np.zeros(4)
    P = lambda a: a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
    fmu.getContinuousStates(P(x), 4)
    fmu.getNominalsOfContinuousStates(P(nominal), 4)
    assert list(x) == [0.4, 0, 0, 0] and list(nominal) == [0.5, 0.5, 5.0, 5.0]
    fmu.getEventIndicators(None, 0)
    fmu.setTime(0.01)
    fmu.getDerivatives(P(dx), 4)
    assert dx[2] < 0  # the elastic backbone pulls theta1 back
    enter_event, terminate = fmu.completedIntegratorStep()
    assert not enter_event and not terminate
    fmu.enterEventMode()
    info = fmu.newDiscreteStates()
    assert not info[0]
    fmu.enterContinuousTimeMode()
    fmu.terminate()


def test_cosimulation_call_sequence_and_status_queries(plant, vr):
    fmu = plant("CoSimulation")
    fmu.setReal([vr["max_step"]], [2e-4])  # tunable in step-complete mode
    fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
    assert fmu.getRealStatus(2) == pytest.approx(1e-3, abs=0)  # fmi2LastSuccessfulTime
    assert fmu.getBooleanStatus(3) == 0  # fmi2Terminated
    with pytest.raises(FMICallException):
        fmu.getStatus(0)  # fmi2DoStepStatus: only for asynchronous steps (fmi2Discard)
    for call in (lambda: fmu.cancelStep(), lambda: fmu.setRealInputDerivatives([vr["tau1"]], [1], [0.0]),
                 lambda: fmu.getRealOutputDerivatives([vr["x_tip"]], [1]),
                 lambda: fmu.getDirectionalDerivative([vr["x_tip"]], [vr["theta1"]], [1.0])):
        with pytest.raises(FMICallException) as exc:
            call()
        assert exc.value.status == FMI2_ERROR
    fmu.terminate()


# ---- the bad-input table of docs/fmu.md, row by row ---------------------------------------------

def _docs_rows() -> list[tuple[str, ...]]:
    text = (ROOT / "docs" / "fmu.md").read_text()
    section = text.split("## Bad input", 1)[1]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 5 and cells[0].startswith("fmi2"):
            rows.append(tuple(cells))
    return rows


ROWS: dict[tuple[str, str], callable] = {}


def row(function: str, bad: str):
    def register(check):
        ROWS[(function, bad)] = check
        return check
    return register


def expect(call, status, callbacks, *fragments, category="logStatusError"):
    with pytest.raises(FMICallException) as exc:
        call()
    assert exc.value.status == status
    assert callbacks.messages, "no message was logged"
    st, cat, message = callbacks.messages[-1]
    assert (st, cat) == (status, category), message
    for f in fragments:
        assert f in message, f"{f!r} not in {message!r}"
    callbacks.messages.clear()


def _in_init(callbacks, interface="CoSimulation"):
    fmu = instantiate(interface, logging=True, callbacks=callbacks.struct)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    return fmu


def _bad_parameter(name, value, *fragments):
    def check(ctx):
        fmu, vr = _in_init(ctx.callbacks), ctx.vr
        ctx.made.append(fmu)
        if name == "mounting":
            fmu.setInteger([vr[name]], [value])
        else:
            fmu.setReal([vr[name]], [value])
        expect(fmu.exitInitializationMode, FMI2_ERROR, ctx.callbacks, *fragments)
        assert (fmu.getInteger([vr[name]]) if name == "mounting" else fmu.getReal([vr[name]])) == [value]
        # still in initialization mode: correct the value and go on
        default = V.by_name(name).start
        (fmu.setInteger if name == "mounting" else fmu.setReal)([vr[name]], [default])
        fmu.exitInitializationMode()
    return check


for _label, _name, _value, _text in [
        ("l1 = 0", "l1", 0.0, "l1 = 0 must be > 0"), ("m2 = -0.01", "m2", -0.01, "m2 = -0.01 must be > 0"),
        ("E = 0", "E", 0.0, "E = 0 must be > 0"), ("I = -3.97e-12", "I", -3.97e-12, "I = -3.97e-12 must be > 0"),
        ("J1 = -1e-9", "J1", -1e-9, "J1 = -1e-09 must be >= 0"), ("b2 = -0.1", "b2", -0.1, "b2 = -0.1 must be >= 0"),
        ("mounting = 3", "mounting", 3, "mounting = 3 must be a whole number from 0 to 2"),
        ("max_step = 0", "max_step", 0.0, "max_step = 0 must be > 0")]:
    row("fmi2ExitInitializationMode", _label)(_bad_parameter(_name, _value, _text))


def _set_real_rejected(name, value, *fragments, after_init=False):
    def check(ctx):
        vr = ctx.vr
        fmu = ctx.plant("CoSimulation", callbacks=ctx.callbacks) if after_init else _in_init(ctx.callbacks)
        if not after_init:
            ctx.made.append(fmu)
        refs = [vr["tau2"], vr[name] if isinstance(name, str) else name]
        before = fmu.getReal([vr["tau2"]] + ([vr[name]] if isinstance(name, str) else []))
        expect(lambda: fmu.setReal(refs, [0.7, value]), FMI2_ERROR, ctx.callbacks, *fragments)
        assert fmu.getReal([vr["tau2"]] + ([vr[name]] if isinstance(name, str) else [])) == before
    return check


row("fmi2SetReal", "tau1 = NaN")(_set_real_rejected("tau1", math.nan, "tau1 = nan"))
row("fmi2SetReal", "d2 = +Inf")(_set_real_rejected("d2", math.inf, "d2 = inf"))
row("fmi2SetReal", "l1 = NaN")(_set_real_rejected("l1", math.nan, "l1 = nan"))
row("fmi2SetReal", "theta1 = NaN")(_set_real_rejected("theta1", math.nan, "theta1 = nan"))
row("fmi2SetReal", "max_step = -1 after initialization")(
    _set_real_rejected("max_step", -1.0, "max_step = -1 must be > 0", after_init=True))
row("fmi2SetReal", "l1 after initialization")(
    _set_real_rejected("l1", 0.4, "l1 cannot be set in this mode", after_init=True))
row("fmi2SetReal", "x_tip (an output)")(_set_real_rejected("x_tip", 0.1, "x_tip cannot be set"))
row("fmi2SetReal", "unknown value reference")(_set_real_rejected(999, 1.0, "value reference 999"))


@row("fmi2SetInteger", "mounting after initialization")
def _(ctx):
    fmu = ctx.plant("CoSimulation", callbacks=ctx.callbacks)
    expect(lambda: fmu.setInteger([ctx.vr["mounting"]], [1]), FMI2_ERROR, ctx.callbacks,
           "mounting cannot be set in this mode")
    assert fmu.getInteger([ctx.vr["mounting"]]) == [0]


@row("fmi2SetContinuousStates", "omega2 = NaN")
def _(ctx):
    fmu = ctx.plant("ModelExchange", {"theta1": 0.1}, callbacks=ctx.callbacks)
    x = np.array([0.5, 0.5, 0.5, math.nan])
    expect(lambda: fmu.setContinuousStates(x.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), 4), FMI2_ERROR,
           ctx.callbacks, "omega2 = nan")
    assert fmu.getReal([ctx.vr[s] for s in V.STATES]) == [0.1, 0.0, 0.0, 0.0]


@row("fmi2SetTime", "time = NaN")
def _(ctx):
    fmu = ctx.plant("ModelExchange", callbacks=ctx.callbacks)
    fmu.setTime(0.25)
    expect(lambda: fmu.setTime(math.nan), FMI2_ERROR, ctx.callbacks, "time = nan")
    assert fmu.getReal([ctx.vr["time"]]) == [0.25]


def _diverging(ctx):
    fmu = ctx.plant("CoSimulation", {"max_step": 1e-4}, callbacks=ctx.callbacks)
    fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
    fmu.setReal([ctx.vr["tau1"]], [1e300])
    return fmu


@row("fmi2DoStep", "state stops being finite")
def _(ctx):
    fmu = _diverging(ctx)
    expect(lambda: fmu.doStep(currentCommunicationPoint=1e-3, communicationStepSize=1e-3), FMI2_DISCARD,
           ctx.callbacks, "state not finite after sub-step", category="logStatusDiscard")
    last = fmu.getRealStatus(2)
    assert 1e-3 <= last < 2e-3
    assert fmu.getReal([ctx.vr["time"]]) == [last]
    assert all(math.isfinite(v) for v in fmu.getReal([ctx.vr[s] for s in V.STATES]))


@row("fmi2DoStep", "after fmi2Discard")
def _(ctx):
    fmu = _diverging(ctx)
    with pytest.raises(FMICallException):
        fmu.doStep(currentCommunicationPoint=1e-3, communicationStepSize=1e-3)
    ctx.callbacks.messages.clear()
    state = fmu.getReal([ctx.vr[s] for s in V.STATES] + [ctx.vr["time"]])
    t = state[-1]
    expect(lambda: fmu.doStep(currentCommunicationPoint=t, communicationStepSize=1e-3), FMI2_ERROR,
           ctx.callbacks, "not allowed in step-failed mode")
    assert fmu.getReal([ctx.vr[s] for s in V.STATES] + [ctx.vr["time"]]) == state


def _step_rejected(t, h, *fragments):
    def check(ctx):
        fmu = ctx.plant("CoSimulation", {"theta1": 0.1}, callbacks=ctx.callbacks)
        refs = [ctx.vr[s] for s in V.STATES] + [ctx.vr["time"]]
        before = fmu.getReal(refs)
        expect(lambda: fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h), FMI2_ERROR,
               ctx.callbacks, *fragments)
        assert fmu.getReal(refs) == before
    return check


row("fmi2DoStep", "communicationStepSize = 0")(_step_rejected(0.0, 0.0, "communicationStepSize = 0"))
row("fmi2DoStep", "currentCommunicationPoint ≠ FMU time")(
    _step_rejected(0.5, 1e-3, "currentCommunicationPoint = 0.5 but the FMU is at time 0"))


@row("fmi2DoStep", "before initialization")
def _(ctx):
    fmu = instantiate("CoSimulation", logging=True, callbacks=ctx.callbacks.struct)
    ctx.made.append(fmu)
    expect(lambda: fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3), FMI2_ERROR,
           ctx.callbacks, "fmi2DoStep: not allowed in instantiated mode")
    fmu.setupExperiment(startTime=0.0)  # still instantiated, so this is allowed


@row("fmi2GetDerivatives", "on a CoSimulation instance")
def _(ctx):
    fmu = ctx.plant("CoSimulation", callbacks=ctx.callbacks)
    dx = np.zeros(4)
    raw = fmu.dll.fmi2GetDerivatives  # fmpy offers no ME calls on a CS instance: call the binary itself
    raw.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_double), ctypes.c_size_t]

    def call():
        status = raw(fmu.component, dx.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), 4)
        if status > 1:
            raise FMICallException("fmi2GetDerivatives", status)

    expect(call, FMI2_ERROR, ctx.callbacks, "not ModelExchange")


@row("fmi2ExitInitializationMode", "without fmi2EnterInitializationMode")
def _(ctx):
    fmu = instantiate("CoSimulation", logging=True, callbacks=ctx.callbacks.struct)
    ctx.made.append(fmu)
    expect(fmu.exitInitializationMode, FMI2_ERROR, ctx.callbacks, "not allowed in instantiated mode")
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()


@row("fmi2SetupExperiment", "after initialization")
def _(ctx):
    fmu = ctx.plant("CoSimulation", callbacks=ctx.callbacks)
    expect(lambda: fmu.setupExperiment(startTime=5.0), FMI2_ERROR, ctx.callbacks, "fmi2SetupExperiment")
    assert fmu.getReal([ctx.vr["time"]]) == [0.0]


@row("fmi2Instantiate", "wrong GUID")
def _(ctx):
    from fmpy.fmi2 import FMU2Slave
    fmu = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=str(unzip_dir()),
                    modelIdentifier=V.MODEL_NAME, instanceName="wrong")
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmu.instantiate(callbacks=ctx.callbacks.struct, loggingOn=True)
    status, category, message = ctx.callbacks.messages[-1]
    assert (status, category) == (FMI2_ERROR, "logStatusError")
    assert "{00000000-0000-0000-0000-000000000000}" in message
    assert ctx.callbacks.outstanding_bytes == 0
    fmu.freeLibrary()


@row("fmi2SetDebugLogging", "unknown category")
def _(ctx):
    fmu = ctx.plant("CoSimulation", callbacks=ctx.callbacks)
    expect(lambda: fmu.setDebugLogging(True, ["logNoSuchThing"]), FMI2_ERROR, ctx.callbacks, '"logNoSuchThing"')


@row("fmi2DeSerializeFMUstate", "bytes that are not a state of this FMU")
def _(ctx):
    fmu = ctx.plant("CoSimulation", callbacks=ctx.callbacks)
    size = len(fmu.serializeFMUstate(state := fmu.getFMUstate()))
    fmu.freeFMUstate(state)
    expect(lambda: fmu.deSerializeFMUstate(bytes(size)), FMI2_ERROR, ctx.callbacks, "not a serialized state")


@row("fmi2DeSerializeFMUstate", "a state of this FMU with a field out of range")
def _(ctx):
    fmu = ctx.plant("CoSimulation", {"theta1": 0.123456789, "l1": 0.31}, callbacks=ctx.callbacks)
    state = fmu.getFMUstate()
    blob = fmu.serializeFMUstate(state)
    mode_zero = blob[:4] + bytes(4) + blob[8:]  # docs/fmu.md: the mode is the header's second uint32
    expect(lambda: fmu.deSerializeFMUstate(mode_zero, state), FMI2_ERROR, ctx.callbacks,
           "serialized state refused: mode = 0x0 is not one mode of a CoSimulation instance")
    for value, bad, text in ((0.123456789, math.nan, "theta1 = nan is not finite"),
                             (0.31, 0.0, "l1 = 0 must be > 0")):
        assert blob.count(struct.pack("=d", value)) == 1
        mutated = blob.replace(struct.pack("=d", value), struct.pack("=d", bad))
        expect(lambda m=mutated: fmu.deSerializeFMUstate(m, state), FMI2_ERROR, ctx.callbacks, text)
    assert fmu.serializeFMUstate(state) == blob  # the state object given to be reused is untouched
    fmu.freeFMUstate(state)


class _Context:
    def __init__(self, plant, callbacks, vr):
        self.plant, self.callbacks, self.vr, self.made = plant, callbacks, vr, []


def test_every_documented_bad_input_has_a_test_and_vice_versa():
    documented = {(r[0], r[1]) for r in _docs_rows()}
    assert documented == set(ROWS), (documented ^ set(ROWS))


@pytest.mark.parametrize("function,bad", sorted(ROWS), ids=lambda x: x)
def test_bad_input_row(function, bad, plant, callbacks, vr):
    ctx = _Context(plant, callbacks, vr)
    documented = {(r[0], r[1]): r for r in _docs_rows()}[(function, bad)]
    try:
        ROWS[(function, bad)](ctx)
    finally:
        for fmu in ctx.made:
            fmu.freeInstance()
    assert documented[2] in ("fmi2Error", "fmi2Discard", "NULL")


def test_logging_categories_are_honoured(callbacks, vr):
    fmu = instantiate("CoSimulation", logging=False, callbacks=callbacks.struct)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    with pytest.raises(FMICallException):
        fmu.setReal([vr["tau1"]], [math.nan])
    assert callbacks.messages == []  # loggingOn = false: the logger is never called
    fmu.setDebugLogging(True, ["logCalls"])
    fmu.getReal([vr["l1"]])
    assert callbacks.messages[-1][1:] == ("logCalls", "fmi2GetReal")
    fmu.setDebugLogging(False, [])
    callbacks.messages.clear()
    fmu.getReal([vr["l1"]])
    assert callbacks.messages == []
    fmu.freeInstance()


# ---- building ------------------------------------------------------------------------------------

def test_fmpy_rebuilds_a_working_binary_from_the_shipped_sources(tmp_path, vr, monkeypatch):
    from fmpy import extract
    from fmpy.build import build_platform_binary
    monkeypatch.setenv("PATH", str(Path(sys.executable).parent) + ":" + __import__("os").environ["PATH"])
    if not shutil.which("cmake"):
        pytest.fail("cmake (a dependency of fmpy) is not on PATH")
    unzipped = tmp_path / "unzipped"
    extract(str(fmu_path()), str(unzipped))
    shutil.rmtree(unzipped / "binaries")
    (tmp_path / "cmake-build").mkdir()
    build_platform_binary(unzipped, build_dir=tmp_path / "cmake-build")
    from fmpy.fmi2 import FMU2Slave
    rebuilt = FMU2Slave(guid=model_description().guid, unzipDirectory=str(unzipped),
                        modelIdentifier=V.MODEL_NAME, instanceName="rebuilt")
    rebuilt.instantiate()
    rebuilt.setupExperiment(startTime=0.0)
    rebuilt.enterInitializationMode()
    rebuilt.setReal([vr["theta1"]], [0.3])
    rebuilt.exitInitializationMode()
    original = instantiate("CoSimulation")
    original.setupExperiment(startTime=0.0)
    original.enterInitializationMode()
    original.setReal([vr["theta1"]], [0.3])
    original.exitInitializationMode()
    a, b = _run_cs(rebuilt, vr), _run_cs(original, vr)
    rebuilt.freeInstance()
    original.freeInstance()
    np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-15)
    print(f"fmpy/CMake rebuild vs install-time build: max |diff| = {np.abs(a - b).max():.1e}")


def test_build_writes_a_valid_fmu_with_sources(tmp_path):
    from fmpy.model_description import read_build_description
    path = build.build_fmu(tmp_path)
    assert validate_fmu(str(path)) == []
    names = set(zipfile.ZipFile(path).namelist())
    assert {f"sources/{f}" for f in build.c_sources(2) + build.C_HEADERS + (build.GENERATED_HEADER,)} <= names
    config, = read_build_description(str(path))  # validated against FMI 3.0's schema
    assert config.sourceFileSets[0].sourceFiles == list(build.c_sources(2))
    fileset = ET.fromstring(zipfile.ZipFile(path).read("sources/buildDescription.xml")).find(".//SourceFileSet")
    assert fileset.get("compilerOptions") == "-ffp-contract=off"
    again = build.build_fmu(tmp_path / "again")
    assert again.read_bytes() == path.read_bytes()  # the same sources and compiler give the same archive


def test_missing_compiler_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with pytest.raises(build.BuildError) as exc:
        build.build_fmu(tmp_path)
    assert str(exc.value) == "crtube: no C compiler found (set CC)"
    proc = subprocess.run([sys.executable, str(ROOT / "fmu" / "build.py"), str(tmp_path)], capture_output=True,
                          text=True, check=False, env={**__import__("os").environ, "CC": str(tmp_path / "no-such-cc")})
    assert proc.returncode == 1
    assert proc.stderr == "crtube: no C compiler found (set CC)\n"


@pytest.mark.slow
def test_pip_install_without_compiler_prints_one_line_and_no_traceback(tmp_path):
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".git", ".venv*", "build", "*.fmu", "__pycache__",
                                                             "*.egg-info", ".pytest_cache", ".hypothesis"))
    env = {**__import__("os").environ, "CC": "/nonexistent/cc"}
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", str(tmp_path / "wheels"),
                           str(src)], capture_output=True, text=True, check=False, env=env)
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0
    assert "crtube: no C compiler found (set CC)" in out
    assert "Traceback" not in out


def test_loader_rebuilds_a_stale_fmu(tmp_path, monkeypatch, capsys):
    stale = tmp_path / build.FMU_NAME
    shutil.copy(fmu_path(), stale)
    monkeypatch.setattr(loader, "FMU_PATH", stale)
    loader.fmu_path.cache_clear()
    try:
        assert loader.fmu_path() == stale and capsys.readouterr().err == ""  # fresh: used as it is
        loader.fmu_path.cache_clear()
        monkeypatch.setattr(build, "source_checksum", lambda spec=build.PLANT: "edited sources")
        assert loader.fmu_path() == stale
        assert "was built from other C sources; rebuilding it" in capsys.readouterr().err
        assert loader._guid_in(stale) == build.model_guid("edited sources")
        loader.fmu_path.cache_clear()
        monkeypatch.setattr(build, "source_checksum", lambda spec=build.PLANT: "edited again")
        monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
        with pytest.raises(loader.FMUNotAvailable, match="rebuilding failed .*pip install"):
            loader.fmu_path()
    finally:
        loader.fmu_path.cache_clear()


# ---- command line --------------------------------------------------------------------------------

def test_cli_fmu_info_build_and_simulate(tmp_path):
    from click.testing import CliRunner
    from crtube.cli.main import cli
    runner = CliRunner()
    info = runner.invoke(cli, ["fmu", "info"])
    assert info.exit_code == 0, info.output
    assert re.search(r"^theta1\s+1\s+output\s+continuous\s+0\s+rad", info.output, re.MULTILINE)
    assert re.search(r"^E\s+\d+\s+parameter\s+fixed\s+2.1e\+11\s+Pa", info.output, re.MULTILINE)
    built = runner.invoke(cli, ["fmu", "build", "--out", str(tmp_path)])
    assert built.exit_code == 0, built.output
    assert validate_fmu(str(tmp_path / build.FMU_NAME)) == []
    sim = runner.invoke(cli, ["fmu", "simulate", "--stop-time", "0.2", "--every", "0.1"])
    assert sim.exit_code == 0, sim.output
    lines = sim.output.strip().splitlines()
    assert lines[0].split() == ["t", "theta1", "theta2", "x_tip", "z_tip"] and len(lines) == 4
    assert float(lines[1].split()[4]) == pytest.approx(0.6)  # straight robot: tip at l1 + l2
    bad = runner.invoke(cli, ["fmu", "simulate", "--step", "-1"])
    assert bad.exit_code == 2 and bad.output.strip() == "crtube: error: step: -1.0 must be finite, > 0 and <= stop_time"
