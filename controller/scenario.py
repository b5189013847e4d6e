"""A scenario: everything one closed-loop run depends on, validated before any step runs.

``Scenario.load`` reads a scenario file, ``Scenario.from_dict`` takes nested tables (as from
TOML) and ``with_overrides`` takes ``key.path=value`` settings; all refuse bad input with a
ValueError naming the field. ``set_field`` is the one dotted-path setter: ``--set`` and
campaign axes both go through it.

``FIELDS`` is the one table of scenario fields (type, unit, default, bounds, description):
defaults, checks and docs/scenario.md come from it. The plant's and the nominal model's fields
are the plant FMU's parameters (crtube.fmu.variables), the reference's and the disturbance
components' fields come from references.py and disturbances.py. A field's default may depend
on ``controller.law`` (``Field.by_law``, ``defaults_for``).
"""

from __future__ import annotations

import copy
import functools
import math
import re
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from crtube.fmu import bench_variables, build, controller_map, loader, plant_map, rod_variables, variables

from . import controller_fmu, disturbances, law, nominal, plugins, references, robust_flex, toml_file
from .choices import METHODS, PAPER_CASES
from .fields import (
    CHOICE,
    FILE,
    NAMES,
    NUMBER,
    NUMBER_TABLE,
    PAIR,
    Q0,
    VALUES,
    WHOLE,
    Field,
    SameAs,
    Type,
    check_fields,
    check_kinded,
    index,
    kinded_defaults,
    refuse_unknown,
    rows,
    table,
)
from .jit import cache_root, interpreted
from .layouts import FLEX_MAX_DELAY, Law, Param, record_columns
from .status import DIVERGENCE_LIMIT

INTERFACES = ("ModelExchange", "CoSimulation")
# mismatch.KEY scales these plant parameters; the nominal model keeps the unscaled ones
MISMATCH_SCALES = {"m": ("m1", "m2"), "E": ("E",), "J": ("J1", "J2"), "l": ("l1", "l2"), "b": ("b1", "b2")}
MISMATCH_KEYS = tuple(MISMATCH_SCALES)

# What one run may take (docs/scenario.md), refused when the scenario is read rather than
# failing, or exhausting the machine, once it runs.
MAX_STEPS = 10**9                 # control steps x sub-steps: some ten minutes at 0.6 us a step
MAX_NOISE_SAMPLES = 10**7         # per noise source (16 bytes each)
MAX_DELAY_STEPS = 10**7           # the delay line holds 32 bytes a step
MAX_RECORD_BYTES = 2 * 2**30      # the time series a run holds in memory
MAX_SEED = 2**63 - 1
ROD_SEGMENTS = rod_variables.DEFAULT_SEGMENTS
ROD_RHO_L = rod_variables.RHO_L_DEFAULT
# robust_flex's parameters, resolved from the scenario by its rule (Scenario.flex_design), not fields
FLEX_PARAMS = tuple(p.name for p in Param if p.name.startswith("flex_"))


def _components(path: str, value, f: Field) -> None:
    table(path, value)
    for name, c in value.items():
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_-]+", name):
            raise ValueError(f"{path}.{name}: a component's name is letters, digits, _ and - (a key path part)")
        check_kinded(f"{path}.{name}", c, _COMPONENT_FIELDS)


COMPONENTS = Type("tables by name", _components)
_COMPONENT_FIELDS = {f.name: f for f in disturbances.COMPONENT_FIELDS}


def _law(path: str, value, f: Field) -> None:
    """A built-in law's name or a registered plug-in law's (controller/plugins.py)."""
    if not (value in (f.choices or ()) or plugins.is_plugin(value)):
        raise ValueError(f"{path}: {value!r} is not a known law (known: {', '.join([*law.LAWS, *plugins.names()])})")


LAW = Type("text", _law)


def _plant_field(section: str, v: variables.Variable) -> Field:
    default: Any = (int(v.start or 0) if v.integer else float(v.start or 0.0)) if section == "plant" \
        else SameAs(f"plant.{v.name}")
    return Field(section, v.name, WHOLE if v.integer else NUMBER, v.unit, default, v.description,
                 problem=functools.partial(variables.check_parameter, v.name), bounds_doc=_fmu_bounds(v))


def _fmu_bounds(v: variables.Variable) -> str:
    if v.min is None and v.max is None:
        return ""
    return v.bounds_problem.removeprefix("must be ").replace(">=", "≥").replace("<=", "≤")


