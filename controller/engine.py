"""Sampled-data co-simulation: the controller every h with zero-order hold, the plant FMU over h.

One compiled loop, ``loop``, serves both sampled masters; only its function table differs:
- ``fast``: the FMU binary's own C functions (crtube.controller.fmu_session.library);
- ``fmpy``: the same calls made through fmpy's Python API (fmu_session.fmpy_functions), the
  reference path.
The loop is cached on disk (crtube.controller.jit), so a new process does not compile it again.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from . import controller_fmu, law, metrics, plugins, references, robust_flex, stiff
from .jit import hot, hot_inline, hot_loop
from .layouts import (
    REC_FORCES,
    REC_MONITOR,
    REC_WEIGHTS,
    Law,
    Memory,
    Monitor,
    Param,
    Signal,
    memory_size,
    record_columns,
)
from .scenario import Scenario
from .status import DIVERGENCE_LIMIT, Stop

__all__ = ["ControlLaw", "PlantInstance", "Prepared", "Schedule", "Scratch", "loop", "record_columns"]

FMI_DISCARD = 2
# The plant FMU calls a failure's message names, by the code the loop leaves in Scratch.failed
# (calls made together return their statuses ORed: the message names them all)
FAILED_CALLS = {1: ("set_real",), 2: ("set_time", "set_states", "get_derivatives"),
                3: ("set_time", "set_states", "completed_integrator_step"), 4: ("set_time", "set_states", "get_real"),
                5: ("do_step",), 6: ("get_real",)}
N_DISTURBANCES = 4  # d1, d2, F_tip_x, F_tip_z
N_INPUTS = 2 + N_DISTURBANCES
CLOCK_EVERY = 4096  # steps between two looks at the clock (a step costs well under a microsecond)
CLOCK_MONOTONIC = 1


class Prepared:
    """A scenario resolved into the arrays the compiled loops take."""

    def __init__(self, sc: Scenario):
        from . import disturbances
        self.scenario = sc
        self.ref = references.build(sc.reference, sc.base_dir)
        # y_r(0) in plain Python, as validation takes it (the same numbers): the loop is then the
        # only compiled code a run loads from the cache
        at_start = self.ref.plain()
        self.cp = sc.controller_vector(at_start)
        self.mp = sc.model_vector()
        self.plant = sc.plant_parameters()
        self.plant_fmu = sc.plant_fmu()   # None: crtube's own plant
        self.controller_fmu = sc.controller_fmu()   # None: a law of crtube's or a plug-in law
        sim = sc.sim
        self.h = float(sim["h"])
        self.n_steps = round(sim["duration"] / self.h)
        self.rec_every = max(1, round(sim["record_every"] / self.h))
        self.substeps = int(sim["substeps"])
        self.neurons = int(sc.controller["neurons"])
        self.dist = disturbances.build(sc.disturbances, sc.sim["seed"], self.n_steps * self.h, sc.sensor)
        self.x0 = np.array([*sc.initial["theta"], *sc.initial["omega"]], dtype=float)
        self.e0 = sc.initial_error(at_start)
        self.interface = sim["interface"]

    def schedule(self, budget: float) -> Schedule:
        return Schedule(self.n_steps, self.h, self.substeps, self.rec_every, budget)

    def judge(self) -> Judge:
        """A fresh metrics accumulator with what it judges against."""
        t_end = self.n_steps * self.h
        return Judge(metrics.new_accumulator(t_end, self.h), metrics.settle_band(self.cp), self.e0,
                     metrics.steady_window_start(t_end))

    def memory(self) -> np.ndarray:
        name = self.scenario.controller["law"]
        if self.controller_fmu is not None:
            return np.zeros(0)  # the FMU keeps its own
        if plugins.is_plugin(name):
            return np.zeros(plugins.load(name).cls.state_size)
        return np.zeros(memory_size(self.neurons, int(self.cp[Param.law])))

    def record(self) -> np.ndarray:
        # a column per row: the record's columns are contiguous, as its encoding takes them
        return np.full((len(record_columns(self.neurons)), self.n_steps // self.rec_every + 1), np.nan)


class Judge(NamedTuple):
    """The metrics accumulator and what it judges against: settling band, e(0), steady window."""
    acc: np.ndarray
    band: float
    e0: np.ndarray
    t_ss: float


class Schedule(NamedTuple):
    """When the loop steps, records and gives up."""
    n_steps: int            # control steps after t = 0
    h: float                # the control period [s]
    substeps: int           # RK4 steps of the plant per period (ModelExchange)
    rec_every: int          # control steps between two record rows
    budget: float           # wall time [s] from the loop's start, then Stop.timeout


class PlantInstance(NamedTuple):
    """The plant FMU as the loop drives it."""
    fns: Any                # fmu_session.FunctionTable: its calls on this path
    comp: int               # the instance handle fns take
    integrator: int         # 0: Co-Simulation (the FMU's doStep), else ModelExchange's (stiff.RK4, stiff.ROS2)
    wires: Any              # fmu_session.Wiring: which variables carry crtube's inputs and the measurement
    x: np.ndarray           # the measured (theta, omega), read from wires.vr_x after every step
    xs: np.ndarray          # the continuous states RK4 steps (the built-in plant's are x itself)
    xm: np.ndarray          # what the law measures of (theta, omega): a sensor stage's (wires.sensed), else x itself


class ControlLaw(NamedTuple):
    """The law the loop runs and what it keeps between steps."""
    cp: np.ndarray          # its parameters (layout Param), the law's code among them
    mp: np.ndarray          # the nominal model (layout ModelParam)
    mem: np.ndarray         # its memory (layout Memory, a plug-in's own, or none for an FMU)
    ext: plugins.External   # the plug-in law called when cp's law is Law.external
    ctl: controller_fmu.Calls  # the controller FMU called when it is Law.fmu


class Scratch(NamedTuple):
    """Scratch memory of one run, allocated in Python so the compiled loop allocates nothing."""
    phi: np.ndarray         # RBF activations
    rates: np.ndarray       # the law's weight rates (laid out like its memory's weights)
    mon: np.ndarray         # layout Monitor
    yr: np.ndarray
    dyr: np.ndarray
    ddyr: np.ndarray
    u: np.ndarray           # applied (saturated) torques
    d: np.ndarray           # disturbances: torques d1, d2 [N.m], tip force F_tip_x, F_tip_z [N]
    meas: np.ndarray        # measured theta, omega
    inputs: np.ndarray      # tau1, tau2, d1, d2, F_tip_x, F_tip_z as sent to the FMU
    k1: np.ndarray
    k2: np.ndarray
    k3: np.ndarray
    k4: np.ndarray
    y: np.ndarray
    hist: np.ndarray        # the last delay + 1 true states, for the measurement delay
    timespec: np.ndarray    # the clock's struct timespec (two int64)
    flags: np.ndarray       # fmi2CompletedIntegratorStep's two fmi2Boolean results
    jac: np.ndarray         # ROS2's matrix (stiff.ros2), 0 x 0 for the other integrators
    piv: np.ndarray         # its pivots
    failed: np.ndarray      # int64[1]: which plant FMU calls failed (FAILED_CALLS), read when one did


def scratch(neurons: int, delay: int = 0, n_states: int = 4, integrator: int = stiff.RK4) -> Scratch:
    """``n_states``: the plant FMU's continuous states (the integrator stages' size);
    ``integrator``: the loop's ``me`` code."""
    n = max(neurons, 1)
    v = np.zeros
    return Scratch(v(n), v(4 * n), v(len(Monitor)), v(2), v(2), v(2), v(2), v(N_DISTURBANCES), v(4),
                   v(N_INPUTS), v(n_states), v(n_states), v(n_states), v(n_states), v(n_states), v((delay + 1, 4)),
                   np.zeros(2, dtype=np.int64), np.zeros(2, dtype=np.int32),
                   stiff.jacobian_scratch(n_states, integrator), np.zeros(n_states, dtype=np.int64),
                   np.zeros(1, dtype=np.int64))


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


