"""robust_flex: the robust law's tube, sliding surface and actor-critic, made to run on a bench
robot: a delayed, filtered, quantised measurement of theta alone (docs/controller.md).

- An extended state observer (Han 2009; Gao 2003) of each joint's (theta, omega, d), d the
  disturbance acceleration beside the nominal model's, on the measurement's own time line: at
  sample k it measures theta(t_(k - delay)), so it steps under the torque held over that period
  (the matching delayed torque) and corrects with the measured angle. The sensor's analogue
  low-pass enters its output map by its series in the signal's derivatives to the second,
  theta_f = theta - tau omega + tau2 alpha (alpha the model's acceleration plus d): the lag it puts
  on a slow signal and how that lag bends while the robot accelerates.
- A predictor: from that estimate, ``delay`` steps of the nominal model (plus d) under the
  torques applied since, to the present sample.
- The robust law's step on the predicted state, with its own gains mu, gamma from the bandwidth
  rule (``design``) and no set-valued layer (k_ph = 0), so the feedback stays linear near s = 0,
  and the logit continued by its tangent near the walls (``law.transform`` with ``tangent``),
  so that a force too big for the tube leaves it with bounded torque (controller.eps_min unused).
- On a tendon drive (a first-order lag T_a from command to torque), the drive inverted from the
  law's own model of it: mostly (DRIVE_MEAN) the command whose torque averages the law's torque
  over the period, which is what the law's step and its model of the hold assume; and limited to
  what the tendons deliver (``pair_capacity``) and to within a twentieth of it of the drive's
  present torque (``deliverable``), so that model stays true of the drive.

The gains come from ``design`` (Python, when the scenario is resolved), the step from ``control``
(numba), which every loop calls for this law; its memory is layout FlexMemory after the weights.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from . import law, nominal
from .jit import hot, hot_inline, interpreted
from .layouts import FLEX_MAX_DELAY, FlexMemory, Memory, Monitor, Param
from .status import DIVERGENCE_LIMIT

# The bandwidth rule (docs/controller.md, "robust_flex"): the slowest of three limits, each a
# fraction of the rate at which the thing it guards acts.
LAG_FRACTION = 0.3       # omega_c <= LAG_FRACTION / (the loop's lag: h/2 + delay h + the filter's)
SAMPLE_FRACTION = 0.2    # omega_c <= SAMPLE_FRACTION / h: a sampled loop well inside its Nyquist rate
MODE_FACTOR = 6.0        # omega_c <= MODE_FACTOR x the design model's first mode
# A design model with the backbone's mass (model.rho_l > 0) stands for a continuum, whose modes
# beyond the model's first it does not carry (its own second is a Rayleigh-Ritz upper bound, 57 %
# above the damped rod's): the continuum's second mode is taken at CONTINUUM_RATIO x the first
# (a uniform clamped-free beam's (4.694/1.875)^2), and the s-loop's pole mu + gamma = (1 +
# GAMMA_FACTOR) omega_c kept at CONTINUUM_FRACTION of it. The fraction is calibrated on the bench
# rod (docs/robustness.md, "The damped rod"): the one whose cases 1-3 keep the largest smallest margin
# at h = 1e-3 and 1e-4 s; its loop there loses stability at 1.25 times its omega_c
CONTINUUM_RATIO = (4.694091 / 1.875104) ** 2
CONTINUUM_FRACTION = 0.57
OBSERVER_FACTOR = 3.0    # the observer's poles at OBSERVER_FACTOR omega_c (capped at 0.3 / h)
# The tendon drive's command: DRIVE_MEAN of the one whose torque averages the law's over the period
# (what the law's step assumes; alone, it rings at the sample rate, by (beta - kappa)/(1 - kappa) =
# -0.94 per sample at T_a = 5 h), the rest of the one whose torque reaches it at the period's end
# (no ringing, but half a period of lag the step does not see): the ringing falls to -0.70 per sample
DRIVE_MEAN = 0.75
# The inversion's gain, about 1.75 T_a/h, turns a step of the law's torque (at t = 0, at a corner of the
# reference) into a command that many times larger for one sample (88 x at T_a = 50 h, up to a pair's
# whole capacity) and rings after it, at -0.70 per sample. Each command stays within OVERDRIVE x a pair's
# capacity of the torque the drive gives (its torque then moves at most OVERDRIVE pair/T_a per second
# while the pairs' limit does not clip), so such a step is spread over a few samples, while steady
# tracking is inverted whole (on the bench rod the limit acts only about the start and the
# reference's corner, docs/controller.md).
# Calibrated with CONTINUUM_FRACTION on the bench rod (docs/robustness.md):
# 0.2 left case 1 at h = 1e-3 s just outside its tube, 0.05 holds cases 1-3 at both h
OVERDRIVE = 0.05
# The error transformation's logit ends where eps (1 - eps) ln(eps/(1 - eps)) peaks in size (the
# root of (1 - 2 eps) ln(eps/(1 - eps)) + 1 = 0), and continues by its tangent beyond (law.transform)
EPS_LINEAR = 0.17604088548519864
GAMMA_FACTOR = 2.0       # gamma = GAMMA_FACTOR omega_c: the s-loop at 3 omega_c, the z-loop at omega_c


class Design(NamedTuple):
    """The gains the rule gives a scenario, with the limits it chose among."""
    mu: float             # [1/s] the z-loop's rate omega_c (mu after Tp, its cap before)
    gamma: float          # [1/s]
    observer: float       # [rad/s] the observer's (triple) pole
    gains: tuple[float, float, float]  # l1, l2, l3 of the observer's correction
    lag: float            # [s] what the rule counts as the loop's lag
    filter_lag: float     # [s] the sensor filter's part of it, 2 zeta_f/omega_f
    filter_lag2: float    # [s^2] the filter's second-order term (4 zeta_f^2 - 1)/omega_f^2 (``filter_terms``)
    drive_lag: float      # [s] the tendon drive's time constant T_a, which the law inverts (0: none)
    pair: float           # [N.m] the largest torque difference a tendon pair delivers (0: no limit)
    first_mode: float     # [rad/s] the design model's first mode
    limit: str            # which limit set omega_c: "lag", "sampling", "mode", "continuum" or "cap" (controller.mu_max)


def first_mode(mp: np.ndarray) -> float:
    """The design model's lowest natural frequency [rad/s], about the straight robot at rest:
    the square root of the smallest eigenvalue of -df/dtheta (stiffness and gravity over M)."""
    drift = interpreted(nominal.drift)
    eps = 1e-6
    jac = np.empty((2, 2))
    for j in range(2):
        th = np.zeros(2)
        th[j] = eps
        fp = drift(mp, th[0], th[1], 0.0, 0.0)[:2]
        fm = drift(mp, -th[0], -th[1], 0.0, 0.0)[:2]
        jac[:, j] = (np.array(fp) - np.array(fm)) / (2 * eps)
    lam = np.linalg.eigvals(-jac).real
    return float(math.sqrt(max(float(np.min(lam)), 0.0)))


def filter_terms(omega_f: float, zeta_f: float) -> tuple[float, float]:
    """The sensor's low-pass omega_f^2/(s^2 + 2 zeta_f omega_f s + omega_f^2) as 1 - tau s + tau2 s^2
    + O(s^3) on a signal slow beside omega_f: (tau, tau2) = (2 zeta_f/omega_f, (4 zeta_f^2 - 1)/omega_f^2),
    (0, 0) without a filter. At zeta_f^2 = 1/2 (the default) the s^3 term, tau (2/omega_f^2 - tau^2),
    vanishes, so the two terms are the filter to third order."""
    if omega_f <= 0.0:
        return 0.0, 0.0
    return 2.0 * zeta_f / omega_f, (4.0 * zeta_f * zeta_f - 1.0) / (omega_f * omega_f)


def observer_gains(h: float, lag: float, pole: float, lag2: float = 0.0) -> tuple[float, float, float]:
    """(l1, l2, l3) that put the three error eigenvalues of the observer (predict with
    A = [[1, h, h^2/2], [0, 1, h], [0, 0, 1]], correct by L on y = theta - lag omega + lag2 d, the
    filter's terms with d the part of the acceleration the model does not know) at exp(-pole h).
    Its characteristic polynomial is affine in L, so four evaluations fix it."""
    a = np.array([[1.0, h, 0.5 * h * h], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    c = np.array([[1.0, -lag, lag2]])

    def coefficients(gain):
        return np.poly((np.eye(3) - np.asarray(gain).reshape(3, 1) @ c) @ a)[1:]
    base = coefficients(np.zeros(3))
    m = np.column_stack([coefficients(np.eye(3)[j]) - base for j in range(3)])
    target = np.poly([math.exp(-pole * h)] * 3)[1:]
    gain = np.linalg.solve(m, target - base)
    return float(gain[0]), float(gain[1]), float(gain[2])


def pair_capacity(d: float, T_max: float, T0: float) -> float:
    """The largest torque d (T_hi - T_lo) a tendon pair delivers as commanded [N.m]. The drive
    (fmu/c/bench.c, bench_allocate) pulls T0 +- delta/2 for a tension difference delta, or delta and
    0 once T0 - delta/2 would go below zero, each clamped to [0, T_max]: the pair delivers delta
    exactly up to T_max, or with a pretension above T_max/2 only up to 2 (T_max - T0), where the
    tighter tendon reaches T_max while the other still pulls (beyond, half of delta's growth)."""
    return d * min(T_max, 2.0 * (T_max - T0))


def design(h: float, delay: int, filter_lag: float, drive_lag: float, mp: np.ndarray, cap: float = math.inf,
           pair: float = 0.0, filter_lag2: float = 0.0) -> Design:
    """The bandwidth rule: omega_c the smallest of LAG_FRACTION/lag, SAMPLE_FRACTION/h,
    MODE_FACTOR x the design model's first mode, on a design model with the backbone's mass the
    continuum's second mode's limit CONTINUUM_FRACTION CONTINUUM_RATIO first mode/(1 + GAMMA_FACTOR),
    and ``cap`` (controller.mu_max); gamma and the observer in proportion. The lag
    counts the hold (h/2), the delay and the filter's 2 zeta_f/omega_f: the predictor removes the
    delay only as far as the model is right, and the filter only to first order. The tendon drive
    adds nothing: the law inverts it on each period's mean (``control``). ``pair`` (pair_capacity)
    and ``filter_lag2`` (filter_terms) are carried to the step as they are."""
    lag = h * (0.5 + delay) + filter_lag
    mode = first_mode(mp)
    limits = {"lag": LAG_FRACTION / lag, "sampling": SAMPLE_FRACTION / h, "mode": MODE_FACTOR * mode,
              "continuum": CONTINUUM_FRACTION * CONTINUUM_RATIO * mode / (1.0 + GAMMA_FACTOR), "cap": cap}
    if mode <= 0.0:
        del limits["mode"], limits["continuum"]  # a design model without stiffness has no mode to stay below
    elif not mp[nominal.RHO_L] > 0.0:
        del limits["continuum"]  # a lumped design model: the robot it stands for has no modes beyond its two
    which = min(limits, key=lambda k: limits[k])
    wc = limits[which]
    pole = min(OBSERVER_FACTOR * wc, 0.3 / h)
    return Design(wc, GAMMA_FACTOR * wc, pole, observer_gains(h, filter_lag, pole, filter_lag2), lag, filter_lag,
                  filter_lag2, drive_lag, pair, mode, which)


@hot
def _accel(mp, th1, th2, om1, om2, u1, u2, d1, d2):
    a1, a2 = law.predicted_acceleration(mp, th1, th2, om1, om2, u1, u2)
    return a1 + d1, a2 + d2


@hot
def _period(mp, h, p1, p2, w1, w2, u1, u2, d1, d2):
    """The nominal model (plus the disturbance estimate) over one period under the held torque: one
    classical RK4 step, so the model's own fast mode (the stiffness, hundreds of rad/s) is followed
    and not left to the observer's disturbance estimate."""
    k1a, k1b = _accel(mp, p1, p2, w1, w2, u1, u2, d1, d2)
    q = 0.5 * h
    k2a, k2b = _accel(mp, p1 + q * w1, p2 + q * w2, w1 + q * k1a, w2 + q * k1b, u1, u2, d1, d2)
    v2a, v2b = w1 + q * k1a, w2 + q * k1b
    k3a, k3b = _accel(mp, p1 + q * v2a, p2 + q * v2b, w1 + q * k2a, w2 + q * k2b, u1, u2, d1, d2)
    v3a, v3b = w1 + q * k2a, w2 + q * k2b
    v4a, v4b = w1 + h * k3a, w2 + h * k3b
    k4a, k4b = _accel(mp, p1 + h * v3a, p2 + h * v3b, v4a, v4b, u1, u2, d1, d2)
    return (p1 + h / 6.0 * (w1 + 2.0 * v2a + 2.0 * v3a + v4a), p2 + h / 6.0 * (w2 + 2.0 * v2b + 2.0 * v3b + v4b),
            w1 + h / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a), w2 + h / 6.0 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b))