C, D, S = "controller", "disturbances", "sim"
FIELDS: tuple[Field, ...] = (
    *references.FIELDS,
    Field(C, "law", LAW, None, "proposed", "control law: the paper's, an ablation, a baseline or a plug-in law "
          "([extending](extending.md))", choices=tuple(law.LAWS),
          bounds_doc="one of " + ", ".join(f'"{name}"' for name in law.LAWS) + ", or a plug-in law's registered name"),
    Field(C, "params", NUMBER_TABLE, None, {}, "a plug-in law's own parameters by name (the law's defaults for "
          "those left out); empty for the built-in laws"),
    Field(C, "fmu", FILE, None, "", "a co-simulation FMU (FMI 2.0 or 3.0) as the controller instead of a law "
          "([extending](extending.md#a-controller-fmu)); a relative path is the scenario's (campaign's) folder's; "
          "controller.law is then only a label"),
    Field(C, "fmu_map", NAMES, None, {}, "with controller.fmu: the FMU's variable for each of crtube's controller "
          f"signals ({', '.join(controller_map.SIGNALS)}); a signal left out is the variable of its own name"),
    Field(C, "fmu_parameters", VALUES, None, {}, "with controller.fmu: the FMU's own parameters, by name"),
    Field(C, "boundary", CHOICE, None, "tube", "the paper's monotone tube or a classic funnel",
          choices=tuple(law.BOUNDARIES)),
    Field(C, "Tp", NUMBER, "s", 0.25, "prescribed time: mu = sigma/(Tp - t) before it, delta after", gt=0),
    Field(C, "sigma", NUMBER, "1", 1.0, "numerator of the prescribed-time gain mu", gt=0),
    Field(C, "delta", NUMBER, "1/s", 1.0, "the gain mu after Tp (robust: mu_max, so mu is continuous at its cap)",
          gt=0, by_law={"robust": 1000.0}),
    Field(C, "mu_max", NUMBER, "1/s", 1e3, "cap of mu before Tp (robust_flex: a cap on the bandwidth its rule sets)", gt=0),
    Field(C, "mu_const", NUMBER, "1/s", 4.0, "the constant mu of const_mu", gt=0),
    Field(C, "gamma_a", NUMBER, "1/s", 1000.0, "gain on s, (mu + gamma) s, gamma the mean of gamma_a and gamma_c",
          ge=0),
    Field(C, "gamma_c", NUMBER, "1/s", 1000.0, "see gamma_a", ge=0),
    Field(C, "Gamma_a", NUMBER, "1", 1.0, "actor learning rate: dW_a/dt = -Gamma_a mu (W_a - W_c)", ge=0),
    Field(C, "Gamma_c", NUMBER, "1", 1.0, "critic learning rate: dW_c/dt = -Gamma_c (Phi s' + mu W_c)", ge=0),
    Field(C, "rho", NUMBER, "1", 1.0, "width of the RBF activations exp(-|s - m_k|^2/rho^2)", gt=0),
    Field(C, "neurons", WHOLE, None, 5, "RBF neurons, centres evenly on [-1, 1] (1, 1)", gt=0, le=law.MAX_NEURONS),
    Field(C, "s_scale", NUMBER, "s", 1.0, "scale of s at the network's input", ge=0),
    Field(C, "q0", Q0, "1 (funnel: rad)", 2.0,
          'tube: q0 of csch(q0 + alpha t/(Tc - t)); funnel: rho0; per joint as a pair; "auto" centres e(0)', gt=0),
    Field(C, "q_inf", NUMBER, "rad", 0.01, "final size of the tube (funnel): q after Tc", gt=0),
    Field(C, "alpha", NUMBER, "1", 1.0, "rate of the tube: csch(q0 + alpha t/(Tc - t)) + q_inf", gt=0),
    Field(C, "Tc", NUMBER, "s", 0.25, "time at which the tube reaches q_inf", gt=0),
    Field(C, "lambda_lo", NUMBER, "1", 0.5, "lower bound at -lambda_lo q (shifted by sign(e(0)) (q - q_inf))",
          gt=0),
    Field(C, "lambda_hi", NUMBER, "1", 0.5, "upper bound at +lambda_hi q (shifted likewise)", gt=0),
    Field(C, "eps_min", NUMBER, "1", 1e-6, "the transformed error is clamped into (eps_min, 1 - eps_min)",
          gt=0, lt=0.5),
    Field(C, "funnel_a", NUMBER, "1/s", 10.0, "decay rate of the funnel (rho0 - q_inf) exp(-funnel_a t) + q_inf",
          gt=0),
    Field(C, "kp", NUMBER, "1/s2", 400.0, "computed_torque_pd: proportional gain", gt=0),
    Field(C, "kd", NUMBER, "1/s", 40.0, "computed_torque_pd: derivative gain", gt=0),
    Field(C, "smc_lambda", NUMBER, "1/s", 8.0, "pt_smc: sliding surface s = de + smc_lambda e", gt=0),
    Field(C, "smc_T", NUMBER, "s", 0.5, "pt_smc: predefined time of the reaching law", gt=0),
    Field(C, "smc_p", NUMBER, "1", 0.5, "pt_smc: exponent of the reaching law", gt=0),
    Field(C, "smc_k", NUMBER, "1/s", 5.0, "pt_smc: linear term -smc_k s of the reaching law", ge=0),
    Field(C, "smc_phi", NUMBER, "rad/s", 0.01, "pt_smc: boundary layer, tanh(s/smc_phi) for sign(s)", gt=0),
    Field(C, "L_obs", NUMBER, "rad/s", 2000.0, "robust: bandwidth L of the disturbance observer", gt=0),
    Field(C, "k_ph", NUMBER, "rad/s2", 300.0, "robust: set-valued part of the implicit sliding step, as an "
          "acceleration (docs/controller.md: why 300)", ge=0),
    *(_plant_field("plant", v) for v in variables.PLANT_PARAMETERS),
    Field("plant", "model", CHOICE, None, "cc", "crtube's own plant: constant curvature, or the backbone as a rod "
          "of rigid segments (docs/rod-plant.md), whose parameters are the fields above and rho_l (a field left out "
          "takes the rod's own default: its disks' J, B_bt)", choices=("cc", "rod")),
    Field("plant", "segments", WHOLE, None, ROD_SEGMENTS, "rod: rigid segments N per section",
          ge=rod_variables.SEGMENT_RANGE[0], le=rod_variables.SEGMENT_RANGE[1]),
    Field("plant", "rho_l", NUMBER, "kg/m", ROD_RHO_L, "rod: backbone mass per length", gt=0),
    Field("plant", "B_bt", NUMBER, "N.m2.s", 0.0, "Kelvin-Voigt bending damping of the backbone: b_i + B_bt/l_i on "
          f"theta_i, B_bt/ds on each rod joint; default 0, on the rod {rod_variables.B_BT_DEFAULT:g}", ge=0),
    Field("plant", "fmu", FILE, None, "", "a plant FMU of your own (FMI 2.0 or 3.0) instead of crtube's; a relative "
          "path is the scenario's (campaign's) folder's; the fields above are then not taken"),
    Field("plant", "map", NAMES, None, {}, "with plant.fmu: the FMU's variable for each of crtube's signals "
          f"({', '.join(plant_map.SIGNALS)}); a signal left out is the variable of its own name"),
    Field("plant", "parameters", VALUES, None, {}, "with plant.fmu: the FMU's own parameters, by name"),
    *(Field("mismatch", k, NUMBER, "1", 1.0, "factor on plant." + " and plant.".join(names), gt=0)
      for k, names in MISMATCH_SCALES.items()),
    *(_plant_field("model", v) for v in variables.PLANT_PARAMETERS),
    Field("model", "rho_l", NUMBER, "kg/m", 0.0, "backbone mass per length the design model spreads along each "
          "section at constant curvature (0: the paper's lumped tip masses; docs/plant-model.md)", ge=0),
    Field(D, "sines", rows(("joint", "amplitude", "frequency", "phase"), 0), "-, N.m, Hz, rad", [],
          "sinusoidal torques amplitude sin(2 pi frequency t + phase) on a joint (1 or 2)"),
    Field(D, "steps", rows(("joint", "time", "amplitude"), 0), "-, s, N.m", [],
          "torque steps: amplitude on a joint (1 or 2) from time on"),
    Field(D, "torque_noise", NUMBER, "N.m", 0.0, "standard deviation of the torque noise on each joint", ge=0),
    Field(D, "noise_dt", NUMBER, "s", 1e-3, "sample period of the torque noise (linear between samples)", gt=0),
    Field(D, "theta_noise", NUMBER, "rad", 0.0, "standard deviation of the noise on the measured theta", ge=0),
    Field(D, "omega_noise", NUMBER, "rad/s", 0.0, "standard deviation of the noise on the measured omega", ge=0),
    Field(D, "meas_noise_dt", NUMBER, "s", 1e-4, "sample period of the measurement noise", gt=0),
    Field(D, "delay_steps", WHOLE, None, 0, "measurement delay in whole control periods h", ge=0),
    Field(D, "u_max", NUMBER, "N.m", math.inf, "actuator saturation |u_i| <= u_max", gt=0, inf_ok=True),
    Field(D, "components", COMPONENTS, None, {}, "named sines and steps (below), each a table of its own"),
    *disturbances.COMPONENT_FIELDS,
    Field("initial", "theta", PAIR, "rad", [0.0, 0.0], "bending angles at t = 0"),
    Field("initial", "omega", PAIR, "rad/s", [0.0, 0.0], "bending rates at t = 0"),
    Field("drive", "model", CHOICE, None, "ideal", "the actuator: an ideal torque source, or per section an "
          "antagonistic tendon pair in the plant FMU that pulls only (docs/rod-plant.md)",
          choices=("ideal", "tendon")),
    Field("drive", "T_a", NUMBER, "s", 5e-3, "tendon: time constant of each tension's first-order lag (motor and "
          "capstan)", gt=0),
    Field("drive", "d", NUMBER, "m", 0.01, "tendon: offset of the tendons from the backbone", gt=0),
    Field("drive", "T0", NUMBER, "N", 10.0, "tendon: pretension of each tendon at zero torque command", ge=0),
    Field("drive", "T_max", NUMBER, "N", 500.0, "tendon: largest tension a motor pulls; tensions stay in "
          "[0, T_max] (below the loop's divergence limit on every state, 1000)", gt=0, lt=DIVERGENCE_LIMIT),
    Field("drive", "k_t", NUMBER, "N/m", 0.0, "tendon: stiffness of a tendon, which turns the section's motion "
          "into a tension disturbance k_t d theta' on the tension loop (0: none)", ge=0),
    Field("drive", "mu_f", NUMBER, "1", 0.0, "tendon: capstan friction coefficient along the routing: a tendon "
          "delivers exp(-mu_f phi) of its tension, phi its wrap angle (0: none)", ge=0),
    Field("drive", "wrap", NUMBER, "rad", 0.0, "tendon: wrap angle of the routing before the robot (a sheath), to "
          "which the bending of the sections the tendon passes adds", ge=0),
    Field("sensor", "omega_f", NUMBER, "rad/s", 0.0, "natural frequency of the 2nd-order analogue low-pass on the "
          "measured theta, integrated with the plant (0: none)", ge=0),
    Field("sensor", "zeta_f", NUMBER, "1", 0.7071, "damping ratio of that low-pass", gt=0),
    Field("sensor", "resolution", NUMBER, "rad", 0.0, "the encoder's resolution: the measured theta is the nearest "
          "multiple of it, after noise and delay (0: none)", ge=0),
    Field("sensor", "rates", CHOICE, None, "measured", "measured: the law gets the plant's rates (with "
          "disturbances.omega_noise); estimated: theta only, and the law forms its own rates (robust_flex)",
          choices=("measured", "estimated")),
    Field(S, "h", NUMBER, "s", 1e-5, "communication step: the controller runs every h, its torque held", gt=0),
    Field(S, "duration", NUMBER, "s", 10.0, "length of the run", gt=0),
    Field(S, "substeps", WHOLE, None, 1, "RK4 sub-steps of the plant per h (CoSimulation: max_step = h/substeps)",
          ge=1),
    Field(S, "record_every", NUMBER, "s", 1e-3, "period of the recorded time series, rounded to whole steps h",
          gt=0),
    Field(S, "interface", CHOICE, None, "ModelExchange", "the plant FMU's interface: crtube's step (sim.integrator), or its doStep",
          choices=INTERFACES),
    Field(S, "integrator", CHOICE, None, "auto", "ModelExchange: crtube's step of the plant, rk4 or ros2 (L-stable "
          "Rosenbrock, for stiff plants); auto: ros2 on the rod plant, rk4 otherwise", choices=("auto", "rk4", "ros2")),
    Field(S, "method", CHOICE, None, "fast", "fast: the compiled loop; fmpy: the same through fmpy; continuous: "
          "one ODE", choices=METHODS),
    Field(S, "seed", WHOLE, None, 0, "seed of the noise sources (a campaign's runs too: replicates are a sim.seed axis)",
          ge=0, le=MAX_SEED),
)
del C, D, S
SECTIONS = ("reference", "controller", "plant", "mismatch", "model", "disturbances", "drive", "sensor", "initial",
            "sim")
