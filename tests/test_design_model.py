"""The design model with the backbone's distributed mass (model.rho_l, controller/nominal.py).

Anchors computed here without nominal.distributed: the kinetic energy of the arcs by brute-force
quadrature of finite-difference velocities, energy conservation of the model's own dynamics, and
the constant-curvature projection of the rod plant FMU (its E_kin and E_pot outputs along
constant-curvature shapes, q_j = theta_i/N).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from crtube.controller import nominal, paper_case
from crtube.fmu import rod_variables as R
from scipy.integrate import solve_ivp

RHO = R.RHO_L_DEFAULT


def _params(rho_l=RHO, **values):
    return nominal.parameter_vector(values, rho_l)


def _end(theta, length):
    return (length * 2 * math.sin(theta / 2) ** 2 / theta, length * math.sin(theta) / theta) if theta else (0.0, length)


def _points(th, l1=0.3, l2=0.3, n=400):
    """Midpoint samples along both arcs (x, z) and their mass weights, from cos and sin directly."""
    s = (np.arange(n) + 0.5) / n

    def arc(theta, length):
        phi = theta * s
        # the tangent's angle grows linearly: integrate (sin, cos) of it exactly
        if theta == 0.0:
            return 0.0 * s, length * s
        return length * 2 * np.sin(phi / 2) ** 2 / theta, length * np.sin(phi) / theta

    x1, z1 = arc(th[0], l1)
    u, w = arc(th[1], l2)
    c, sn = math.cos(th[0]), math.sin(th[0])
    ex, ez = _end(th[0], l1)
    x2, z2 = ex + c * u + sn * w, ez - sn * u + c * w
    return np.concatenate([x1, x2]), np.concatenate([z1, z2]), np.concatenate([np.full(n, l1 / n), np.full(n, l2 / n)])


def _backbone_kinetic_energy(th, om, h=1e-6):
    xp, zp, wt = _points(np.asarray(th) + h * np.asarray(om))
    xm, zm, _ = _points(np.asarray(th) - h * np.asarray(om))
    return 0.5 * RHO * np.sum(wt * (((xp - xm) / (2 * h)) ** 2 + ((zp - zm) / (2 * h)) ** 2))


def test_lumped_model_is_unchanged_by_default():
    p = nominal.parameter_vector()
    assert p[nominal.RHO_L] == 0.0 and len(p) == nominal.RHO_L + 1
    assert paper_case(1).model_vector()[nominal.RHO_L] == 0.0


@pytest.mark.parametrize("th", [(0.0, 0.0), (0.7, -0.4), (1e-9, 2.5)])
def test_mass_matrix_carries_the_backbones_kinetic_energy(th):
    lumped, spread = nominal.terms(_params(0.0), *th, 0.0, 0.0), nominal.terms(_params(), *th, 0.0, 0.0)
    M = np.array([[spread[0] - lumped[0], spread[1] - lumped[1]], [spread[1] - lumped[1], spread[2] - lumped[2]]])
    for om in ((1.0, 0.0), (0.0, 1.0), (0.6, -1.3)):
        om = np.array(om)
        ref = _backbone_kinetic_energy(th, om)
        assert 0.5 * om @ M @ om == pytest.approx(ref, rel=2e-5)  # midpoint rule with 400 points


def test_distributed_model_conserves_energy():
    """Unforced, undamped: T + U_g + U_e of the model's own accelerations is constant, with T and
    U_g of the backbone taken by brute-force quadrature (tip masses by the paper's formulas)."""
    p = _params()
    k = 2.1e11 * 3.97e-12 / 0.3

    def accel(y):
        f1, f2, *_ = nominal.drift(p, *y)
        return np.array([y[2], y[3], f1, f2])

    def energy(y):
        th, om = y[:2], y[2:]
        M11, M12, M22, *_ = nominal.terms(_params(0.0), *th, 0.0, 0.0)
        tips = 0.5 * om @ np.array([[M11, M12], [M12, M22]]) @ om
        _, z, wt = _points(th)
        u_backbone = RHO * 9.81 * np.sum(wt * z)
        c, s = math.cos(th[0]), math.sin(th[0])
        e1, loc = np.array(_end(th[0], 0.3)), np.array(_end(th[1], 0.3))
        e2 = e1 + np.array([c * loc[0] + s * loc[1], -s * loc[0] + c * loc[1]])
        u_tips = 0.01 * 9.81 * (e1[1] + e2[1])
        return tips + _backbone_kinetic_energy(th, om) + u_backbone + u_tips + 0.5 * k * (th[0] ** 2 + th[1] ** 2)

    y0 = np.array([0.6, -0.5, 1.0, -2.0])
    sol = solve_ivp(lambda t, y: accel(y), (0.0, 1.0), y0, method="DOP853", rtol=1e-12, atol=1e-12,
                    t_eval=np.linspace(0, 1.0, 21))
    e = np.array([energy(y) for y in sol.y.T])
    drift = np.abs(e - e[0]).max() / abs(e[0])
    print(f"relative energy drift over 1 s {drift:.1e} (quadrature of T and U_g: 400 midpoints per arc)")
    assert sol.success and drift < 1e-5


def _linear_modes(p) -> np.ndarray:
    M11, M12, M22, *_ = nominal.terms(p, 0.0, 0.0, 0.0, 0.0)
    h = 1e-7
    K = np.column_stack([(np.array(nominal.terms(p, *(h * e), 0.0, 0.0)[5:]) -
                          np.array(nominal.terms(p, *(-h * e), 0.0, 0.0)[5:])) / (2 * h) for e in np.eye(2)])
    return np.sort(np.sqrt(np.linalg.eigvals(np.linalg.solve([[M11, M12], [M12, M22]], K)).real)) / (2 * np.pi)


def test_distributed_model_is_the_constant_curvature_projection_of_the_rod(tmp_path):
    """The rod FMU constrained to constant curvature (its E_kin, E_pot outputs at q_j = theta_i/N,
    N = 40) has the distributed design model's M and modes: the same Lagrangian, reached twice."""
    import ctypes

    from crtube.fmu import build
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Model
    N = 40
    folder = extract(str(build.build_fmu(tmp_path, spec=build.rod_spec(N))))
    md = read_model_description(folder)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Model(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.modelExchange.modelIdentifier,
                    instanceName="cc")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.enterContinuousTimeMode()
    P = np.zeros((4 * N, 4))
    P[:N, 0] = P[N:2 * N, 1] = P[2 * N:3 * N, 2] = P[3 * N:, 3] = 1.0 / N

    def outputs(y):
        x = np.ascontiguousarray(P @ y)
        fmu.setContinuousStates(x.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), 4 * N)
        return fmu.getReal([vr["E_kin"], vr["E_pot"]])

    E = np.eye(2)

    def mass_matrix(th):
        """From E_kin at the rates a + b: 2 M_aa at 2a, (M_aa + 2 M_ab + M_bb)/2 at a + b."""
        T = np.array([[outputs(np.concatenate([th, a + b]))[0] for b in E] for a in E])
        d = np.diag(T) / 2
        return T - (d[:, None] + d[None, :]) / 2

    th = np.array([0.7, -0.4])
    M_rod = mass_matrix(th)
    p = _params(J1=R.J_DEFAULT, J2=R.J_DEFAULT)
    M11, M12, M22, *_ = nominal.terms(p, *th, 0.0, 0.0)
    np.testing.assert_allclose(M_rod, [[M11, M12], [M12, M22]], rtol=2e-3)  # the rod's 1/N^2 error at N = 40
    h = 1e-4
    U = np.array([[(outputs(np.concatenate([h * (a + b), [0, 0]]))[1] - outputs(np.concatenate([h * (a - b), [0, 0]]))[1]
                    - outputs(np.concatenate([h * (b - a), [0, 0]]))[1] + outputs(np.concatenate([-h * (a + b), [0, 0]]))[1])
                   / (4 * h * h) for b in E] for a in E])
    rod_cc = np.sort(np.sqrt(np.linalg.eigvals(np.linalg.solve(mass_matrix(np.zeros(2)), U)).real)) / (2 * np.pi)
    model = _linear_modes(p)
    print(f"modes: constant-curvature projection of the rod (N = {N}) {rod_cc} Hz, distributed design model {model} Hz")
    np.testing.assert_allclose(model, rod_cc, rtol=1e-3)
    fmu.terminate()
    fmu.freeInstance()


