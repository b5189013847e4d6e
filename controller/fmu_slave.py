"""The controller as an FMI 2.0 co-simulation slave (pythonfmu), for a law modified in Python.

One implementation: each step calls ``Controller.step`` (``law.control``), the function the
co-simulation loops use. ``crtube fmu export-controller --python`` writes a small script that
subclasses ``CrtubeControllerBase`` with a resolved scenario and builds the FMU with pythonfmu
(the optional ``crtube[pythonfmu]``). The native FMU (controller/fmu_native.py) has the same
inputs, outputs and semantics, and needs no Python at run time.

Semantics at a communication point t_k (master order: set theta_k -> read tau_k -> plant step
-> controller step): reading the outputs computes u(t_k) from the inputs at t_k and the
weights W_k, without learning; ``doStep(t_k, h)`` then takes the weight update to W_{k+1} with
the same inputs, exactly as the sampled loop in crtube does, and moves the time to t_k + h.
"""

from __future__ import annotations

import json
import math
from typing import ClassVar

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real

from . import law
from .controller import Controller
from .references import build as build_reference
from .scenario import CONTROLLER_DEFAULTS, Scenario

STATES = ("theta1", "theta2", "omega1", "omega2")
REFERENCE_INPUTS = ("yr1", "yr2", "dyr1", "dyr2", "ddyr1", "ddyr2")
OUTPUT_MONITOR = ("e1", "e2", "b_lo1", "b_hi1", "b_lo2", "b_hi2", "eps1", "eps2", "z1", "z2", "s1", "s2", "mu")
# q0 is a number, a pair or "auto": the FMU has q0_1, q0_2 and the Boolean q0_auto for it
NUMERIC_PARAMETERS = tuple(k for k, v in CONTROLLER_DEFAULTS.items()
                           if isinstance(v, (int, float)) and not isinstance(v, bool) and k != "q0")


