"""A scenario: everything one closed-loop run depends on, validated before any step runs.

``Scenario.load`` reads a scenario file, ``Scenario.from_dict`` takes nested tables (as from
TOML) and ``with_overrides`` takes ``key.path=value`` settings; all refuse bad input with a
ValueError naming the field. ``set_field`` is the one dotted-path setter: ``--set`` and
campaign axes both go through it.
"""

from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from crtube.fmu import variables

from . import law, nominal, references
from .layouts import Param

CONTROLLER_DEFAULTS: dict[str, Any] = {
    "law": "proposed", "boundary": "tube", "Tp": 0.25, "sigma": 1.0, "delta": 1.0, "mu_max": 1e3,
    "mu_const": 4.0, "gamma_a": 1000.0, "gamma_c": 1000.0, "Gamma_a": 1.0, "Gamma_c": 1.0, "rho": 1.0,
    "neurons": 5, "s_scale": 1.0, "q0": 2.0, "q_inf": 0.01, "alpha": 1.0, "Tc": 0.25, "lambda_lo": 0.5,
    "lambda_hi": 0.5, "eps_min": 1e-6, "funnel_a": 10.0, "kp": 400.0, "kd": 40.0, "smc_lambda": 8.0,
    "smc_T": 0.5, "smc_p": 0.5, "smc_k": 5.0, "smc_phi": 0.01,
}
DISTURBANCE_DEFAULTS: dict[str, Any] = {
    "sines": [],            # [[joint (1|2), amplitude N.m, frequency Hz, phase rad], ...]
    "steps": [],            # [[joint, time s, amplitude N.m], ...]
    "torque_noise": 0.0,    # standard deviation [N.m] of band-limited torque noise
    "noise_dt": 1e-3,       # its sample period [s] (linear interpolation between samples)
    "theta_noise": 0.0,     # measurement noise std [rad], on its own grid of meas_noise_dt
    "omega_noise": 0.0,     # [rad/s]
    "meas_noise_dt": 1e-4,
    "delay_steps": 0,       # sensor/computation delay in whole control periods
    "u_max": math.inf,      # actuator saturation |u_i| <= u_max [N.m]
}
MISMATCH_KEYS = ("m", "E", "J", "l", "b")
SIM_DEFAULTS: dict[str, Any] = {"h": 1e-5, "duration": 10.0, "substeps": 1, "record_every": 1e-3,
                                "interface": "ModelExchange", "method": "fast", "seed": 0}
METHODS = ("fast", "fmpy", "continuous")