@hot_inline
def disturbance(t, dist, d):
    """External torques d(t) (band-limited noise, sinusoids, steps) into d[0], d[1], and the tip
    force (sinusoids, steps along their directions) into d[2], d[3]."""
    for i in range(2):
        d[i] = _interp(dist.torque, dist.torque_dt, t, i)
    d[2] = d[3] = 0.0
    sines, steps = dist.sines, dist.steps
    for j in range(sines.shape[0]):
        d[int(sines[j, 0]) - 1] += sines[j, 1] * math.sin(2.0 * math.pi * sines[j, 2] * t + sines[j, 3])
    for j in range(steps.shape[0]):
        if t >= steps[j, 1]:
            d[int(steps[j, 0]) - 1] += steps[j, 2]
    tips = dist.tip_sines
    for j in range(tips.shape[0]):
        f = tips[j, 2] * math.sin(2.0 * math.pi * tips[j, 3] * t + tips[j, 4])
        d[2] += tips[j, 0] * f
        d[3] += tips[j, 1] * f
    tips = dist.tip_steps
    for j in range(tips.shape[0]):
        if t >= tips[j, 2]:
            d[2] += tips[j, 0] * tips[j, 3]
            d[3] += tips[j, 1] * tips[j, 3]


@hot
def fill_inputs(inputs, sel, fold, u, d):
    """The values of the FMU's inputs: entry j is crtube's input sel[j] of (tau1, tau2, d1, d2,
    F_tip_x, F_tip_z), with d1, d2 added to the torques when ``fold`` (a plant without them)."""
    for j in range(sel.shape[0]):
        s = sel[j]
        if s < 2:
            inputs[j] = u[s] + d[s] if fold else u[s]
        else:
            inputs[j] = d[s - 2]


