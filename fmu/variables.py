"""The one table of the plant FMU's variables.

Both the C side (``crtube_variables.h``: value references, start values, kinds, names, the
parameters' bounds) and ``modelDescription.xml`` are generated from this table at build time
(:mod:`generator`, whose ``Variable`` the table is made of),
so value references cannot drift between them. Python code that checks plant parameters or
needs their defaults takes them from here too (``check_parameter``, ``parameter_defaults``),
so the FMU and its Python callers accept exactly the same values.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

try:  # a package module at run time, a loose file when setup.py loads build.py before installation
    from .generator import DERIVATIVE, INDEPENDENT, INPUT, OUTPUT, PARAMETER, STATE, TUNABLE, Variable
except ImportError:
    from generator import DERIVATIVE, INDEPENDENT, INPUT, OUTPUT, PARAMETER, STATE, TUNABLE, Variable  # type: ignore[no-redef]

MODEL_NAME = "ContinuumRobot"

# Unit name -> SI base-unit exponents (FMI 2.0 <BaseUnit>).
UNITS = {
    "s": {"s": 1},
    "m": {"m": 1},
    "kg": {"kg": 1},
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "m4": {"m": 4},
    "kg.m2": {"kg": 1, "m": 2},
    "m/s2": {"m": 1, "s": -2},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "N.m2.s": {"kg": 1, "m": 3, "s": -1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2},
}

POSITIVE: dict[str, Any] = {"min": 0.0, "min_exclusive": True}
NON_NEGATIVE: dict[str, Any] = {"min": 0.0}


STATES = ("theta1", "theta2", "omega1", "omega2")
FORCES = ("tau1", "tau2", "d1", "d2", "F_tip_x", "F_tip_z")

VARIABLES: tuple[Variable, ...] = (
    Variable("time", INDEPENDENT, "s", "Simulation time"),
    Variable("theta1", STATE, "rad", "Bending angle of section 1", 0.0, 0.5, depends_on=("theta1",)),
    Variable("theta2", STATE, "rad", "Bending angle of section 2 relative to section 1", 0.0, 0.5,
             depends_on=("theta2",)),
    Variable("omega1", STATE, "rad/s", "Bending rate of section 1", 0.0, 5.0, depends_on=("omega1",)),
    Variable("omega2", STATE, "rad/s", "Bending rate of section 2", 0.0, 5.0, depends_on=("omega2",)),
    Variable("der(theta1)", DERIVATIVE, "rad/s", "d theta1/dt", derivative_of="theta1",
             depends_on=("omega1",)),
    Variable("der(theta2)", DERIVATIVE, "rad/s", "d theta2/dt", derivative_of="theta2",
             depends_on=("omega2",)),
    Variable("der(omega1)", DERIVATIVE, "rad/s2", "d omega1/dt", derivative_of="omega1",
             depends_on=STATES + FORCES),
    Variable("der(omega2)", DERIVATIVE, "rad/s2", "d omega2/dt", derivative_of="omega2",
             depends_on=STATES + FORCES),
    Variable("tau1", INPUT, "N.m", "Actuator torque on section 1", 0.0),
    Variable("tau2", INPUT, "N.m", "Actuator torque on section 2", 0.0),
    Variable("d1", INPUT, "N.m", "External disturbance torque on section 1", 0.0),
    Variable("d2", INPUT, "N.m", "External disturbance torque on section 2", 0.0),
    Variable("x_tip", OUTPUT, "m", "Tip of section 2, x", depends_on=("theta1", "theta2")),
    Variable("z_tip", OUTPUT, "m", "Tip of section 2, z (along the straight robot)",
             depends_on=("theta1", "theta2")),
    Variable("E_kin", OUTPUT, "J", "Kinetic energy", depends_on=STATES),
    Variable("E_pot", OUTPUT, "J", "Gravity plus elastic energy, 0 at theta = 0",
             depends_on=("theta1", "theta2")),
    Variable("l1", PARAMETER, "m", "Length of section 1", 0.3, **POSITIVE),
    Variable("l2", PARAMETER, "m", "Length of section 2", 0.3, **POSITIVE),
    Variable("m1", PARAMETER, "kg", "Tip (disk) mass of section 1", 0.01, **POSITIVE),
    Variable("m2", PARAMETER, "kg", "Tip (disk) mass of section 2", 0.01, **POSITIVE),
    Variable("E", PARAMETER, "Pa", "Young's modulus of the backbone", 2.1e11, **POSITIVE),
    Variable("I", PARAMETER, "m4", "Second moment of area of the backbone (paper's Table 1 'I_b')",
             3.97e-12, **POSITIVE),
    Variable("J1", PARAMETER, "kg.m2", "Rotary inertia of end disk 1 about the bending axis", 0.0, **NON_NEGATIVE),
    Variable("J2", PARAMETER, "kg.m2", "Rotary inertia of end disk 2 about the bending axis", 0.0, **NON_NEGATIVE),
    Variable("g", PARAMETER, "m/s2", "Gravitational acceleration", 9.81),
    Variable("b1", PARAMETER, "N.m.s/rad", "Viscous damping of joint 1", 0.0, **NON_NEGATIVE),
    Variable("b2", PARAMETER, "N.m.s/rad", "Viscous damping of joint 2", 0.0, **NON_NEGATIVE),
    Variable("max_step", TUNABLE, "s",
             "Co-simulation: largest RK4 sub-step; doStep takes ceil(h/max_step) equal sub-steps", 1e-5,
             **POSITIVE),
    # Appended after the parameters so that every earlier value reference stays what it was.
    Variable("F_tip_x", INPUT, "N", "External force on the tip of section 2, x (in the bending plane)", 0.0),
    Variable("F_tip_z", INPUT, "N", "External force on the tip of section 2, z", 0.0),
    # The last real, before the one integer (the table in value-reference order); an option beside
    # b1, b2 (the paper has no damping): the rod plant's damping in the same units.
    Variable("B_bt", PARAMETER, "N.m2.s", "Kelvin-Voigt bending damping of the backbone (adds B_bt/l_i to b_i)",
             0.0, **NON_NEGATIVE),
    Variable("mounting", PARAMETER, None, "0 standing (gravity along -z), 1 hanging, 2 horizontal",
             0, integer=True, min=0, max=2),
)

REALS = tuple(v for v in VARIABLES if not v.integer)
INTEGERS = tuple(v for v in VARIABLES if v.integer)


def value_references() -> dict[str, int]:
    """Value references: the reals from 0 in table order, then the integers (unique across types)."""
    return {v.name: i for i, v in enumerate(REALS + INTEGERS)}


def by_name(name: str) -> Variable:
    for v in VARIABLES:
        if v.name == name:
            return v
    raise KeyError(name)


# The physical parameters, in the order of RobotParams (robot.h); max_step is the solver's.
PLANT_PARAMETERS: tuple[Variable, ...] = tuple(
    by_name(n) for n in ("l1", "l2", "m1", "m2", "E", "I", "J1", "J2", "g", "b1", "b2", "mounting"))
SOLVER_PARAMETERS: tuple[Variable, ...] = (by_name("max_step"),)
# Physical options outside the nominal model's layout (the laws' design model has b1, b2 only).
OPTION_PARAMETERS: tuple[Variable, ...] = (by_name("B_bt"),)


def parameter_defaults() -> dict[str, float | int]:
    """Name -> default of each plant parameter (``int`` for ``mounting``)."""
    return {v.name: int(v.start or 0) if v.integer else float(v.start or 0.0) for v in PLANT_PARAMETERS}


def check_parameter(name: str, value) -> str | None:
    """None if ``value`` is acceptable for the plant or solver parameter ``name``, else what is
    wrong with it ("must be > 0", "is not finite", ...), for the caller to prefix with name and value.

    These are the checks of fmi2ExitInitializationMode (plant_instance.c), from the same bounds.
    """
    v = next((p for p in PLANT_PARAMETERS + SOLVER_PARAMETERS + OPTION_PARAMETERS if p.name == name), None)
    if v is None:
        raise KeyError(name)
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return "is not a number"
    x = float(value)
    if not math.isfinite(x):
        return "is not finite"
    return None if v.inside(x) else v.bounds_problem
