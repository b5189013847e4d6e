"""How large a disturbance the paper's law (``proposed``) can oppose after Tp (docs/robustness.md).

After Tp, at rest (μ = δ), the law's restoring acceleration on a joint is δ(δ + γ)·Δb·g(ε) with
g(ε) = ε(1 − ε)·ln(ε/(1 − ε)); it peaks at g* and falls to zero at the tube's wall, so a steady
unmodelled acceleration above g*·δ(δ + γ)·Δb has no equilibrium inside the tube. A sine of angular
frequency ω reaches the error attenuated by δ/|jω + δ|, so the law holds about |jω + δ|/δ more.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from . import nominal, references

# max over eps of eps (1 - eps) ln(eps / (1 - eps)), reached at eps = 0.8240: the largest restoring
# acceleration per unit of mu (mu + gamma) Delta_b that the paper's law produces after Tp
G_STAR = 0.2238


def acceleration(controller: Mapping) -> float:
    """g*·δ(δ + γ)·Δb [rad/s²]: the largest steady unmodelled acceleration of a joint the law
    holds in the tube after Tp, γ = (γ_a + γ_c)/2 and Δb = (λ_lo + λ_hi)·q∞ its final width."""
    delta = float(controller["delta"])
    gamma = (float(controller["gamma_a"]) + float(controller["gamma_c"])) / 2
    width = (float(controller["lambda_lo"]) + float(controller["lambda_hi"])) * float(controller["q_inf"])
    return G_STAR * delta * (delta + gamma) * width


def sine_torque(controller: Mapping, reference: Mapping, model: Mapping, joints: Iterable[int],
                frequency) -> np.ndarray:
    """The largest sine torque amplitude [N·m] on ``joints`` (1, 2) at ``frequency`` [Hz] the law
    holds after Tp: ``acceleration`` through the nominal M at θ = y_r(0), the joint it moves most
    setting the limit, divided by the attenuation δ/|jω + δ| of a sine on the way to the error."""
    yr, _, _ = references.build(dict(reference))(0.0)
    m11, m12, m22, *_ = nominal.terms(nominal.parameter_vector(dict(model)), float(yr[0]), float(yr[1]), 0.0, 0.0)
    unit = np.zeros(2)
    unit[[j - 1 for j in joints]] = 1.0
    per_nm = np.abs(np.linalg.solve(np.array([[m11, m12], [m12, m22]]), unit)).max()   # rad/s² per N·m
    delta = float(controller["delta"])
    w = 2 * np.pi * np.asarray(frequency, dtype=float)
    return acceleration(controller) / per_nm * np.abs(1j * w + delta) / delta