# these hold every field, at its default unless given; the others only what was given
RESOLVED = ("controller", "disturbances", "drive", "sensor", "initial", "sim")
# The plant section's fields that choose the plant rather than set the built-in one's parameters
PLANT_CHOICE_KEYS = ("model", "segments", "rho_l", "B_bt", "fmu", "map", "parameters")
BY_SECTION = index(FIELDS)  # section -> name -> Field


def defaults_for(section: str, law: str | None = None) -> dict[str, Any]:
    """The defaults of a section's fields under control law ``law`` (None: the default law's);
    a model field's default is the plant's."""
    law = law or BY_SECTION["controller"]["law"].default
    out = {}
    for name, f in BY_SECTION[section].items():
        d = f.default_for(law)
        if isinstance(d, SameAs) and "." in d.name:
            other, key = d.name.split(".")
            d = BY_SECTION[other][key].default_for(law)
        out[name] = copy.deepcopy(d) if isinstance(d, list | dict) else d
    return out


CONTROLLER_DEFAULTS: dict[str, Any] = defaults_for("controller")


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
    except ValueError:  # TOMLDecodeError, or an integer of more digits than Python converts
        return key, raw  # a bare word such as funnel
    except RecursionError:
        raise ValueError(f"--set {key}: the value is nested too deeply") from None


