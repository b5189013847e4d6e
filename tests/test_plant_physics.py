"""The plant FMU against an independent derivation and against physics it must obey.

The reference is derived here by sympy from the paper's kinematics and the energies alone
(Lagrange's equations), with the raw (1 - cos t)/t and sin t / t forms, not the alpha/beta
kernels of the C code, and evaluated in mpmath at 150 digits. At theta_i = 0 exactly, where
those forms are 0/0, the reference is the symmetric limit (f(d) + f(-d))/2 at d = 1e-30,
which is f(0) + O(d^2) for these analytic functions.
"""

from __future__ import annotations

import ctypes
import functools

import mpmath
import numpy as np
import pytest
import sympy as sp
from crtube.fmu import variables as V
from scipy.integrate import solve_ivp

PARAM_NAMES = ("l1", "l2", "m1", "m2", "E", "I", "J1", "J2", "g", "b1", "b2")
DEFAULTS = {v.name: v.start for v in V.VARIABLES if v.kind == V.PARAMETER}
EXACT_ZERO_OFFSET = mpmath.mpf("1e-30")
mpmath.mp.dps = 150


@functools.cache
def reference(mounting: int):
    """(M, C, K, J) as mpmath functions of (th1, th2, om1, om2, *PARAM_NAMES), from kinematics and
    energies; J = d(x_tip, z_tip)/d(th), through which a tip force does its virtual work."""
    t1, t2, w1, w2 = sp.symbols("t1 t2 w1 w2", real=True)
    l1, l2, m1, m2, E, I, J1, J2, g, _b1, _b2 = sp.symbols(" ".join(PARAM_NAMES), real=True)  # damping: not in M, C, K

    def local_tip(l, t):
        return sp.Matrix([l * (1 - sp.cos(t)) / t, l * sp.sin(t) / t])

    R = sp.Matrix([[sp.cos(t1), sp.sin(t1)], [-sp.sin(t1), sp.cos(t1)]])
    P1 = local_tip(l1, t1)
    P2 = P1 + R * local_tip(l2, t2)
    q, qd = sp.Matrix([t1, t2]), sp.Matrix([w1, w2])
    V1, V2 = P1.jacobian(q) * qd, P2.jacobian(q) * qd
    T = (m1 * V1.dot(V1) + m2 * V2.dot(V2) + J1 * w1**2 + J2 * (w1 + w2) ** 2) / 2
    up = {0: (0, 1), 1: (0, -1), 2: (1, 0)}[mounting]  # standing: gravity -z; hanging: +z; horizontal: -x
    n = sp.Matrix(up)
    U = g * (m1 * n.dot(P1) + m2 * n.dot(P2)) + E * I / 2 * (t1**2 / l1 + t2**2 / l2)
    M = sp.hessian(T, qd)
    p = M * qd  # dT/dqd, as T is quadratic in qd
    C = p.jacobian(q) * qd - sp.Matrix([sp.diff(T, x) for x in q])
    K = sp.Matrix([sp.diff(U, x) for x in q])
    args = (t1, t2, w1, w2, *sp.symbols(" ".join(PARAM_NAMES), real=True))
    return sp.lambdify(args, (M, C, K, P2.jacobian(q)), modules="mpmath")


def reference_terms(mounting, th, om, params):
    """M, C, K, J at a state; at an exact zero angle, the symmetric limit described above."""
    f = reference(mounting)
    ps = [mpmath.mpf(params[k]) for k in PARAM_NAMES]
    shifts = [[mpmath.mpf(0)] if th[i] != 0 else [EXACT_ZERO_OFFSET, -EXACT_ZERO_OFFSET] for i in range(2)]
    terms = []
    for d1 in shifts[0]:
        for d2 in shifts[1]:
            M, C, K, J = f(mpmath.mpf(th[0]) + d1, mpmath.mpf(th[1]) + d2, mpmath.mpf(om[0]), mpmath.mpf(om[1]), *ps)
            terms.append((mpmath.matrix(M), mpmath.matrix(C), mpmath.matrix(K), mpmath.matrix(J)))
    n = len(terms)
    return tuple(sum((t[j] for t in terms[1:]), terms[0][j]) / n for j in range(4))


def reference_acceleration(mounting, th, om, F, params, tip=(0.0, 0.0)):
    M, C, K, J = reference_terms(mounting, th, om, params)
    D = mpmath.matrix([[params["b1"] * om[0]], [params["b2"] * om[1]]])
    acc = mpmath.lu_solve(M, mpmath.matrix(F) + J.T * mpmath.matrix(tip) - C - K - D)
    to_np = lambda m: np.array(m.tolist(), dtype=float).reshape(m.rows, m.cols)
    return to_np(acc).ravel(), to_np(M), to_np(C).ravel(), to_np(K).ravel()


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def fmu_acceleration(fmu, vr, th, om, F, tip=(0.0, 0.0)):
    fmu.setReal([vr["tau1"], vr["tau2"], vr["F_tip_x"], vr["F_tip_z"]], [*F, *tip])
    x, dx = np.array([*th, *om], dtype=float), np.zeros(4)
    fmu.setContinuousStates(_ptr(x), 4)
    fmu.getDerivatives(_ptr(dx), 4)
    return dx[2:]


