"""The continuous-time reference: the same closed loop as one ODE, integrated by scipy.

The state is (theta, omega, W_c, W_a); the plant's derivatives come from the FMU's
ModelExchange interface, the controller is ``law.control`` evaluated in continuous time (no
hold, no noise, no delay) and the weights follow ``law.weight_rates``. The integration restarts
at every kink of the law: where mu reaches its cap (Tp - sigma/mu_max), at Tp, at Tc and at the
reference's corners.
"""

from __future__ import annotations

import functools
import time as _time

import numpy as np
import pandas as pd
from numba import njit
from scipy.integrate import solve_ivp

from . import engine, law, references
from .result import Result
from .scenario import Scenario
from .simulate import _instantiate, fmu_library


@functools.cache
def _rhs():
    fns = engine.fmu_functions(fmu_library())
    set_real, set_x, get_dx, set_time = (fns["fmi2SetReal"], fns["fmi2SetContinuousStates"],
                                         fns["fmi2GetDerivatives"], fns["fmi2SetTime"])

    @njit(_nrt=False)
    def rhs(comp, t, y, dy, cp, mp, rk, rp, rb, rc, sines, steps, tn, tn_dt, u_max, vr_in, ws, Wa, Wc, dWa, dWc):
        n = Wa.shape[0]
        phi, mon, yr, dyr, ddyr, u, d, meas, inputs, _, _, _, _, _ = engine._workspace(ws, n)
        for k in range(n):
            for i in range(2):
                Wc[k, i] = y[4 + 2 * k + i]
                Wa[k, i] = y[4 + 2 * n + 2 * k + i]
        references.evaluate(rk, rp, rb, rc, t, yr, dyr, ddyr)
        for j in range(4):
            meas[j] = y[j]
        u1, u2 = law.control(cp, mp, 0.0, t, meas[:2], meas[2:], yr, dyr, ddyr, Wa, Wc, dWa, dWc, phi, mon,
                             False)
        engine.disturbance(t, sines, steps, tn, tn_dt, d)
        inputs[0], inputs[1] = min(max(u1, -u_max), u_max), min(max(u2, -u_max), u_max)
        inputs[2], inputs[3] = d[0], d[1]
        st = set_real(comp, vr_in.ctypes.data, 4, inputs.ctypes.data) | set_time(comp, t)
        st |= set_x(comp, meas.ctypes.data, 4) | get_dx(comp, dy.ctypes.data, 4)
        law.weight_rates(cp, mon[law.O_s1], mon[law.O_s2], mon[law.O_mu], phi, Wa, Wc, dWa, dWc)
        for k in range(n):
            for i in range(2):
                dy[4 + 2 * k + i] = dWc[k, i]
                dy[4 + 2 * n + 2 * k + i] = dWa[k, i]
        return st

    return rhs


def breakpoints(prep: engine.Prepared) -> list[float]:
    c, T = prep.scenario.controller, prep.n_steps * prep.h
    kinks = {c["Tp"], c["Tp"] - c["sigma"] / c["mu_max"], *prep.ref.corners}
    if c["boundary"] == "tube":
        kinks.add(c["Tc"])
    return sorted(k for k in kinks if 0.0 < k < T)


