"""The named layouts of the vectors the compiled loop passes around.

numba compiles an ``IntEnum`` member to the integer it stands for, so ``cp[Param.Tp]`` costs
what ``cp[2]`` costs while every reader (and ruff, and the type checker) sees the name. Each
layout is written out once here; everything else indexes through it.
"""

from __future__ import annotations

from enum import IntEnum


class Law(IntEnum):
    """Control laws; the ablations keep the paper's law and remove one ingredient each."""
    proposed = 0
    no_rl = 1
    const_mu = 2
    no_tube = 3
    computed_torque_pd = 4
    pt_smc = 5
    robust = 6  # the paper's structure with a disturbance observer and an implicit sliding step
    external = 7  # a plug-in law from another package, called through its C function (controller/plugins.py)
    fmu = 8  # a co-simulation FMU as the controller, stepped beside the plant (controller/controller_fmu.py)
    robust_flex = 9  # the robust law for a bench robot: delay predictor, observer of theta alone (controller/robust_flex.py)


class Boundary(IntEnum):
    """The paper's monotone tube, or the exponential funnel of classic PPC."""
    tube = 0
    funnel = 1


class Param(IntEnum):
    """The controller's parameter vector: scenario ``controller.*`` fields, resolved."""
    law = 0
    boundary = 1
    Tp = 2
    sigma = 3
    delta = 4
    mu_max = 5
    mu_const = 6
    gamma_a = 7
    gamma_c = 8
    Gamma_a = 9
    Gamma_c = 10
    rho = 11
    neurons = 12
    s_scale = 13
    q0_1 = 14
    q0_2 = 15
    q_inf = 16
    alpha = 17
    Tc = 18
    lambda_lo = 19
    lambda_hi = 20
    eps_min = 21
    sign_1 = 22
    sign_2 = 23
    funnel_a = 24
    kp = 25
    kd = 26
    smc_lambda = 27
    smc_T = 28
    smc_p = 29
    smc_k = 30
    smc_phi = 31
    L_obs = 32     # robust: disturbance-observer bandwidth [rad/s]
    k_ph = 33      # robust: set-valued part of the sliding step, in physical acceleration [rad/s^2]
    # robust_flex, resolved from the scenario by its bandwidth rule (controller/robust_flex.py)
    flex_delay = 34  # the measurement delay it predicts over [samples]
    flex_lag = 35    # the sensor filter's low-frequency lag 2 zeta_f/omega_f [s] (0: no filter)
    flex_mu = 36     # its gain mu after Tp and cap before it [1/s]
    flex_gamma = 37  # its gain gamma on s [1/s]
    flex_l1 = 38     # its observer's correction gains on theta, omega, d_hat [1, 1/s, 1/s^2]
    flex_l2 = 39
    flex_l3 = 40
    flex_drive = 41  # the tendon drive's time constant T_a it inverts [s] (0: an ideal torque source)
    flex_pair = 42   # the largest torque a tendon pair delivers exactly (robust_flex.pair_capacity) [N.m] (0: no limit)
    flex_lag2 = 43   # the sensor filter's second-order term (4 zeta_f^2 - 1)/omega_f^2 [s^2] (robust_flex.filter_terms)


class Monitor(IntEnum):
    """What a control step reports besides its torques (recorded, and judged by the metrics)."""
    e1 = 0
    e2 = 1
    b_lo1 = 2
    b_hi1 = 3
    b_lo2 = 4
    b_hi2 = 5
    eps1 = 6
    eps2 = 7
    z1 = 8
    z2 = 9
    s1 = 10
    s2 = 11
    mu = 12
    violated1 = 13
    violated2 = 14


class Memory(IntEnum):
    """What a law keeps from one step to the next, as one flat vector.

    Fixed fields come before ``WEIGHTS``; from there the actor weights W_a (neurons x 2, row
    k = neuron, column = joint) and then the critic weights W_c. The robust law's observer keeps
    its estimate and the previous sample (measured state and applied torque); the continuous
    path integrates ``obs`` as the observer's state xi (d_hat = xi + L omega)."""
    obs1 = 0
    obs2 = 1
    theta_prev1 = 2
    theta_prev2 = 3
    omega_prev1 = 4
    omega_prev2 = 5
    u_prev1 = 6
    u_prev2 = 7
    primed = 8     # 1 once a previous sample is stored
    WEIGHTS = 9


