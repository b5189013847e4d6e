"""``simulate(scenario) -> Result``: one closed-loop co-simulation with the plant FMU."""

from __future__ import annotations

import math
import time as _time

import numpy as np
from crtube.fmu import controller_map
from fmpy.fmi1 import FMICallException

from . import controller_fmu, engine, fmu_session, interrupts, metrics, plugins, stiff
from .result import BUILT_IN, CONTROLLER_FMU, Record, Result
from .scenario import METHODS, Scenario
from .status import Status, Stop, classify

# A plant FMU's measured start may differ from initial.* by rounding (a rod's section angle is the
# sum of its joints'), not by more.
START_TOLERANCE = 1e-12


def simulate(scenario: Scenario | dict, *, method: str | None = None, duration: float | None = None,
             timeout: float | None = None) -> Result:
    """Run one scenario.

    ``method`` (default: the scenario's ``sim.method``, itself ``"fast"``): ``"fast"`` (the
    compiled sampled-data loop), ``"fmpy"`` (the same loop through fmpy's Python API: slow, the
    reference path) or ``"continuous"`` (the loop as one ODE, no sampling). ``duration``
    shortens the run without changing anything else. ``timeout`` [s] is the
    run's wall-time budget, counted from the start of its loop (compilation excluded); a run past
    it stops with status ``timeout``. Never raises for a run that diverges, leaves the tube or
    runs out of time: the Result carries the status."""
    sc = scenario if isinstance(scenario, Scenario) else Scenario.from_dict(scenario)
    method = method or sc.sim["method"]
    if method not in METHODS:
        raise ValueError(f"method: {method!r} is not one of {', '.join(METHODS)}")
    if duration is not None:
        sc = sc.with_overrides([f"sim.duration={float(duration)!r}"])
    return run(engine.Prepared(sc), method, timeout)


def run(prep: engine.Prepared, method: str, timeout: float | None = None) -> Result:
    """Run a resolved scenario by ``method``: every path starts here."""
    budget = math.inf if timeout is None else float(timeout)
    if method == "continuous":
        from .continuous import integrate
        return integrate(prep, budget=budget)
    started = _time.perf_counter()
    interrupts.clear()
    user = prep.plant_fmu
    if user is None:
        fmu = fmu_session.start(prep.interface, prep.plant, prep.x0, prep.h / prep.substeps)
        x = prep.x0.copy()
        xs = x  # the built-in plant's continuous states are the measurement itself
    else:
        fmu, x, xs = fmu_session.start_user(user, prep.x0)
        if not np.all(np.abs(x - prep.x0) <= START_TOLERANCE * np.maximum(1.0, np.abs(prep.x0))):
            return _refused_start(prep, user, x, method, _time.perf_counter() - started)
    fns, comp = _calls(user, fmu, method, "plant.fmu")
    wires = fmu_session.wiring(user)
    rec, judge, mem = prep.record(), prep.judge(), prep.memory()
    ext, slow = plugins.external(prep.scenario, prep.mp, mem)
    try:
        ctl = _controller_calls(prep, fns, method)
    except FMICallException as exc:  # the controller FMU refused its start (a parameter out of its bounds)
        assert prep.controller_fmu is not None
        return _failed_start(prep, f"{prep.controller_fmu.name} failed its initialisation: {exc}", method,
                             _time.perf_counter() - started)
    me = 0 if prep.interface != "ModelExchange" else stiff.integrator(prep.scenario.sim["integrator"],
                                                                      prep.scenario.plant.get("model") == "rod")
    ws = engine.scratch(prep.neurons, prep.dist.delay, len(xs), me)
    xm = fmu_session.sensed(fmu, wires, x)
    with interrupts.deferred(method != "fast" or slow is not None):
        stop, k_stop = engine.loop(engine.PlantInstance(fns, comp, me, wires, x, xs, xm), prep.schedule(budget),
                                   engine.ControlLaw(prep.cp, prep.mp, mem, ext, ctl), prep.ref.arrays, prep.dist, ws,
                                   judge, rec)
    wall = _time.perf_counter() - started
    if stop == Stop.fmu_fatal:
        fmu_session.poison(fmu_session.builtin_checksum() if user is None else user.checksum)
    elif stop == Stop.law_failed and prep.controller_fmu is not None and controller_fmu.fatal(ctl):
        fmu_session.poison(prep.controller_fmu.checksum)
    interrupts.raise_interrupt()  # a Ctrl-C a callback caught: the run is not a result
    if stop == Stop.plant_discarded and _discard_is_divergence(prep):
        stop, k_stop = Stop.state_diverged, k_stop + 1
    t_last = k_stop * prep.h
    m = metrics.finalize(judge.acc, prep.h, t_last, prep.e0)
    rows = int(np.count_nonzero(~np.isnan(rec[0])))  # rows are written in order; a diverged run stops early
    stop = Stop(stop)
    detail = f"{budget:g} s" if stop == Stop.timeout else _law_failure(prep, ext, slow, ctl) \
        if stop == Stop.law_failed else interrupts.held() or _failed_calls(user, ws, stop)
    status, message = classify(stop, t_last, m["tube_violations"], max(m["violation_depth_1"], m["violation_depth_2"]),
                               detail)
    if not status.completed:
        m = metrics.not_completed(m)
    m["t_reached"] = t_last
    m["wall_time"] = wall
    return Result(Record(engine.record_columns(prep.neurons), rec, rows), status, message, prep.scenario, m, method,
                  law_path=_law_path(prep))