def simulate_continuous(scenario: Scenario, *, method: str = "LSODA", rtol: float = 1e-10, atol: float = 1e-12,
                        duration: float | None = None, noise_seed: int | None = None) -> Result:
    """Integrate the continuous closed loop; the Result is sampled on the scenario's record grid."""
    sc = scenario if duration is None else scenario.with_overrides([f"sim.duration={float(duration)!r}"])
    prep = engine.Prepared(sc, noise_seed)
    started = _time.perf_counter()
    fmu, vr = _instantiate(prep)
    n = prep.neurons
    ws, _ = engine.workspace(n, 0)
    Wa, Wc, dWa, dWc = (np.zeros((n, 2)) for _ in range(4))
    dist, ref = prep.dist, prep.ref
    vr_in = np.array([vr[k] for k in ("tau1", "tau2", "d1", "d2")], dtype=np.uint32)
    rhs = _rhs()
    args = (prep.cp, prep.mp, ref.kind, ref.params, ref.breaks, ref.coeffs, dist.sines, dist.steps, dist.torque,
            dist.torque_dt, dist.u_max, vr_in, ws, Wa, Wc, dWa, dWc)
    comp = fmu.component

    def f(t, y):
        dy = np.empty_like(y)
        if rhs(comp, t, np.ascontiguousarray(y), dy, *args) != 0:
            raise FloatingPointError(f"the plant FMU refused the state at t = {t}")
        return dy

    T = prep.n_steps * prep.h
    grid = np.arange(prep.n_steps // prep.rec_every + 1) * prep.rec_every * prep.h
    edges = [0.0, *breakpoints(prep), T]
    y = np.concatenate([prep.x0, np.zeros(4 * n)])
    times, states, nfev, status, message = [], [], 0, "ok", "integrated"
    try:
        for a, b in zip(edges[:-1], edges[1:]):
            keep = (grid >= a) & ((grid < b) | ((b == T) & (grid <= b)))
            # b itself is always evaluated: it is the next segment's start
            t_eval = np.union1d(grid[keep], [b])
            sol = solve_ivp(f, (a, b), y, method=method, rtol=rtol, atol=atol, t_eval=t_eval)
            nfev += sol.nfev
            if not sol.success:
                status, message = "failed", f"{method} failed at t = {sol.t[-1]:.6g}: {sol.message}"
                break
            on_grid = np.isin(sol.t, grid[keep])
            times.append(sol.t[on_grid])
            states.append(sol.y.T[on_grid])
            y = sol.y[:, -1]
    except FloatingPointError as exc:
        status, message = "failed", str(exc)
    t_all = np.concatenate(times) if times else np.zeros(0)
    Y = np.vstack(states) if states else np.zeros((0, 4 + 4 * n))
    rec = _record(prep, t_all, Y, args)
    cols = engine.record_columns(n)
    outside = int(np.nansum(rec[:, cols.index("violated1")]) + np.nansum(rec[:, cols.index("violated2")]))
    if status == "ok" and outside:
        # no per-step metrics here: the tube is judged on the record grid
        status, message = "tube_violated", f"{outside} recorded samples outside the tube"
    wall = _time.perf_counter() - started
    return Result(pd.DataFrame(rec, columns=engine.record_columns(n)), status, message, sc,
                  {"nfev": nfev, "wall_time": wall, "method": method, "rtol": rtol}, "continuous")


def _record(prep, t_all, Y, args):
    """Rows like the sampled loop's: the law evaluated (without learning) at each output state."""
    cp, mp, rk, rp, rb, rc, sines, steps, tn, tn_dt, u_max, _, ws, Wa, Wc, dWa, dWc = args
    n = Wa.shape[0]
    rec = np.full((len(t_all), len(engine.record_columns(n))), np.nan)
    phi, mon, yr, dyr, ddyr, u, d, *_ = engine.workspace_views(ws, n)
    for row, (t, y) in enumerate(zip(t_all, Y)):
        Wc[:] = y[4:4 + 2 * n].reshape(n, 2)
        Wa[:] = y[4 + 2 * n:].reshape(n, 2)
        references.evaluate(rk, rp, rb, rc, t, yr, dyr, ddyr)
        x = np.ascontiguousarray(y[:4])
        u1, u2 = law.control(cp, mp, 0.0, t, x[:2].copy(), x[2:].copy(), yr, dyr, ddyr, Wa, Wc, dWa, dWc, phi,
                             mon, False)
        u[0], u[1] = min(max(u1, -u_max), u_max), min(max(u2, -u_max), u_max)
        engine.disturbance(t, sines, steps, tn, tn_dt, d)
        engine._record(rec, row, t, x, yr, dyr, mon, u, d, Wa, Wc, n)
    return rec
