"""Sampled-data co-simulation: the controller every h with zero-order hold, the plant FMU over h.

Two masters share everything but the plant call:
- ``fast``: one numba-compiled loop that calls the FMU's C functions through ctypes pointers;
- ``fmpy``: a plain Python loop through fmpy's API, the reference path.
Both evaluate the reference, disturbances, controller and metrics with the same compiled
functions (``_controller_side``) in the same order, so they agree to rounding.
"""

from __future__ import annotations

import ctypes
import math

import numpy as np
from numba import njit

from . import law, metrics, references
from .jit import hot
from .scenario import Scenario

OK, DIVERGED, FAILED = 0, 1, 2
DIVERGENCE_LIMIT = 1e3  # |theta| [rad] or |omega| [rad/s] beyond which a run is called diverged
REC_BASE = ("t", "yr1", "yr2", "dyr1", "dyr2", "theta1", "theta2", "omega1", "omega2", *law.MONITOR,
            "u1", "u2", "d1", "d2")


def record_columns(neurons: int) -> tuple[str, ...]:
    w = tuple(f"{name}_{k}_{i}" for name in ("Wa", "Wc") for k in range(neurons) for i in (1, 2))
    return REC_BASE + w


class Prepared:
    """A scenario resolved into the arrays the compiled loops take."""

    def __init__(self, sc: Scenario, noise_seed: int | None = None):
        from crtube.controller import disturbances
        self.scenario = sc
        self.ref = references.build(sc.reference, sc.reference.get("_base_dir"))
        self.cp = sc.controller_vector(self.ref)
        self.mp = np.array([float(sc.model_parameters()[k]) for k in law.nominal.PARAMS])
        self.plant = sc.plant_parameters()
        sim = sc.sim
        self.h = float(sim["h"])
        self.n_steps = int(round(sim["duration"] / self.h))
        self.rec_every = max(1, int(round(sim["record_every"] / self.h)))
        self.substeps = int(sim["substeps"])
        self.neurons = int(sc.controller["neurons"])
        self.dist = disturbances.build(sc, self.n_steps * self.h, noise_seed)
        self.x0 = np.array([*sc.initial["theta"], *sc.initial["omega"]], dtype=float)
        self.settle_band = metrics.settle_band(self.cp)
        self.e0 = sc.initial_error(self.ref)
        self.window_start = metrics.steady_window_start(self.n_steps * self.h)


@hot
def _controller_side(k, h, x, hist, cp, mp, rk, rp, rb, rc, dist_sines, dist_steps, tn, tn_dt, mn_th, mn_om,
                     mn_dt, delay, u_max, Wa, Wc, dWa, dWc, phi, mon, yr, dyr, ddyr, u, d, meas, acc, band, e0,
                     t_ss):
    """Reference, measurement, control, saturation, disturbance and metrics at t_k = k h.
    Returns 0, or 1 when u is not finite (nothing is sent to the plant then)."""
    t = k * h
    references.evaluate(rk, rp, rb, rc, t, yr, dyr, ddyr)
    # the measurement is the state `delay` samples ago, plus noise on its own time base
    slot = k % (delay + 1)
    for j in range(4):
        hist[slot, j] = x[j]
    old = (k - delay) % (delay + 1) if k >= delay else 0
    th = meas[:2]
    om = meas[2:]
    for i in range(2):
        th[i] = hist[old, i] + _interp(mn_th, mn_dt, t, i)
        om[i] = hist[old, 2 + i] + _interp(mn_om, mn_dt, t, i)
    u1, u2 = law.control(cp, mp, h, t, th, om, yr, dyr, ddyr, Wa, Wc, dWa, dWc, phi, mon, True)
    if not (math.isfinite(u1) and math.isfinite(u2)):
        return 1
    u[0] = min(max(u1, -u_max), u_max)
    u[1] = min(max(u2, -u_max), u_max)
    disturbance(t, dist_sines, dist_steps, tn, tn_dt, d)
    # metrics judge the true state against the tube, every step (mon holds the measured errors)
    metrics.accumulate(acc, cp, t, h, x, yr, dyr, u, mon, band, e0, t_ss)
    return 0


@hot
def disturbance(t, sines, steps, tn, tn_dt, d):
    """External torques d(t): band-limited noise, sinusoids (joint, amplitude, Hz, phase), steps."""
    for i in range(2):
        d[i] = _interp(tn, tn_dt, t, i)
    for j in range(sines.shape[0]):
        d[int(sines[j, 0]) - 1] += sines[j, 1] * math.sin(2.0 * math.pi * sines[j, 2] * t + sines[j, 3])
    for j in range(steps.shape[0]):
        if t >= steps[j, 1]:
            d[int(steps[j, 0]) - 1] += steps[j, 2]


@hot
def _interp(samples, dt, t, i):
    if samples.shape[0] == 0:
        return 0.0
    pos = t / dt
    j = int(pos)
    if j >= samples.shape[0] - 1:
        return samples[samples.shape[0] - 1, i]
    w = pos - j
    return samples[j, i] * (1.0 - w) + samples[j + 1, i] * w


@hot
def _record(rec, row, t, x, yr, dyr, mon, u, d, Wa, Wc, n):
    rec[row, 0] = t
    rec[row, 1], rec[row, 2], rec[row, 3], rec[row, 4] = yr[0], yr[1], dyr[0], dyr[1]
    for j in range(4):
        rec[row, 5 + j] = x[j]
    m = mon.shape[0]
    for j in range(m):
        rec[row, 9 + j] = mon[j]
    c = 9 + m
    rec[row, c], rec[row, c + 1], rec[row, c + 2], rec[row, c + 3] = u[0], u[1], d[0], d[1]
    c += 4
    for k in range(n):
        for i in range(2):
            rec[row, c + 2 * k + i] = Wa[k, i]
            rec[row, c + 2 * n + 2 * k + i] = Wc[k, i]


