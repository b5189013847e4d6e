"""``simulate(scenario) -> Result``: one closed-loop co-simulation with the plant FMU."""

from __future__ import annotations

import atexit
import ctypes
import functools
import time as _time

import numpy as np
import pandas as pd

from crtube.fmu import loader

from . import engine, metrics
from .result import Result
from .scenario import METHODS, Scenario


@functools.cache
def fmu_library() -> ctypes.CDLL:
    """The process's FMU binary, held open for the life of the process: numba compiles the
    functions' addresses into the loops, so the library must never be unmapped under them."""
    return ctypes.CDLL(str(next((loader.unzip_dir() / "binaries").glob("*/ContinuumRobot.*"))))


@functools.cache
def _fast_loop():
    return engine.make_fast_loop(engine.fmu_functions(fmu_library()))


_INSTANCES: dict[str, object] = {}


@atexit.register
def _free_instances() -> None:
    while _INSTANCES:
        _INSTANCES.popitem()[1].freeInstance()


def _instantiate(prep: engine.Prepared):
    """The process's instance of the interface, reset to its start values (runs in one process
    reuse it: a fresh fmpy instance loads the library and its functions again, ~ms per run)."""
    sc = prep.scenario
    vr = loader.value_references()
    iface = sc.sim["interface"]
    fmu = _INSTANCES.get(iface)
    if fmu is None:
        fmu = _INSTANCES[iface] = loader.instantiate(iface, instance_name="crtube-plant")
    else:
        fmu.reset()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    loader.set_values(fmu, prep.plant)
    fmu.setReal([vr[n] for n in ("theta1", "theta2", "omega1", "omega2")], list(prep.x0))
    if sc.sim["interface"] == "CoSimulation":
        fmu.setReal([vr["max_step"]], [prep.h / prep.substeps])
    fmu.exitInitializationMode()
    if sc.sim["interface"] == "ModelExchange":
        fmu.enterContinuousTimeMode()
    return fmu, vr


def simulate(scenario: Scenario | dict, *, method: str | None = None, duration: float | None = None,
             noise_seed: int | None = None) -> Result:
    """Run one scenario.

    ``method`` (default: the scenario's ``sim.method``, itself ``"fast"``): ``"fast"`` (the
    compiled sampled-data loop), ``"fmpy"`` (the same loop through fmpy's Python API: slow, the
    reference path) or ``"continuous"`` (the loop as one ODE, no sampling). ``duration``
    shortens the run without changing anything else; ``noise_seed`` replaces ``sim.seed`` as
    the seed of every noise source (campaigns derive it from the run id). Never raises for a
    run that diverges or leaves the tube: the Result carries the status."""
    sc = scenario if isinstance(scenario, Scenario) else Scenario.from_dict(scenario)
    method = method or sc.sim["method"]
    if method not in METHODS:
        raise ValueError(f"method: {method!r} is not one of {', '.join(METHODS)}")
    if duration is not None:
        sc = sc.with_overrides([f"sim.duration={float(duration)!r}"])
    if method == "continuous":
        from .continuous import simulate_continuous
        return simulate_continuous(sc, noise_seed=noise_seed)
    prep = engine.Prepared(sc, noise_seed)
    started = _time.perf_counter()
    fmu, vr = _instantiate(prep)
    n_rec = prep.n_steps // prep.rec_every + 1
    rec = np.full((n_rec, len(engine.record_columns(prep.neurons))), np.nan)
    acc = metrics.new_accumulator(prep.n_steps * prep.h)
    Wa = np.zeros((prep.neurons, 2))
    Wc = np.zeros((prep.neurons, 2))
    x = prep.x0.copy()
    dist, ref = prep.dist, prep.ref
    vr_in = np.array([vr[n] for n in ("tau1", "tau2", "d1", "d2")], dtype=np.uint32)
    vr_x = np.array([vr[n] for n in ("theta1", "theta2", "omega1", "omega2")], dtype=np.uint32)
    args = (prep.n_steps, prep.h, prep.substeps, x, vr_in, vr_x, prep.cp, prep.mp, ref.kind, ref.params,
            ref.breaks, ref.coeffs, dist.sines, dist.steps, dist.torque, dist.torque_dt, dist.theta, dist.omega,
            dist.meas_dt, dist.delay, dist.u_max, Wa, Wc, np.zeros_like(Wa), np.zeros_like(Wc), rec, prep.rec_every, acc, prep.settle_band, prep.e0,
            prep.window_start, *engine.workspace(prep.neurons, dist.delay))
    me = sc.sim["interface"] == "ModelExchange"
    if method == "fast":
        code, k_stop = _fast_loop()(fmu.component, me, *args)
    else:
        code, k_stop = _fmpy_loop(fmu, me, *args)
    wall = _time.perf_counter() - started
    t_last = k_stop * prep.h
    m = metrics.finalize(acc, prep.h, t_last, prep.e0)
    rows = int(np.count_nonzero(~np.isnan(rec[:, 0])))  # rows are written in order; a diverged run stops early
    df = pd.DataFrame(rec[:rows], columns=engine.record_columns(prep.neurons))
    if code == engine.DIVERGED:
        status, message = "diverged", (f"diverged at t = {t_last:.6g} s: state beyond {engine.DIVERGENCE_LIMIT:g} "
                                       "or not finite, or a non-finite torque was withheld")
    elif code == engine.FAILED:
        status, message = "failed", f"the plant FMU refused an input at t = {t_last:.6g} s"
    elif m["tube_violations"]:
        status, message = "tube_violated", (f"{m['tube_violations']} samples outside the tube "
                                            f"(deepest {max(m['violation_depth_1'], m['violation_depth_2']):.3g} rad)")
    else:
        status, message = "ok", "completed inside the tube"
    m["wall_time"] = wall
    return Result(df, status, message, sc, m, method)