@hot_inline
def controller_side(k, h, x, xm, controller, ref, dist, ws, judge):
    """Reference, measurement (of xm, the sensor's, x itself without one), control, saturation,
    disturbance and metrics (of the true x) at t_k = k h.
    Returns Stop.torque_not_finite when u is not finite (nothing is sent to the plant then), or
    Stop.law_failed when a plug-in law (controller.ext) returns nonzero or a call of the controller
    FMU (controller.ctl) does not return OK."""
    cp, mp, mem = controller.cp, controller.mp, controller.mem
    t = k * h
    references.evaluate_at(ref, t, ws.yr, ws.dyr, ws.ddyr)
    # the measurement is the state `delay` samples ago, plus noise on its own time base
    delay, hist = dist.delay, ws.hist
    slot = k % (delay + 1) if delay else 0  # without a delay, no division every step
    for j in range(4):
        hist[slot, j] = xm[j]
    old = (k - delay) % (delay + 1) if delay and k >= delay else 0
    th = ws.meas[:2]
    om = ws.meas[2:]
    for i in range(2):
        th[i] = hist[old, i] + _interp(dist.theta, dist.meas_dt, t, i)
        om[i] = hist[old, 2 + i] + _interp(dist.omega, dist.meas_dt, t, i)
    if dist.resolution > 0.0:  # the encoder's count: the nearest multiple of its resolution
        for i in range(2):
            th[i] = dist.resolution * math.floor(th[i] / dist.resolution + 0.5)
    if dist.rates_estimated:  # the sensor gives theta only: no rate reaches the law
        om[0] = om[1] = math.nan
    code = int(cp[Param.law])
    if code == Law.external:
        if plugins.control(controller.ext, cp, mp, h, t, ws.meas, ws.yr, ws.dyr, ws.ddyr, mem, ws.u, ws.mon,
                           dist.u_max) != 0:
            return Stop.law_failed
        u1, u2 = ws.u[0], ws.u[1]
    elif code == Law.fmu:
        stop = controller_fmu.control(controller.ctl, cp, t, ws.meas, ws.yr, ws.dyr, ws.ddyr, ws.u, ws.mon, dist.u_max)
        if stop != Stop.completed:
            return stop
        u1, u2 = ws.u[0], ws.u[1]
    elif code == Law.robust_flex:
        u1, u2 = robust_flex.control(cp, mp, h, t, th, om, ws.yr, ws.dyr, ws.ddyr, mem, ws.phi, ws.rates, ws.mon, True,
                                     dist.u_max)
    else:
        u1, u2 = law.control(cp, mp, h, t, th, om, ws.yr, ws.dyr, ws.ddyr, mem, ws.phi, ws.rates, ws.mon, True,
                             dist.u_max)
    if not (math.isfinite(u1) and math.isfinite(u2)):
        return Stop.torque_not_finite
    ws.u[0], ws.u[1] = u1, u2
    disturbance(t, dist, ws.d)
    # metrics judge the true state against the tube, every step (mon holds the measured errors)
    metrics.accumulate(judge.acc, cp, t, h, x, ws.yr, ws.u, ws.mon, judge.band, judge.e0, judge.t_ss)
    return Stop.completed