PARAMETER_SETS = {
    "paper": (dict(DEFAULTS), 0),
    "unequal-J-b-hanging": ({**DEFAULTS, "l1": 0.25, "l2": 0.35, "m1": 0.02, "m2": 0.015, "J1": 3.06e-7,
                             "J2": 1.5e-7, "b1": 0.01, "b2": 0.02}, 1),
    "horizontal": ({**DEFAULTS, "l1": 0.31, "l2": 0.27, "J2": 3.06e-7, "b1": 0.005}, 2),
}


def _states(rng):
    special = [(0.0, 0.0), (0.0, 0.7), (-1.1, 0.0), (1e-9, -1e-9), (-1e-9, 2.5), (0.3, 1e-9), (1e-9, 0.0)]
    random = [tuple(rng.uniform(-np.pi, np.pi, 2)) for _ in range(6)]
    return special + random


@pytest.mark.parametrize("case", sorted(PARAMETER_SETS))
def test_accelerations_match_independent_derivation(case, plant, vr):
    params, mounting = PARAMETER_SETS[case]
    fmu = plant("ModelExchange", {**params, "mounting": mounting})
    rng = np.random.default_rng(20251)
    worst = 0.0
    for th in _states(rng):
        om = tuple(rng.uniform(-20, 20, 2))
        F = tuple(rng.uniform(-5, 5, 2))
        tip = tuple(rng.uniform(-1, 1, 2))  # tissue contact forces are 0.1-1 N
        ref, M, C, K = reference_acceleration(mounting, th, om, F, params, tip)
        got = fmu_acceleration(fmu, vr, th, om, F, tip)
        lever = params["l1"] + params["l2"]  # |J| <= l1 + l2
        scale = np.abs(ref).max() + np.linalg.norm(np.linalg.inv(M), np.inf) * (
            np.abs(F).max() + lever * np.abs(tip).max() + np.abs(C).max() + np.abs(K).max())
        err = np.abs(got - ref).max()
        worst = max(worst, err / scale)
        assert err <= 1e-10 * scale, f"theta={th}: |d acc| = {err:.3e} > 1e-10 * {scale:.3e}"
    print(f"{case}: worst relative acceleration error {worst:.2e}")


def test_exact_at_zero_where_naive_evaluation_fails(plant, vr):
    """The model must be exact at and near theta = 0 (naive float64 gives M11 = 0 at 1e-7)."""
    fmu = plant("ModelExchange")
    for th in [(0.0, 0.0), (1e-7, 1e-7), (1e-12, -1e-12)]:
        ref, *_ = reference_acceleration(0, th, (0.3, -0.2), (0.1, 0.05), DEFAULTS, (0.4, -0.3))
        got = fmu_acceleration(fmu, vr, th, (0.3, -0.2), (0.1, 0.05), (0.4, -0.3))
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=0)


def _tip(fmu, vr, th):
    x = np.array([*th, 0.0, 0.0])
    fmu.setContinuousStates(_ptr(x), 4)
    return np.array(fmu.getReal([vr["x_tip"], vr["z_tip"]]))


@pytest.mark.parametrize("case", sorted(PARAMETER_SETS))
def test_tip_force_acts_through_the_fmus_own_kinematics(case, plant, vr):
    """A tip force F gives the accelerations of the joint torques J^T F, with J the central finite
    difference of the FMU's own x_tip, z_tip outputs: the FMU maps forces by the kinematics it reports."""
    params, mounting = PARAMETER_SETS[case]
    fmu = plant("ModelExchange", {**params, "mounting": mounting})
    rng = np.random.default_rng(7)
    step = 1e-6
    for th in _states(rng):
        J = np.column_stack([(_tip(fmu, vr, np.add(th, d)) - _tip(fmu, vr, np.subtract(th, d))) / (2 * step)
                             for d in (np.array([step, 0.0]), np.array([0.0, step]))])
        om, tau, tip = rng.uniform(-5, 5, 2), rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        got = fmu_acceleration(fmu, vr, th, om, tau, tip)
        expected = fmu_acceleration(fmu, vr, th, om, tau + J.T @ tip)
        np.testing.assert_allclose(got, expected, rtol=1e-7, atol=1e-7 * np.abs(expected).max(),
                                   err_msg=f"theta={th}")
    fmu.setReal([vr["F_tip_x"], vr["F_tip_z"]], [0.0, 0.0])