@hot
def _beyond(p1, p2, w1, w2):
    """An estimate past the loop's divergence bound (or not finite): no state to act on, and the
    model stepped on from it soon reaches angles whose M is singular (a division by zero). The law
    then gives no torque, which the loop reports as a divergence."""
    return not (abs(p1) < DIVERGENCE_LIMIT and abs(p2) < DIVERGENCE_LIMIT and abs(w1) < DIVERGENCE_LIMIT
                and abs(w2) < DIVERGENCE_LIMIT)


@hot
def deliverable(c1, c2, g1, g2, pair):
    """The joint commands (c1, c2) limited to what the tendons deliver, the drive's torques being
    (g1, g2): each command within OVERDRIVE x ``pair`` of its joint's torque, and then section 2's
    pair carrying c2, section 1's the difference c1 - c2 (joint 1's torque is both pairs'), each
    at most ``pair`` in size (0: no limit). The drive clamps each pair so; the law, by doing it
    first, keeps its model of the drive true."""
    if pair <= 0.0:
        return c1, c2
    over = OVERDRIVE * pair
    c1 = g1 + min(max(c1 - g1, -over), over)
    c2 = g2 + min(max(c2 - g2, -over), over)
    p1 = min(max(c1 - c2, -pair), pair)
    p2 = min(max(c2, -pair), pair)
    return p1 + p2, p2


