"""The small-signal analysis of the sampled loop: its regression figures, its linear algebra
against a closed form, its plant step against RK4 of the FMU, and its verdict against simulation."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from click.testing import CliRunner
from crtube.cli.main import cli
from crtube.controller import analyze, engine, paper_case, simulate, stiff
from crtube.controller.analyze import Blocks, closed_loop

ROBUST = 'controller.law="robust"'


def robust(h: float, delay: int = 0, case: int = 1, *more: str):
    return paper_case(case).with_overrides([ROBUST, f"sim.h={h}", f"disturbances.delay_steps={delay}", *more])



def _central_jacobian(f, z0: np.ndarray) -> np.ndarray:
    """The Jacobian of ``f`` at ``z0`` by central differences, a step of 1e-6 relative (at least 1e-6)."""
    cols = []
    for j in range(z0.size):
        dz = 1e-6 * max(1.0, abs(z0[j]))
        zp, zm = z0.copy(), z0.copy()
        zp[j] += dz
        zm[j] -= dz
        cols.append((f(zp) - f(zm)) / (2 * dz))
    return np.array(cols).T

def test_robust_law_on_the_paper_plant_holds_without_delay_and_not_with_one_sample():
    fast, slow = analyze(robust(1e-4)), analyze(robust(1e-3))
    assert fast.rho < 1 and slow.rho < 1
    # the set-valued sliding step is deadbeat in s, so z decays as dz/dt = -mu z: exp(-mu h) per sample
    assert fast.rho == pytest.approx(math.exp(-1000 * 1e-4), abs=1e-3)
    assert slow.rho == pytest.approx(0.354, abs=2e-3)
    delayed_fast, delayed_slow = analyze(robust(1e-4, 1)), analyze(robust(1e-3, 1))
    assert delayed_slow.rho > 1
    assert delayed_fast.rho == pytest.approx(1.153, abs=2e-3) and delayed_slow.rho == pytest.approx(1.778, abs=2e-3)
    assert (fast.delay_margin, slow.delay_margin, delayed_slow.delay_margin) == (1, 1, 0)
    # the growing mode of the delayed loop oscillates: a complex pair, negative damping
    assert delayed_slow.damping < 0 and 0 < delayed_slow.frequency < 500
    for a in (fast, slow, delayed_fast, delayed_slow):
        assert a.step_check < 1e-5  # the difference steps at 4x give the same radius


def test_the_delay_line_gives_the_closed_forms_characteristic_roots():
    # one plant state x' = a x + b u measured as y = (x, 0, 0, 0), u = k y(k - d): z^(d+1) - a z^d - b k = 0
    a, b, k = 0.9, 0.5, -0.7
    c = np.zeros((4, 1))
    c[0, 0] = 1.0
    ly = np.zeros((2, 4))
    ly[0, 0] = k
    blocks = Blocks(np.array([[a]]), np.array([[b, 0.0]]), c, ly, np.zeros((2, 0)), np.zeros((0, 4)),
                    np.zeros((0, 0)))
    for d in range(4):
        eig = np.linalg.eigvals(closed_loop(blocks, d))
        roots = np.roots([1.0, -a, *([0.0] * (d - 1)), -b * k] if d else [1.0, -(a + b * k)])
        assert np.sort_complex(eig[np.abs(eig) > 1e-12]) == pytest.approx(np.sort_complex(roots), abs=1e-12)


def test_the_plants_period_map_is_rk4_of_the_fmu_about_rest():
    from crtube.controller.analyze import STEP, _operating_point, _PlantAtRest
    sc = robust(1e-3, 0, 1, "sim.substeps=3")
    prep = engine.Prepared(sc)
    rest = _PlantAtRest(prep, _operating_point(prep))
    f, y = rest.evaluate(rest.xs, rest.u)
    assert np.max(np.abs(f)) < 1e-9 and y[:2] == pytest.approx(_operating_point(prep).theta, abs=1e-12)
    p = rest.one_period(prep.h, 3, stiff.RK4, STEP)

    def period(x, u, d):  # three classical RK4 steps of the FMU's derivatives under the held torque and forces
        dt = prep.h / 3
        for _ in range(3):
            k1 = rest.evaluate(x, u, d)[0]
            k2 = rest.evaluate(x + dt / 2 * k1, u, d)[0]
            k3 = rest.evaluate(x + dt / 2 * k2, u, d)[0]
            k4 = rest.evaluate(x + dt * k3, u, d)[0]
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return x

    direct = _central_jacobian(lambda z: period(z[:4], z[4:6], z[6:]), np.concatenate([rest.xs, rest.u, rest.d]))
    assert p.phi == pytest.approx(direct[:, :4], rel=1e-6, abs=1e-9)
    assert p.gamma == pytest.approx(direct[:, 4:6], rel=1e-6, abs=1e-9)
    # the joint torques d1, d2 act as the torque does; the tip force bends both sections
    assert p.gamma_d[:, :2] == pytest.approx(p.gamma, rel=1e-6, abs=1e-12)
    assert p.gamma_d == pytest.approx(direct[:, 6:], rel=1e-6, abs=1e-9) and np.all(np.abs(p.gamma_d[2:, 2]) > 0)
    assert p.c_theta == pytest.approx(p.c[:2], abs=0)   # without a sensor the law reads the plant's own angles


def test_the_plants_period_map_is_the_loops_own_ros2_step_about_rest():
    # the rod takes ROS2 (sim.integrator = "auto"): its linearisation against stiff.ros2 itself
    from crtube.controller.analyze import STEP, _operating_point, _PlantAtRest
    sc = paper_case(2).with_overrides([ROBUST, 'plant.model="rod"', "plant.segments=2", "sim.h=1e-3",
                                       "sim.substeps=2"])
    prep = engine.Prepared(sc)
    rest = _PlantAtRest(prep, _operating_point(prep))
    n = rest.n
    phi, gamma = rest.one_period(prep.h, 2, stiff.ROS2, STEP)[:2]
    ws = engine.scratch(0, 0, n, stiff.ROS2)

    def period(x, u):
        rest.evaluate(x, u)  # sets the torque the steps hold
        x = x.copy()
        for sub in range(2):
            assert stiff.ros2(rest.fns, rest.comp, prep.h / 2 * sub, prep.h / 2, x, ws) == 0
        return x

    direct = _central_jacobian(lambda z: period(z[:n], z[n:]), np.concatenate([rest.xs, rest.u]))
    scale = np.max(np.abs(direct))
    assert np.max(np.abs(phi - direct[:, :n])) < 1e-6 * scale
    assert np.max(np.abs(gamma - direct[:, n:])) < 1e-6 * np.max(np.abs(direct[:, n:]))


def test_the_assembled_loop_is_the_one_step_maps_jacobian():
    # the whole loop as one map of (plant, memory, delay line) over a period, differentiated directly
    from crtube.controller import Controller
    from crtube.controller.analyze import STEP, _fixed_memory, _operating_point, _PlantAtRest
    from crtube.controller.layouts import Memory
    sc = robust(1e-3, 1)
    prep = engine.Prepared(sc)
    point = _operating_point(prep)
    rest = _PlantAtRest(prep, point)
    ctl = Controller(sc)
    mem0 = _fixed_memory(ctl, prep, point, rest)
    keep = [j for j in range(mem0.size) if j != Memory.primed]
    zero = np.zeros(2)

    def one_period(state):
        xs, buf = state[:4], state[-4:]
        mem = mem0.copy()
        mem[keep] = state[4:-4]
        ctl.memory = mem
        u = np.array(ctl.step(point.t, buf[:2], buf[2:], point.yr, zero, zero, prep.h))
        measured = rest.evaluate(xs, u)[1][:4]   # what the law reads
        k1 = rest.evaluate(xs, u)[0]
        k2 = rest.evaluate(xs + prep.h / 2 * k1, u)[0]
        k3 = rest.evaluate(xs + prep.h / 2 * k2, u)[0]
        k4 = rest.evaluate(xs + prep.h * k3, u)[0]
        return np.concatenate([xs + prep.h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), ctl.memory[keep], measured])

    x0 = np.concatenate([rest.xs, mem0[keep], rest.evaluate(rest.xs, rest.u)[1][:4]])
    assert one_period(x0) == pytest.approx(x0, abs=1e-9)  # a fixed point
    jac = np.empty((x0.size, x0.size))
    for j in range(x0.size):
        dx = STEP * (1e-2 if j in (0, 1, x0.size - 4, x0.size - 3) else max(1.0, abs(x0[j])))
        xp, xm = x0.copy(), x0.copy()
        xp[j] += dx
        xm[j] -= dx
        jac[:, j] = (one_period(xp) - one_period(xm)) / (2 * dx)
    assert np.max(np.abs(np.linalg.eigvals(jac))) == pytest.approx(analyze(sc).rho, rel=1e-6)


def test_the_dominant_mode_is_the_decay_the_loop_shows():
    # case 2 holds y_r still on [2, 4) s: after the slope change at 2 s the error returns to the
    # tube's centre at the loop's slowest rate, per sample the dominant eigenvalue
    sc = robust(1e-4, 0, 2, "sim.record_every=1e-4")
    a = analyze(sc)
    series = simulate(sc, duration=2.01).series
    e = series.loc[series.t > 2.0 - 1e-9, "e1"].to_numpy()
    dev = np.abs(e[10:60] - e[-1])
    ratio = np.exp(np.polyfit(np.arange(dev.size), np.log(dev), 1)[0])
    assert a.frequency == 0.0 and ratio == pytest.approx(a.rho, abs=2e-3)


def test_a_law_without_mu_and_one_with_a_range():
    pd = analyze(paper_case(1).with_overrides(['controller.law="computed_torque_pd"', "sim.h=1e-3"]))
    assert math.isnan(pd.mu) and pd.rho_by_mu == ()
    paper = analyze(paper_case(1).with_overrides(["sim.h=1e-4"]))
    mus = [m for m, _ in paper.rho_by_mu]
    assert mus[0] == pytest.approx(1.0) and mus[-1] == pytest.approx(1000.0)  # delta (after Tp) to mu_max
    assert paper.rho == max(r for _, r in paper.rho_by_mu)


def test_the_rod_plant_is_analysed_through_its_fmu():
    a = analyze(paper_case(2).with_overrides([ROBUST, 'plant.model="rod"', "plant.segments=2", "sim.h=1e-4"]))
    assert a.states > 32 and a.rho > 1  # the robust law's deadbeat step against the rod's flexible modes


def test_a_bench_build_is_analysed_with_the_drive_or_the_filter_alone():
    # the bench build carries the tensions and the filter's states either way; the one the scenario
    # leaves out has no dynamics (Newton was singular on it) and is not a state of the loop
    base = paper_case(2).with_overrides(['controller.law="robust_flex"', 'plant.model="rod"', "plant.segments=2",
                                         "sim.h=1e-3", "disturbances.delay_steps=1", "controller.mu_max=20"])
    plain = analyze(base)
    drive = analyze(base.with_overrides(['drive.model="tendon"']))
    sensor = analyze(base.with_overrides(["sensor.omega_f=300"]))
    both = analyze(base.with_overrides(['drive.model="tendon"', "sensor.omega_f=300"]))
    # four tensions and robust_flex's model of the drive's two torques; the filter's four states
    assert (drive.states, sensor.states, both.states) == (plain.states + 6, plain.states + 4, plain.states + 10)
    for a in (drive, sensor, both):
        assert a.torque == pytest.approx(plain.torque, rel=1e-9) and a.rho < 1
    # the law inverts the drive: its loop is the ideal torque source's to four digits
    assert drive.rho == pytest.approx(plain.rho, abs=1e-4)


def test_cli_prints_the_analysis_and_refuses_bad_input():
    runner = CliRunner()
    out = runner.invoke(cli, ["analyze", "--case", "paper1", "--controller", "robust", "--set", "sim.h=1e-3"])
    assert out.exit_code == 0, out.output
    assert out.output.startswith("spectral radius: 0.35") and "delay margin: 1 sample" in out.output
    js = runner.invoke(cli, ["analyze", "--case", "paper1", "--controller", "robust", "--set", "sim.h=1e-3",
                             "--set", "disturbances.delay_steps=1", "--json"])
    d = json.loads(js.output)
    assert d["rho"] == pytest.approx(1.778, abs=2e-3) and d["delay_margin"] == 0
    bad = runner.invoke(cli, ["analyze", "--case", "paper1", "--set", "sim.h=-1"])
    assert bad.exit_code == 2 and bad.output.startswith("crtube: error: sim.h")
    neither = runner.invoke(cli, ["analyze"])
    assert neither.exit_code == 2
    weak = runner.invoke(cli, ["analyze", "--case", "paper1", "--set", "disturbances.u_max=1.0"])
    assert weak.exit_code == 2 and weak.output.startswith("crtube: error: disturbances.u_max: holding the tube's")
    # a tendon drive whose pairs deliver 0.02 N.m: its tensions saturate before the tube's centre is held
    slack = runner.invoke(cli, ["analyze", "--case", "paper2", "--set", 'drive.model="tendon"', "--set", "drive.T0=9",
                                "--set", "drive.T_max=10"])
    assert slack.exit_code == 2 and slack.output.startswith("crtube: error: drive.T_max: holding the tube's centre")


# Cells of h, delay, law, Tp, mismatch and plant: the analysis's verdict against a short run's.
R = ROBUST
CELLS = [
    (1, [R, "sim.h=1e-4"]), (1, [R, "sim.h=1e-3"]), (1, [R, "sim.h=1.5e-3"]),
    (1, [R, "sim.h=2.5e-3"]),  # the actor-critic's forward-Euler step, 1 - Gamma mu h = -1.5 per sample
    (1, [R, "sim.h=1e-4", "disturbances.delay_steps=1"]), (1, [R, "sim.h=1e-3", "disturbances.delay_steps=1"]),
    (1, [R, "sim.h=1e-4", "disturbances.delay_steps=2"]), (1, [R, "sim.h=1e-3", "disturbances.delay_steps=2"]),
    (3, [R, "sim.h=1e-3", "disturbances.delay_steps=1"]),
    (1, [R, "sim.h=1e-3", "controller.mu_max=100", "controller.delta=100"]),
    (1, [R, "sim.h=1e-3", "controller.mu_max=100", "controller.delta=100", "disturbances.delay_steps=1"]),
    (1, [R, "sim.h=1e-3", "controller.mu_max=30", "controller.delta=30", "controller.L_obs=100",
         "disturbances.delay_steps=1"]),
    (1, [R, "sim.h=1e-3", "controller.L_obs=200", "disturbances.delay_steps=1"]),
    (1, [R, "sim.h=1e-3", "mismatch.m=1.5"]), (1, [R, "sim.h=1e-3", "mismatch.E=0.7", "disturbances.delay_steps=1"]),
    (1, [R, "sim.h=1e-4", "mismatch.m=1.3", "disturbances.delay_steps=1"]),
    (1, [R, "sim.h=1e-4", "mismatch.m=2", "disturbances.delay_steps=1"]),
    (1, ["sim.h=1e-4"]), (1, ["sim.h=5e-4"]), (1, ["sim.h=1e-4", "disturbances.delay_steps=1"]),
    (1, ["sim.h=1e-4", "controller.Tp=0.5"]), (1, ["sim.h=1e-4", "controller.Tp=0.5", "disturbances.delay_steps=4"]),
    (1, ["sim.h=1e-4", "controller.Tp=0.5", "disturbances.delay_steps=6"]),
    (1, ['controller.law="no_rl"', "sim.h=1e-4", "disturbances.delay_steps=1"]),
    (1, ['controller.law="const_mu"', "sim.h=1e-4"]),
    (1, ['controller.law="computed_torque_pd"', "sim.h=1e-3"]),
    (1, ['controller.law="computed_torque_pd"', "sim.h=1e-3", "disturbances.delay_steps=1"]),
    (1, ['controller.law="computed_torque_pd"', "sim.h=1e-2"]),
    (1, ['controller.law="pt_smc"', "sim.h=1e-3"]),
    (2, [R, 'plant.model="rod"', "plant.segments=2", "sim.h=1e-4"]),
    # the sensor's low-pass: the law reads its output, whose lag the direct-drive law does not survive
    (2, [R, "sim.h=1e-3", "sensor.omega_f=2000"]), (2, ["sim.h=1e-4", "sensor.omega_f=300"]),
]
DURATION = 1.0        # [s]: at least 0.5 s after t* (at most 0.5 s) for an unstable mode to show
WINDOW = 0.1          # [s] at the end of the run
OSCILLATING = 0.01    # [N.m]: largest |u_(k+1) - 2 u_k + u_(k-1)| in WINDOW above which the loop is not at rest


def simulated_verdict(sc) -> tuple[bool, str]:
    """(held, what the run showed): held = completed, and the torque at rest to second differences
    below OSCILLATING in the last WINDOW (an unstable loop the nonlinearity bounds limit-cycles)."""
    r = simulate(sc, duration=DURATION)
    if not r.status.completed:
        return False, str(r.status)
    s = r.series
    u = s.loc[s.t >= s.t.iloc[-1] - WINDOW, ["u1", "u2"]].to_numpy()
    wiggle = float(np.max(np.abs(np.diff(u, 2, axis=0))))
    return wiggle < OSCILLATING, f"{r.status}, max |Δ²u| {wiggle:.2g} N·m"


@pytest.mark.slow
def test_the_spectral_radius_predicts_what_a_run_does():
    print("\n| case | settings | ρ | delay margin | run |\n|---|---|---|---|---|")
    wrong = []
    for case, sets in CELLS:
        h = next(float(x.split("=")[1]) for x in sets if x.startswith("sim.h="))
        sc = paper_case(case).with_overrides([*sets, f"sim.record_every={h}"])
        a = analyze(sc)
        held, shown = simulated_verdict(sc)
        print(f"| {case} | {', '.join(sets)} | {a.rho:.4g} | {a.delay_margin} | {shown} |")
        if held != (a.rho < 1):
            wrong.append((case, sets, a.rho, shown))
    assert len(CELLS) >= 20 and not wrong


def test_the_campaign_columns_are_the_analysis_radius_and_wall_and_nan_where_it_does_not_apply():
    from crtube.controller.analyze import predictions
    sc = robust(1e-3, 1)
    unstable = predictions(sc)
    assert unstable.rho == analyze(sc).rho > 1 and math.isnan(unstable.force_scale)   # no forced response
    assert predictions(robust(1e-3, 0)).force_scale == math.inf   # stable, and no sinusoid: no wall
    held = sc.with_overrides(["disturbances.u_max=1.0"])  # the actuators cannot hold the tube's centre
    assert all(math.isnan(x) for x in predictions(held))
    forced = _heartbeat(2.0)
    a = analyze(forced)
    assert predictions(forced) == (a.rho, a.force_scale) and 0 < a.force_scale < math.inf


# robust_flex on the paper plant holding y_r still: after the start's transient the error is the
# loop's steady response to the heartbeat's tip force alone
STILL = ['controller.law="robust_flex"', "sim.h=1e-3", "disturbances.delay_steps=1", "reference.offset=[0.5, 0.6]",
         "reference.slopes=[0.0, 0.0, 0.0, 0.0, 0.0]", "initial.theta=[0.5, 0.6]", "sim.duration=4.0",
         "sim.record_every=1e-3"]


def _heartbeat(amplitude: float):
    return paper_case(3).with_overrides(
        [*STILL, f'disturbances.components.heart={{kind="tip_sine", amplitude={amplitude}, frequency=1.2}}'])


def test_the_forced_response_is_the_runs_steady_sinusoid_through_the_transformation():
    unit = analyze(_heartbeat(1.0))
    assert unit.half_width == pytest.approx((0.005, 0.005))   # q_inf = 0.01 rad, the tube's centre at e = 0
    for k in (0.25, 0.8, 1.25):   # the logit's inner branch, its tangent, beyond the wall
        a = analyze(_heartbeat(k * unit.force_scale))
        assert a.forced_error == pytest.approx(np.array(unit.forced_error) * k * unit.force_scale, rel=1e-9)
        s = simulate(_heartbeat(k * unit.force_scale)).series
        w = s.loc[s.t >= 2.0]
        measured = np.abs(w[["theta1", "theta2"]].to_numpy() - w[["yr1", "yr2"]].to_numpy()).max(axis=0)
        assert measured == pytest.approx(np.array(a.forced_offset), rel=0.02)
        assert (np.max(measured / np.array(a.half_width)) < 1.0) == (k < 1.0)   # the wall at force_scale
    # at a small force the transformation is linear: the offset is the linear loop's error
    small = analyze(_heartbeat(0.05 * unit.force_scale))
    assert small.forced_offset == pytest.approx(small.forced_error, rel=2e-3)


def test_the_transformations_balance_and_reach():
    from crtube.controller.forced_response import LOGIT_PEAK, TANGENT_REACH
    from crtube.controller.forced_response import offset as _offset
    from crtube.controller.layouts import Law
    from crtube.controller.robust_flex import EPS_LINEAR
    assert LOGIT_PEAK == pytest.approx(0.22387, abs=1e-5) and TANGENT_REACH == pytest.approx(LOGIT_PEAK + EPS_LINEAR)
    assert _offset(LOGIT_PEAK, Law.robust) == pytest.approx(0.5 - EPS_LINEAR, abs=1e-6)   # the logit's peak
    assert _offset(LOGIT_PEAK + 1e-6, Law.robust) == math.inf                               # beyond it, none
    assert _offset(TANGENT_REACH, Law.robust_flex) == pytest.approx(0.5)                   # the wall
    assert _offset(0.3, Law.computed_torque_pd) == 0.3                                      # a law on e itself
    q = 0.1
    o = _offset(q, Law.proposed)   # z/r of the logit there is q
    assert (0.25 - o * o) * math.log((0.5 + o) / (0.5 - o)) == pytest.approx(q, rel=1e-12)


def test_the_forced_line_says_when_its_steady_state_comes():
    # the quick robustness map's paper-law cell that holds a torque beyond its predicted wall: the
    # loop's slowest mode outlasts the 0.75 s the run has after t*, so the run never sees the steady state
    torque = 'disturbances.components.torque={kind="sine", amplitude=0.001, frequency=0.25, phase=0.0, joints=[1, 2]}'
    sc = paper_case(1).with_overrides(["sim.h=1e-4", "sim.duration=1.0", torque])
    a = analyze(sc)
    assert a.force_scale < 1 and a.time_constant == pytest.approx(1e-4 / -math.log(a.rho), rel=1e-12)
    assert a.time_constant > sc.sim["duration"] - a.t
    assert a.summary().endswith(f"the wall at {a.force_scale:.3g} x their amplitudes, in the steady state "
                                f"(the slowest mode's time constant {a.time_constant:.3g} s)")
    assert a.to_dict()["time_constant"] == a.time_constant
    assert dataclasses.replace(a, rho=0.0).time_constant == 0.0   # deadbeat: no log of 0
    assert dataclasses.replace(a, rho=1.0).to_dict()["time_constant"] is None


def test_analyze_at_a_later_time_and_its_errors():
    sc = paper_case(2).with_overrides(['controller.law="robust_flex"', "sim.h=1e-3"])
    late = analyze(sc, at=3.0)
    assert late.t == pytest.approx(3.0) and late.theta != analyze(sc).theta
    with pytest.raises(ValueError, match=r"^at: 0.1 s is before t\* = max\(Tp, Tc\) = 0.25 s"):
        analyze(sc, at=0.1)
    out = CliRunner().invoke(cli, ["analyze", "--case", "paper3", "--controller", "robust_flex", "--set", "sim.h=1e-3",
                                   "--set", 'disturbances.components.heart={kind="tip_sine", amplitude=1, frequency=1.2}',
                                   "--at", "1.0", "--json"])
    assert out.exit_code == 0, out.output
    d = json.loads(out.output)
    assert d["t"] == pytest.approx(1.0) and d["force_scale"] > 1 and len(d["forced_offset"]) == 2
    bad = CliRunner().invoke(cli, ["analyze", "--case", "paper2", "--at", "0.1"])
    assert bad.exit_code == 2 and bad.output.startswith("crtube: error: at: 0.1 s is before t*")
    none = json.loads(CliRunner().invoke(cli, ["analyze", "--case", "paper3", "--json"]).output)
    assert none["force_scale"] is None and none["forced_error"] == [0.0, 0.0]   # no sinusoid: no wall
    assert d["time_constant"] == pytest.approx(1e-3 / -math.log(d["rho"]))
    # an unstable loop has no forced response, which is said only where there are sinusoids
    unstable = ["analyze", "--case", "paper1", "--controller", "robust", "--set", "sim.h=1e-3",
                "--set", "disturbances.delay_steps=1"]
    assert "sinusoidal" not in CliRunner().invoke(cli, unstable).output
    sine = 'disturbances.components.heart={kind="tip_sine", amplitude=1, frequency=1.2}'
    assert CliRunner().invoke(cli, [*unstable, "--set", sine]).output.rstrip().endswith(
        "sinusoidal disturbances: no forced response (the loop is unstable)")