def _me_rhs(fmu):
    def rhs(t, x):
        x, dx = np.ascontiguousarray(x, dtype=float), np.zeros(4)
        fmu.setTime(t)
        fmu.setContinuousStates(_ptr(x), 4)
        fmu.getDerivatives(_ptr(dx), 4)
        return dx

    return rhs


def test_energy_is_conserved_unforced_undamped(plant, vr):
    start = {"theta1": 0.5, "theta2": -0.3, "omega1": 0.5, "omega2": -1.0}
    fmu = plant("ModelExchange", start)
    sol = solve_ivp(_me_rhs(fmu), (0.0, 2.0), [0.5, -0.3, 0.5, -1.0], method="DOP853", rtol=1e-12,
                    atol=1e-12, dense_output=False, t_eval=np.linspace(0, 2, 401))
    assert sol.success, sol.message
    assert np.any(np.diff(np.sign(sol.y[0])) != 0), "the run should pass through theta1 = 0"
    rhs = _me_rhs(fmu)
    energy = []
    for t, x in zip(sol.t, sol.y.T, strict=True):
        rhs(t, x)
        energy.append(sum(fmu.getReal([vr["E_kin"], vr["E_pot"]])))
    energy = np.array(energy)
    drift = np.abs(energy - energy[0]).max() / abs(energy[0])
    print(f"energy {energy[0]:.12f} J, max relative drift over 2 s: {drift:.2e}")
    assert drift <= 1e-9


def _linear_frequencies(plant, vr):
    fmu = plant("ModelExchange", {"g": 0.0})
    h = 1e-6
    A = np.zeros((2, 2))
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        A[:, j] = (fmu_acceleration(fmu, vr, tuple(e), (0, 0), (0, 0))
                   - fmu_acceleration(fmu, vr, tuple(-e), (0, 0), (0, 0))) / (2 * h)
    return np.sort(np.sqrt(np.linalg.eigvals(-A).real)) / (2 * np.pi)


def test_linearised_frequencies(plant, vr):
    f = _linear_frequencies(plant, vr)
    print(f"linearised frequencies at theta = 0: {f[0]:.4f} Hz, {f[1]:.3f} Hz")
    np.testing.assert_allclose(f, [5.355, 58.42], rtol=2e-4)
    # and against the independent derivation's M(0), dK/dtheta(0)
    M, *_ = reference_terms(0, (0.0, 0.0), (0.0, 0.0), {**DEFAULTS, "g": 0.0})
    k = DEFAULTS["E"] * DEFAULTS["I"] / np.array([DEFAULTS["l1"], DEFAULTS["l2"]])
    Mf = np.array(M.tolist(), dtype=float)
    ref = np.sort(np.sqrt(np.linalg.eigvals(np.linalg.solve(Mf, np.diag(k))).real)) / (2 * np.pi)
    np.testing.assert_allclose(f, ref, rtol=1e-7)


def test_model_exchange_and_cosimulation_agree_under_piecewise_constant_input(plant, vr):
    """fmpy's CVode on the ME interface against our doStep (RK4), the same torque steps."""
    from crtube.fmu import fmu_path
    from fmpy import simulate_fmu
    switches = [(0.0, 0.2, -0.1), (0.1, -0.3, 0.2), (0.25, 0.5, 0.0), (0.4, 0.0, 0.0)]
    rows = []
    for k, (t, a, b) in enumerate(switches):
        if k:
            rows.append((t, *switches[k - 1][1:]))
        rows.append((t, a, b))
    rows.append((0.5, *switches[-1][1:]))
    signal = np.array([(*r, 0.0, 0.0) for r in rows],
                      dtype=[("time", float), ("tau1", float), ("tau2", float), ("d1", float), ("d2", float)])
    me = simulate_fmu(str(fmu_path()), fmi_type="ModelExchange", stop_time=0.5, input=signal,
                      output_interval=1e-3, relative_tolerance=1e-11, output=["theta1", "theta2"])
    cs = plant("CoSimulation", {"max_step": 1e-5})
    h = 1e-3
    got = [cs.getReal([vr["theta1"], vr["theta2"]])]
    for k in range(500):
        t = k * h
        tau = [s for s in switches if s[0] <= t + 1e-12][-1][1:]
        cs.setReal([vr["tau1"], vr["tau2"]], list(tau))
        cs.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        got.append(cs.getReal([vr["theta1"], vr["theta2"]]))
    got = np.array(got)
    me_t = me["time"]
    idx = np.searchsorted(me_t, np.arange(501) * h - 1e-9)
    diff = max(np.abs(me["theta1"][idx] - got[:, 0]).max(), np.abs(me["theta2"][idx] - got[:, 1]).max())
    print(f"ME (CVode, rtol 1e-11) vs CS (RK4, 1e-5 sub-steps): max |d theta| = {diff:.2e} rad")
    assert diff < 1e-7