@hot
def _gain(cp, t):
    """mu = sigma/(Tp - t) capped at flex_mu, flex_mu after Tp."""
    cap = cp[Param.flex_mu]
    Tp = cp[Param.Tp]
    if t >= Tp:
        return cap, 0.0
    d = Tp - t
    mu = cp[Param.sigma] / d
    if mu >= cap:
        return cap, 0.0
    return mu, cp[Param.sigma] / (d * d)


@hot
def _joint(cp, i, t, e, de, mu, dmu, f, ddyr, mon, h):
    """The robust law's joint (law._joint) with this law's gamma, no set-valued layer and the
    logit continued by its tangent: returns (s, r, the model-based part of the acceleration)."""
    b_lo, _, db_lo, ddb_lo, w, dw, ddw = law.tube_monitor(cp, i, t, e, mon)
    # the logit on [EPS_LINEAR, 1 - EPS_LINEAR] and its tangent beyond (docs/controller.md): where
    # the logit holds, an acceleration error da of the law's model settles the loop at z/r =
    # da/(mu (mu + gamma)), and z/r = eps (1 - eps) w z peaks in size at EPS_LINEAR. A force beyond
    # that peak ran the error to the wall, where a clamped eps gives r ~ 1/(eps_min w) and a torque
    # ~ r de^2 (the run diverged); on the tangent z/r keeps growing with e, so such a force leaves
    # the tube by what the gains let it, and the run says so
    _, z, dz, r, dr, _, dom = law.transform(e, de, b_lo, db_lo, ddb_lo, w, dw, ddw, EPS_LINEAR, True)
    mon[Monitor.z1 + i] = z
    sv = dz + mu * z
    mon[Monitor.s1 + i] = sv
    fb = law.implicit_feedback(sv, r, z, dz, mu, dmu, cp[Param.flex_gamma], 0.0, h)
    v = fb + r * (f - ddyr) + dr * de + dom + dmu * z + mu * dz
    return sv, r, -v / r


