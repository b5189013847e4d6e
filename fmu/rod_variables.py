"""The variable table of the discretised-rod plant FMU, one table per number of segments N.

N is structural: the 2N joint angles and rates are the FMU's continuous states, so each N is its
own FMU (``crtube fmu build --model rod --segments N``). ``fmu/generator.py`` generates the
FMU's ``crtube_variables.h`` and ``modelDescription.xml`` from :func:`variables` as it does the
two-DoF plant's table (:mod:`variables`), whose ``Variable`` it shares; see
docs/rod-plant.md for the model.
"""

from __future__ import annotations

try:  # a package module at run time, a loose file when setup.py loads build.py before installation
    from . import variables as V
except ImportError:
    import variables as V  # type: ignore[no-redef]

MODEL_NAME = "ContinuumRobotN"
DEFAULT_SEGMENTS = 5  # what `crtube fmu build --model rod` and plant.model = "rod" take by default
SEGMENT_RANGE = (1, 100)  # per section; 100 makes 400 states, an O(N^3) Cholesky of 200 joints per derivative

# A 3 mm steel wire (the default I = pi d^4/64 and E of steel), 7850 kg/m3: rho_l = 7850 pi (1.5e-3)^2.
RHO_L_DEFAULT = 0.0555

# The end disks: 10 g (the tip masses m1, m2) of radius 11.06 mm, thin, turning about a diameter:
# J = m r^2/4 = 3.06e-7 kg m^2, the figure the paper's Table 1 prints under the swapped label
# (docs/plant-model.md).
DISK_MASS, DISK_RADIUS = 0.01, 0.01106
J_DEFAULT = 3.06e-7

# Kelvin-Voigt bending damping of the backbone (Till, Aloi & Rucker, IJRR 2019, their tendon robot):
# the bending moment B_bt dkappa/dt, B_bt/ds on each joint.
B_BT_DEFAULT = 5e-4

# The default co-simulation sub-step, the same for every N: the L-stable ROS2 step (rod.c) takes the
# chain's stiff spring-damper modes implicitly, so the step is set by the accuracy wanted on the
# physical modes, not by the stiffest eigenvalue, which grows as N^2. At 1e-5 s the fifth mode (306 Hz)
# is at omega dt = 0.02 and torque steps leave the co-simulation within 1e-5 rad of a tight
# ModelExchange solution (second order: 1.9e-4 rad at 5e-5 s; docs/rod-plant.md).
MAX_STEP = 1e-5

FORCES = ("tau1", "tau2", "d1", "d2", "F_tip_x", "F_tip_z")

POSITIVE, NON_NEGATIVE = V.POSITIVE, V.NON_NEGATIVE


