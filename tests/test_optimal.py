"""The least-effort control inside the tube (crtube.controller.optimal): its CasADi model against
the plant FMU, its transcription against closed-form optima, its trajectory replayed through the
FMU, grid refinement, the built-in laws against it, and bad input."""

from __future__ import annotations

import ctypes
import math
import sys

import numpy as np
import pytest
from click.testing import CliRunner

ca = pytest.importorskip("casadi")

from crtube.cli.main import cli
from crtube.controller import Result, nominal, optimal_model, paper_case
from crtube.controller import transcription as tr
from crtube.controller.layouts import record_columns
from crtube.controller.optimal import compare, holding_effort, optimal, replay

SHORT = 0.3  # [s]: the paper cases' transient and some tracking, in a few seconds of solving


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


PARAMETER_SETS = {
    "paper": dict(nominal.DEFAULTS),
    "unequal-J-b-hanging": {**nominal.DEFAULTS, "l1": 0.25, "l2": 0.35, "m1": 0.02, "m2": 0.015, "J1": 3.06e-7,
                            "J2": 1.5e-7, "b1": 0.01, "b2": 0.02, "mounting": 1},
    "horizontal": {**nominal.DEFAULTS, "l1": 0.31, "l2": 0.27, "J2": 3.06e-7, "b1": 0.005, "mounting": 2},
}


@pytest.mark.parametrize("case", sorted(PARAMETER_SETS))
def test_casadi_model_matches_the_plant_fmu(case, plant, vr):
    """The CasADi dynamics against the FMU's derivatives, at and near theta = 0 (where naive
    evaluation fails), across the series' switch at |theta| = 1, and at random states."""
    params = PARAMETER_SETS[case]
    fmu = plant("ModelExchange", params)
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    f = ca.Function("f", [x, u], [optimal_model.state_rate(ca, params, x, u)])
    rng = np.random.default_rng(2112)
    special = [(0.0, 0.0), (1e-12, -1e-12), (1e-7, 1e-7), (-1e-9, 2.5), (1.0 - 1e-12, -1.0), (1.0 + 1e-12, 0.3)]
    worst = 0.0
    for th in special + [tuple(rng.uniform(-np.pi, np.pi, 2)) for _ in range(40)]:
        om, tau = rng.uniform(-20, 20, 2), rng.uniform(-5, 5, 2)
        fmu.setReal([vr["tau1"], vr["tau2"]], list(tau))
        xs, dx = np.array([*th, *om]), np.zeros(4)
        fmu.setContinuousStates(_ptr(xs), 4)
        fmu.getDerivatives(_ptr(dx), 4)
        got = np.asarray(f(xs, tau)).ravel()
        err = np.abs(got - dx).max() / np.abs(dx).max()
        worst = max(worst, err)
        assert err <= 1e-12, f"theta = {th}: relative error {err:.2e}"
    print(f"{case}: worst relative error {worst:.1e}")


def test_casadi_model_derivatives_are_finite_at_zero():
    """The selected Taylor branch hides the closed form's 0/0 from the derivatives too."""
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    rate = optimal_model.state_rate(ca, nominal.DEFAULTS, x, u)
    z = ca.vertcat(x, u)
    H = ca.Function("H", [z], [ca.jacobian(rate, z), ca.hessian(ca.sum1(rate), z)[0]])
    for th in ([0.0, 0.0], [1e-9, 0.0], [0.0, -1e-9]):
        jac, hess = (np.asarray(a) for a in H(np.array([*th, 0.3, -0.2, 0.1, 0.05])))
        assert np.isfinite(jac).all() and np.isfinite(hess).all()


def _double_integrator(ca, x, u, q):
    return ca.vertcat(x[1], u[0])


def _reach(T: float, horizon: float, h: float, u_max: float, hold: str) -> tr.Problem:
    """x'' = u from rest, x >= 1 from t = T on: min-energy reach of x = 1 at T, v(T) free."""
    n = round(horizon / h)
    lower, upper = np.full((n + 1, 2), -np.inf), np.full((n + 1, 2), np.inf)
    lower[round(T / h):, 0] = 1.0
    return tr.Problem(_double_integrator, np.zeros(2), h, n, 1, lower, upper, u_max=u_max, hold=hold)