WORKSPACE = (len(law.MONITOR), 2, 2, 2, 2, 2, 4, 4, 4, 4, 4, 4, 4)  # after phi: mon, yr, ..., y


def workspace(neurons: int, delay: int) -> tuple[np.ndarray, np.ndarray]:
    """Scratch memory of one run, allocated here so the compiled loop allocates nothing."""
    return np.zeros(max(neurons, 1) + sum(WORKSPACE)), np.zeros((delay + 1, 4))


N_MONITOR = len(law.MONITOR)


def workspace_views(ws, n):
    """Views of the scratch array: phi, mon, yr, dyr, ddyr, u, d, meas, inputs, k1..k4, y.
    Plain Python for the fmpy master, compiled as ``_workspace`` for the fast loop."""
    n = max(n, 1)
    o = n + N_MONITOR
    return (ws[:n], ws[n:o], ws[o:o + 2], ws[o + 2:o + 4], ws[o + 4:o + 6], ws[o + 6:o + 8], ws[o + 8:o + 10],
            ws[o + 10:o + 14], ws[o + 14:o + 18], ws[o + 18:o + 22], ws[o + 22:o + 26], ws[o + 26:o + 30],
            ws[o + 30:o + 34], ws[o + 34:o + 38])


_workspace = hot(workspace_views)


def fmu_functions(lib: ctypes.CDLL) -> dict:
    """ctypes pointers to the FMU binary's C functions, with argtypes numba understands."""
    vp, sz = ctypes.c_void_p, ctypes.c_size_t
    sig = {"fmi2SetReal": [vp, vp, sz, vp], "fmi2GetReal": [vp, vp, sz, vp], "fmi2SetContinuousStates": [vp, vp, sz],
           "fmi2GetDerivatives": [vp, vp, sz], "fmi2DoStep": [vp, ctypes.c_double, ctypes.c_double, ctypes.c_int],
           "fmi2SetTime": [vp, ctypes.c_double]}
    out = {}
    for name, args in sig.items():
        f = getattr(lib, name)
        f.argtypes, f.restype = args, ctypes.c_int
        out[name] = f
    return out


def make_fast_loop(fns):
    """Compile the loop around this FMU binary's functions (numba treats them as constants)."""
    set_real, get_real = fns["fmi2SetReal"], fns["fmi2GetReal"]
    set_x, get_dx, do_step, set_time = (fns["fmi2SetContinuousStates"], fns["fmi2GetDerivatives"],
                                        fns["fmi2DoStep"], fns["fmi2SetTime"])

    @njit(_nrt=False)
    def loop(comp, me, n_steps, h, substeps, x, vr_in, vr_x, cp, mp, rk, rp, rb, rc, sines, steps, tn, tn_dt,
             mn_th, mn_om, mn_dt, delay, u_max, Wa, Wc, dWa, dWc, rec, rec_every, acc, band, e0, t_ss, ws, hist):
        n = Wa.shape[0]
        phi, mon, yr, dyr, ddyr, u, d, meas, inputs, k1, k2, k3, k4, y = _workspace(ws, n)
        dt = h / substeps
        for k in range(n_steps + 1):
            bad = _controller_side(k, h, x, hist, cp, mp, rk, rp, rb, rc, sines, steps, tn, tn_dt, mn_th, mn_om,
                                   mn_dt, delay, u_max, Wa, Wc, dWa, dWc, phi, mon, yr, dyr, ddyr, u, d, meas, acc,
                                   band, e0, t_ss)
            if k % rec_every == 0:
                _record(rec, k // rec_every, k * h, x, yr, dyr, mon, u, d, Wa, Wc, n)
            if bad:
                return DIVERGED, k
            if k == n_steps:
                break
            inputs[0], inputs[1], inputs[2], inputs[3] = u[0], u[1], d[0], d[1]
            if set_real(comp, vr_in.ctypes.data, 4, inputs.ctypes.data) != 0:
                return FAILED, k
            t = k * h
            if me:
                for sub in range(substeps):
                    st = set_time(comp, t + sub * dt)
                    st |= set_x(comp, x.ctypes.data, 4) | get_dx(comp, k1.ctypes.data, 4)
                    for j in range(4):
                        y[j] = x[j] + (dt / 2.0) * k1[j]
                    st |= set_x(comp, y.ctypes.data, 4) | get_dx(comp, k2.ctypes.data, 4)
                    for j in range(4):
                        y[j] = x[j] + (dt / 2.0) * k2[j]
                    st |= set_x(comp, y.ctypes.data, 4) | get_dx(comp, k3.ctypes.data, 4)
                    for j in range(4):
                        y[j] = x[j] + dt * k3[j]
                    st |= set_x(comp, y.ctypes.data, 4) | get_dx(comp, k4.ctypes.data, 4)
                    if st != 0:
                        return DIVERGED, k
                    for j in range(4):
                        x[j] = x[j] + (dt / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            else:
                if do_step(comp, t, h, 1) != 0:
                    return DIVERGED, k
                get_real(comp, vr_x.ctypes.data, 4, x.ctypes.data)
            for j in range(4):
                if not (abs(x[j]) < DIVERGENCE_LIMIT):
                    return DIVERGED, k + 1
        return OK, n_steps

    return loop