def joint_names(segments: int) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The state names: joint angles q1..q2N and joint rates qd1..qd2N (section 1's first)."""
    n = 2 * segments
    return tuple(f"q{k}" for k in range(1, n + 1)), tuple(f"qd{k}" for k in range(1, n + 1))


def states(segments: int) -> tuple[str, ...]:
    """The continuous states in the order of fmi2GetContinuousStates: the angles, then the rates."""
    q, qd = joint_names(segments)
    return q + qd


def work_size(segments: int) -> int:
    """Doubles of scratch memory rod.c needs: its ROD_WORK_SIZE(N), which rod_plant.c checks."""
    return 12 * segments * segments + 48 * segments


def default_max_step(segments: int) -> float:
    del segments  # the implicit step's size does not depend on N
    return MAX_STEP


def _joint(k: int, segments: int) -> str:
    section, j = divmod(k - 1, segments)
    return f"joint {j + 1} of {segments} in section {section + 1}"


def variables(segments: int) -> tuple[V.Variable, ...]:
    """The table for N = ``segments`` joints per section, in value-reference order."""
    lo, hi = SEGMENT_RANGE
    if not (isinstance(segments, int) and lo <= segments <= hi):
        raise ValueError(f"--segments: {segments!r} must be a whole number from {lo} to {hi}")
    q, qd = joint_names(segments)
    section = (q[:segments], q[segments:]), (qd[:segments], qd[segments:])
    every = states(segments)
    return (
        V.Variable("time", V.INDEPENDENT, "s", "Simulation time"),
        *(V.Variable(name, V.STATE, "rad", f"Angle of {_joint(k, segments)} (relative to the joint before)",
                     0.0, 0.5 / segments, depends_on=(name,)) for k, name in enumerate(q, 1)),
        *(V.Variable(name, V.STATE, "rad/s", f"Rate of {_joint(k, segments)}", 0.0, 5.0 / segments,
                     depends_on=(name,)) for k, name in enumerate(qd, 1)),
        *(V.Variable(f"der({name})", V.DERIVATIVE, "rad/s", f"d {name}/dt", derivative_of=name, depends_on=(rate,))
          for name, rate in zip(q, qd, strict=True)),
        *(V.Variable(f"der({name})", V.DERIVATIVE, "rad/s2", f"d {name}/dt", derivative_of=name,
                     depends_on=every + FORCES) for name in qd),
        V.Variable("tau1", V.INPUT, "N.m", "Actuator torque on section 1, a bending moment on each of its joints", 0.0),
        V.Variable("tau2", V.INPUT, "N.m", "Actuator torque on section 2, a bending moment on each of its joints", 0.0),
        V.Variable("d1", V.INPUT, "N.m", "External disturbance torque on section 1 (added to tau1)", 0.0),
        V.Variable("d2", V.INPUT, "N.m", "External disturbance torque on section 2 (added to tau2)", 0.0),
        V.Variable("F_tip_x", V.INPUT, "N", "Force on the tip of section 2, x", 0.0),
        V.Variable("F_tip_z", V.INPUT, "N", "Force on the tip of section 2, z (along the straight robot)", 0.0),
        V.Variable("theta1", V.OUTPUT, "rad", "Bending angle of section 1: the sum of its joint angles",
                   depends_on=section[0][0]),
        V.Variable("theta2", V.OUTPUT, "rad", "Bending angle of section 2 relative to section 1: the sum of its "
                   "joint angles", depends_on=section[0][1]),
        V.Variable("omega1", V.OUTPUT, "rad/s", "Bending rate of section 1", depends_on=section[1][0]),
        V.Variable("omega2", V.OUTPUT, "rad/s", "Bending rate of section 2", depends_on=section[1][1]),
        V.Variable("x_tip", V.OUTPUT, "m", "Tip of section 2, x", depends_on=q),
        V.Variable("z_tip", V.OUTPUT, "m", "Tip of section 2, z (along the straight robot)", depends_on=q),
        V.Variable("E_kin", V.OUTPUT, "J", "Kinetic energy", depends_on=every),
        V.Variable("E_pot", V.OUTPUT, "J", "Gravity plus elastic energy, 0 for the straight rod", depends_on=q),
        V.Variable("l1", V.PARAMETER, "m", "Length of section 1", 0.3, **POSITIVE),
        V.Variable("l2", V.PARAMETER, "m", "Length of section 2", 0.3, **POSITIVE),
        V.Variable("m1", V.PARAMETER, "kg", "Tip (disk) mass of section 1", 0.01, **NON_NEGATIVE),
        V.Variable("m2", V.PARAMETER, "kg", "Tip (disk) mass of section 2", 0.01, **NON_NEGATIVE),
        V.Variable("rho_l", V.PARAMETER, "kg/m", "Backbone mass per length (3 mm steel wire)", RHO_L_DEFAULT,
                   **POSITIVE),
        V.Variable("E", V.PARAMETER, "Pa", "Young's modulus of the backbone", 2.1e11, **POSITIVE),
        V.Variable("I", V.PARAMETER, "m4", "Second moment of area of the backbone", 3.97e-12, **POSITIVE),
        V.Variable("J1", V.PARAMETER, "kg.m2", "Rotary inertia of end disk 1 about the bending axis (10 g, "
                   "radius 11.06 mm)", J_DEFAULT, **NON_NEGATIVE),
        V.Variable("J2", V.PARAMETER, "kg.m2", "Rotary inertia of end disk 2 about the bending axis (10 g, "
                   "radius 11.06 mm)", J_DEFAULT, **NON_NEGATIVE),
        V.Variable("g", V.PARAMETER, "m/s2", "Gravitational acceleration", 9.81),
        V.Variable("b1", V.PARAMETER, "N.m.s/rad", "Viscous damping of theta1 (N b1 on each joint of section 1)",
                   0.0, **NON_NEGATIVE),
        V.Variable("b2", V.PARAMETER, "N.m.s/rad", "Viscous damping of theta2 (N b2 on each joint of section 2)",
                   0.0, **NON_NEGATIVE),
        V.Variable("B_bt", V.PARAMETER, "N.m2.s", "Kelvin-Voigt bending damping of the backbone (B_bt/ds on each "
                   "joint; Till, Aloi & Rucker 2019)", B_BT_DEFAULT, **NON_NEGATIVE),
        V.Variable("theta1_start", V.PARAMETER, "rad", "Initial theta1, spread evenly over section 1's joints "
                   "(added to their start values)", 0.0),
        V.Variable("theta2_start", V.PARAMETER, "rad", "Initial theta2, spread evenly over section 2's joints "
                   "(added to their start values)", 0.0),
        V.Variable("max_step", V.TUNABLE, "s",
                   "Co-simulation: largest ROS2 (L-stable Rosenbrock) sub-step; doStep takes ceil(h/max_step) "
                   "equal sub-steps",
                   default_max_step(segments), **POSITIVE),
        V.Variable("mounting", V.PARAMETER, None, "0 standing (gravity along -z), 1 hanging, 2 horizontal",
                   0, integer=True, min=0, max=2),
    )


UNITS = {**V.UNITS, "N": {"kg": 1, "m": 1, "s": -2}, "kg/m": {"kg": 1, "m": -1}}


def parameter_defaults(segments: int = DEFAULT_SEGMENTS) -> dict[str, float | int]:
    """Name -> default of each physical parameter of the rod (the bench robot's: end-disk inertia,
    Kelvin-Voigt damping), for the callers that fill in what a scenario leaves out."""
    return {v.name: int(v.start or 0) if v.integer else float(v.start or 0.0) for v in variables(segments)
            if v.kind == V.PARAMETER and not v.name.endswith("_start")}