def _discrete_optimum(T: float, h: float, u_max: float) -> float:
    """The sampled problem's optimum: x(T) = Σ g_k u_k with g_k = h (T - t_k - h/2), so
    u_k = min(c g_k, u_max) with c from x(T) = 1 (the first m intervals saturated)."""
    n = round(T / h)
    g = h * (T - np.arange(n) * h - h / 2)
    for m in range(n + 1):
        c = (1.0 - u_max * g[:m].sum()) / np.sum(g[m:] ** 2)
        if (m == 0 or c * g[m - 1] >= u_max) and (m == n or c * g[m] <= u_max):
            u = np.minimum(c * g, u_max)
            return float(h * np.sum(u * u))
    raise AssertionError("no saturation count fits")


def _continuous_optimum(T: float, u_max: float) -> float:
    """u = min(u_max, c (T - t)); the unsaturated tail s = u_max/c from x(T) = u_max (T²/2 - s²/6) = 1."""
    s = math.sqrt(3 * T * T - 6 / u_max)
    assert 0 < s < T  # the bound is active: 2/T² < u_max < 3/T²
    return u_max * u_max * (T - 2 * s / 3)


def test_double_integrator_with_active_box_matches_closed_forms():
    T, u_max, h = 1.0, 2.5, 1e-3
    sampled = tr.solve(_reach(T, 1.5, h, u_max, "sampled"))
    assert sampled.status == "ok", sampled.message
    assert np.max(np.abs(sampled.u)) <= u_max
    assert sampled.cost == pytest.approx(_discrete_optimum(T, h, u_max), rel=1e-6)
    continuous = tr.solve(_reach(T, 1.5, h, u_max, "continuous"))
    assert continuous.status == "ok", continuous.message
    assert continuous.cost == pytest.approx(_continuous_optimum(T, u_max), rel=1e-6)


def test_double_integrator_sampled_optimum_converges_with_order_two():
    T, u_max = 1.0, 2.5
    exact = _continuous_optimum(T, u_max)
    errors = [tr.solve(_reach(T, 1.2, h, u_max, "sampled")).cost - exact for h in (8e-3, 4e-3, 2e-3)]
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(2)]
    print(f"sampled - continuous optimum: {errors}, orders {orders}")
    assert all(e > 0 for e in errors)  # holding the torque can only cost more
    assert all(1.8 < p < 2.2 for p in orders)


@pytest.fixture(scope="module")
def case1_short():
    return optimal(paper_case(1), h=1e-3, duration=SHORT)


def test_paper_case_optimum_replays_inside_the_tube(case1_short):
    r = case1_short
    assert r.status == "ok", r.message
    assert list(r.series.columns) == list(record_columns(0))
    back = replay(r)
    m, b = r.metrics(), back.metrics()
    assert back.status == "ok", back.message
    assert min(b["min_margin_1"], b["min_margin_2"]) >= 0.0
    assert b["int_u2"] == pytest.approx(m["int_u2"], rel=1e-6)
    drift = np.abs(back.series[["theta1", "theta2"]].to_numpy() - r.series[["theta1", "theta2"]].to_numpy()).max()
    assert drift < 1e-9  # the same RK4 steps: only round-off and IPOPT's defect tolerance apart
    assert r.solver["max_defect"] < 1e-8


def test_holding_effort_and_effort_above_it(case1_short):
    m = case1_short.metrics()
    assert m["holding_int_u2"] == pytest.approx(holding_effort(paper_case(1), duration=SHORT), rel=1e-12)
    assert m["above_holding"] == pytest.approx(m["int_u2"] - m["holding_int_u2"])
    # u_s = K(y_r) by the nominal model against the stiffness alone, to within gravity's ~1 %
    k = nominal.DEFAULTS["E"] * nominal.DEFAULTS["I"] / nominal.DEFAULTS["l1"]
    t = np.linspace(0, SHORT, 3001)
    yr = np.array([0.2, 0.3])[:, None] + np.sin(2 * t)[None, :]
    assert m["holding_int_u2"] == pytest.approx(np.trapezoid(np.sum((k * yr) ** 2, axis=0), t), rel=0.05)


def test_grid_refinement_converges():
    sc = paper_case(1)
    costs = [optimal(sc, h=h, duration=0.2, compiled=False).metrics()["int_u2"] for h in (4e-3, 2e-3, 1e-3)]
    d1, d2 = costs[0] - costs[1], costs[1] - costs[2]
    order = math.log2(abs(d1) / abs(d2))
    print(f"costs {costs}, measured order {order:.2f}")
    assert d1 > 0 and d2 > 0 and 1.0 < order < 3.0


