"""The discretised-rod plant FMU (ContinuumRobot_rodN.fmu) against independent anchors.

Each anchor is computed here without the FMU's C code: the two-DoF plant's static answer, a
large-deflection elastica solved by scipy's boundary-value solver, Euler-Bernoulli cantilever
theory, energy conservation, and finite differences of the FMU's own outputs. The FMUs are
built once per session, for the few N the checks need.
"""

from __future__ import annotations

import ctypes
import math
from pathlib import Path

import numpy as np
import pytest
from crtube.fmu import build
from crtube.fmu import rod_variables as R
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Model, FMU2Slave
from fmpy.fmi3 import FMU3Model, FMU3Slave
from fmpy.validation import validate_fmu
from scipy.integrate import solve_bvp, solve_ivp

EI = 2.1e11 * 3.97e-12  # the defaults of E and I
BETA_L = (1.8751040687119611, 4.6940911329741745)  # Euler-Bernoulli cantilever, first two modes


@pytest.fixture(scope="session")
def rod_fmu(tmp_path_factory):
    """rod_fmu(N, fmi_version=2) -> (path, unzipped folder, model description), built once."""
    out = tmp_path_factory.mktemp("rod")
    made: dict = {}

    def get(segments: int, fmi_version: int = 2):
        key = segments, fmi_version
        if key not in made:
            path = build.build_fmu(out / f"fmi{fmi_version}", fmi_version=fmi_version, spec=build.rod_spec(segments))
            folder = extract(str(path))
            made[key] = path, folder, read_model_description(folder)
        return made[key]

    return get


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