def test_distributed_mass_moves_the_modes_toward_the_rods():
    """Rod, N -> infinity, gravity on: 3.85 and 23.87 Hz (docs/scripts/rod_modes.py). The lumped
    model has 5.30 and 58.1 Hz; the backbone's mass brings the first within 5 %. The second
    stays 57 % high: it is a bending of section 2 against section 1 that constant curvature per
    section cannot take (the projection's frequencies are Rayleigh-Ritz upper bounds)."""
    rod = np.array([3.85, 23.87])
    lumped = _linear_modes(_params(0.0, J1=R.J_DEFAULT, J2=R.J_DEFAULT))
    spread = _linear_modes(_params(J1=R.J_DEFAULT, J2=R.J_DEFAULT))
    print(f"lumped {lumped} Hz, distributed {spread} Hz, rod {rod} Hz")
    assert np.all(spread >= rod) and np.all(spread < lumped)
    assert spread[0] / rod[0] - 1 < 0.05


def test_scenario_model_rho_l_reaches_the_law_and_stays_off_the_controller_fmu():
    sc = paper_case(1).with_overrides(["model.rho_l=0.0555"])
    assert sc.model_vector()[nominal.RHO_L] == 0.0555 and "rho_l" not in sc.model_parameters()
    with pytest.raises(ValueError, match=r"model.rho_l: -1 must be >= 0|model\.rho_l"):
        paper_case(1).with_overrides(["model.rho_l=-1"])
