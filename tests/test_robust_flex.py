"""robust_flex, the law for a bench robot: its predictor against the delay that breaks the robust
law, the bench targets on the paper plant, the sensor's encoder and rates, what it refuses."""

from __future__ import annotations

import math

import numpy as np
import pytest
from crtube.controller import Controller, analyze, paper_case, references, simulate
from crtube.controller.robust_flex import observer_gains

FLEX = 'controller.law="robust_flex"'
TIP = ['disturbances.components.resp={kind="tip_sine", amplitude=0.5, frequency=0.25}',
       'disturbances.components.heart={kind="tip_sine", amplitude=0.2, frequency=1.2}']
BENCH = ["sim.h=1e-3", "disturbances.delay_steps=1", "disturbances.theta_noise=1e-4", "sensor.resolution=1e-4",
         'sensor.rates="estimated"', *TIP]


@pytest.mark.parametrize("delay", [1, 2])
def test_the_predictor_holds_the_delay_at_1_khz_where_the_robust_law_diverges(delay):
    sets = ["sim.h=1e-3", f"disturbances.delay_steps={delay}", "sim.duration=1.0"]
    robust = paper_case(1).with_overrides(['controller.law="robust"', *sets])
    flex = paper_case(1).with_overrides([FLEX, *sets])
    assert simulate(robust).status == "diverged" and analyze(robust).rho > 1
    assert simulate(flex).status == "ok" and analyze(flex).rho < 1


def test_the_bench_targets_on_the_paper_plant_case_1():
    sc = paper_case(1).with_overrides([FLEX, *BENCH])
    r = simulate(sc)
    m = r.metrics()
    assert r.status == "ok"
    assert m["torque_hf_rms_1"] < 0.05 and m["torque_hf_rms_2"] < 0.05
    # the analysis' torque noise (encoder step as uniform noise) is the jitter the run shows, within 25 %
    a = analyze(sc)
    assert a.rho < 1
    for i in (0, 1):
        assert a.torque_noise[i] == pytest.approx(m[f"torque_hf_rms_{i + 1}"], rel=0.25)


def test_the_encoder_gives_whole_counts_and_estimated_rates_reach_no_law_that_reads_them():
    q = 1e-3
    r = simulate(paper_case(1).with_overrides([FLEX, "sim.h=1e-3", "sim.duration=0.3", f"sensor.resolution={q}",
                                              'sensor.rates="estimated"']))
    df = r.to_pandas()
    counts = (df["e1"] + df["yr1"]) / q  # the law's measured theta, in counts
    assert r.status == "ok" and np.max(np.abs(counts - np.round(counts))) < 1e-6
    for law in ("robust", "proposed"):
        with pytest.raises(ValueError, match=r"^sensor\.rates: .*robust_flex"):
            paper_case(1).with_overrides([f"controller.law={law!r}", 'sensor.rates="estimated"'])
    with pytest.raises(ValueError, match=r"^sensor\.resolution: the continuous path has no samples"):
        paper_case(1).with_overrides(['sim.method="continuous"', "sensor.resolution=1e-4"])


def test_what_robust_flex_refuses_names_the_field():
    with pytest.raises(ValueError, match=r"^sim\.method: robust_flex is a sampled law"):
        paper_case(1).with_overrides([FLEX, 'sim.method="continuous"'])
    with pytest.raises(ValueError, match=r"^disturbances\.delay_steps: 9 samples; robust_flex predicts over at most 8"):
        paper_case(1).with_overrides([FLEX, "sim.h=1e-3", "disturbances.delay_steps=9"])
    with pytest.raises(ValueError, match=r"^drive\.T0: 500 N leaves no tension difference"):
        paper_case(1).with_overrides([FLEX, 'drive.model="tendon"', "drive.T0=500"])
    from crtube.controller import fmu_native
    with pytest.raises(ValueError, match=r"^controller\.law: the native controller FMU does not hold 'robust_flex'"):
        fmu_native.start_values(paper_case(1).with_overrides([FLEX]))