class Rod:
    """An fmpy FMI 2.0 instance of the rod FMU, taken through initialization with ``start``."""

    def __init__(self, rod_fmu, segments: int, interface: str = "ModelExchange", start: dict | None = None,
                 callbacks=None):
        _, folder, md = rod_fmu(segments)
        self.segments, self.nx = segments, md.numberOfContinuousStates
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        cls = FMU2Model if interface == "ModelExchange" else FMU2Slave
        self.fmu = cls(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                       instanceName="rod")
        self.fmu.instantiate(loggingOn=True, callbacks=callbacks)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for name, value in (start or {}).items():
            if name == "mounting":
                self.fmu.setInteger([self.vr[name]], [int(value)])
            else:
                self.fmu.setReal([self.vr[name]], [float(value)])
        self.fmu.exitInitializationMode()
        if interface == "ModelExchange":
            self.fmu.enterContinuousTimeMode()

    def set(self, **values):
        self.fmu.setReal([self.vr[k] for k in values], [float(v) for v in values.values()])

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def derivatives(self, x) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=float)
        dx = np.zeros(self.nx)
        self.fmu.setContinuousStates(_ptr(x), self.nx)
        self.fmu.getDerivatives(_ptr(dx), self.nx)
        return dx

    def acceleration(self, q, qd=None) -> np.ndarray:
        n = self.nx // 2
        return self.derivatives(np.concatenate([q, np.zeros(n) if qd is None else qd]))[n:]

    def outputs_at(self, x, *names):
        self.derivatives(x)  # sets the states
        return np.array(self.get(*names))

    def static(self, q0, tol=1e-15, iterations=30) -> np.ndarray:
        """The equilibrium near q0: Newton on the accelerations at rest (the FMU's der(qd) = 0)."""
        q, h = np.array(q0, dtype=float), 1e-7
        for _ in range(iterations):
            f = self.acceleration(q)
            J = np.column_stack([(self.acceleration(q + e) - self.acceleration(q - e)) / (2 * h)
                                 for e in h * np.eye(len(q))])
            step = np.linalg.solve(J, -f)
            q += step
            if np.abs(step).max() <= tol * max(1.0, np.abs(q).max()):
                return q
        raise AssertionError(f"Newton did not converge: last step {np.abs(step).max():.2e}")

    def free(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


@pytest.fixture
def rod(rod_fmu):
    made: list[Rod] = []

    def make(segments: int, start: dict | None = None, interface: str = "ModelExchange", callbacks=None) -> Rod:
        made.append(Rod(rod_fmu, segments, interface, start, callbacks))
        return made[-1]

    yield make
    for r in made:
        r.free()


def _two_dof_in_continuous_time(params: dict):
    """The two-DoF plant FMU (ModelExchange) with ``params`` set, in continuous-time mode."""
    from crtube.fmu import instantiate
    from crtube.fmu.loader import set_values
    fmu = instantiate("ModelExchange")
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    set_values(fmu, params)
    fmu.exitInitializationMode()
    fmu.enterContinuousTimeMode()
    return fmu


def _two_dof_static(params: dict, tau) -> np.ndarray:
    """The two-DoF plant's static answer: Newton on its own FMU's accelerations at rest."""
    fmu = _two_dof_in_continuous_time(params)
    vr = {v.name: v.valueReference for v in read_model_description(str(build.HERE / build.FMU_NAME)).modelVariables}
    fmu.setReal([vr["tau1"], vr["tau2"]], list(tau))

    def acc(th):
        x, dx = np.array([*th, 0.0, 0.0]), np.zeros(4)
        fmu.setContinuousStates(_ptr(x), 4)
        fmu.getDerivatives(_ptr(dx), 4)
        return dx[2:]

    th, h = np.zeros(2), 1e-7
    for _ in range(30):
        J = np.column_stack([(acc(th + e) - acc(th - e)) / (2 * h) for e in h * np.eye(2)])
        step = np.linalg.solve(J, -acc(th))
        th += step
        if np.abs(step).max() < 1e-16:
            break
    fmu.terminate()
    fmu.freeInstance()
    return th


@pytest.mark.parametrize("lengths", [(0.3, 0.3), (0.25, 0.35)])
def test_pure_end_moments_bend_at_constant_curvature(rod, lengths):
    N, tau = 5, (0.3, -0.2)
    params = {"l1": lengths[0], "l2": lengths[1], "g": 0.0}
    r = rod(N, params)
    r.set(tau1=tau[0], tau2=tau[1])
    q = r.static(np.zeros(2 * N))
    theta = np.array([q[:N].sum(), q[N:].sum()])
    ref = _two_dof_static(params, tau)
    err = np.abs(theta - ref).max()
    print(f"l = {lengths}: theta = {theta}, two-DoF {ref}, |d theta| = {err:.1e} rad")
    assert err <= 1e-10
    # constant curvature: each section's joints turn alike
    assert np.ptp(q[:N]) <= 1e-12 and np.ptp(q[N:]) <= 1e-12
    x = np.concatenate([q, np.zeros(2 * N)])
    assert np.allclose(r.outputs_at(x, "theta1", "theta2"), theta, rtol=0, atol=1e-15)


def _elastica_tip(L, w):
    """Tip (x, z, angle) of the cantilever along +z under its own weight along -x, w = rho g / (E I):
    psi'' = w (L - s) cos psi, psi(0) = 0, psi'(L) = 0; x' = sin psi, z' = cos psi."""
    def f(s, y):
        return np.vstack([y[1], w * (L - s) * np.cos(y[0]), np.sin(y[0]), np.cos(y[0])])

    def bc(a, b):
        return np.array([a[0], b[1], a[2], a[3]])

    s = np.linspace(0, L, 201)
    sol = solve_bvp(f, bc, s, np.zeros((4, s.size)) + [[0], [0], [0], [1]] * s, tol=1e-10, bc_tol=1e-14, max_nodes=100000)
    assert sol.success, sol.message
    psi, _, x, z = sol.sol(L)
    return np.array([x, z, psi])


def test_cantilever_under_its_own_weight_converges_to_the_elastica(rod):
    # One uniform section of length L = l1 + l2 (equal pieces); E lowered so the tip turns ~25 degrees.
    L, E, rho = 0.3, 1.2e9, R.RHO_L_DEFAULT
    params = {"l1": L / 2, "l2": L / 2, "m1": 0.0, "m2": 0.0, "E": E, "mounting": 2}
    ref = _elastica_tip(L, rho * 9.81 / (E * 3.97e-12))
    errors = []
    for N in (2, 4, 8):
        r = rod(N, params)
        q = r.static(np.zeros(2 * N))
        got = np.array([*r.outputs_at(np.concatenate([q, np.zeros(2 * N)]), "x_tip", "z_tip"), q.sum()])
        errors.append(np.abs(got - ref).max())
        print(f"N = {N}: tip {got}, elastica {ref}, error {errors[-1]:.2e}")
    orders = np.log2(np.array(errors[:-1]) / errors[1:])
    print(f"elastica: tip angle {math.degrees(ref[2]):.2f} deg, observed orders {orders}")
    assert ref[2] < -0.4  # a large deflection, not the linear regime
    assert np.all(orders > 1.9) and errors[-1] < 1e-3


def _frequencies(r: Rod) -> np.ndarray:
    h, n = 1e-7, r.nx
    A = np.column_stack([(r.derivatives(e) - r.derivatives(-e)) / (2 * h) for e in h * np.eye(n)])
    return np.sort(np.abs(np.linalg.eigvals(A).imag))[::2]


def test_bending_frequencies_converge_to_euler_bernoulli(rod):
    L, rho = 0.6, R.RHO_L_DEFAULT
    theory = np.array(BETA_L) ** 2 * math.sqrt(EI / (rho * L**4))
    errors = []
    for N in (2, 4, 8):
        f = _frequencies(rod(N, {"g": 0.0, "m1": 0.0, "m2": 0.0, "J1": 0.0, "J2": 0.0, "B_bt": 0.0, "l1": L / 2,
                                 "l2": L / 2}))
        errors.append(np.abs(f[:2] / theory - 1))
        print(f"N = {N}: {f[0] / 2 / np.pi:.4f} Hz, {f[1] / 2 / np.pi:.3f} Hz; relative errors {errors[-1]}")
    errors = np.array(errors)
    orders = np.log2(errors[:-1] / errors[1:])
    print(f"Euler-Bernoulli {theory / 2 / np.pi} Hz; observed orders {orders.tolist()}")
    assert np.all((orders > 1.9) & (orders < 2.2)) and np.all(errors[-1] < 4e-3)


def _energy_drift(r: Rod, x0, t_end=2.0) -> float:
    def rhs(t, x):
        r.fmu.setTime(t)
        return r.derivatives(x)

    sol = solve_ivp(rhs, (0.0, t_end), x0, method="DOP853", rtol=1e-12, atol=1e-12, t_eval=np.linspace(0, t_end, 201))
    assert sol.success, sol.message
    energy = np.array([r.outputs_at(x, "E_kin", "E_pot").sum() for x in sol.y.T])
    return float(np.abs(energy - energy[0]).max() / abs(energy[0]))


def _bent_moving_state(N):
    k = np.arange(2 * N)
    return np.concatenate([np.where(k < N, 0.5, -0.3) / N + 0.05 * np.sin(k), np.where(k < N, 0.5, -1.0) / N])


@pytest.mark.parametrize("N", [1, 2, 5])
def test_energy_is_conserved_unforced_undamped(rod, N):
    r = rod(N, {"J1": 3.06e-7, "J2": 3.06e-7, "B_bt": 0.0})
    drift = _energy_drift(r, _bent_moving_state(N))
    print(f"N = {N}: relative energy drift over 2 s {drift:.2e}")
    assert drift <= 1e-9


def _mass_matrix(r: Rod, q) -> np.ndarray:
    """M from the kinetic-energy output alone: E_kin(e_j + e_k) = (M_jj + 2 M_jk + M_kk) / 2."""
    n = len(q)

    def ekin(qd):
        return r.outputs_at(np.concatenate([q, qd]), "E_kin")[0]

    diag = np.array([2 * ekin(e) for e in np.eye(n)])
    M = np.diag(diag)
    for j in range(n):
        for k in range(j):
            M[j, k] = M[k, j] = ekin(np.eye(n)[j] + np.eye(n)[k]) - (diag[j] + diag[k]) / 2
    return M


def _tip_jacobian(r: Rod, q, h=1e-6) -> np.ndarray:
    zeros = np.zeros(len(q))
    return np.column_stack([(r.outputs_at(np.concatenate([q + e, zeros]), "x_tip", "z_tip")
                             - r.outputs_at(np.concatenate([q - e, zeros]), "x_tip", "z_tip")) / (2 * h)
                            for e in h * np.eye(len(q))])


@pytest.mark.parametrize("where", ["random", "straight", "near straight"])
def test_tip_force_is_the_transposed_jacobian_of_the_tip_outputs(rod, where):
    N = 3
    r = rod(N, {"l1": 0.25, "l2": 0.35, "mounting": 2})
    rng = np.random.default_rng(7)
    q = {"random": rng.uniform(-0.6, 0.6, 2 * N), "straight": np.zeros(2 * N),
         "near straight": 1e-9 * rng.uniform(-1, 1, 2 * N)}[where]
    qd = rng.uniform(-2, 2, 2 * N)
    F = np.array([0.7, -0.4])
    base = r.acceleration(q, qd)
    r.set(F_tip_x=F[0], F_tip_z=F[1])
    forced = r.acceleration(q, qd)
    r.set(F_tip_x=0.0, F_tip_z=0.0)
    M, J = _mass_matrix(r, q), _tip_jacobian(r, q)
    lhs, rhs = M @ (forced - base), J.T @ F
    err = np.abs(lhs - rhs).max() / np.abs(rhs).max()
    print(f"{where}: |M (qdd(F) - qdd(0)) - J^T F| / |J^T F| = {err:.1e}")
    assert err <= 1e-7


def test_exact_through_straight(rod):
    """Everything is a sum of angles: no 0/0, so the accelerations are linear in q down to 1e-300."""
    N = 4
    r = rod(N, {"g": 0.0})
    v = np.random.default_rng(3).uniform(-1, 1, 2 * N)
    reference = r.acceleration(1e-9 * v) / 1e-9  # the nonlinear terms are O(q^2): 1e-18 relative here
    for eps in (1e-15, 1e-300):
        np.testing.assert_allclose(r.acceleration(eps * v) / eps, reference, rtol=1e-14)
    assert np.all(r.acceleration(np.zeros(2 * N)) == 0.0)
    x, z = r.outputs_at(np.zeros(4 * N), "x_tip", "z_tip")
    assert x == 0.0 and z == pytest.approx(0.6, rel=1e-15)


def test_theta_start_bends_each_section_evenly(rod):
    N = 5
    r = rod(N, {"theta1_start": 0.4, "theta2_start": -0.25, "q1": 0.01})
    q = np.array(r.get(*R.joint_names(N)[0]))
    np.testing.assert_allclose(q, [0.09] + [0.08] * (N - 1) + [-0.05] * N, rtol=0, atol=1e-16)
    assert r.get("theta1", "theta2") == pytest.approx([0.41, -0.25], abs=1e-15)


def _torque_steps():
    rows = [(0.0, 0.2, -0.1, 0.0), (0.1, 0.2, -0.1, 0.0), (0.1, -0.3, 0.2, 0.3), (0.25, -0.3, 0.2, 0.3),
            (0.25, 0.0, 0.0, 0.0), (0.3, 0.0, 0.0, 0.0)]
    return np.array(rows, dtype=[("time", float), ("tau1", float), ("tau2", float), ("F_tip_x", float)])


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_model_exchange_and_cosimulation_agree_in_fmpy(rod_fmu, fmi_version):
    path, _, _ = rod_fmu(3, fmi_version)
    assert validate_fmu(str(path)) == []
    kw = {"stop_time": 0.3, "input": _torque_steps(), "output_interval": 1e-3,
          "output": ["theta1", "theta2", "x_tip"], "start_values": {"theta1_start": 0.2}}
    me = simulate_fmu(str(path), fmi_type="ModelExchange", relative_tolerance=1e-11, **kw)
    cs = simulate_fmu(str(path), fmi_type="CoSimulation", **kw)
    # ME's output has two rows at each input switch; the angles are continuous, so interpolate
    diff = max(np.abs(np.interp(cs["time"], me["time"], me[k]) - cs[k]).max() for k in ("theta1", "theta2"))
    print(f"FMI {fmi_version}.0, N = 3: ME (CVode, rtol 1e-11) vs CS (ROS2, default max_step): "
          f"max |d theta| = {diff:.1e} rad")
    assert abs(me["theta1"][0] - 0.2) < 1e-15 and np.ptp(me["theta1"]) > 0.05
    assert diff < 1e-5


def test_default_max_step_resolves_the_physical_modes(rod):
    """The implicit step's default is set by the physical modes (the fifth at omega dt <= 0.1), while the stiffest
    eigenvalue, far beyond any explicit method's reach at that step, is left to L-stability."""
    for N in (1, 5):
        r = rod(N)
        lam = _eigenvalues(r)
        w, _ = _lowest_modes(lam, 5)
        print(f"N = {N}: omega_5 dt = {w[-1] * R.default_max_step(N):.3f}, |lambda|_max dt = "
              f"{np.abs(lam).max() * R.default_max_step(N):.2f}")
        assert w[-1] * R.default_max_step(N) <= 0.1
        assert r.get("max_step") == [R.MAX_STEP]


# ---- the FMI interface: bad input, FMU states, the build ---------------------------------------

def _messages(callbacks):
    return [m for _, _, m in callbacks.messages]


@pytest.mark.parametrize("name, value, text", [
    ("tau1", math.nan, "tau1 = nan is not finite"), ("F_tip_x", math.inf, "F_tip_x = inf is not finite"),
    ("d2", -math.inf, "d2 = -inf is not finite")])
def test_non_finite_inputs_are_refused_in_one_line(rod, callbacks, name, value, text):
    from fmpy.fmi1 import FMICallException
    r = rod(2, callbacks=callbacks.struct)
    before = r.get(name)
    with pytest.raises(FMICallException):
        r.set(**{name: value})
    assert r.get(name) == before
    assert len(callbacks.messages) == 1 and text in _messages(callbacks)[0] and "\n" not in _messages(callbacks)[0]


@pytest.mark.parametrize("name, value, text", [("rho_l", 0.0, "rho_l = 0 must be > 0"),
                                               ("m2", -0.01, "m2 = -0.01 must be >= 0"),
                                               ("mounting", 3, "mounting = 3 must be a whole number from 0 to 2")])
def test_parameters_are_bounds_checked_at_exit_of_initialization(rod_fmu, callbacks, name, value, text):
    from fmpy.fmi1 import FMICallException
    with pytest.raises(FMICallException):
        Rod(rod_fmu, 2, start={name: value}, callbacks=callbacks.struct)
    assert _messages(callbacks) == [f"fmi2ExitInitializationMode: {text}"]


def test_non_finite_states_name_the_joint(rod, callbacks):
    from fmpy.fmi1 import FMICallException
    r = rod(2, callbacks=callbacks.struct)
    x = np.zeros(8)
    x[6] = math.nan
    with pytest.raises(FMICallException):
        r.fmu.setContinuousStates(_ptr(x), 8)
    assert _messages(callbacks) == ["fmi2SetContinuousStates: qd3 = nan is not finite; states left unchanged"]


def test_diverging_step_is_discarded_keeping_the_last_finite_state(rod, callbacks):
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import fmi2Discard
    r = rod(2, {"max_step": 1e-4}, interface="CoSimulation", callbacks=callbacks.struct)
    r.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
    r.set(tau1=1e300)
    with pytest.raises(FMICallException) as exc:
        r.fmu.doStep(currentCommunicationPoint=1e-3, communicationStepSize=1e-3)
    assert exc.value.status == fmi2Discard
    last = r.fmu.getRealStatus(2)
    assert 1e-3 <= last < 2e-3 and r.get("time") == [last]
    assert all(map(math.isfinite, r.get(*R.states(2))))
    assert callbacks.messages[-1][1] == "logStatusDiscard" and "state not finite after sub-step" in \
        callbacks.messages[-1][2]


def test_fmu_state_round_trip_is_bitwise(rod):
    r = rod(3, {"theta1_start": 0.3}, interface="CoSimulation")
    r.set(tau2=0.1, F_tip_z=-0.2)
    r.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
    state = r.fmu.serializeFMUstate(r.fmu.getFMUstate())
    r.fmu.doStep(currentCommunicationPoint=1e-3, communicationStepSize=1e-3)
    after = r.get(*R.states(3), "x_tip")
    r.fmu.setFMUstate(r.fmu.deSerializeFMUstate(state))
    assert r.get("time") == [1e-3]
    r.fmu.doStep(currentCommunicationPoint=1e-3, communicationStepSize=1e-3)
    assert r.get(*R.states(3), "x_tip") == after


def test_fmi3_instance_runs_and_refuses_bad_input(rod_fmu):
    _, folder, md = rod_fmu(3, 3)
    messages = []
    for cls in (FMU3Model, FMU3Slave):
        fmu = cls(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="rod3")
        fmu.instantiate(loggingOn=True, logMessage=lambda env, status, cat, msg: messages.append(msg.decode()))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        fmu.enterInitializationMode(startTime=0.0)
        fmu.setFloat64([vr["theta2_start"]], [0.3])
        fmu.exitInitializationMode()
        assert fmu.getFloat64([vr["theta2"]]) == pytest.approx([0.3], abs=1e-16)
        with pytest.raises(Exception, match="fmi3SetFloat64"):
            fmu.setFloat64([vr["F_tip_z"]], [math.nan])
        fmu.terminate()
        fmu.freeInstance()
    assert messages.count("fmi3SetFloat64: F_tip_z = nan is not finite; value left unchanged") == 2


def test_rod_table_drives_xml_and_header(rod_fmu):
    path, folder, md = rod_fmu(3)
    spec = build.rod_spec(3)
    assert md.modelName == "ContinuumRobotN" and "N = 3" in md.description
    assert path.name == "ContinuumRobot_rod3.fmu" and md.coSimulation.modelIdentifier == "ContinuumRobot_rod3"
    assert {v.name: v.valueReference for v in md.modelVariables} == spec.value_references()
    assert [d.variable.name for d in md.derivatives] == [f"der({s})" for s in R.states(3)]
    names = {v.name: v for v in md.modelVariables}
    assert {"tau1", "tau2", "d1", "d2", "F_tip_x", "F_tip_z"} <= {n for n, v in names.items() if v.causality == "input"}
    assert {"theta1", "theta2", "omega1", "omega2", "x_tip", "z_tip"} <= {
        n for n, v in names.items() if v.causality == "output"}
    header = (Path(folder) / "sources" / build.GENERATED_HEADER).read_text()
    assert "#define ROD_SEGMENTS 3" in header and f'"{md.guid}"' in header
    assert md.guid != build.model_guid() and md.guid != build.model_guid(spec=build.rod_spec(4))


def test_cli_builds_a_rod_fmu(tmp_path):
    from click.testing import CliRunner
    from crtube.cli.main import cli
    runner = CliRunner()
    built = runner.invoke(cli, ["fmu", "build", "--model", "rod", "--segments", "2", "--out", str(tmp_path),
                                "--fmi-version", "3"])
    assert built.exit_code == 0, built.output
    assert validate_fmu(str(tmp_path / "ContinuumRobot_rod2.fmu")) == []
    for args, text in ((["--model", "rod", "--segments", "0"], "--segments: 0 must be a whole number from 1 to 100"),
                       (["--segments", "3"], "--segments: only for --model rod")):
        bad = runner.invoke(cli, ["fmu", "build", "--out", str(tmp_path), *args])
        assert bad.exit_code == 2 and text in bad.output



# ---- the bench robot: Kelvin-Voigt damping, disk inertia, the L-stable step ---------------------

def _eigenvalues(r: Rod) -> np.ndarray:
    h, n = 1e-7, r.nx
    return np.linalg.eigvals(np.column_stack([(r.derivatives(e) - r.derivatives(-e)) / (2 * h) for e in h * np.eye(n)]))


def _lowest_modes(lam: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Undamped frequency |lambda| [rad/s] and damping ratio of the ``count`` lowest oscillatory modes."""
    osc = lam[lam.imag > 0]
    osc = osc[np.argsort(np.abs(osc))][:count]
    return np.abs(osc), -osc.real / np.abs(osc)


def test_defaults_are_the_bench_robot():
    """10 g end disks of radius 11.06 mm about a diameter, Till, Aloi & Rucker's B_bt."""
    d = R.parameter_defaults()
    assert d["J1"] == d["J2"] == R.J_DEFAULT == pytest.approx(R.DISK_MASS * R.DISK_RADIUS**2 / 4, rel=1e-3)
    assert d["B_bt"] == 5e-4 and d["b1"] == d["b2"] == 0.0


def test_modes_and_damping_ratios_converge_to_euler_bernoulli_with_kelvin_voigt(rod):
    """A uniform cantilever (L = 0.6 m, m = J = g = 0) with Kelvin-Voigt damping: each mode of the
    continuum has omega_n = (beta_n L)^2 sqrt(E I/(rho L^4)) and zeta_n = B_bt omega_n/(2 E I)."""
    L, rho, B = 0.6, R.RHO_L_DEFAULT, R.B_BT_DEFAULT
    omega = np.array(BETA_L) ** 2 * math.sqrt(EI / (rho * L**4))
    zeta = B * omega / (2 * EI)
    errors = []
    for N in (5, 10, 20):
        lam = _eigenvalues(rod(N, {"g": 0.0, "m1": 0.0, "m2": 0.0, "J1": 0.0, "J2": 0.0, "l1": L / 2, "l2": L / 2}))
        w, z = _lowest_modes(lam, 2)
        # D = (B_bt/EI) K joint by joint: every discrete mode is damped as Kelvin-Voigt says
        np.testing.assert_allclose(z, B * w / (2 * EI), rtol=1e-6)
        errors.append(np.concatenate([np.abs(w / omega - 1), np.abs(z / zeta - 1)]))
        print(f"N = {N}: {w / 2 / np.pi} Hz, zeta {z}; relative errors (omega, zeta) {errors[-1]}")
    errors = np.array(errors)
    orders = np.log2(errors[:-1] / errors[1:])
    print(f"Euler-Bernoulli with Kelvin-Voigt: {omega / 2 / np.pi} Hz, zeta {zeta}; observed orders {orders.tolist()}")
    assert np.all((orders > 1.9) & (orders < 2.1)) and np.all(errors[-1] < 1e-3)


@pytest.mark.parametrize("N", [2, 5])
def test_energy_balance_with_damping(rod, N):
    """E(t) + the work of the dampers = E(0), the dampers' power sum_j d_j qd_j^2 with
    d_j = B_bt/ds_i (computed here from the parameters, not read from the FMU)."""
    r = rod(N)
    d = np.full(2 * N, R.B_BT_DEFAULT * N / 0.3)

    def rhs(t, y):
        r.fmu.setTime(t)
        return np.append(r.derivatives(y[:-1]), np.sum(d * y[2 * N:-1] ** 2))

    y0 = np.append(_bent_moving_state(N), 0.0)
    sol = solve_ivp(rhs, (0.0, 2.0), y0, method="DOP853", rtol=1e-12, atol=1e-14, t_eval=np.linspace(0, 2.0, 101))
    assert sol.success, sol.message
    energy = np.array([r.outputs_at(y[:-1], "E_kin", "E_pot").sum() for y in sol.y.T])
    balance = np.abs(energy + sol.y[-1] - energy[0]).max() / abs(energy[0])
    print(f"N = {N}: E(2 s)/E(0) = {energy[-1] / energy[0]:.3e}; |E(t) + dissipated - E(0)|/E(0) <= {balance:.1e}")
    assert energy[-1] < 0.5 * energy[0] and balance <= 1e-8  # the dampers took most of E(0)


def _cs_run(rod, N, x0, T, max_step, tau=(0.1, -0.05)):
    """The FMU's own doStep over T from the states x0, tau held; the states at T."""
    r = rod(N, {**dict(zip(R.states(N), x0, strict=True)), "max_step": max_step}, interface="CoSimulation")
    r.set(tau1=tau[0], tau2=tau[1])
    t, steps = 0.0, 50
    for k in range(steps):
        r.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=T / steps)
        t = (k + 1) * T / steps
    return np.array(r.get(*R.states(N)))


def _me_run(N, x0, T, dt, tau=(0.1, -0.05)):
    """crtube's ModelExchange step (controller/stiff.py) on the rod FMU, open loop, likewise."""
    from crtube.controller import engine, fmu_session, paper_case, stiff
    from crtube.controller.status import Stop
    user = paper_case(1).with_overrides(['plant.model="rod"', f"plant.segments={N}"]).plant_fmu()
    fmu, _, xs = fmu_session.start_user(user, np.zeros(4))
    xs[:] = x0
    fmu.setReal([user.vr["tau1"], user.vr["tau2"]], list(tau))
    lib = fmu_session.library(user)
    fns, comp, ws = lib.functions, lib.handle(fmu), engine.scratch(1, 0, len(xs), stiff.ROS2)
    for k in range(round(T / dt)):
        assert stiff.ros2(fns, comp, k * dt, dt, xs, ws) == Stop.completed
    return xs.copy()


def _bent_at_rest(N, theta=(0.5, -0.3)) -> np.ndarray:
    """Each section bent at constant curvature, at rest: how a scenario starts the rod."""
    return np.concatenate([np.full(N, theta[0] / N), np.full(N, theta[1] / N), np.zeros(2 * N)])


def test_ros2_converges_at_second_order_in_both_interfaces(rod):
    """The FMU's doStep (W: the spring-damper Jacobian) and crtube's ModelExchange step (W: the
    finite-difference Jacobian) are both ROS2: each converges at order 2 to the same solution."""
    N, T, x0 = 5, 0.1, _bent_moving_state(5)

    def theta(x):  # what a loop measures: the sections' angles
        return np.array([x[:N].sum(), x[N:2 * N].sum()])

    ref = theta(_cs_run(rod, N, x0, T, 1e-6))
    steps = (1e-4, 5e-5, 2.5e-5)
    cs = [np.abs(theta(_cs_run(rod, N, x0, T, dt)) - ref).max() for dt in steps]
    me = [np.abs(theta(_me_run(N, x0, T, dt)) - ref).max() for dt in steps]
    gap = np.abs(theta(_me_run(N, x0, T, 2.5e-5)) - theta(_cs_run(rod, N, x0, T, 2.5e-5))).max()
    for name, e in (("CoSimulation", cs), ("ModelExchange", me)):
        orders = np.log2(np.array(e[:-1]) / e[1:])
        print(f"{name}: theta errors at dt = {steps}: {np.array(e)}; observed orders {orders}")
        assert np.all((orders > 1.8) & (orders < 2.3))
    print(f"ModelExchange against CoSimulation at dt = 2.5e-5: {gap:.1e} rad")
    assert gap < cs[-1] + me[-1]


def test_damped_rod_at_n20_does_not_diverge_open_loop_at_the_default_step(rod):
    """N = 20 with the default damping: its stiffest eigenvalue is -8.3e6 1/s, yet the default
    co-simulation step settles even a start that shakes every joint (the stiffest modes hardest),
    and crtube's ModelExchange step at h = 1e-3 follows it from a bent start at rest."""
    N, T = 20, 2.0
    lam = _eigenvalues(rod(N))
    assert lam.real.min() < -8e6
    shaken = _cs_run(rod, N, _bent_moving_state(N), T, R.default_max_step(N), tau=(0.1, 0.0))
    x0 = _bent_at_rest(N)
    cs = _cs_run(rod, N, x0, T, R.default_max_step(N), tau=(0.1, 0.0))
    me = _me_run(N, x0, T, 1e-3, tau=(0.1, 0.0))
    for name, x in (("CoSimulation, shaken start", shaken), ("CoSimulation", cs), ("ModelExchange", me)):
        print(f"{name}: theta(2 s) = {x[:N].sum():.5f}, {x[N:2 * N].sum():.5f} rad; max |qd| {np.abs(x[2 * N:]).max():.3g}")
        assert np.all(np.isfinite(x)) and np.abs(x[2 * N:]).max() < 1.0 and abs(x[:N].sum()) < 0.5
    # theta swings by 0.8 rad; h = 1e-3 is a coarse step for modes 3 to 5 (omega h = 0.55 to 1.9)
    gap = max(abs(cs[:N].sum() - me[:N].sum()), abs(cs[N:2 * N].sum() - me[N:2 * N].sum()))
    print(f"ModelExchange (h = 1e-3) against CoSimulation (default max_step): |d theta| {gap:.1e} rad")
    assert gap < 1e-2


def test_rod_b_bt_is_a_damping_of_each_joints_curvature_rate(rod):
    """B_bt/ds on each joint is N (B_bt/l_i): the same as b_i = B_bt/l_i shared over the section."""
    N, B = 4, 7e-4
    x = _bent_moving_state(N)
    a = rod(N, {"B_bt": B, "l2": 0.25}).derivatives(x)
    b = rod(N, {"B_bt": 0.0, "b1": B / 0.3, "b2": B / 0.25, "l2": 0.25}).derivatives(x)
    np.testing.assert_allclose(a, b, rtol=1e-13, atol=0)


def test_two_dof_plant_takes_b_bt_as_b_over_l():
    """The paper's plant keeps b1 = b2 = B_bt = 0; B_bt adds B_bt/l_i to b_i, exactly."""
    from crtube.fmu import variables
    assert variables.by_name("B_bt").start == 0.0

    def derivatives(params):
        fmu = _two_dof_in_continuous_time(params)
        x, dx = np.array([0.3, -0.2, 1.5, -2.0]), np.zeros(4)
        fmu.setContinuousStates(_ptr(x), 4)
        fmu.getDerivatives(_ptr(dx), 4)
        fmu.terminate()
        fmu.freeInstance()
        return dx

    with_b_bt = derivatives({"B_bt": 6e-4, "l2": 0.25})
    assert np.array_equal(with_b_bt, derivatives({"b1": 6e-4 / 0.3, "b2": 6e-4 / 0.25, "l2": 0.25}))
    assert not np.array_equal(with_b_bt, derivatives({"l2": 0.25}))