class FlexMemory(IntEnum):
    """robust_flex's memory, after the weights (at Memory.WEIGHTS + 4 neurons): its observer's
    estimate of the state at the measured sample, the samples it has taken, the tendon drive's
    torque at this sample (its model of the drive's lag) and the torques applied over the last
    FLEX_MAX_DELAY + 1 periods, newest first (u1, u2 each; on the drive, each period's mean)."""
    theta1 = 0
    theta2 = 1
    omega1 = 2
    omega2 = 3
    dist1 = 4      # the observer's disturbance estimate, an acceleration [rad/s^2]
    dist2 = 5
    samples = 6
    drive1 = 7     # the drive's torque now [N.m]
    drive2 = 8
    U = 9


FLEX_MAX_DELAY = 8
FLEX_MEMORY = FlexMemory.U + 2 * (FLEX_MAX_DELAY + 1)


def memory_size(neurons: int, law: int | None = None) -> int:
    """The memory of a built-in law with ``neurons`` (``law``: its code; robust_flex keeps more)."""
    return Memory.WEIGHTS + 4 * neurons + (FLEX_MEMORY if law == Law.robust_flex else 0)


class ModelParam(IntEnum):
    """The nominal model's parameter vector: the plant FMU's physical parameters, in the order
    of crtube.fmu.variables.PLANT_PARAMETERS (a test holds the two together)."""
    l1 = 0
    l2 = 1
    m1 = 2
    m2 = 3
    E = 4
    I = 5
    J1 = 6
    J2 = 7
    g = 8
    b1 = 9
    b2 = 10
    mounting = 11


class JointSlot(IntEnum):
    """Per-joint slots of the metrics accumulator; joint i's block starts at i * len(JointSlot)."""
    iae = 0
    ise = 1
    itae = 2
    last_out_abs = 3
    last_out_rel = 4
    overshoot = 5
    violation_samples = 6
    violation_depth = 7
    min_margin = 8
    steady_max_abs_e = 9
    final_abs_e = 10
    torque_tv = 11
    torque_step_max = 12
    torque_hf_sq = 13       # sum of squared residuals from the centred moving mean
    torque_window_sum = 14  # sum of the torques in the moving-mean window


JOINT_SLOTS = len(JointSlot)


class GlobalSlot(IntEnum):
    """Slots of the metrics accumulator after both joints' blocks."""
    int_u2 = 2 * JOINT_SLOTS
    int_abs_u = 2 * JOINT_SLOTS + 1
    max_abs_u = 2 * JOINT_SLOTS + 2
    tv_u = 2 * JOINT_SLOTS + 3
    prev_u1 = 2 * JOINT_SLOTS + 4
    prev_u2 = 2 * JOINT_SLOTS + 5
    have_prev = 2 * JOINT_SLOTS + 6
    t_end = 2 * JOINT_SLOTS + 7
    hf_half = 2 * JOINT_SLOTS + 8     # H: the moving mean's window is 2H + 1 control samples
    hf_pushed = 2 * JOINT_SLOTS + 9   # applied torques pushed into the window so far
    hf_count = 2 * JOINT_SLOTS + 10   # residuals summed (samples with a whole window about them)
    first_out = 2 * JOINT_SLOTS + 11  # t of the first sample outside the tube, either joint; -1: none yet


# The fixed slots; the moving-mean window of each joint's torque (2H + 1 values) follows them.
ACCUMULATOR_SIZE = 2 * JOINT_SLOTS + len(GlobalSlot)


class Signal(IntEnum):
    """Leading columns of a run's record; the monitor, the torques and the weights follow."""
    t = 0
    yr1 = 1
    yr2 = 2
    dyr1 = 3
    dyr2 = 4
    theta1 = 5
    theta2 = 6
    omega1 = 7
    omega2 = 8


REC_MONITOR = len(Signal)
FORCE_COLUMNS = ("u1", "u2", "d1", "d2", "F_tip_x", "F_tip_z")
REC_FORCES = REC_MONITOR + len(Monitor)
REC_WEIGHTS = REC_FORCES + len(FORCE_COLUMNS)


def record_columns(neurons: int) -> tuple[str, ...]:
    weights = tuple(f"{name}_{k}_{i}" for name in ("Wa", "Wc") for k in range(neurons) for i in (1, 2))
    return (*Signal.__members__, *Monitor.__members__, *FORCE_COLUMNS, *weights)
