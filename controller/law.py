"""The control laws: the paper's tube + prescribed-time sliding surface + actor-critic, its
ablations and two baselines, all behind one numba-compiled step function.

Every law reads the same parameter vector (layout ``PARAMS``) and writes the same monitor
vector (layout ``MONITOR``), so the fast loop, the plain fmpy loop, the continuous reference
and the controller FMU all call this one implementation. Equations: docs/controller.md.
"""

from __future__ import annotations

import math

from . import nominal
from .jit import hot, hot_inline
from .layouts import Boundary, Law, Memory, Monitor, Param

# the built-in laws, by their scenario names (not a plug-in law's or a controller FMU's code)
LAWS = {law.name: law for law in Law if law not in (Law.external, Law.fmu)}
BOUNDARIES = {b.name: b for b in Boundary}
PARAMS = tuple(Param.__members__)
MONITOR = tuple(Monitor.__members__)
MAX_NEURONS = 64


@hot
def csch_coth(x):
    """csch x and coth x through exp(-x): no overflow, and both fall smoothly to (0, 1)."""
    w = math.exp(-x)
    w2 = w * w
    return 2.0 * w / (1.0 - w2), (1.0 + w2) / (1.0 - w2)


# A master that keeps its time as a running sum (OMSimulator: t += h) reaches k h a few ulps off,
# on either side, and the law's instants sit on crtube's grid (Tp; the gain's cap at
# Tp - sigma/mu_max, 0.249 s at 1 kHz): a controller FMU evaluates the law and the reference at
# k h when the master's time is within this fraction of h of it, as crtube's own loop does.
GRID_TOL = 1e-3


@hot
def on_grid(t, h):
    """The sample instant k h nearest t when t is within GRID_TOL h of it, else t (h > 0)."""
    k = math.floor(t / h + 0.5)
    tk = k * h
    return tk if abs(t - tk) <= GRID_TOL * h else t


@hot
def tube_q(t, q0, q_inf, alpha, Tc):
    """q, dq/dt, d2q/dt2 of the monotone tube q = csch(q0 + alpha t/(Tc - t)) + q_inf."""
    if t >= Tc:
        return q_inf, 0.0, 0.0
    d = Tc - t
    Pv = q0 + alpha * t / d
    if Pv > 700.0:  # csch underflows; its products with the growing P-dot are 0 as well
        return q_inf, 0.0, 0.0
    dP = alpha * Tc / (d * d)
    ddP = 2.0 * alpha * Tc / (d * d * d)
    cs, ct = csch_coth(Pv)
    return cs + q_inf, -cs * ct * dP, cs * (ct * ct + cs * cs) * dP * dP - cs * ct * ddP


@hot
def funnel_q(t, rho0, rho_inf, a):
    """rho, its derivatives, of the exponential funnel (rho0 - rho_inf) exp(-a t) + rho_inf."""
    x = (rho0 - rho_inf) * math.exp(-a * t)
    return x + rho_inf, -a * x, a * a * x


@hot_inline
def bounds(cp, i, t):
    """b_lo, b_hi and (d/dt, d2/dt2) of b_lo and of the width for joint i (0 or 1)."""
    lo, hi = cp[Param.lambda_lo], cp[Param.lambda_hi]
    sg = cp[Param.sign_1 + i]
    q0 = cp[Param.q0_1 + i]
    if int(cp[Param.boundary]) == Boundary.funnel:
        q, dq, ddq = funnel_q(t, q0, cp[Param.q_inf], cp[Param.funnel_a])
        shift, dshift, ddshift = 0.0, 0.0, 0.0  # symmetric about 0: overshoot is admissible
    else:
        q, dq, ddq = tube_q(t, q0, cp[Param.q_inf], cp[Param.alpha], cp[Param.Tc])
        shift, dshift, ddshift = sg * (q - cp[Param.q_inf]), sg * dq, sg * ddq
    b_lo = shift - lo * q
    width = (lo + hi) * q
    return b_lo, b_lo + width, dshift - lo * dq, ddshift - lo * ddq, width, (lo + hi) * dq, (lo + hi) * ddq