def _failed_calls(user, ws: engine.Scratch, stop: Stop) -> str:
    """Which of the plant FMU's calls failed ("fmi2DoStep failed"), for a run stopped by one."""
    if stop not in (Stop.fmu_error, Stop.fmu_fatal):
        return ""
    names = fmu_session.call_names(user is not None and user.fmi_version == "3.0")
    calls = [names[c] for c in engine.FAILED_CALLS.get(int(ws.failed[0]), ())]
    if not calls:
        return ""
    return (calls[0] if len(calls) == 1 else ", ".join(calls[:-1]) + " or " + calls[-1]) + " failed"


def _discard_is_divergence(prep: engine.Prepared) -> bool:
    """Whether the plant's Discard means its state stopped being finite in the step: so crtube's own
    plants (the built-in one, its bench build, the rod, the built-in one's FMU file) document it; a
    user's FMU may mean anything."""
    user = prep.plant_fmu
    return user is None or not prep.scenario.plant.get("fmu") or user.guid == fmu_session.builtin_guid()


def _controller_calls(prep: engine.Prepared, plant_fns: fmu_session.FunctionTable, method: str) -> controller_fmu.Calls:
    """The loop's controller-FMU argument: the started controller FMU's calls on ``method``'s
    path, or a placeholder made of the plant's (never called) for a law."""
    ctl = prep.controller_fmu
    if ctl is None:
        return controller_fmu.calls(plant_fns, 0, None)
    yr, dyr, ddyr = prep.ref(0.0)
    fmu = controller_fmu.start(ctl, prep.x0, np.concatenate([yr, dyr, ddyr]))
    return controller_fmu.calls(*_calls(ctl, fmu, method, controller_map.FIELD), ctl)


def _calls(user, fmu, method: str, field: str) -> tuple[fmu_session.FunctionTable, int]:
    """The function table and instance handle the loop calls an FMU through on ``method``'s path:
    its binary's functions (fast), or fmpy's Python API (fmpy)."""
    if method != "fast":
        return fmu_session.fmpy_functions(fmu), fmu.component
    lib = fmu_session.library(user, field)
    return lib.functions, lib.handle(fmu)


def _law_failure(prep: engine.Prepared, ext: plugins.External, slow, ctl: controller_fmu.Calls) -> str:
    if prep.controller_fmu is not None:
        return controller_fmu.failure(prep.controller_fmu, ctl)
    return plugins.failure(ext, slow)


def _law_path(prep: engine.Prepared) -> str:
    """How the law ran (Result.law_path): built-in, a plug-in's path, or the controller FMU."""
    if prep.controller_fmu is not None:
        return CONTROLLER_FMU
    ident = plugins.identity(prep.scenario)
    return ident["path"] if ident else BUILT_IN


def _refused_start(prep: engine.Prepared, user, x, method: str, wall: float) -> Result:
    """A user's FMU that starts elsewhere than initial.* (it gives crtube no start value to set):
    a failed run, as the tube and the metrics are built around initial.*."""
    message = (f"initial: {user.name} starts at theta = ({x[0]:.6g}, {x[1]:.6g}), omega = ({x[2]:.6g}, {x[3]:.6g}), "
               "not at initial.theta, initial.omega, and declares no start values crtube could set")
    return _failed_start(prep, message, method, wall)


def _failed_start(prep: engine.Prepared, message: str, method: str, wall: float) -> Result:
    """A run that failed before its first step."""
    import pandas as pd  # here only: a run that starts hands the loop's record to Result

    m = metrics.not_reached()
    m["t_reached"], m["t_first_violation"], m["wall_time"] = 0.0, None, wall
    return Result(pd.DataFrame(columns=engine.record_columns(prep.neurons)), Status.failed, message, prep.scenario,
                  m, method, law_path=_law_path(prep))