def test_continuous_hold_brackets_the_sampled_optimum(case1_short):
    cont = optimal(paper_case(1), h=1e-3, duration=SHORT, hold="continuous", compiled=False)
    assert cont.status == "ok", cont.message
    # holding each torque over h can only cost more than the limit the two holds approach
    assert cont.metrics()["int_u2"] < case1_short.metrics()["int_u2"]
    assert cont.metrics()["int_u2"] == pytest.approx(case1_short.metrics()["int_u2"], rel=1e-3)


def test_no_law_that_keeps_the_tube_spends_less_than_the_optimum():
    """On the loop's own grid (h = sim.h, one RK4 step each, no margin) a law's sampled run is a
    feasible point of the problem, so its ∫uᵀu cannot be below the optimum."""
    h = 2e-4
    sc = paper_case(1).with_overrides([f"sim.h={h}", "sim.record_every=2e-4"])
    best = optimal(sc, duration=0.12, margin=0.0, substeps=1, compiled=False)
    assert best.status == "ok", best.message
    table = compare(sc, best).set_index("law")
    print(table.drop(columns="message").to_string())
    kept = table[table.status == "ok"].drop(index="optimal")
    assert {"proposed", "robust"} <= set(kept.index)
    assert (kept.int_u2 >= best.metrics()["int_u2"] * (1 - 1e-9)).all()


def test_tube_too_narrow_for_u_max_is_infeasible_not_an_error():
    sc = paper_case(1).with_overrides(["disturbances.u_max=0.2"])
    r = optimal(sc, h=4e-3, duration=0.1, compiled=False)
    assert r.status == "infeasible"
    assert "no control with |u| <= 0.2" in r.message and "IPOPT" in r.message
    assert not r.success and r.series.empty


def test_initial_state_outside_the_tube_is_infeasible():
    r = optimal(paper_case(1), h=4e-3, duration=SHORT, margin=0.3)  # e1(0) sits at eps = 0.77
    assert r.status == "infeasible"
    assert r.message.startswith("the initial state θ1(0) = 0 is outside its bounds")
    p = tr.Problem(_double_integrator, np.array([2.0, 0.0]), 0.1, 5, 1, np.full((6, 2), -1.0), np.full((6, 2), 1.0))
    assert tr.solve(p).status == "infeasible"


def test_cli_writes_the_record_and_refuses_bad_input(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    res = runner.invoke(cli, ["optimal", "--case", "paper1", "--h", "4e-3", "--duration", "0.2", "--out", "opt.parquet"])
    assert res.exit_code == 0, res.output
    assert "optimal ∫uᵀu =" in res.output and "Solve_Succeeded" in res.output and "CPU" in res.output
    back = Result.from_parquet("opt.parquet")
    assert back.method == "optimal" and len(back.series) == 51
    bad = runner.invoke(cli, ["optimal", "--case", "paper1", "--h", "-1"])
    assert bad.exit_code == 2 and "h: -1.0 must be finite, > 0" in bad.output
    narrow = runner.invoke(cli, ["optimal", "--case", "paper1", "--h", "4e-3", "--duration", "0.1",
                                 "--set", "disturbances.u_max=0.2"])
    assert narrow.exit_code == 1 and "infeasible" in narrow.output and "Traceback" not in narrow.output


def test_missing_casadi_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "casadi", None)
    with pytest.raises(ImportError, match=r"pip install 'crtube\[optimal\]'"):
        optimal(paper_case(1), h=4e-3, duration=0.1)
    res = CliRunner().invoke(cli, ["optimal", "--case", "paper1", "--h", "4e-3"])
    assert res.exit_code == 2
    assert res.output.strip().splitlines() == [
        "crtube: error: the optimal-control problem needs CasADi with IPOPT: pip install 'crtube[optimal]'"]


@pytest.mark.slow
def test_compiled_and_uncompiled_derivatives_give_the_same_optimum():
    sc = paper_case(2)
    fast = optimal(sc, h=2e-3, duration=0.5, compiled=True)
    plain = optimal(sc, h=2e-3, duration=0.5, compiled=False)
    assert fast.solver["code"] == "compiled" and plain.solver["code"].startswith("uncompiled")
    assert fast.metrics()["int_u2"] == pytest.approx(plain.metrics()["int_u2"], rel=1e-10)