@hot
def transform(e, de, b_lo, db_lo, ddb_lo, w, dw, ddw, eps_min, tangent=False):
    """Error transformation: eps (raw), z, dz/dt, r, dr/dt, omega, d omega/dt.

    The logit z = ln(eps/(1 - eps)) on [eps_min, 1 - eps_min]. Beyond, eps is clamped so z stays
    finite (the caller counts the raw eps outside (0, 1) as a tube violation), or with ``tangent``
    the logit is continued by its tangent there (robust_flex: z and r continuous, r constant)."""
    eps_raw = (e - b_lo) / w
    beyond = tangent and not eps_min <= eps_raw <= 1.0 - eps_min
    if beyond:
        edge = eps_min if eps_raw < eps_min else 1.0 - eps_min
        slope = 1.0 / (eps_min * (1.0 - eps_min))  # dz/d eps at the edge, and beyond it
        eps = eps_raw
        z = math.log(edge / (1.0 - edge)) + slope * (eps - edge)
        r = slope / w
    else:
        eps = min(max(eps_raw, eps_min), 1.0 - eps_min)
        z = math.log(eps / (1.0 - eps))
        r = 1.0 / (eps * (1.0 - eps) * w)
    om = -r * (db_lo + eps * dw)
    dz = r * de + om
    deps = (de - db_lo - eps * dw) / w
    if beyond:
        dr = -r * dw / w
    else:
        dr = -r * r * (deps * (1.0 - 2.0 * eps) * w + eps * (1.0 - eps) * dw)
    dom = -dr * (db_lo + eps * dw) - r * (ddb_lo + deps * dw + eps * ddw)
    return eps_raw, z, dz, r, dr, om, dom


@hot
def gain(cp, t):
    """Prescribed-time gain mu and d mu/dt: sigma/(Tp - t) capped at mu_max, delta after Tp."""
    if int(cp[Param.law]) == Law.const_mu:
        return cp[Param.mu_const], 0.0
    Tp = cp[Param.Tp]
    if t >= Tp:
        return cp[Param.delta], 0.0
    d = Tp - t
    mu = cp[Param.sigma] / d
    if mu >= cp[Param.mu_max]:
        return cp[Param.mu_max], 0.0
    return mu, cp[Param.sigma] / (d * d)


@hot
def rbf(cp, s1, s2, phi):
    """phi_k = exp(-|s - m_k|^2 / rho^2), centres m_k = c_k (1, 1), c_k evenly in [-1, 1]."""
    n = int(cp[Param.neurons])
    k2 = cp[Param.s_scale]
    x1, x2 = s1 * k2, s2 * k2
    rho2 = cp[Param.rho] ** 2
    # every exponent first, then the exps: the divisions behind the exponents then overlap
    # instead of each waiting for the previous neuron's exp call
    for k in range(n):
        c = -1.0 + 2.0 * k / (n - 1) if n > 1 else 0.0
        phi[k] = -((x1 - c) ** 2 + (x2 - c) ** 2) / rho2
    for k in range(n):
        phi[k] = math.exp(phi[k])


@hot
def _smc_reaching(cp, sv):
    """Predefined-time reaching law (Sanchez-Torres et al. 2018 class), tanh-smoothed sign."""
    p, T, k, phi = cp[Param.smc_p], cp[Param.smc_T], cp[Param.smc_k], cp[Param.smc_phi]
    a = abs(sv)
    return -(1.0 / (p * T)) * math.exp(a ** p) * a ** (1.0 - p) * math.tanh(sv / phi) - k * sv


SLIDING_LAYER = 1e-6  # [s]: the continuous path's stand-in for Sgn(0) (see implicit_feedback)


@hot
def implicit_feedback(sv, r, z, dz, mu, dmu, gamma, k_ph, h):
    """The robust law's sliding feedback phi(s) = Sgn(s) max((mu + gamma)|s|, K), K = r k_ph: the
    paper's linear feedback far from s = 0 and a set-valued one of physical size k_ph near it.

    Sampled (h > 0): the s-loop ds/dt = -phi(s) stepped by backward Euler over the hold
    (Acary & Brogliato 2010) from the hold-aware prediction s0, so the set-valued part never
    chatters: within h K of 0, s is taken to 0 exactly. Continuous (h = 0): phi itself, Sgn(0)
    resolved by a boundary layer |s| < K SLIDING_LAYER (a gain of 1/SLIDING_LAYER there), which a
    stiff integrator follows to the sliding motion."""
    g = mu + gamma
    K = r * k_ph
    if h == 0.0:
        a = abs(sv)
        return (1.0 if sv >= 0.0 else -1.0) * max(g * a, min(a / SLIDING_LAYER, K))
    hp = h * (1.0 + 0.5 * mu * h)  # the hold-aware prediction horizon
    s0 = sv - 0.5 * mu * h * h * (dmu * z + mu * dz)
    a0 = abs(s0)
    if a0 <= hp * K:
        return s0 / hp
    # the step's end s1 solves s1 + hp phi(s1) = s0, in the regime phi's size says
    a1 = a0 / (1.0 + hp * g)
    if g * a1 < K:
        a1 = a0 - hp * K
    return (a0 - a1) / hp * (1.0 if s0 > 0.0 else -1.0)


