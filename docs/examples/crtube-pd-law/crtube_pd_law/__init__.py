"""A PD law with gravity and stiffness compensation, as a crtube plug-in law.

    u = K(theta) + kp (y_r - theta) + kd (dy_r - omega)

K(theta) is the nominal model's stiffness and gravity vector (docs/plant-model.md), computed
here from the scenario's nominal model (``model``, layout crtube.controller.layouts.ModelParam),
so a mismatch study's model error reaches the law as it reaches the built-in ones.

``PDGravity`` brings its step as a numba cfunc: crtube's compiled loop calls it at compiled
speed. ``PDGravityPython`` is the same law without the cfunc, which crtube runs on its slow
Python path; it is registered too, so the two paths can be compared.
"""

from __future__ import annotations

import math
from typing import ClassVar

from crtube.controller.layouts import ModelParam
from crtube.controller.plugins import STEP_SIGNATURE, PluginLaw
from numba import carray, cfunc, njit

SERIES_BELOW = 1e-2  # |t| under which the kernels are taken from their series (no 0/0 at t = 0)
KP, KD = 0, 1        # the law's parameter vector, in the order of PDGravity.parameters
MEAS, REF, PARAMS, MODEL, TORQUES = 4, 6, 2, len(ModelParam), 2  # lengths of what step() is given
STANDING, HANGING = 0, 1  # model mounting: 0 standing, 1 hanging, 2 horizontal


@njit(cache=True)
def _kernels(t):
    """(1 - cos t)/t^2 and (t - sin t)/t^2; the series' next terms are below 1e-16 where used."""
    if abs(t) < SERIES_BELOW:
        t2 = t * t
        return 0.5 - t2 / 24.0 + t2 * t2 / 720.0, t * (1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0)
    h = math.sin(0.5 * t)
    return 2.0 * h * h / (t * t), (t - math.sin(t)) / (t * t)


@njit(cache=True)
def stiffness_gravity(p, th1, th2):
    """K(theta) = (E I / l_i) theta_i + g G_i(theta) of the nominal model ``p``."""
    l1, l2, m1, m2 = p[ModelParam.l1], p[ModelParam.l2], p[ModelParam.m1], p[ModelParam.m2]
    a1, b1 = _kernels(th1)
    a2, b2 = _kernels(th2)
    p1, q1 = 1.0 - a1 - th1 * b1, b1 - th1 * a1
    p2, q2 = 1.0 - a2 - th2 * b2, b2 - th2 * a2
    s1, c1 = math.sin(th1), math.cos(th1)
    w2, u2 = 1.0 - th2 * b2, th2 * a2
    mounting = int(p[ModelParam.mounting])
    if mounting == STANDING or mounting == HANGING:
        sg = 1.0 if mounting == STANDING else -1.0
        G1 = sg * (l1 * (m1 + m2) * q1 - m2 * l2 * (c1 * u2 + s1 * w2))
        G2 = sg * l2 * m2 * (-s1 * p2 + c1 * q2)
    else:  # horizontal
        G1 = l1 * (m1 + m2) * p1 + m2 * l2 * (-s1 * u2 + c1 * w2)
        G2 = l2 * m2 * (c1 * p2 + s1 * q2)
    EI, g = p[ModelParam.E] * p[ModelParam.I], p[ModelParam.g]
    return EI / l1 * th1 + g * G1, EI / l2 * th2 + g * G2


@cfunc(STEP_SIGNATURE, cache=True)
def step(t, h, meas, ref, params, model, state, u):
    """The law's step in crtube's C signature (crtube.controller.plugins.STEP_SIGNATURE)."""
    m, r, k = carray(meas, MEAS), carray(ref, REF), carray(params, PARAMS)
    mp, out = carray(model, MODEL), carray(u, TORQUES)
    K1, K2 = stiffness_gravity(mp, m[0], m[1])
    out[0] = K1 + k[KP] * (r[0] - m[0]) + k[KD] * (r[2] - m[2])
    out[1] = K2 + k[KP] * (r[1] - m[1]) + k[KD] * (r[3] - m[3])
    return 0


class PDGravity(PluginLaw):
    """PD with gravity and stiffness compensation: the compiled path (step_cfunc)."""

    version = "1.0"
    parameters: ClassVar = {"kp": 50.0, "kd": 0.5}  # [N.m/rad], [N.m.s/rad], the same on both joints
    state_size = 0                         # a PD law remembers nothing
    step_cfunc = step


class PDGravityPython(PDGravity):
    """The same law in Python, without a cfunc: crtube runs it on the slow path."""

    step_cfunc = None

    def step(self, t, theta, omega, yr, dyr, ddyr, h, learn=True):
        kp, kd = self.params[KP], self.params[KD]
        K1, K2 = stiffness_gravity(self.model, theta[0], theta[1])
        return K1 + kp * (yr[0] - theta[0]) + kd * (dyr[0] - omega[0]), \
            K2 + kp * (yr[1] - theta[1]) + kd * (dyr[1] - omega[1])