def _fmpy_loop(fmu, me, n_steps, h, substeps, x, vr_in, vr_x, cp, mp, rk, rp, rb, rc, sines, steps, tn, tn_dt,
               mn_th, mn_om, mn_dt, delay, u_max, Wa, Wc, dWa, dWc, rec, rec_every, acc, band, e0, t_ss, ws, hist):
    """The reference master: fmpy's API for every plant call, the same compiled controller side."""
    from fmpy.fmi1 import FMICallException
    P = ctypes.POINTER(ctypes.c_double)
    n = Wa.shape[0]
    phi, mon, yr, dyr, ddyr, u, d, meas, _, *ks, _ = engine.workspace_views(ws, n)
    vin, vx = [int(v) for v in vr_in], [int(v) for v in vr_x]
    dt = h / substeps
    for k in range(n_steps + 1):
        bad = engine._controller_side(k, h, x, hist, cp, mp, rk, rp, rb, rc, sines, steps, tn, tn_dt, mn_th, mn_om,
                                      mn_dt, delay, u_max, Wa, Wc, dWa, dWc, phi, mon, yr, dyr, ddyr, u, d, meas, acc,
                                      band, e0, t_ss)
        if k % rec_every == 0:
            engine._record(rec, k // rec_every, k * h, x, yr, dyr, mon, u, d, Wa, Wc, n)
        if bad:
            return engine.DIVERGED, k
        if k == n_steps:
            break
        try:
            fmu.setReal(vin, [u[0], u[1], d[0], d[1]])
            t = k * h
            if me:
                for sub in range(substeps):
                    fmu.setTime(t + sub * dt)
                    y = x
                    for j, frac in enumerate((0.5, 0.5, 1.0, None)):
                        fmu.setContinuousStates(np.ascontiguousarray(y).ctypes.data_as(P), 4)
                        fmu.getDerivatives(ks[j].ctypes.data_as(P), 4)
                        if frac is not None:
                            y = x + (dt / 2.0 if frac == 0.5 else dt) * ks[j]
                    x[:] = x + (dt / 6.0) * (ks[0] + 2.0 * ks[1] + 2.0 * ks[2] + ks[3])
            else:
                fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
                x[:] = fmu.getReal(vx)
        except FMICallException:
            return engine.DIVERGED, k
        if not np.all(np.abs(x) < engine.DIVERGENCE_LIMIT):
            return engine.DIVERGED, k + 1
    return engine.OK, n_steps
