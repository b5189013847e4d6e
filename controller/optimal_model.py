"""The plant of docs/plant-model.md as CasADi expressions, for the optimal-control problem.

A third writing of the physics (after fmu/c/robot.c and controller/nominal.py), needed because
the NLP solver differentiates the dynamics twice: numbers from a compiled FMU cannot give it
exact Hessians. It follows robot.c term by term, with the same Taylor series for |theta| < 1,
so it is exact at and near theta = 0; tests/test_optimal.py holds it to the FMU's derivatives.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

SERIES_TERMS = 9  # as robot.c: the first term left out is below 3e-18 of the sum for |t| < 1
HANGING, HORIZONTAL = 1, 2


def _coefficients() -> tuple[list[float], ...]:
    """Taylor coefficients in t^2 of alpha, beta/t, alpha'/t and beta' (docs/plant-model.md)."""
    n = range(SERIES_TERMS)
    f = math.factorial
    return ([(-1) ** k / f(2 * k + 2) for k in n], [(-1) ** k / f(2 * k + 3) for k in n],
            [(-1) ** (k + 1) * (2 * k + 2) / f(2 * k + 4) for k in n], [(-1) ** k * (2 * k + 1) / f(2 * k + 3) for k in n])


A, B, DA, DB = _coefficients()


def _poly(c: list[float], x):
    out = c[-1]
    for ck in reversed(c[:-1]):
        out = ck + x * out
    return out


def kernel(ca, t) -> dict[str, Any]:
    """alpha, beta, alpha', beta', p, q, p', q' of angle t (robot.c's RobotKernel), exact through 0.

    Both branches are built and one is selected; the closed forms see an argument kept away from
    0 so that neither they nor their derivatives are ever 0/0 (a NaN would leak through the
    derivative of the selection)."""
    t2 = t * t
    small = ca.fabs(t) < 1.0
    tg = ca.if_else(small, 2.0, t)
    hs, st = ca.sin(0.5 * tg), ca.sin(tg)
    a_c = 2.0 * hs * hs / (tg * tg)
    b_c = (tg - st) / (tg * tg)
    a = ca.if_else(small, _poly(A, t2), a_c)
    b = ca.if_else(small, t * _poly(B, t2), b_c)
    da = ca.if_else(small, t * _poly(DA, t2), (st / tg - 2.0 * a_c) / tg)
    db = ca.if_else(small, _poly(DB, t2), a_c - 2.0 * b_c / tg)
    return {"a": a, "b": b, "da": da, "db": db, "p": 1.0 - a - t * b, "q": b - t * a,
            "dp": -da - b - t * db, "dq": db - a - t * da, "s": ca.sin(t), "c": ca.cos(t)}


def terms(ca, p: Mapping[str, float], th1, th2, om1, om2):
    """(M11, M12, M22), (C1, C2), (K1, K2) of robot.c for parameters ``p`` (plant field names)."""
    l1, l2, m1, m2 = p["l1"], p["l2"], p["m1"], p["m2"]
    k1, k2 = kernel(ca, th1), kernel(ca, th2)
    w = 1.0 - th2 * k2["b"]
    M11 = (m1 + m2) * l1 * l1 * (k1["a"] * k1["a"] + k1["b"] * k1["b"]) \
        + 2.0 * m2 * (l2 * l2 * k2["a"] + l1 * l2 * (w * k1["a"] - th2 * k2["a"] * k1["b"])) + p["J1"] + p["J2"]
    M12 = m2 * (l2 * l2 * k2["a"] + l1 * l2 * (k1["a"] * k2["p"] + k1["b"] * k2["q"])) + p["J2"]
    M22 = m2 * l2 * l2 * (k2["a"] * k2["a"] + k2["b"] * k2["b"]) + p["J2"]
    dM11_1 = 2.0 * (m1 + m2) * l1 * l1 * (k1["a"] * k1["da"] + k1["b"] * k1["db"]) \
        + 2.0 * m2 * l1 * l2 * (w * k1["da"] - th2 * k2["a"] * k1["db"])
    dM11_2 = 2.0 * m2 * (l2 * l2 * k2["da"] + l1 * l2 * (-(k2["b"] + th2 * k2["db"]) * k1["a"]
                                                         - (k2["a"] + th2 * k2["da"]) * k1["b"]))
    dM12_1 = m2 * l1 * l2 * (k1["da"] * k2["p"] + k1["db"] * k2["q"])
    dM12_2 = m2 * (l2 * l2 * k2["da"] + l1 * l2 * (k1["a"] * k2["dp"] + k1["b"] * k2["dq"]))
    dM22_2 = 2.0 * m2 * l2 * l2 * (k2["a"] * k2["da"] + k2["b"] * k2["db"])
    C1 = 0.5 * dM11_1 * om1 * om1 + dM11_2 * om1 * om2 + dM12_2 * om2 * om2
    C2 = (dM12_1 - 0.5 * dM11_2) * om1 * om1 + 0.5 * dM22_2 * om2 * om2
    u = th2 * k2["a"]
    s1, c1 = k1["s"], k1["c"]
    if int(p["mounting"]) == HORIZONTAL:
        G1 = l1 * (m1 + m2) * k1["p"] + m2 * l2 * (-s1 * u + c1 * w)
        G2 = l2 * m2 * (c1 * k2["p"] + s1 * k2["q"])
    else:
        sg = -1.0 if int(p["mounting"]) == HANGING else 1.0
        G1 = sg * (l1 * (m1 + m2) * k1["q"] - m2 * l2 * (c1 * u + s1 * w))
        G2 = sg * (l2 * m2 * (-s1 * k2["p"] + c1 * k2["q"]))
    EI = p["E"] * p["I"]
    K1 = EI / l1 * th1 + p["g"] * G1
    K2 = EI / l2 * th2 + p["g"] * G2
    return (M11, M12, M22), (C1, C2), (K1, K2)


def acceleration(ca, p: Mapping[str, float], x, tau):
    """theta'' = M^-1 (tau - C - K - D omega) at state x = (theta1, theta2, omega1, omega2)."""
    (M11, M12, M22), (C1, C2), (K1, K2) = terms(ca, p, x[0], x[1], x[2], x[3])
    r1 = tau[0] - C1 - K1 - p["b1"] * x[2]
    r2 = tau[1] - C2 - K2 - p["b2"] * x[3]
    det = M11 * M22 - M12 * M12
    return ca.vertcat((M22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det)


def state_rate(ca, p: Mapping[str, float], x, tau):
    """dx/dt of x = (theta, omega) under torque tau."""
    return ca.vertcat(x[2], x[3], acceleration(ca, p, x, tau))