@hot
def record_row(rec, row, t, x, ws, mem, n):
    rec[Signal.t, row] = t
    rec[Signal.yr1, row], rec[Signal.yr2, row] = ws.yr[0], ws.yr[1]
    rec[Signal.dyr1, row], rec[Signal.dyr2, row] = ws.dyr[0], ws.dyr[1]
    for j in range(4):
        rec[Signal.theta1 + j, row] = x[j]
    for j in range(ws.mon.shape[0]):
        rec[REC_MONITOR + j, row] = ws.mon[j]
    rec[REC_FORCES, row], rec[REC_FORCES + 1, row] = ws.u[0], ws.u[1]
    for j in range(N_DISTURBANCES):
        rec[REC_FORCES + 2 + j, row] = ws.d[j]
    for j in range(4 * n):
        rec[REC_WEIGHTS + j, row] = mem[Memory.WEIGHTS + j]


@hot
def beyond_limit(v):
    """A state is diverged when any component is beyond the limit or not finite."""
    for j in range(v.shape[0]):
        if not (abs(v[j]) < DIVERGENCE_LIMIT):
            return True
    return False


@hot_inline
def _rk4(fns, comp, t, dt, x, ws):
    """One classical RK4 step of the ME plant's n continuous states from x at t, in place;
    returns a Stop code."""
    k1, k2, k3, k4, y = ws.k1, ws.k2, ws.k3, ws.k4, ws.y
    n = x.shape[0]
    st = fns.set_time(comp, t)
    st |= fns.set_states(comp, x.ctypes.data, n) | fns.get_derivatives(comp, k1.ctypes.data, n)
    for j in range(n):
        y[j] = x[j] + (dt / 2.0) * k1[j]
    st |= fns.set_time(comp, t + dt / 2.0)
    st |= fns.set_states(comp, y.ctypes.data, n) | fns.get_derivatives(comp, k2.ctypes.data, n)
    for j in range(n):
        y[j] = x[j] + (dt / 2.0) * k2[j]
    st |= fns.set_states(comp, y.ctypes.data, n) | fns.get_derivatives(comp, k3.ctypes.data, n)
    for j in range(n):
        y[j] = x[j] + dt * k3[j]
    st |= fns.set_time(comp, t + dt)
    st |= fns.set_states(comp, y.ctypes.data, n) | fns.get_derivatives(comp, k4.ctypes.data, n)
    if st != 0:
        # a stage state that left the limit is the loop diverging, not the FMU failing; but a
        # Fatal FMU is one whatever the state, so that it is never called again
        if st & stiff.FMI_FATAL or not beyond_limit(y):
            return stiff.fmu_stop(st)
        return Stop.state_diverged
    for j in range(n):
        x[j] = x[j] + (dt / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    return Stop.completed


@hot
def seconds(fns, ts):
    """Monotonic time [s], the clock of Python's time.monotonic (numba has no clock of its own)."""
    fns.clock_gettime(CLOCK_MONOTONIC, ts.ctypes.data)
    return ts[0] + 1e-9 * ts[1]


@hot_loop
def loop(plant, schedule, controller, ref, dist, ws, judge, rec):
    """The sampled-data loop: returns (Stop code, the step it stopped at). schedule.budget [s]
    of wall time counts from here, after compilation: past it the loop stops with Stop.timeout.

    ``plant`` (PlantInstance) is the plant FMU: its integrator (0: Co-Simulation, the FMU's
    doStep; else the ModelExchange integrator, stiff.RK4 or stiff.ROS2), its wires, which say
    which of crtube's inputs it takes (fill_inputs) and where the measurement is;
    ``wires.completed`` calls fmi2CompletedIntegratorStep after each step, for an FMU that needs
    it. ``controller`` (ControlLaw) is the law: the built-in one its cp names, the plug-in law
    (ext) when that is Law.external, the controller FMU (ctl) when it is Law.fmu: its inputs are
    set and its torque read in controller_side, its doStep(t_k, h) follows the plant's step."""
    fns, comp, me, wires, x, xs, xm = plant.fns, plant.comp, plant.integrator, plant.wires, plant.x, plant.xs, plant.xm
    n_steps, h, substeps, rec_every = schedule.n_steps, schedule.h, schedule.substeps, schedule.rec_every
    vr_in, vr_x = wires.vr_in, wires.vr_x
    mem = controller.mem
    n = int(controller.cp[Param.neurons])
    fmu_law = int(controller.cp[Param.law]) == Law.fmu
    dt = h / substeps
    inputs = ws.inputs
    # The built-in plant measures its continuous states themselves (x is xs): the step's end is
    # xs, read back unchanged, and the FMU, left at the last RK4 stage, is given its time and
    # states by the next step's first stage anyway; so no calls at the step's end.
    states_measured = x.ctypes.data == xs.ctypes.data and not wires.sensed
    deadline = seconds(fns, ws.timespec) + schedule.budget
    row, until_row = 0, 0  # the next record row, and the steps until it (k % rec_every without a division)
    for k in range(n_steps + 1):
        if k % CLOCK_EVERY == CLOCK_EVERY - 1 and seconds(fns, ws.timespec) > deadline:
            return Stop.timeout, k
        stop = controller_side(k, h, x, xm, controller, ref, dist, ws, judge)
        if until_row == 0:
            record_row(rec, row, k * h, x, ws, mem, n)
            row, until_row = row + 1, rec_every
        until_row -= 1
        if stop != Stop.completed:
            return stop, k
        if k == n_steps:
            break
        fill_inputs(inputs, wires.sel, wires.fold, ws.u, ws.d)
        status = fns.set_real(comp, vr_in.ctypes.data, vr_in.shape[0], inputs.ctypes.data)
        if status != 0:
            ws.failed[0] = 1
            return stiff.fmu_stop(status), k
        t = k * h
        if me:
            for sub in range(substeps):
                if me == stiff.ROS2:
                    stop = stiff.ros2(fns, comp, t + sub * dt, dt, xs, ws)
                    if stop == Stop.fmu_error and beyond_limit(ws.y):
                        stop = Stop.state_diverged
                else:
                    stop = _rk4(fns, comp, t + sub * dt, dt, xs, ws)
                if stop != Stop.completed:
                    ws.failed[0] = 2
                    return stop, k
                if beyond_limit(xs):
                    return Stop.state_diverged, k + 1
                if wires.completed:
                    # the accepted step's end, then the call; an FMU that asks for event mode or to
                    # terminate needs a master that handles events, which this one is not
                    end = t + (sub + 1) * dt
                    flags = ws.flags.ctypes.data
                    status = fns.set_time(comp, end) | fns.set_states(comp, xs.ctypes.data, xs.shape[0]) | \
                        fns.completed_integrator_step(comp, 1, flags, flags + 4)
                    if status != 0:
                        ws.failed[0] = 3
                        return stiff.fmu_stop(status), k
                    if ws.flags[0] != 0 or ws.flags[1] != 0:
                        return Stop.plant_event, k + 1
            if not states_measured:
                # the FMU holds the last RK4 stage: give it the step's end before reading the measurement
                status = fns.set_time(comp, t + h) | fns.set_states(comp, xs.ctypes.data, xs.shape[0]) | \
                    fns.get_real(comp, vr_x.ctypes.data, 4, x.ctypes.data)
                if status != 0:
                    ws.failed[0] = 4
                    return stiff.fmu_stop(status), k
        else:
            status = fns.do_step(comp, t, h, 1)
            if status == FMI_DISCARD:  # the step from t_k was not taken (simulate says what that means for the plant)
                return Stop.plant_discarded, k
            if status != 0:
                ws.failed[0] = 5
                return stiff.fmu_stop(status), k
            status = fns.get_real(comp, vr_x.ctypes.data, 4, x.ctypes.data)
            if status != 0:
                ws.failed[0] = 6
                return stiff.fmu_stop(status), k
        if wires.sensed:
            status = fns.get_real(comp, wires.vr_m.ctypes.data, 4, xm.ctypes.data)
            if status != 0:
                ws.failed[0] = 6
                return stiff.fmu_stop(status), k
        if beyond_limit(x):
            return Stop.state_diverged, k + 1
        if fmu_law and controller_fmu.advance(controller.ctl, t, h) != Stop.completed:
            return Stop.law_failed, k
    return Stop.completed, n_steps