@hot_inline
def tube_monitor(cp, i, t, e, mon):
    """The tube of joint i at t and where the error e sits in it, into ``mon`` (e, b_lo, b_hi, eps,
    violated): what the metrics judge, for every law. Returns bounds()'s values."""
    b_lo, b_hi, db_lo, ddb_lo, w, dw, ddw = bounds(cp, i, t)
    eps_raw = (e - b_lo) / w
    mon[Monitor.e1 + i] = e
    mon[Monitor.b_lo1 + 2 * i] = b_lo
    mon[Monitor.b_hi1 + 2 * i] = b_hi
    mon[Monitor.eps1 + i] = eps_raw
    mon[Monitor.violated1 + i] = 0.0 if 0.0 < eps_raw < 1.0 else 1.0
    return b_lo, b_hi, db_lo, ddb_lo, w, dw, ddw


@hot_inline
def _joint(cp, i, t, law, e, de, mu, dmu, f, ddyr, mon, h):
    """Boundary, transformation and sliding variable of joint i: returns (s, r, v/r), where v/r
    is the model-based part of the law without the RL term."""
    b_lo, _, db_lo, ddb_lo, w, dw, ddw = tube_monitor(cp, i, t, e, mon)
    if law == Law.no_tube:
        z, dz, r, dr, dom = e, de, 1.0, 0.0, 0.0
    else:
        _, z, dz, r, dr, _, dom = transform(e, de, b_lo, db_lo, ddb_lo, w, dw, ddw, cp[Param.eps_min])
    mon[Monitor.z1 + i] = z
    if law == Law.computed_torque_pd:
        sv = de + cp[Param.kp] / cp[Param.kd] * e
        mon[Monitor.s1 + i] = sv
        return sv, 1.0, ddyr - cp[Param.kd] * de - cp[Param.kp] * e - f
    if law == Law.pt_smc:
        sv = de + cp[Param.smc_lambda] * e
        mon[Monitor.s1 + i] = sv
        return sv, 1.0, _smc_reaching(cp, sv) - f + ddyr - cp[Param.smc_lambda] * de
    sv = dz + mu * z
    mon[Monitor.s1 + i] = sv
    gamma = 0.5 * (cp[Param.gamma_a] + cp[Param.gamma_c])
    if law == Law.robust:
        fb = implicit_feedback(sv, r, z, dz, mu, dmu, gamma, cp[Param.k_ph], h)
    else:
        fb = (mu + gamma) * sv
    v = fb + r * (f - ddyr) + dr * de + dom + dmu * z + mu * dz
    return sv, r, -v / r


@hot
def weight_rates(cp, s1, s2, mu, phi, mem, rates):
    """dW_c/dt = -Gamma_c (Phi s' + mu W_c), dW_a/dt = -Gamma_a mu (W_a - W_c) (Eqs. 61, 68),
    into ``rates`` laid out like the weights in ``mem`` (W_a block, then W_c block)."""
    Ga, Gc = cp[Param.Gamma_a], cp[Param.Gamma_c]
    n = int(cp[Param.neurons])
    w = Memory.WEIGHTS
    for k in range(n):
        for i in range(2):
            si = s1 if i == 0 else s2
            a, c = w + 2 * k + i, w + 2 * n + 2 * k + i
            rates[c - w] = -Gc * (phi[k] * si + mu * mem[c])
            rates[a - w] = -Ga * mu * (mem[a] - mem[c])


@hot
def predicted_acceleration(mp, th1, th2, om1, om2, u1, u2):
    """The nominal model's acceleration M^-1 (u - n) at a state under the torque u."""
    f1, f2, M11, M12, M22 = nominal.drift(mp, th1, th2, om1, om2)
    det = M11 * M22 - M12 * M12
    return f1 + (M22 * u1 - M12 * u2) / det, f2 + (M11 * u2 - M12 * u1) / det


@hot
def _observe(cp, mp, h, th, om, mem):
    """The sampled disturbance observer (Chen et al. 2000 class): the one-step difference of the
    measured omega less the nominal acceleration under the torque held over that step, through
    a first-order filter of bandwidth L. Returns d_hat (an acceleration, per joint)."""
    if mem[Memory.primed] > 0.0:
        beta = 1.0 - math.exp(-cp[Param.L_obs] * h)
        a1, a2 = predicted_acceleration(mp, mem[Memory.theta_prev1], mem[Memory.theta_prev2],
                                        mem[Memory.omega_prev1], mem[Memory.omega_prev2],
                                        mem[Memory.u_prev1], mem[Memory.u_prev2])
        mem[Memory.obs1] += beta * ((om[0] - mem[Memory.omega_prev1]) / h - a1 - mem[Memory.obs1])
        mem[Memory.obs2] += beta * ((om[1] - mem[Memory.omega_prev2]) / h - a2 - mem[Memory.obs2])
    mem[Memory.theta_prev1], mem[Memory.theta_prev2] = th[0], th[1]
    mem[Memory.omega_prev1], mem[Memory.omega_prev2] = om[0], om[1]
    mem[Memory.primed] = 1.0
    return mem[Memory.obs1], mem[Memory.obs2]