class CrtubeControllerBase(Fmi2Slave):
    SCENARIO: ClassVar[dict] = {}  # the resolved scenario the FMU was exported with; the subclass sets it

    author = "crtube"
    description = "Safe prescribed-time RL controller (Jabari et al. 2025), crtube"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.scenario = Scenario.from_dict(json.loads(json.dumps(self.SCENARIO)))
        c = self.scenario.controller
        for name in STATES + REFERENCE_INPUTS:
            setattr(self, name, 0.0)
        self.theta1, self.theta2 = self.scenario.initial["theta"]
        self.use_reference_inputs = False
        self.time = 0.0
        self.ctl: Controller | None = None
        self._ref = build_reference(self.scenario.reference, self.scenario.base_dir)
        self._last = None  # the Controller of the last evaluation (in initialization mode a provisional one)
        self._cache = None
        for name in NUMERIC_PARAMETERS:
            setattr(self, name, int(c[name]) if name == "neurons" else float(c[name]))
        q0 = c["q0"]
        self.q0_auto = isinstance(q0, str)
        self.q0_1, self.q0_2 = (2.0, 2.0) if self.q0_auto else (q0 if isinstance(q0, list) else (q0, q0))
        self.register_variable(Boolean("use_reference_inputs", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed,
                                       description="true: y_r and derivatives from the inputs yr*, dyr*, ddyr*; "
                                                   "false: the exported scenario's reference"))
        self.register_variable(Boolean("q0_auto", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed,
                                       description='controller.q0 = "auto": q0 = asinh(1/|e(0)|) per joint, decided '
                                                   "at exitInitializationMode; q0_1 and q0_2 are then unused"))
        for name in ("q0_1", "q0_2"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                        description=f"controller.q0 of joint {name[-1]} (docs/controller.md)"))
        for name in NUMERIC_PARAMETERS:
            kind = Integer if name == "neurons" else Real
            self.register_variable(kind(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                        description=f"controller.{name} (docs/controller.md)"))
        for name in STATES + REFERENCE_INPUTS:
            self.register_variable(Real(name, causality=Fmi2Causality.input, setter=self._setter(name),
                                        getter=self._getter(name)))
        for name in ("tau1", "tau2", *OUTPUT_MONITOR):
            self.register_variable(Real(name, causality=Fmi2Causality.output, getter=self._output(name)))
        self.register_variable(Boolean("violated", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete,
                                       getter=lambda: bool(self._outputs()["violated"])))

    # ---- variable plumbing ------------------------------------------------------------------

    def _setter(self, name):
        def set_(value):
            setattr(self, name, float(value))
            self._cache = None
        return set_

    def _getter(self, name):
        return lambda: getattr(self, name)

    def _output(self, name):
        return lambda: self._outputs()[name]

    def _reference(self, t):
        if self.use_reference_inputs:
            return ([self.yr1, self.yr2], [self.dyr1, self.dyr2], [self.ddyr1, self.ddyr2])
        return self._ref(t)

    def _make(self):
        """The controller and reference from the parameters and the inputs as they are now."""
        d = self.scenario.to_dict()
        d["controller"] = {**d["controller"], **{k: (int(getattr(self, k)) if k == "neurons" else getattr(self, k))
                                                 for k in NUMERIC_PARAMETERS},
                           "q0": "auto" if self.q0_auto else [float(self.q0_1), float(self.q0_2)]}
        if self.use_reference_inputs:
            # the tube is decided on e(0) = theta(0) - y_r(0): give the reference its start value
            yr0 = [self.yr1, self.yr2]
            d["reference"] = {"kind": "min_jerk", "start": yr0, "stop": yr0, "duration": 1.0}
        d["initial"] = {"theta": [self.theta1, self.theta2], "omega": [self.omega1, self.omega2]}
        return Controller(Scenario.from_dict(d)), build_reference(self.scenario.reference, self.scenario.base_dir)

    def _step(self, h: float, learn: bool) -> tuple[float, float]:
        # in initialization mode (the outputs are initial unknowns): the controller that
        # exitInitializationMode would make from the parameters and inputs as they are now
        ctl = self.ctl or self._make()[0]
        t = law.on_grid(self.time, float(self.scenario.sim["h"]))  # the law's instants at crtube's k h
        yr, dyr, ddyr = self._reference(t)
        # a look (learn false) is the sampled step itself with its memory put back: the step's torque
        # comes from the observers' estimates after this sample (robust, robust_flex), which a step
        # without learning does not form, and robust_flex has no step of length 0 (the native FMU's
        # look computes the same)
        memory = None if learn else ctl.state
        u1, u2 = ctl.step(t, [self.theta1, self.theta2], [self.omega1, self.omega2], yr, dyr, ddyr, h)
        if memory is not None:
            ctl.state = memory
        self._last = ctl
        if not (math.isfinite(u1) and math.isfinite(u2)):
            raise FloatingPointError(f"the control law gave a non-finite torque at t = {self.time}")
        return u1, u2

    def _outputs(self) -> dict:
        if self._cache is None:
            u1, u2 = self._step(float(self.scenario.sim["h"]), learn=False)
            assert self._last is not None  # _step sets it
            mon = self._last.monitor()
            self._cache = {"tau1": u1, "tau2": u2, **{k: mon[k] for k in OUTPUT_MONITOR},
                           "violated": mon["violated1"] > 0 or mon["violated2"] > 0}
        return self._cache

    # ---- FMI life cycle ---------------------------------------------------------------------

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.time = float(start_time)

    def exit_initialization_mode(self):
        """The controller is built now: parameters are final, and the inputs at the start time
        decide sign(e(0)) and, with q0 = "auto", the tube's q0."""
        self.ctl, self._ref = self._make()
        self._cache = None

    def do_step(self, current_time, step_size):
        self.time = float(current_time)
        self._cache = None
        self._step(float(step_size), learn=True)
        self.time = float(current_time) + float(step_size)
        self._cache = None
        return True

    # ---- FMU state: everything the controller remembers -------------------------------------

    def _get_fmu_state(self):
        state = super()._get_fmu_state()
        state.pop("violated", None)
        for k in ("tau1", "tau2", *OUTPUT_MONITOR):
            state.pop(k, None)
        state["__crtube__"] = {"time": self.time, "weights": self.ctl.state.tolist() if self.ctl else None,
                               "cp": self.ctl.cp.tolist() if self.ctl else None}
        return state

    def _set_fmu_state(self, state):
        state = dict(state)
        extra = state.pop("__crtube__")
        for k in ("tau1", "tau2", "violated", *OUTPUT_MONITOR):
            state.pop(k, None)
        super()._set_fmu_state(state)
        self.time = extra["time"]
        if extra["weights"] is not None:
            if self.ctl is None:
                self.exit_initialization_mode()
            self.ctl.cp[:] = np.array(extra["cp"])
            self.ctl.state = extra["weights"]
        self._cache = None