def _given(path: str, value) -> dict:
    return {} if value is None else dict(table(path, value))


def _resolve(section: str, given, law_name) -> dict:
    """A section holding every field: the given values over the defaults under the given law."""
    given = _given(section, given)
    refuse_unknown(section, given, BY_SECTION[section])
    values = {**defaults_for(section, law_name if isinstance(law_name, str) else None), **given}
    if section == "controller" and plugins.is_plugin(law_name) and isinstance(values["params"], dict):
        values["params"] = {**plugins.load(law_name).cls.parameters, **values["params"]}
    if section == "disturbances":
        comps = values["components"]
        BY_SECTION[section]["components"].check("disturbances.components", comps)
        values["components"] = {name: {**c, **copy.deepcopy(kinded_defaults(c, _COMPONENT_FIELDS))}
                                for name, c in comps.items()}
    return values


@dataclass(frozen=True)
class Scenario:
    reference: dict = field(default_factory=lambda: {"kind": "sine"})
    controller: dict = field(default_factory=lambda: defaults_for("controller"))
    plant: dict = field(default_factory=dict)          # FMU parameter values (the true plant)
    mismatch: dict = field(default_factory=dict)       # scale factors on the plant, the model keeps nominal
    model: dict = field(default_factory=dict)          # the controller's nominal model parameters
    disturbances: dict = field(default_factory=lambda: defaults_for("disturbances"))
    drive: dict = field(default_factory=lambda: defaults_for("drive"))
    sensor: dict = field(default_factory=lambda: defaults_for("sensor"))
    initial: dict = field(default_factory=lambda: defaults_for("initial"))
    sim: dict = field(default_factory=lambda: defaults_for("sim"))
    name: str = "scenario"
    base_dir: str | None = None  # where a table reference's relative path starts; not part of the run

    @classmethod
    def load(cls, path: str | Path, overrides: Iterable[str] = ()) -> Scenario:
        """A scenario file (TOML, the tables of ``from_dict``), named after the file; a table
        reference's path is relative to the file. ``overrides`` (``section.key=value``) are set in
        the file's tables before anything is checked, as a campaign's ``--set`` in its [base]."""
        path = Path(path)
        _, data = toml_file.read(path, "scenario file")
        for item in overrides:
            set_field(data, *parse_setting(item))
        return cls.from_dict(data, path.stem, base_dir=path.resolve().parent)

    @classmethod
    def from_dict(cls, d: dict, name: str = "scenario", base_dir: str | Path | None = None) -> Scenario:
        if not isinstance(d, dict):
            raise ValueError(f"scenario: expected a table, got {d!r}")
        known = {*SECTIONS, "name"}
        unknown = sorted(set(d) - known, key=str)
        if unknown:
            raise ValueError(f"{unknown[0]}: unknown field (known: {', '.join(sorted(known))})")
        controller = _given("controller", d.get("controller"))
        law_name = controller.get("law")
        s = cls(reference=_given("reference", d.get("reference", {"kind": "sine"})),
                plant=_given("plant", d.get("plant")), mismatch=_given("mismatch", d.get("mismatch")),
                model=_given("model", d.get("model")),
                **{section: _resolve(section, d.get(section), law_name) for section in RESOLVED},
                name=str(d.get("name", name)), base_dir=None if base_dir is None else str(base_dir))
        s.validate()
        return s

    def to_dict(self) -> dict:
        return {"name": self.name, "reference": self.reference, "controller": self.controller,
                "plant": self.plant, "mismatch": self.mismatch, "model": self.model,
                "disturbances": self.disturbances, "drive": self.drive, "sensor": self.sensor,
                "initial": self.initial, "sim": self.sim}

    def with_overrides(self, settings: list[str]) -> Scenario:
        """Apply ``section.key=value`` settings (value parsed as TOML: 0.5, "funnel", [1, 2]).

        A setting of controller.law moves the controller fields still at the old law's default
        to the new law's, where the two differ; fields set here keep their values."""
        d = copy.deepcopy(self.to_dict())
        parsed = [parse_setting(item) for item in settings]
        for key, value in parsed:
            set_field(d, key, value)
        controller: dict = d["controller"]  # a table still: set_field replaces no table
        old, new = self.controller.get("law"), controller.get("law")
        given = {key.split(".", 1)[1] for key, _ in parsed if key.startswith("controller.")}
        if new != old and not any(k.split(".", 1)[0] == "params" for k in given):
            controller["params"] = {}  # the old law's parameters; the new law's defaults follow
        if isinstance(new, str) and new != old and new in law.LAWS:
            was, now = defaults_for("controller", old), defaults_for("controller", new)
            for k, v in list(controller.items()):
                if k not in given and k in was and type(v) is type(was[k]) and v == was[k] and now[k] != was[k]:
                    controller[k] = now[k]
        return Scenario.from_dict(d, self.name, self.base_dir)

    # ---- validation ----------------------------------------------------------------------

    def validate(self) -> None:
        """Refuse anything a run could not take, naming the field: each field against the table,
        then what involves several, then what the run would cost (MAX_STEPS, ...)."""
        for section in SECTIONS[1:]:
            check_fields(section, table(section, getattr(self, section)), BY_SECTION[section],
                         complete=section in RESOLVED)
        self._check_plant_fmu()
        self._check_drive_sensor()
        self._check_controller_fmu()
        c, sim = self.controller, self.sim
        h = sim["h"]
        if c["fmu"]:
            pass  # checked above; the built-in laws' guards below are not the FMU's
        elif plugins.is_plugin(c["law"]):
            problem = plugins.params_problem(c["law"], c["params"])
            if problem:
                raise ValueError(problem)
            if sim["method"] == "continuous":
                raise ValueError(plugins.continuous_refused(c["law"]))
        elif c["params"]:
            raise ValueError(f"controller.params: only a plug-in law takes params; the built-in law {c['law']!r} "
                             "has fields of its own (docs/scenario.md)")
        elif not h < c["Tp"]:
            raise ValueError(f"sim.h: {h!r} must be smaller than controller.Tp = {c['Tp']!r}")
        if c["law"] in ("proposed", "no_rl", "no_tube", "const_mu") and not c["fmu"]:
            # the explicit sampled s-loop s' = (1 - h (2 mu + gamma)) s is stable only for h (2 mu + gamma) < 2,
            # with mu's largest value: its cap before Tp, delta after it (const_mu: mu_const throughout)
            g = (c["gamma_a"] + c["gamma_c"]) / 2
            mu_name = "mu_const" if c["law"] == "const_mu" else "mu_max" if c["mu_max"] >= c["delta"] else "delta"
            if not h * (2 * c[mu_name] + g) < 2:
                raise ValueError(f"sim.h: h*(2 {mu_name} + gamma) = {h * (2 * c[mu_name] + g):.3g} must be < 2 for a "
                                 f"stable sampled sliding surface of the {c['law']} law (h < "
                                 f"{2 / (2 * c[mu_name] + g):.3g} s); reduce h or {mu_name}, or use the robust law")
        self._check_sensor_and_flex()
        if sim["record_every"] < h:
            raise ValueError(f"sim.record_every: {sim['record_every']!r} is shorter than sim.h = {h!r}")
        if sim["record_every"] > sim["duration"]:
            raise ValueError(f"sim.record_every: {sim['record_every']!r} is longer than the run, "
                             f"sim.duration = {sim['duration']!r}")
        # the FMU's own bounds, from its variable table: refused here, before the FMU sees them
        for section, params in (("plant", self.plant_parameters()), ("model", self.model_parameters())):
            for key, value in params.items():
                problem = variables.check_parameter(key, value)
                if problem:
                    raise ValueError(f"{section}.{key}: {value!r} {problem}")
        self._check_cost()
        # plain Python for these few values: validation compiles nothing and writes no cache
        self._check_inside_tube(references.build(self.reference, self.base_dir).plain())

    def _check_sensor_and_flex(self) -> None:
        """What the sensor's rates and the robust_flex law need, refused naming the field."""
        c = self.controller
        flex = c["law"] == "robust_flex" and not c["fmu"]
        if self.sensor["resolution"] > 0 and self.sim["method"] == "continuous":
            raise ValueError("sensor.resolution: the continuous path has no samples to count; run the encoder on "
                             '"fast" or "fmpy"')
        if self.sensor["rates"] == "estimated" and not flex:
            who = f"controller FMU {c['fmu']}" if c["fmu"] else f"law {c['law']!r}"
            raise ValueError(f'sensor.rates: "estimated" gives the law theta only, and the {who} reads measured '
                             'rates; robust_flex forms its own')
        if not flex:
            return
        if self.sim["method"] == "continuous":
            raise ValueError('sim.method: robust_flex is a sampled law (its observer and predictor step by sim.h); '
                             'run it on "fast" or "fmpy"')
        if self.disturbances["delay_steps"] > FLEX_MAX_DELAY:
            raise ValueError(f"disturbances.delay_steps: {self.disturbances['delay_steps']!r} samples; robust_flex "
                             f"predicts over at most {FLEX_MAX_DELAY}")
        if self.drive["model"] == "tendon" and self.drive["T0"] >= self.drive["T_max"]:
            raise ValueError(f"drive.T0: {self.drive['T0']!r} N leaves no tension difference the drive gives as "
                             f"commanded below drive.T_max = {self.drive['T_max']!r} N, and robust_flex limits its "
                             "command to that")

    def flex_design(self) -> robust_flex.Design:
        """robust_flex's gains for this scenario (its bandwidth rule, controller/robust_flex.py)."""
        lag, lag2 = robust_flex.filter_terms(float(self.sensor["omega_f"]), float(self.sensor["zeta_f"]))
        tendon = self.drive["model"] == "tendon"
        drive_lag = float(self.drive["T_a"]) if tendon else 0.0
        pair = self.pair_capacity()
        return robust_flex.design(float(self.sim["h"]), int(self.disturbances["delay_steps"]), lag, drive_lag,
                                  self.model_vector(), float(self.controller["mu_max"]), pair, lag2)

    def pair_capacity(self) -> float:
        """The largest torque one of the tendon drive's pairs delivers as commanded [N.m]
        (robust_flex.pair_capacity), 0 without a tendon drive (an ideal torque source: no limit)."""
        d = self.drive
        if d["model"] != "tendon":
            return 0.0
        return robust_flex.pair_capacity(float(d["d"]), float(d["T_max"]), float(d["T0"]))

    def warnings(self) -> list[str]:
        """One line for each setting that runs but is known to serve badly (docs/robustness.md)."""
        c, d = self.controller, self.disturbances
        out: list[str] = []
        dt = self.sim["h"] / self.sim["substeps"]
        rk4 = self.sim["integrator"] == "rk4" or (self.sim["integrator"] == "auto" and self.plant.get("model") != "rod")
        if self.bench() and self.sim["interface"] == "ModelExchange" and rk4:
            # RK4's stability interval on the real axis ends at -2.785
            fast = [(f"sensor.omega_f = {self.sensor['omega_f']:g} rad/s", self.sensor["omega_f"] * dt),
                    (f"drive.T_a = {self.drive['T_a']:g} s", dt / self.drive["T_a"] if self.drive["model"] == "tendon"
                     else 0.0)]
            out += [f"{what}: RK4 steps of {dt:g} s are unstable on it ({x:.3g} > 2.7); raise sim.substeps or set "
                    'sim.integrator = "ros2"' for what, x in fast if x > 2.7]
        if c["fmu"]:
            return out  # what follows is known of crtube's own laws
        disturbed = (any(v != 1.0 for v in self.mismatch.values()) or d["sines"] or d["steps"]
                     or d["torque_noise"] > 0 or d.get("components"))
        if c["law"] == "proposed" and c["delta"] <= 1.0 and disturbed:
            out.append(f"controller.delta = {c['delta']:g}: the paper's law leaves the tube under almost any "
                       "disturbance or model error at this gain; the robust law holds it (docs/robustness.md)")
        if plugins.is_plugin(c["law"]) and plugins.load(c["law"]).cfunc is None:
            out.append(plugins.slow_path_warning(c["law"]))
        if c["law"] == "robust":
            limit = 1e-3 if c["delta"] > 100 else 3e-3
            if self.sim["h"] > limit:
                out.append(f"sim.h = {self.sim['h']:g} s: above {limit:g} s the robust law at delta = "
                           f"{c['delta']:g} is not known to hold the tube (delta = 100 allows about 3 ms)")
        if c["law"] == "robust_flex" and self.drive["model"] == "tendon" and not self.model.get("rho_l"):
            out.append(f'drive.model = "tendon": robust_flex\'s limits on the drive\'s command are calibrated on the '
                       f"bench rod (omega_c about 30 1/s); with a lumped design model its rule sets omega_c = "
                       f"{self.flex_design().mu:.3g} 1/s, where on the paper plant it loses the tube at the "
                       "reference's corners and passes theta noise through the drive's inversion (docs/robustness.md)")
        return out

    def control_steps(self) -> int:
        """Control steps of one run (each one h long), as the loop counts them."""
        return round(self.sim["duration"] / self.sim["h"])

    def record_bytes(self) -> int:
        """Bytes of one run's time series (float64 rows of ``layouts.record_columns``), as the
        loop allocates it."""
        rec_every = max(1, round(self.sim["record_every"] / self.sim["h"]))
        rows = self.control_steps() // rec_every + 1
        return rows * len(record_columns(int(self.controller["neurons"]))) * 8

    def _check_cost(self) -> None:
        sim, dist = self.sim, self.disturbances
        h, duration, substeps = sim["h"], sim["duration"], sim["substeps"]
        steps = duration / h
        if not steps <= MAX_STEPS:
            raise ValueError(f"sim.duration: {duration!r} s in steps of sim.h = {h!r} s is {steps:.3g} steps, more "
                             f"than the {MAX_STEPS:,} a run may take")
        if steps * substeps > MAX_STEPS:
            raise ValueError(f"sim.substeps: {substeps!r} sub-steps in each of {round(steps):,} steps is "
                             f"{steps * substeps:.3g}, more than the {MAX_STEPS:,} a run may take")
        n = self.control_steps()
        delay = dist["delay_steps"]
        if delay > n:
            raise ValueError(f"disturbances.delay_steps: {delay!r} is longer than the run ({n:,} steps)")
        if delay > MAX_DELAY_STEPS:
            raise ValueError(f"disturbances.delay_steps: {delay!r} is more than the {MAX_DELAY_STEPS:,} allowed")
        t_end = n * h
        for key, stds in (("noise_dt", ("torque_noise",)), ("meas_noise_dt", ("theta_noise", "omega_noise"))):
            per_run = t_end / dist[key]
            # as disturbances._samples draws them, and only for a source that is on
            samples = math.ceil(per_run) + 2 if per_run <= MAX_NOISE_SAMPLES else math.inf
            if any(dist[std] > 0 for std in stds) and samples > MAX_NOISE_SAMPLES:
                raise ValueError(f"disturbances.{key}: {dist[key]!r} s over a {t_end:g} s run is {per_run:.3g} "
                                 f"noise samples, more than the {MAX_NOISE_SAMPLES:,} a noise source may take")
        size = self.record_bytes()
        if size > MAX_RECORD_BYTES:
            raise ValueError(f"sim.record_every: {sim['record_every']!r} s makes a time series of {size / 2**30:.3g} "
                             f"GiB, more than the {MAX_RECORD_BYTES / 2**30:g} GiB a run may hold; record less often "
                             "or shorten sim.duration")

    def _check_inside_tube(self, ref) -> None:
        e0 = self.initial_error(ref)
        cp = self.controller_vector(ref)
        for i in range(2):
            b_lo, b_hi, *_ = interpreted(law.bounds)(cp, i, 0.0)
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

    def _own_plant(self) -> dict:
        """The given values of crtube's own plant's parameters (not plant.fmu, model, ...)."""
        return {k: v for k, v in self.plant.items() if k not in PLANT_CHOICE_KEYS}

    def plant_parameters(self, defaults: dict = nominal.DEFAULTS) -> dict:
        """The plant's physical parameters: ``defaults`` (the two-DoF plant's) under the given
        values, scaled by mismatch.*; B_bt where it is given."""
        p = {**defaults, **self._own_plant()}
        if "B_bt" in self.plant:
            p["B_bt"] = self.plant["B_bt"]
        for key, factor in self.mismatch.items():
            for name in MISMATCH_SCALES[key]:
                p[name] = p[name] * factor
        return p

    def model_parameters(self) -> dict:
        return {**nominal.DEFAULTS, **self._own_plant(), **{k: v for k, v in self.model.items() if k != "rho_l"}}

    def plant_fmu(self) -> plant_map.PlantFMU | None:
        """The plant FMU the loops run when it is not the built-in constant-curvature one: a user's
        (plant.fmu) or the discretised rod (plant.model = "rod"), resolved against its model
        description; None for the built-in plant. The tendon drive or the sensor's low-pass make it
        the plant's bench build (fmu/bench_variables.py)."""
        bench = self.bench()
        if self.plant.get("model", "cc") == "rod":
            n = int(self.plant.get("segments", ROD_SEGMENTS))
            path = loader.rod_fmu(n, cache_root() / "fmus", bench)
            # the rod's own defaults (the bench robot's disks and damping) where the scenario is silent
            rod_defaults = rod_variables.parameter_defaults(n)
            values: dict[str, Any] = {**self.plant_parameters(rod_defaults), "rho_l": self.plant.get("rho_l", ROD_RHO_L),
                                      "B_bt": self.plant.get("B_bt", rod_defaults["B_bt"]),
                                      "theta1_start": self.initial["theta"][0],
                                      "theta2_start": self.initial["theta"][1]}
            if self.sim["interface"] == "CoSimulation":  # sim.substeps means what it means for the built-in plant
                values["max_step"] = self.sim["h"] / self.sim["substeps"]
            if bench:
                values.update(self.bench_parameters())
            return plant_map.resolve(str(path), None, {}, values, self.sim["interface"])
        if bench and not self.plant.get("fmu"):
            values = {**self.plant_parameters(), **self.bench_parameters()}
            if self.sim["interface"] == "CoSimulation":
                values["max_step"] = self.sim["h"] / self.sim["substeps"]
            return plant_map.resolve(str(loader.bench_fmu(cache_root() / "fmus")), None, {}, values,
                                     self.sim["interface"])
        if not self.plant.get("fmu"):
            return None
        return plant_map.resolve(self.plant["fmu"], self.base_dir, self.plant.get("map", {}),
                                 self.plant.get("parameters", {}), self.sim["interface"])

    def bench(self) -> bool:
        """Whether the run needs the plant's bench build: the tendon drive or the sensor's low-pass."""
        return self.drive["model"] != "ideal" or self.sensor["omega_f"] > 0

    def bench_parameters(self) -> dict:
        """The bench build's parameters (fmu/bench_variables.py) from drive.* and sensor.*."""
        values: dict[str, Any] = {name: getattr(self, section)[key]
                                  for name, (section, key) in bench_variables.SCENARIO_NAMES.items()}
        values["drive"] = bench_variables.DRIVES["torque" if self.drive["model"] == "tendon" else "ideal"]
        return values

    def _check_plant_fmu(self) -> None:
        """What a plant FMU other than the built-in one cannot take, refused naming the field."""
        model, user_fmu = self.plant.get("model", "cc"), self.plant.get("fmu")
        if model != "rod":
            for key in ("segments", "rho_l"):
                if key in self.plant:
                    raise ValueError(f'plant.{key}: only with plant.model = "rod"')
        if not user_fmu:
            for key in ("map", "parameters"):
                if self.plant.get(key):
                    raise ValueError(f"plant.{key}: only with plant.fmu (crtube's own plant takes plant.l1, ...)")
        if model == "rod":
            if user_fmu:
                raise ValueError('plant.model: "rod" is crtube\'s own rod plant; plant.fmu names another')
            if any(w != 0 for w in self.initial["omega"]):
                raise ValueError(f"initial.omega: {self.initial['omega']!r}: the rod plant starts at rest (its "
                                 "sections' bending spread evenly over their joints)")
        elif not user_fmu:
            return
        else:
            own = sorted(self._own_plant())
            if own:
                raise ValueError(f"plant.{own[0]}: sets crtube's own plant, which plant.fmu replaces; set the FMU's "
                                 "parameters in plant.parameters (and the law's model in model.*)")
            scaled = sorted(k for k, v in self.mismatch.items() if v != 1.0)
            if scaled:
                raise ValueError(f"mismatch.{scaled[0]}: scales crtube's own plant; with plant.fmu set the FMU's "
                                 "parameters in plant.parameters")
        if model == "rod":  # crtube's own, known by its table: validation builds no FMU
            spec = build.rod_spec(int(self.plant.get("segments", ROD_SEGMENTS)))
            name, tip_force = spec.fmu_name, any(v.name == "F_tip_x" for v in spec.variables)
        else:
            user = self.plant_fmu()
            assert user is not None
            name, tip_force = user.name, user.has("F_tip_x")
        method = self.sim["method"]
        if method == "continuous":
            raise ValueError(f"sim.method: the continuous path runs crtube's constant-curvature plant only; {name} "
                             'runs on "fast" or "fmpy"')
        tips = sorted(n for n, c in self.disturbances["components"].items() if c["kind"] in disturbances.ON_TIP)
        if tips and not tip_force:
            raise ValueError(f"disturbances.components.{tips[0]}: a tip force needs the plant's F_tip_x, F_tip_z "
                             f"inputs, which {name} does not have (plant.map)")

    def _check_drive_sensor(self) -> None:
        """The tendon drive and the sensor's low-pass are states of crtube's own plant FMUs."""
        drive, sensor = self.drive, self.sensor
        if drive["T0"] > drive["T_max"]:
            raise ValueError(f"drive.T0: {drive['T0']!r} N is more than drive.T_max = {drive['T_max']!r} N")
        used = [name for name, on in (("drive.model", drive["model"] != "ideal"), ("sensor.omega_f", sensor["omega_f"] > 0))
                if on]
        if used and self.plant.get("fmu"):
            raise ValueError(f"{used[0]}: the drive and the sensor's filter are part of crtube's own plant FMUs; "
                             "plant.fmu names another")
        if used and self.sim["method"] == "continuous":
            raise ValueError(f"{used[0]}: the continuous path runs the ideal plant only; use sim.method = \"fast\" "
                             "or \"fmpy\"")

    def controller_fmu(self) -> controller_map.ControllerFMU | None:
        """The controller FMU (controller.fmu) resolved against its model description, or None
        for a law."""
        c = self.controller
        if not c.get("fmu"):
            return None
        return controller_map.resolve(c["fmu"], self.base_dir, c["fmu_map"], c["fmu_parameters"])

    def _check_controller_fmu(self) -> None:
        """What a controller FMU cannot take, refused naming the field."""
        c = self.controller
        if not c["fmu"]:
            for key in ("fmu_map", "fmu_parameters"):
                if c[key]:
                    raise ValueError(f"controller.{key}: only with controller.fmu")
            return
        if plugins.is_plugin(c["law"]):
            raise ValueError(f"controller.law: plug-in law {c['law']!r} cannot run beside controller.fmu, which is "
                             "the controller; leave controller.law at a built-in law's name (a label) or drop "
                             "controller.fmu")
        if c["params"]:
            raise ValueError("controller.params: a plug-in law's parameters; the controller FMU's own are "
                             "controller.fmu_parameters")
        if self.model.get("rho_l"):
            raise ValueError("model.rho_l: the controller FMU's design model is the lumped one; drop model.rho_l")
        ctl = self.controller_fmu()
        assert ctl is not None
        method = self.sim["method"]
        if method == "continuous":
            raise ValueError(controller_fmu.continuous_refused(ctl.name))

    def model_vector(self) -> np.ndarray:
        """The controller's nominal model parameters in the layout ``ModelParam``."""
        return nominal.parameter_vector(self.model_parameters(), self.model.get("rho_l", 0.0))

    def controller_vector(self, ref=None) -> np.ndarray:
        c = self.controller
        e0 = self.initial_error(ref)
        sign = [0.0 if abs(x) < 1e-12 else math.copysign(1.0, x) for x in e0]  # sign(0) := 0, with a dead-band
        values = {k: v for k, v in c.items() if k not in ("law", "boundary", "q0", "params")}
        values["law"] = Law.fmu if c["fmu"] else law.LAWS.get(c["law"], Law.external)
        if values["law"] in (Law.external, Law.fmu):
            values["neurons"] = 0  # no network: the record's weight columns stay NaN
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
        flex = dict.fromkeys(FLEX_PARAMS, 0.0)
        if values["law"] == Law.robust_flex:
            dsg = self.flex_design()
            flex.update(flex_delay=self.disturbances["delay_steps"], flex_lag=dsg.filter_lag, flex_mu=dsg.mu, flex_gamma=dsg.gamma,
                        flex_l1=dsg.gains[0], flex_l2=dsg.gains[1], flex_l3=dsg.gains[2], flex_drive=dsg.drive_lag,
                        flex_pair=dsg.pair, flex_lag2=dsg.filter_lag2)
        values.update(flex)
        return np.array([float(values[p.name]) for p in Param])


def paper_case(case: int) -> Scenario:
    """The paper's cases: 1 sine; 2 step-ramp; 3 step-ramp with Tc = Tp = 0.5 s."""
    if case not in PAPER_CASES:
        raise ValueError(f"case: {case!r} is not 1, 2 or 3")
    if case == 1:
        return Scenario.from_dict({"reference": {"kind": "sine", "offset": [0.2, 0.3], "amplitude": 1.0,
                                                 "omega": 2.0}}, "paper1")
    d: dict[str, Any] = {"reference": {"kind": "step_ramp", "offset": [0.2, 0.3]}}
    if case == 3:
        d["controller"] = {"Tp": 0.5, "Tc": 0.5}
    return Scenario.from_dict(d, f"paper{case}")