@hot
def observer_rates(cp, mp, th, om, u1, u2, mem):
    """Continuous form of the observer: d_hat = xi + L omega, dxi/dt = -L xi - L (L omega + a_pred)."""
    L = cp[Param.L_obs]
    a1, a2 = predicted_acceleration(mp, th[0], th[1], om[0], om[1], u1, u2)
    return (-L * mem[Memory.obs1] - L * (L * om[0] + a1), -L * mem[Memory.obs2] - L * (L * om[1] + a2))


@hot_inline
def network(cp, h, s1, s2, mu, mem, phi, rates, learn):
    """The actor's output per joint at (s1, s2); with ``learn`` the weights then take their step."""
    n = int(cp[Param.neurons])
    rbf(cp, s1, s2, phi)
    w = Memory.WEIGHTS
    w1 = 0.0
    w2 = 0.0
    for k in range(n):
        w1 += mem[w + 2 * k] * phi[k]
        w2 += mem[w + 2 * k + 1] * phi[k]
    if learn:
        weight_rates(cp, s1, s2, mu, phi, mem, rates)
        for j in range(4 * n):
            mem[w + j] += h * rates[j]
    return w1, w2


@hot
def saturated(u1, u2, u_max):
    """The torques clipped to |u_i| <= u_max, the actuator limit every law is held to."""
    return min(max(u1, -u_max), u_max), min(max(u2, -u_max), u_max)


@hot_inline
def control(cp, mp, h, t, th, om, yr, dyr, ddyr, mem, phi, rates, mon, learn, u_max):
    """One control step: returns the applied torques (u1, u2), saturated at ``u_max``, or a
    non-finite pair that must not reach the plant; fills ``mon`` and ``phi``. With ``learn``
    (a sampled step of length h) the law's memory takes its step: the actor and critic weights
    one forward-Euler step (``rates`` is scratch for their rates), the robust law's observer
    one sample. With ``learn`` false the memory is read, never written: h = 0 is the continuous
    path (the robust law's observer in its xi form, the sliding step in its limit), h > 0 a look
    at the sampled law.

    Every law computes a desired acceleration-like vector a and applies u = M(theta) a with the
    nominal M; for the paper's law a = -diag(1/r) v (docs/controller.md)."""
    f1, f2, M11, M12, M22 = nominal.drift(mp, th[0], th[1], om[0], om[1])
    law = int(cp[Param.law])
    if law == Law.robust:
        # the observer's estimate joins the nominal drift: f_e = f + d_hat
        if learn:
            d1, d2 = _observe(cp, mp, h, th, om, mem)
        elif h == 0.0:  # the continuous form: obs holds xi
            L = cp[Param.L_obs]
            d1, d2 = mem[Memory.obs1] + L * om[0], mem[Memory.obs2] + L * om[1]
        else:
            d1, d2 = mem[Memory.obs1], mem[Memory.obs2]
        f1 += d1
        f2 += d2
    mu, dmu = gain(cp, t)
    mon[Monitor.mu] = mu
    s1, r1, a1 = _joint(cp, 0, t, law, th[0] - yr[0], om[0] - dyr[0], mu, dmu, f1, ddyr[0], mon, h)
    s2, r2, a2 = _joint(cp, 1, t, law, th[1] - yr[1], om[1] - dyr[1], mu, dmu, f2, ddyr[1], mon, h)
    if law == Law.proposed or law == Law.const_mu or law == Law.no_tube or law == Law.robust:
        w1, w2 = network(cp, h, s1, s2, mu, mem, phi, rates, learn)
        a1 -= w1 / r1
        a2 -= w2 / r2
    u1, u2 = M11 * a1 + M12 * a2, M12 * a1 + M22 * a2
    if not (math.isfinite(u1) and math.isfinite(u2)):
        return u1, u2
    u1, u2 = saturated(u1, u2, u_max)
    if law == Law.robust and learn:
        mem[Memory.u_prev1], mem[Memory.u_prev2] = u1, u2
    return u1, u2
