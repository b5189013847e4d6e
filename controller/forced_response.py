"""The sampled loop's steady response to sinusoidal disturbances, and where a law's error
transformation puts it in the tube (docs/analysis.md, "Sinusoidal disturbances").

``analyze`` drives its linear loop with the scenario's sinusoidal torques and tip forces: the
peak error they make, and the factor on their amplitudes at which it reaches the tube's wall."""

from __future__ import annotations

import cmath
import math

import numpy as np
import scipy.optimize

from .engine import N_DISTURBANCES
from .layouts import Law
from .robust_flex import EPS_LINEAR

# The laws that act on the logit z = ln(eps/(1 - eps)) of the error's place in the tube; robust_flex
# continues it by its tangent beyond EPS_LINEAR; the rest act on the error itself.
LOGIT_LAWS = (Law.proposed, Law.no_rl, Law.const_mu, Law.robust)


def sinusoids(dist) -> dict[float, np.ndarray]:
    """The scenario's sinusoidal torques and tip forces (disturbances.Disturbances) as complex
    amplitudes over the plant's disturbance inputs (d1, d2, F_x, F_z), summed per frequency [Hz]:
    components of one frequency add with their phases."""
    out: dict[float, np.ndarray] = {}
    for joint, amplitude, f, phase in dist.sines:
        v = out.setdefault(float(f), np.zeros(N_DISTURBANCES, dtype=complex))
        v[int(joint) - 1] += amplitude * cmath.exp(1j * phase)
    for x, z, amplitude, f, phase in dist.tip_sines:
        v = out.setdefault(float(f), np.zeros(N_DISTURBANCES, dtype=complex))
        v[2:] += amplitude * cmath.exp(1j * phase) * np.array([x, z])
    return out


def peak(a: np.ndarray, gamma_d: np.ndarray, c_theta: np.ndarray, h: float,
         phasors: dict[float, np.ndarray]) -> np.ndarray:
    """Per joint, the sum over frequencies of |theta_i|'s steady amplitude in the loop of one-period
    matrix ``a`` whose first states are the plant's (x' = ... + gamma_d d, theta = c_theta x): the
    peak the sum of sinusoids of different frequencies reaches (their phases drift through every
    alignment)."""
    n = gamma_d.shape[0]
    out = np.zeros(2)
    for f, v in phasors.items():
        z = cmath.exp(2j * math.pi * f * h)
        rhs = np.zeros(a.shape[0], dtype=complex)
        rhs[:n] = gamma_d @ v
        x = np.linalg.solve(z * np.eye(a.shape[0]) - a, rhs)
        out += np.abs(c_theta @ x[:n])
    return out


def _logit_balance(o: float) -> float:
    """z/r of the logit at the offset o from the tube's centre, in tube widths: (1/4 - o^2) ln((1/2 + o)/(1/2 - o))."""
    return (0.25 - o * o) * math.log((0.5 + o) / (0.5 - o))


LOGIT_PEAK = _logit_balance(0.5 - EPS_LINEAR)   # 0.2239 tube widths, at eps = EPS_LINEAR
TANGENT_REACH = LOGIT_PEAK + EPS_LINEAR          # robust_flex's z/r at the wall


def reach(kind: int) -> float:
    """The linear loop's error (in tube widths) at which the law's error reaches the wall."""
    return TANGENT_REACH if kind == Law.robust_flex else LOGIT_PEAK if kind in LOGIT_LAWS else 0.5


def offset(q: float, kind: int) -> float:
    """The offset from the tube's centre (in tube widths) at which the law's transformation balances
    the linear loop's error q (in tube widths): z(e)/r(e) = q, the quasi-static balance of an
    acceleration error (docs/controller.md); inf where the transformation cannot (a logit's z/r
    peaks at LOGIT_PEAK)."""
    if kind not in LOGIT_LAWS and kind != Law.robust_flex:
        return q
    inner = 0.5 - EPS_LINEAR
    if q <= LOGIT_PEAK:
        return scipy.optimize.brentq(lambda o: _logit_balance(o) - q, 0.0, inner, xtol=1e-14) if q > 0 else 0.0
    return inner + (q - LOGIT_PEAK) if kind == Law.robust_flex else math.inf