def _check_number(path: str, value, *, positive=False, nonnegative=False, integer=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{path}: expected a number, got {value!r}")
    if integer and int(value) != value:
        raise ValueError(f"{path}: expected a whole number, got {value!r}")
    if not math.isfinite(value) and not (path.endswith("u_max") and value == math.inf):
        raise ValueError(f"{path}: {value!r} is not finite")
    if positive and not value > 0:
        raise ValueError(f"{path}: {value!r} must be > 0")
    if nonnegative and not value >= 0:
        raise ValueError(f"{path}: {value!r} must be >= 0")


def _choice(path: str, value, options) -> None:
    if not isinstance(value, str) or value not in options:
        raise ValueError(f"{path}: {value!r} is not one of {', '.join(options)}")


def _table(path: str, value) -> dict:
    if not isinstance(value, dict):
        raise ValueError(f"{path}: expected a table, got {value!r}")
    return dict(value)


def set_field(d: dict, path: str, value) -> None:
    """Set the dotted ``path`` (controller.Tp) in the nested tables ``d``, making missing tables
    on the way; a parent that is not a table is refused. Which fields exist is for
    ``Scenario.from_dict`` to judge, so every caller gets the same errors."""
    *parents, leaf = path.split(".")
    if not leaf or any(not p for p in parents):
        raise ValueError(f"{path!r}: not a key path such as controller.Tp")
    node = d
    for i, p in enumerate(parents):
        child = node.setdefault(p, {})
        if not isinstance(child, dict):
            raise ValueError(f"{path}: {'.'.join(parents[:i + 1])} is not a table")
        node = child
    node[leaf] = copy.deepcopy(value)


def parse_setting(item: str) -> tuple[str, Any]:
    """``key.path=value`` with the value parsed as TOML (0.5, "funnel", [1, 2]) or a bare word."""
    key, sep, raw = item.partition("=")
    if not sep or "." not in key:
        raise ValueError(f"--set {item!r}: expected section.key=value, e.g. controller.Tp=0.5")
    try:
        return key, tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return key, raw  # a bare word such as funnel


def _merge(path: str, defaults: dict, given: dict | None) -> dict:
    given = given or {}
    if not isinstance(given, dict):
        raise ValueError(f"{path}: expected a table, got {given!r}")
    unknown = sorted(set(given) - set(defaults))
    if unknown:
        raise ValueError(f"{path}.{unknown[0]}: unknown field (known: {', '.join(sorted(defaults))})")
    return {**copy.deepcopy(defaults), **given}


@dataclass(frozen=True)
class Scenario:
    reference: dict = field(default_factory=lambda: {"kind": "sine"})
    controller: dict = field(default_factory=lambda: dict(CONTROLLER_DEFAULTS))
    plant: dict = field(default_factory=dict)          # FMU parameter values (the true plant)
    mismatch: dict = field(default_factory=dict)       # scale factors on the plant, the model keeps nominal
    model: dict = field(default_factory=dict)          # the controller's nominal model parameters
    disturbances: dict = field(default_factory=lambda: dict(DISTURBANCE_DEFAULTS))
    initial: dict = field(default_factory=lambda: {"theta": [0.0, 0.0], "omega": [0.0, 0.0]})
    sim: dict = field(default_factory=lambda: dict(SIM_DEFAULTS))
    name: str = "scenario"
    base_dir: str | None = None  # where a table reference's relative path starts; not part of the run

    @classmethod
    def load(cls, path: str | Path) -> Scenario:
        """A scenario file (TOML, the tables of ``from_dict``), named after the file; a table
        reference's path is relative to the file."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"scenario file: {path} does not exist")
        try:
            data = tomllib.loads(path.read_text())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(f"{path}: not valid TOML ({exc})") from None
        return cls.from_dict(data, path.stem, base_dir=path.resolve().parent)

    @classmethod
    def from_dict(cls, d: dict, name: str = "scenario", base_dir: str | Path | None = None) -> Scenario:
        if not isinstance(d, dict):
            raise ValueError(f"scenario: expected a table, got {d!r}")
        known = {"reference", "controller", "plant", "mismatch", "model", "disturbances", "initial", "sim", "name"}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"{unknown[0]}: unknown field (known: {', '.join(sorted(known))})")
        s = cls(reference=_table("reference", d.get("reference", {"kind": "sine"})),
                controller=_merge("controller", CONTROLLER_DEFAULTS, d.get("controller")),
                plant=_table("plant", d.get("plant", {})), mismatch=_table("mismatch", d.get("mismatch", {})),
                model=_table("model", d.get("model", {})),
                disturbances=_merge("disturbances", DISTURBANCE_DEFAULTS, d.get("disturbances")),
                initial=_merge("initial", {"theta": [0.0, 0.0], "omega": [0.0, 0.0]}, d.get("initial")),
                sim=_merge("sim", SIM_DEFAULTS, d.get("sim")), name=str(d.get("name", name)),
                base_dir=None if base_dir is None else str(base_dir))
        s.validate()
        return s

    def to_dict(self) -> dict:
        return {"name": self.name, "reference": self.reference, "controller": self.controller,
                "plant": self.plant, "mismatch": self.mismatch, "model": self.model,
                "disturbances": self.disturbances, "initial": self.initial, "sim": self.sim}

    def with_overrides(self, settings: list[str]) -> Scenario:
        """Apply ``section.key=value`` settings (value parsed as TOML: 0.5, "funnel", [1, 2])."""
        d = copy.deepcopy(self.to_dict())
        for item in settings:
            set_field(d, *parse_setting(item))
        return Scenario.from_dict(d, self.name, self.base_dir)

    # ---- validation ----------------------------------------------------------------------

    def validate(self) -> None:
        c, sim, dist = self.controller, self.sim, self.disturbances
        _choice("controller.law", c["law"], law.LAWS)
        _choice("controller.boundary", c["boundary"], law.BOUNDARIES)
        for key in ("Tp", "sigma", "delta", "mu_max", "mu_const", "rho", "q_inf", "alpha", "Tc", "lambda_lo",
                    "lambda_hi", "eps_min", "funnel_a", "kp", "kd", "smc_lambda", "smc_T", "smc_p", "smc_phi"):
            _check_number(f"controller.{key}", c[key], positive=True)
        for key in ("gamma_a", "gamma_c", "Gamma_a", "Gamma_c", "smc_k", "s_scale"):
            _check_number(f"controller.{key}", c[key], nonnegative=True)
        _check_number("controller.neurons", c["neurons"], positive=True, integer=True)
        if c["neurons"] > law.MAX_NEURONS:
            raise ValueError(f"controller.neurons: {c['neurons']} is more than {law.MAX_NEURONS}")
        if not c["eps_min"] < 0.5:
            raise ValueError(f"controller.eps_min: {c['eps_min']!r} must be < 0.5")
        if c["q0"] != "auto" or isinstance(c["q0"], bool):
            q0 = c["q0"] if isinstance(c["q0"], list) else [c["q0"], c["q0"]]
            if len(q0) != 2:
                raise ValueError("controller.q0: expected a number, [q0_1, q0_2] or \"auto\"")
            for i, v in enumerate(q0):
                _check_number(f"controller.q0[{i}]", v, positive=True)
        for key, value in sim.items():
            if key == "interface":
                _choice("sim.interface", value, ("ModelExchange", "CoSimulation"))
            elif key == "method":
                _choice("sim.method", value, METHODS)
            elif key in ("substeps", "seed"):
                _check_number(f"sim.{key}", value, nonnegative=True, integer=True)
            else:
                _check_number(f"sim.{key}", value, positive=True)
        if sim["substeps"] < 1:
            raise ValueError("sim.substeps: must be >= 1")
        h = sim["h"]
        if not h < c["Tp"]:
            raise ValueError(f"sim.h: {h!r} must be smaller than controller.Tp = {c['Tp']!r}")
        if c["law"] in ("proposed", "no_rl", "no_tube") and not (c["gamma_a"] + c["gamma_c"]) / 2 + c["mu_max"] < 2 / h:
            g = (c["gamma_a"] + c["gamma_c"]) / 2
            raise ValueError(f"sim.h: (gamma + mu_max)*h = {(g + c['mu_max']) * h:.3g} must be < 2 for a stable "
                             "sampled sliding surface; reduce h or mu_max")
        if sim["record_every"] < h:
            raise ValueError(f"sim.record_every: {sim['record_every']!r} is shorter than sim.h = {h!r}")
        for key in ("torque_noise", "theta_noise", "omega_noise"):
            _check_number(f"disturbances.{key}", dist[key], nonnegative=True)
        for key in ("noise_dt", "meas_noise_dt", "u_max"):
            _check_number(f"disturbances.{key}", dist[key], positive=True)
        _check_number("disturbances.delay_steps", dist["delay_steps"], nonnegative=True, integer=True)
        for key, n in (("sines", 4), ("steps", 3)):
            rows = dist[key]
            if not isinstance(rows, list) or any(not isinstance(r, list) or len(r) != n for r in rows):
                raise ValueError(f"disturbances.{key}: expected a list of [{n} numbers] rows")
            for j, r in enumerate(rows):
                for k, v in enumerate(r):
                    _check_number(f"disturbances.{key}[{j}][{k}]", v)
                if r[0] not in (1, 2):
                    raise ValueError(f"disturbances.{key}[{j}][0]: joint {r[0]!r} is not 1 or 2")
        for section in ("plant", "model"):
            for key, value in getattr(self, section).items():
                if key not in nominal.PARAMS:
                    raise ValueError(f"{section}.{key}: unknown field (known: {', '.join(nominal.PARAMS)})")
                _check_number(f"{section}.{key}", value)
        for key, value in self.mismatch.items():
            if key not in MISMATCH_KEYS:
                raise ValueError(f"mismatch.{key}: unknown field (known: {', '.join(MISMATCH_KEYS)})")
            _check_number(f"mismatch.{key}", value, positive=True)
        # the FMU's own bounds, from its variable table: refused here, before the FMU sees them
        for section, params in (("plant", self.plant_parameters()), ("model", self.model_parameters())):
            for key, value in params.items():
                problem = variables.check_parameter(key, value)
                if problem:
                    raise ValueError(f"{section}.{key}: {value!r} {problem}")
        for key in ("theta", "omega"):
            v = self.initial[key]
            if not isinstance(v, list) or len(v) != 2:
                raise ValueError(f"initial.{key}: expected [value_1, value_2]")
            for i, x in enumerate(v):
                _check_number(f"initial.{key}[{i}]", x)
        ref = references.build(self.reference, self.base_dir)
        self._check_inside_tube(ref)

    def _check_inside_tube(self, ref) -> None:
        e0 = self.initial_error(ref)
        cp = self.controller_vector(ref)
        for i in range(2):
            b_lo, b_hi, *_ = law.bounds(cp, i, 0.0)
            if not b_lo < e0[i] < b_hi:
                miss = b_lo - e0[i] if e0[i] <= b_lo else e0[i] - b_hi
                raise ValueError(
                    f"controller.q0: e{i + 1}(0) = {e0[i]:.4g} rad is outside the tube ({b_lo:.4g}, {b_hi:.4g}) "
                    f"by {miss:.3g} rad; use q0 = \"auto\" (centres e(0) in the tube) or change initial.theta")

    # ---- resolved quantities ---------------------------------------------------------------

    def initial_error(self, ref=None) -> np.ndarray:
        ref = ref or references.build(self.reference, self.base_dir)
        yr, _, _ = ref(0.0)
        return np.array(self.initial["theta"], dtype=float) - yr

    def plant_parameters(self) -> dict:
        p = {**nominal.DEFAULTS, **self.plant}
        scale = {"m": ("m1", "m2"), "E": ("E",), "J": ("J1", "J2"), "l": ("l1", "l2"), "b": ("b1", "b2")}
        for key, factor in self.mismatch.items():
            for name in scale[key]:
                p[name] = p[name] * factor
        return p

    def model_parameters(self) -> dict:
        return {**nominal.DEFAULTS, **self.plant, **self.model}

    def model_vector(self) -> np.ndarray:
        """The controller's nominal model parameters in the layout ``ModelParam``."""
        return nominal.parameter_vector(self.model_parameters())

    def controller_vector(self, ref=None) -> np.ndarray:
        c = self.controller
        e0 = self.initial_error(ref)
        sign = [0.0 if abs(x) < 1e-12 else math.copysign(1.0, x) for x in e0]  # sign(0) := 0, with a dead-band
        values = {k: v for k, v in c.items() if k not in ("law", "boundary", "q0")}
        values["law"] = law.LAWS[c["law"]]
        values["boundary"] = law.BOUNDARIES[c["boundary"]]
        if c["boundary"] == "funnel":
            # rho0 puts e(0) halfway to the funnel's wall on its side (or rho0 = 2 q_inf... for e(0) = 0)
            lam = [c["lambda_hi"] if s >= 0 else c["lambda_lo"] for s in sign]
            q0 = [max(2 * abs(e0[i]) / lam[i], 2 * c["q_inf"]) for i in range(2)] if c["q0"] == "auto" else \
                (c["q0"] if isinstance(c["q0"], list) else [c["q0"]] * 2)
        elif c["q0"] == "auto":
            q0 = [math.asinh(1 / abs(x)) if abs(x) > 1e-12 else 2.0 for x in e0]
        else:
            q0 = c["q0"] if isinstance(c["q0"], list) else [c["q0"]] * 2
        values.update(q0_1=q0[0], q0_2=q0[1], sign_1=sign[0], sign_2=sign[1])
        return np.array([float(values[p.name]) for p in Param])


def paper_case(case: int) -> Scenario:
    """The paper's cases: 1 sine; 2 step-ramp; 3 step-ramp with Tc = Tp = 0.5 s."""
    if case == 1:
        return Scenario.from_dict({"reference": {"kind": "sine", "offset": [0.2, 0.3], "amplitude": 1.0,
                                                 "omega": 2.0}}, "paper1")
    if case in (2, 3):
        d: dict[str, Any] = {"reference": {"kind": "step_ramp", "offset": [0.2, 0.3]}}
        if case == 3:
            d["controller"] = {"Tp": 0.5, "Tc": 0.5}
        return Scenario.from_dict(d, f"paper{case}")
    raise ValueError(f"case: {case!r} is not 1, 2 or 3")
