"""``simulate(scenario) -> Result``: one closed-loop co-simulation with the plant FMU."""

from __future__ import annotations

import math
import time as _time

import numpy as np
import pandas as pd

from . import engine, metrics, plant, plugins
from .result import BUILT_IN, Result
from .scenario import METHODS, Scenario
from .status import Status, Stop, classify

# A plant FMU's measured start may differ from initial.* by rounding (a rod's section angle is the
# sum of its joints'), not by more.
START_TOLERANCE = 1e-12


def simulate(scenario: Scenario | dict, *, method: str | None = None, duration: float | None = None,
             noise_seed: int | None = None, timeout: float | None = None) -> Result:
    """Run one scenario.

    ``method`` (default: the scenario's ``sim.method``, itself ``"fast"``): ``"fast"`` (the
    compiled sampled-data loop), ``"fmpy"`` (the same loop through fmpy's Python API: slow, the
    reference path) or ``"continuous"`` (the loop as one ODE, no sampling). ``duration``
    shortens the run without changing anything else; ``noise_seed`` replaces ``sim.seed`` as
    the seed of every noise source (campaigns derive it from the run id). ``timeout`` [s] is the
    run's wall-time budget, counted from the start of its loop (compilation excluded); a run past
    it stops with status ``timeout``. Never raises for a run that diverges, leaves the tube or
    runs out of time: the Result carries the status."""
    sc = scenario if isinstance(scenario, Scenario) else Scenario.from_dict(scenario)
    method = method or sc.sim["method"]
    if method not in METHODS:
        raise ValueError(f"method: {method!r} is not one of {', '.join(METHODS)}")
    if duration is not None:
        sc = sc.with_overrides([f"sim.duration={float(duration)!r}"])
    return run(engine.Prepared(sc, noise_seed), method, timeout)


def run(prep: engine.Prepared, method: str, timeout: float | None = None) -> Result:
    """Run a resolved scenario by ``method``: every path starts here."""
    budget = math.inf if timeout is None else float(timeout)
    if method == "continuous":
        from .continuous import integrate
        return integrate(prep, budget=budget)
    started = _time.perf_counter()
    user = prep.plant_fmu
    if user is None:
        fmu = plant.start(prep.interface, prep.plant, prep.x0, prep.h / prep.substeps)
        x = prep.x0.copy()
        xs = x  # the built-in plant's continuous states are the measurement itself
    else:
        fmu, x, xs = plant.start_user(user, prep.x0)
        if not np.all(np.abs(x - prep.x0) <= START_TOLERANCE * np.maximum(1.0, np.abs(prep.x0))):
            return _refused_start(prep, user, x, method, _time.perf_counter() - started)
    fns = plant.library(user).functions if method == "fast" else plant.fmpy_functions(fmu)
    wires = plant.wiring(user)
    rec, judge, mem = prep.record(), prep.judge(), prep.memory()
    ext, slow = plugins.external(prep.scenario, prep.mp, mem)
    stop, k_stop = engine.loop(fns, fmu.component, prep.interface == "ModelExchange", prep.n_steps, prep.h,
                               prep.substeps, x, xs, wires.vr_in, wires.sel, wires.fold, wires.vr_x, wires.completed,
                               prep.cp, prep.mp, prep.ref.arrays, prep.dist, mem, ext,
                               engine.scratch(prep.neurons, prep.dist.delay, len(xs)), judge, rec, prep.rec_every,
                               budget)
    wall = _time.perf_counter() - started
    t_last = k_stop * prep.h
    m = metrics.finalize(judge.acc, prep.h, t_last, prep.e0)
    rows = int(np.count_nonzero(~np.isnan(rec[:, 0])))  # rows are written in order; a diverged run stops early
    df = pd.DataFrame(rec[:rows], columns=engine.record_columns(prep.neurons))
    stop = Stop(stop)
    detail = f"{budget:g} s" if stop == Stop.timeout else plugins.failure(ext, slow) if stop == Stop.law_failed else ""
    status, message = classify(stop, t_last, m["tube_violations"], max(m["violation_depth_1"], m["violation_depth_2"]),
                               detail)
    if not status.completed:
        m = metrics.not_reached()
    m["t_reached"] = t_last
    m["wall_time"] = wall
    ident = plugins.identity(prep.scenario)
    return Result(df, status, message, prep.scenario, m, method, law_path=ident["path"] if ident else BUILT_IN)


def _refused_start(prep: engine.Prepared, user, x, method: str, wall: float) -> Result:
    """A user's FMU that starts elsewhere than initial.* (it gives crtube no start value to set):
    a failed run, as the tube and the metrics are built around initial.*."""
    m = metrics.not_reached()
    m["t_reached"], m["wall_time"] = 0.0, wall
    message = (f"initial: {user.name} starts at theta = ({x[0]:.6g}, {x[1]:.6g}), omega = ({x[2]:.6g}, {x[3]:.6g}), "
               "not at initial.theta, initial.omega, and declares no start values crtube could set")
    ident = plugins.identity(prep.scenario)
    return Result(pd.DataFrame(columns=engine.record_columns(prep.neurons)), Status.failed, message, prep.scenario,
                  m, method, law_path=ident["path"] if ident else BUILT_IN)
