"""The one table of the plant FMU's variables.

Both the C side (``crtube_variables.h``: value references, start values, kinds, names) and
``modelDescription.xml`` are generated from this table at build time, so value references
cannot drift between them.
"""

from __future__ import annotations

from dataclasses import dataclass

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
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2},
}

# Kinds steer what the C glue allows (see fmi2_glue.c) and how the XML declares a variable.
INDEPENDENT, STATE, DERIVATIVE, INPUT, OUTPUT, PARAMETER, TUNABLE = (
    "independent", "state", "derivative", "input", "output", "parameter", "tunable")


@dataclass(frozen=True)
class Variable:
    name: str
    kind: str
    unit: str | None
    description: str
    start: float | None = None
    nominal: float | None = None
    derivative_of: str | None = None
    depends_on: tuple[str, ...] | None = None  # for outputs and derivatives; None = all knowns
    integer: bool = False
    min: float | None = None
    max: float | None = None

    @property
    def c_name(self) -> str:
        return self.name.replace("der(", "der_").replace(")", "")


STATES = ("theta1", "theta2", "omega1", "omega2")
FORCES = ("tau1", "tau2", "d1", "d2")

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
    Variable("l1", PARAMETER, "m", "Length of section 1", 0.3),
    Variable("l2", PARAMETER, "m", "Length of section 2", 0.3),
    Variable("m1", PARAMETER, "kg", "Tip (disk) mass of section 1", 0.01),
    Variable("m2", PARAMETER, "kg", "Tip (disk) mass of section 2", 0.01),
    Variable("E", PARAMETER, "Pa", "Young's modulus of the backbone", 2.1e11),
    Variable("I", PARAMETER, "m4", "Second moment of area of the backbone (paper's Table 1 'I_b')",
             3.97e-12),
    Variable("J1", PARAMETER, "kg.m2", "Rotary inertia of end disk 1 about the bending axis", 0.0),
    Variable("J2", PARAMETER, "kg.m2", "Rotary inertia of end disk 2 about the bending axis", 0.0),
    Variable("g", PARAMETER, "m/s2", "Gravitational acceleration", 9.81),
    Variable("b1", PARAMETER, "N.m.s/rad", "Viscous damping of joint 1", 0.0),
    Variable("b2", PARAMETER, "N.m.s/rad", "Viscous damping of joint 2", 0.0),
    Variable("max_step", TUNABLE, "s",
             "Co-simulation: largest RK4 sub-step; doStep takes ceil(h/max_step) equal sub-steps", 1e-5),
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