def test_a_look_without_learning_gives_the_step_s_torque():
    # the pythonfmu controller FMU reads the torque without learning, then steps with learning
    sc = paper_case(1).with_overrides([FLEX, "sim.h=1e-3", "disturbances.delay_steps=2"])
    ctl = Controller(sc)
    ref = references.build(sc.reference, None)
    # the measurements of a run of the loop (the delayed angle: the law's measured error plus y_r)
    rec = simulate(sc.with_overrides(["sim.record_every=1e-3"]), duration=0.1).to_pandas()
    for k in range(len(rec)):
        t = k * 1e-3
        yr, dyr, ddyr = ref(t)
        th = np.array([rec.e1[k] + yr[0], rec.e2[k] + yr[1]])
        before = ctl.state
        look = ctl.step(t, th, [math.nan, math.nan], yr, dyr, ddyr, 1e-3, learn=False)
        assert np.array_equal(ctl.state, before)
        step = ctl.step(t, th, [math.nan, math.nan], yr, dyr, ddyr, 1e-3)
        assert look == step and all(math.isfinite(u) for u in step)
        assert not np.array_equal(ctl.state, before)
        assert step == pytest.approx((rec.u1[k], rec.u2[k]), abs=1e-12)  # and it is the loop's own law


@pytest.mark.parametrize("lag", [0.0, 4.7e-3])
def test_the_observer_gains_place_its_error_eigenvalues(lag):
    h, pole = 1e-3, 300.0
    gain = np.array(observer_gains(h, lag, pole)).reshape(3, 1)
    a = np.array([[1.0, h, 0.5 * h * h], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    c = np.array([[1.0, -lag, 0.0]])
    eig = np.linalg.eigvals((np.eye(3) - gain @ c) @ a)
    assert np.allclose(np.abs(eig), math.exp(-pole * h), atol=2e-3)


def test_the_bandwidth_rule_says_which_limit_set_it():
    paper = paper_case(1).with_overrides([FLEX, "sim.h=1e-3", "disturbances.delay_steps=1"]).flex_design()
    assert paper.first_mode == pytest.approx(2 * math.pi * 5.30, rel=0.01)  # the lumped model's first mode
    assert paper.mu == pytest.approx(min(0.3 / 1.5e-3, 0.2 / 1e-3, 6 * paper.first_mode))
    slow = paper_case(1).with_overrides([FLEX, "sim.h=1e-3", "disturbances.delay_steps=4"]).flex_design()
    assert slow.limit == "lag" and slow.mu == pytest.approx(0.3 / 4.5e-3)
    assert slow.gamma == pytest.approx(2 * slow.mu)


def test_the_drive_with_a_lumped_design_model_is_warned_of_and_loses_the_tube_at_the_corner():
    sets = [FLEX, "sim.h=1e-3", "disturbances.delay_steps=1", 'drive.model="tendon"', "sim.duration=3.0"]
    sc = paper_case(2).with_overrides(sets)
    assert any(w.startswith('drive.model = "tendon": robust_flex') for w in sc.warnings())
    assert simulate(sc).status == "tube_violated"  # at the reference's corner, t = 2 s
    assert not any("robust_flex" in w for w in sc.with_overrides(["model.rho_l=0.0555"]).warnings())
    assert not any("robust_flex" in w for w in paper_case(2).with_overrides(sets[:-2]).warnings())


def test_a_damped_rod_of_five_segments_is_held_at_1_khz_with_one_sample_of_delay():
    sc = paper_case(2).with_overrides([FLEX, 'plant.model="rod"', "plant.segments=5", "model.rho_l=0.0555",
                                       "sim.h=1e-3", "disturbances.delay_steps=1", "controller.mu_max=20",
                                       "sim.duration=1.0"])
    assert sc.flex_design().limit == "cap"
    assert analyze(sc).rho < 1 and simulate(sc).status == "ok"
    # at the rule's bandwidth from the lumped design model (it knows nothing of the rod's higher
    # modes, and no sensor filter removes them) the loop is unstable, and the analysis says so before the run
    rule = paper_case(2).with_overrides([FLEX, 'plant.model="rod"', "plant.segments=5", "sim.h=1e-3",
                                         "disturbances.delay_steps=1", "sim.duration=1.0"])
    assert rule.flex_design().limit == "mode"
    assert analyze(rule).rho > 1 and simulate(rule).status == "diverged"


def test_the_rule_keeps_a_continuum_design_model_s_loop_below_its_second_mode():
    from crtube.controller.robust_flex import CONTINUUM_FRACTION, CONTINUUM_RATIO, GAMMA_FACTOR
    rod = [FLEX, 'plant.model="rod"', "plant.segments=5", "sim.h=1e-3", "disturbances.delay_steps=1",
           'drive.model="tendon"', "sensor.omega_f=300"]
    d = paper_case(3).with_overrides([*rod, "model.rho_l=0.0555"]).flex_design()
    assert d.limit == "continuum" and d.first_mode == pytest.approx(2 * math.pi * 4.02, rel=0.01)
    assert d.mu + d.gamma == pytest.approx(CONTINUUM_FRACTION * CONTINUUM_RATIO * d.first_mode)
    assert d.mu == pytest.approx(0.57 * 6.267 * d.first_mode / (1 + GAMMA_FACTOR), rel=1e-3)
    # a lumped design model (the paper's plant, or the rod without rho_l) stands for no continuum
    lumped = paper_case(3).with_overrides(rod).flex_design()
    assert lumped.limit == "lag" and lumped.mu == pytest.approx(0.3 / (1.5e-3 + 2 * 0.7071 / 300), rel=1e-3)
    paper = paper_case(1).with_overrides([FLEX, "sim.h=1e-3", "disturbances.delay_steps=1"]).flex_design()
    assert paper.limit == "mode"


def test_the_bench_rod_of_five_segments_is_held_at_1_khz_on_the_drive_through_the_sensor():
    # the tendon drive (T_a = 5 ms) inverted by the law, the sensor's low-pass, one sample
    # of delay, theta only with noise and the encoder; case 3's tube (Tc = Tp = 0.5 s): the tube
    # that closes in 0.25 s (cases 1, 2) is lost in the transient at this bandwidth
    sc = paper_case(3).with_overrides([FLEX, 'plant.model="rod"', "plant.segments=5", "model.rho_l=0.0555",
                                       'drive.model="tendon"', "sensor.omega_f=300", *BENCH[:5], "sim.duration=1.5"])
    assert sc.flex_design().drive_lag == 5e-3 and sc.flex_design().limit == "continuum"  # the rule's bandwidth
    r = simulate(sc)
    m = r.metrics()
    assert r.status == "ok" and min(m["min_margin_1"], m["min_margin_2"]) > 1e-3
    assert m["torque_hf_rms_1"] < 0.05 and m["torque_hf_rms_2"] < 0.05  # the inverting command's jitter
    assert analyze(sc).rho < 1


def test_without_its_model_of_the_drive_the_bench_rod_is_lost(monkeypatch):
    from crtube.controller import robust_flex
    rule = robust_flex.design
    monkeypatch.setattr(robust_flex, "design", lambda *a, **k: rule(*a, **k)._replace(drive_lag=0.0))
    sc = paper_case(3).with_overrides([FLEX, 'plant.model="rod"', "plant.segments=5", "model.rho_l=0.0555",
                                       'drive.model="tendon"', "sensor.omega_f=300", *BENCH[:5], "sim.duration=1.5"])
    r = simulate(sc)
    # it leaves the tube by more than the tube's final half-width (5 mrad); with the law's logit
    # clamped at the wall (law.transform), it diverged there
    assert sc.flex_design().drive_lag == 0.0 and r.status == "tube_violated"
    assert min(r.metrics()["min_margin_1"], r.metrics()["min_margin_2"]) < -5e-3


@pytest.mark.parametrize("zeta", [0.5, 0.7071, 1.0])
def test_the_filter_s_two_terms_are_its_series_on_a_slow_signal(zeta):
    from crtube.controller.robust_flex import filter_terms
    wf = 300.0
    tau, tau2 = filter_terms(wf, zeta)
    assert filter_terms(0.0, zeta) == (0.0, 0.0)

    def miss(w):
        s = 1j * w
        return abs(wf * wf / (s * s + 2 * zeta * wf * s + wf * wf) - (1 - tau * s + tau2 * s * s))
    # what is left is the s^3 term (x 8 per halving of w), or at zeta^2 = 1/2, where it vanishes, the s^4 (x 16)
    ratio = miss(20.0) / miss(10.0)
    assert ratio == pytest.approx(16.0 if abs(zeta * zeta - 0.5) < 1e-4 else 8.0, rel=0.05)


def test_the_filter_s_second_term_gives_case_2_on_the_bench_rod_its_margin(monkeypatch):
    # case 2's tube closes in 0.25 s: the error, approaching fast, decelerates as the tube's wall
    # stops, and the filter's lag bends by tau2 alpha then; the observer's output map carries it
    from crtube.controller import robust_flex
    sets = [FLEX, 'plant.model="rod"', "plant.segments=5", "model.rho_l=0.0555", 'drive.model="tendon"',
            "sensor.omega_f=300", *BENCH[:5], "sim.duration=0.6"]
    sc = paper_case(2).with_overrides(sets)
    assert sc.flex_design().filter_lag2 == pytest.approx(1.0 / 300 ** 2, rel=1e-3)
    r = simulate(sc)
    assert r.status == "ok"
    held = min(r.metrics()["min_margin_1"], r.metrics()["min_margin_2"])
    assert held > 3e-4
    terms = robust_flex.filter_terms
    monkeypatch.setattr(robust_flex, "filter_terms", lambda *a: (terms(*a)[0], 0.0))
    first = paper_case(2).with_overrides(sets)
    assert first.flex_design().filter_lag2 == 0.0
    # the term is worth 0.4 mrad of margin here: without it the error runs along the closing wall
    # (0.40 mrad held with it, 0.003 mrad outside without)
    without = simulate(first)
    assert held - min(without.metrics()["min_margin_1"], without.metrics()["min_margin_2"]) > 3e-4


def _allocated(d, T_max, T0, delta):
    """The tension difference the drive's allocation (fmu/c/bench.c, bench_allocate) gives a pair."""
    hi, lo = T0 + 0.5 * delta, T0 - 0.5 * delta
    if lo < 0.0:
        hi, lo = delta, 0.0
    if hi < 0.0:
        hi, lo = 0.0, -delta
    return min(max(hi, 0.0), T_max) - min(max(lo, 0.0), T_max)


@pytest.mark.parametrize("T0", [0.0, 10.0, 250.0, 400.0])
def test_a_tendon_pair_s_capacity_is_where_the_drive_s_allocation_stops_being_exact(T0):
    from crtube.controller.robust_flex import pair_capacity
    d, T_max = 0.01, 500.0
    cap = pair_capacity(d, T_max, T0)
    for delta in np.linspace(-cap / d, cap / d, 41):
        assert _allocated(d, T_max, T0, delta) == pytest.approx(delta, abs=1e-9)
    # just beyond it the pair gives less than asked
    assert _allocated(d, T_max, T0, 1.01 * cap / d) < 1.01 * cap / d - 1e-6


def test_on_the_drive_the_law_commands_no_more_than_the_tendons_deliver():
    from crtube.controller.robust_flex import deliverable
    assert deliverable(9.0, 1.0, 8.5, 1.0, 5.0) == (6.0, 1.0) and deliverable(-3.0, 7.0, -3.0, 6.5, 5.0) == (0.0, 5.0)
    assert deliverable(30.0, -40.0, 0.0, 0.0, 0.0) == (30.0, -40.0)  # an ideal torque source: no limit
    # a command at most a twentieth of a pair's capacity (0.25 N.m) from the drive's torque, then the pairs' limit
    assert deliverable(4.0, -3.0, 1.0, -1.5, 5.0) == (1.25, -1.75)
    assert deliverable(1.2, 0.3, 1.0, 0.0, 5.0) == (1.2, 0.25)
    assert deliverable(12.0, -3.0, 9.0, -2.0, 5.0) == (2.75, -2.25)  # 9.25 - (-2.25) past the pair: 5
    # at h = 1e-4 s the drive's inversion turns the torque's first step into commands many times
    # the torque (88 x): they stop 0.25 N.m from the drive's torque, which the drive's own lag
    # (T_a = 5 ms, from rest) gives again from the commands
    sc = paper_case(3).with_overrides([FLEX, 'plant.model="rod"', "plant.segments=5", "model.rho_l=0.0555",
                                       'drive.model="tendon"', "sensor.omega_f=300", "sim.h=1e-4",
                                       "disturbances.delay_steps=1", "sim.duration=0.05", "sim.record_every=1e-4"])
    assert sc.flex_design().pair == pytest.approx(5.0)
    c = simulate(sc).to_pandas()[["u1", "u2"]].to_numpy()
    beta, g, over = np.exp(-1e-4 / 5e-3), np.zeros(2), []
    for ck in c[:-1]:
        over.append(np.abs(ck - g))
        g = ck + (g - ck) * beta
    assert np.max(over) == pytest.approx(0.25) and np.max(over) <= 0.25 + 1e-12
    low = sc.with_overrides(["drive.T0=450"])  # a pretension above T_max/2: 2 (T_max - T0) d = 1 N.m
    assert low.flex_design().pair == pytest.approx(1.0)
    assert paper_case(3).with_overrides([FLEX]).flex_design().pair == 0.0


def _tube_path(t):
    """A tube closing and an error crossing it (and its wall) smoothly: e, b_lo, w and their derivatives."""
    b = (-0.3 + 0.2 * t, 0.2, 0.0)
    w = (0.4 - 0.3 * t * t, -0.6 * t, -0.6)
    e = (-0.35 + 0.5 * t + 0.3 * t * t, 0.5 + 0.6 * t, 0.6)
    return e, b, w


def transform(e, de, b, db, ddb, w, dw, ddw):
    """robust_flex's transformation: law.transform's logit on [EPS_LINEAR, 1 - EPS_LINEAR] and its
    tangent beyond; (z, dz/dt, r, dr/dt, d omega/dt)."""
    from crtube.controller import law
    from crtube.controller.robust_flex import EPS_LINEAR
    _, z, dz, r, dr, _, dom = law.transform(e, de, b, db, ddb, w, dw, ddw, EPS_LINEAR, True)
    return z, dz, r, dr, dom


@pytest.mark.parametrize("t", [0.05, 0.3, 0.6, 0.9])
def test_the_flex_transformation_is_the_logit_inside_its_band_and_its_tangent_beyond(t):
    from crtube.controller import law
    from crtube.controller.robust_flex import EPS_LINEAR

    def at(t):
        (e, de, _), (b, db, ddb), (w, dw, ddw) = _tube_path(t)
        return transform(e, de, b, db, ddb, w, dw, ddw), (e - b) / w, (e, de, b, db, ddb, w, dw, ddw)
    (z, dz, r, dr, dom), eps, args = at(t)
    if EPS_LINEAR <= eps <= 1 - EPS_LINEAR:
        _, z0, dz0, r0, dr0, _, dom0 = law.transform(*args, 1e-6)
        assert (z, dz, r, dr, dom) == (z0, dz0, r0, dr0, dom0)
    else:
        w = args[5]
        assert r == pytest.approx(1 / (EPS_LINEAR * (1 - EPS_LINEAR) * w), rel=1e-12)
    # its rates are those of its values along the path, and r = dz/de
    dt = 1e-6
    (zp, _, rp, _, _), _, ap = at(t + dt)
    (zm, _, rm, _, _), _, am = at(t - dt)
    assert dz == pytest.approx((zp - zm) / (2 * dt), rel=1e-6)
    assert dr == pytest.approx((rp - rm) / (2 * dt), rel=1e-6)
    omega = lambda a, r: -r * (a[3] + (a[0] - a[2]) / a[5] * a[6])
    assert dom == pytest.approx((omega(ap, rp) - omega(am, rm)) / (2 * dt), rel=1e-6)
    e, de, b, db, ddb, w, dw, ddw = args
    zq = transform(e + 1e-7, de, b, db, ddb, w, dw, ddw)[0]
    assert r == pytest.approx((zq - z) / 1e-7, rel=1e-5)


def test_the_flex_transformation_is_continuous_at_the_ends_of_its_band():
    from crtube.controller.robust_flex import EPS_LINEAR
    for edge in (EPS_LINEAR, 1 - EPS_LINEAR):
        inside, beyond = (transform(edge + s * 1e-12, 0.3, 0.0, 0.1, 0.0, 1.0, -0.2, 0.0) for s in (
            1 if edge < 0.5 else -1, -1 if edge < 0.5 else 1))
        assert np.allclose(inside[:3], beyond[:3], rtol=1e-9, atol=1e-9)  # z, dz/dt, r (the tangent is C1)
    # and it ends where the logit's z/r = eps (1 - eps) ln(eps/(1 - eps)) w is largest in size
    g = lambda x: x * (1 - x) * math.log(x / (1 - x))
    assert abs(g(EPS_LINEAR)) > max(abs(g(EPS_LINEAR - 1e-4)), abs(g(EPS_LINEAR + 1e-4)))


def test_a_tip_force_too_big_for_the_bench_rod_s_tube_leaves_it_and_the_run_says_so():
    # 1 N of respiration on the bench rod: more than the law's bandwidth rejects inside the 5 mrad
    # half-width; the error leaves the tube and comes back, with bounded torque, instead of running
    # to the clamped wall, where the logit's r ~ 1/(eps_min w) made the torque diverge
    sc = paper_case(3).with_overrides([FLEX, 'plant.model="rod"', "plant.segments=5", "model.rho_l=0.0555",
                                       'drive.model="tendon"', "sensor.omega_f=300", *BENCH[:5], "sim.duration=1.5",
                                       'disturbances.components.resp={kind="tip_sine", amplitude=1.0, frequency=0.25}'])
    r = simulate(sc)
    m = r.metrics()
    assert r.status == "tube_violated" and m["min_margin_2"] < -1e-3
    assert m["max_abs_u"] < 5.0