@hot_inline
def control(cp, mp, h, t, th, om, yr, dyr, ddyr, mem, phi, rates, mon, learn, u_max):
    """One step of robust_flex, with law.control's arguments and meaning; ``om`` is not read (the
    law forms its rates from theta). Sampled only: h = 0 returns a non-finite pair."""
    if h <= 0.0:
        return math.nan, math.nan
    n = int(cp[Param.neurons])
    base = Memory.WEIGHTS + 4 * n
    U = base + FlexMemory.U
    delay = int(cp[Param.flex_delay])
    lag, lag2 = cp[Param.flex_lag], cp[Param.flex_lag2]
    l1, l2, l3 = cp[Param.flex_l1], cp[Param.flex_l2], cp[Param.flex_l3]
    # the observer, one step on the measurement's time line: under the torque held delay + 1 samples ago
    if mem[base + FlexMemory.samples] > 0.0:
        p1, p2 = mem[base + FlexMemory.theta1], mem[base + FlexMemory.theta2]
        w1, w2 = mem[base + FlexMemory.omega1], mem[base + FlexMemory.omega2]
        d1, d2 = mem[base + FlexMemory.dist1], mem[base + FlexMemory.dist2]
        p1, p2, w1, w2 = _period(mp, h, p1, p2, w1, w2, mem[U + 2 * delay], mem[U + 2 * delay + 1], d1, d2)
        r1, r2 = th[0] - (p1 - lag * w1), th[1] - (p2 - lag * w2)
        if lag2 != 0.0:  # the filter's bend while the robot accelerates, under the same held torque
            x1, x2 = _accel(mp, p1, p2, w1, w2, mem[U + 2 * delay], mem[U + 2 * delay + 1], d1, d2)
            r1, r2 = r1 - lag2 * x1, r2 - lag2 * x2
        p1, p2 = p1 + l1 * r1, p2 + l1 * r2
        w1, w2 = w1 + l2 * r1, w2 + l2 * r2
        d1, d2 = d1 + l3 * r1, d2 + l3 * r2
    else:  # the first sample: at rest where measured, no disturbance known
        p1, p2, w1, w2, d1, d2 = th[0], th[1], 0.0, 0.0, 0.0, 0.0
    if _beyond(p1, p2, w1, w2):
        return math.nan, math.nan
    if learn:
        mem[base + FlexMemory.theta1], mem[base + FlexMemory.theta2] = p1, p2
        mem[base + FlexMemory.omega1], mem[base + FlexMemory.omega2] = w1, w2
        mem[base + FlexMemory.dist1], mem[base + FlexMemory.dist2] = d1, d2
        mem[base + FlexMemory.samples] = min(mem[base + FlexMemory.samples] + 1.0, 1.0 + FLEX_MAX_DELAY)
    # the predictor: from the measured sample to this one under the torques applied since, oldest first
    for j in range(delay - 1, -1, -1):
        p1, p2, w1, w2 = _period(mp, h, p1, p2, w1, w2, mem[U + 2 * j], mem[U + 2 * j + 1], d1, d2)
        if _beyond(p1, p2, w1, w2):
            return math.nan, math.nan
    f1, f2, M11, M12, M22 = nominal.drift(mp, p1, p2, w1, w2)
    # the hold: the torque is held over the period, while the drift moves with the state (the model's
    # fast mode); the law takes the period's mean acceleration, under the last torque, for the present one
    _, _, v1, v2 = _period(mp, h, p1, p2, w1, w2, mem[U], mem[U + 1], d1, d2)
    a1, a2 = _accel(mp, p1, p2, w1, w2, mem[U], mem[U + 1], d1, d2)
    f1 += d1 + (v1 - w1) / h - a1
    f2 += d2 + (v2 - w2) / h - a2
    mu, dmu = _gain(cp, t)
    mon[Monitor.mu] = mu
    s1, r1, a1 = _joint(cp, 0, t, p1 - yr[0], w1 - dyr[0], mu, dmu, f1, ddyr[0], mon, h)
    s2, r2, a2 = _joint(cp, 1, t, p2 - yr[1], w2 - dyr[1], mu, dmu, f2, ddyr[1], mon, h)
    # the tube is judged on the measurement (as for every law), not on the prediction
    law.tube_monitor(cp, 0, t, th[0] - yr[0], mon)
    law.tube_monitor(cp, 1, t, th[1] - yr[1], mon)
    q1, q2 = law.network(cp, h, s1, s2, mu, mem, phi, rates, learn)
    a1 -= q1 / r1
    a2 -= q2 / r2
    u1, u2 = M11 * a1 + M12 * a2, M12 * a1 + M22 * a2
    if not (math.isfinite(u1) and math.isfinite(u2)):
        return u1, u2
    u1, u2 = law.saturated(u1, u2, u_max)
    # what the plant gets over the period: u itself, or on the drive the command between the one whose
    # torque averages u over the period and the one whose torque reaches u at its end (the mean and
    # the drive's model then follow the command as limited to what the tendons deliver)
    c1, c2, m1, m2 = u1, u2, u1, u2
    T_a = cp[Param.flex_drive]
    if T_a > 0.0:
        beta = math.exp(-h / T_a)
        kappa = T_a / h * (1.0 - beta)  # the period mean's weight on the torque it starts from
        g1, g2 = mem[base + FlexMemory.drive1], mem[base + FlexMemory.drive2]
        lm, le = DRIVE_MEAN / (1.0 - kappa), (1.0 - DRIVE_MEAN) / (1.0 - beta)
        c1, c2 = deliverable(lm * (u1 - kappa * g1) + le * (u1 - beta * g1),
                             lm * (u2 - kappa * g2) + le * (u2 - beta * g2), g1, g2, cp[Param.flex_pair])
        c1, c2 = law.saturated(c1, c2, u_max)
        m1, m2 = c1 + (g1 - c1) * kappa, c2 + (g2 - c2) * kappa
        if learn:
            mem[base + FlexMemory.drive1] = c1 + (g1 - c1) * beta
            mem[base + FlexMemory.drive2] = c2 + (g2 - c2) * beta
    if learn:
        for j in range(delay, 0, -1):
            mem[U + 2 * j], mem[U + 2 * j + 1] = mem[U + 2 * j - 2], mem[U + 2 * j - 1]
        mem[U], mem[U + 1] = m1, m2
    return c1, c2
