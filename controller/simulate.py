"""``simulate(scenario) -> Result``: one closed-loop co-simulation with the plant FMU."""

from __future__ import annotations

import math
import time as _time

import numpy as np
import pandas as pd

from . import engine, metrics, plant, plugins
from .result import BUILT_IN, Result
from .scenario import METHODS, Scenario
from .status import Stop, classify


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
    fmu = plant.start(prep.interface, prep.plant, prep.x0, prep.h / prep.substeps)
    fns = plant.library().functions if method == "fast" else plant.fmpy_functions(fmu)
    vr_in, vr_x = plant.input_references()
    rec, judge, mem = prep.record(), prep.judge(), prep.memory()
    ext, slow = plugins.external(prep.scenario, prep.mp, mem)
    x = prep.x0.copy()
    stop, k_stop = engine.loop(fns, fmu.component, prep.interface == "ModelExchange", prep.n_steps, prep.h,
                               prep.substeps, x, vr_in, vr_x, prep.cp, prep.mp, prep.ref.arrays, prep.dist, mem, ext,
                               engine.scratch(prep.neurons, prep.dist.delay), judge, rec, prep.rec_every, budget)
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
