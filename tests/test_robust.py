"""The robust law beside the paper's: nominal performance kept, the tube held under disturbance
and mismatch where the paper's law leaves it, at a real controller rate, without chattering."""

from __future__ import annotations

import itertools
import tomllib
from pathlib import Path

import numpy as np
import pytest
from crtube.controller import Scenario, paper_case, simulate

ROBUST = ['controller.law="robust"']
DISTURBED = ["mismatch.E=0.98", "disturbances.sines=[[1, 0.05, 1.2, 0.0], [2, 0.05, 1.2, 0.0]]", "sim.duration=3.0"]


def test_robust_defaults_are_its_own_and_proposed_keeps_the_papers():
    r, p = paper_case(1).with_overrides(ROBUST).controller, paper_case(1).controller
    assert (r["delta"], r["mu_max"], r["L_obs"], r["k_ph"]) == (1000.0, 1000.0, 2000.0, 300.0)
    assert p["delta"] == 1.0
    # a value the user gives wins over the law's default
    assert paper_case(1).with_overrides([*ROBUST, "controller.delta=100", "controller.mu_max=100"]) \
        .controller["delta"] == 100.0


@pytest.mark.parametrize("case", [1, 2, 3])
def test_robust_keeps_the_papers_nominal_performance(case):
    p = simulate(paper_case(case)).metrics()
    r = simulate(paper_case(case).with_overrides(ROBUST)).metrics()
    assert r["tube_violations"] == 0
    for j in (1, 2):
        assert r[f"settling_time_{j}"] == pytest.approx(p[f"settling_time_{j}"], abs=2e-4)
    assert r["int_u2"] == pytest.approx(p["int_u2"], rel=0.01)
    # case 3: the slope change at 8 s meets mu + gamma = 2000/s instead of the paper's 1001/s
    # after Tp (docs/controller.md, "Why k_ph = 300")
    assert r["max_abs_u"] <= p["max_abs_u"] * (1.25 if case == 3 else 1.0)
    print(f"case {case}: int_u2 {r['int_u2']:.3f} ({p['int_u2']:.3f}), max|u| {r['max_abs_u']:.3f} "
          f"({p['max_abs_u']:.3f})")


def test_robust_holds_the_tube_where_the_papers_law_leaves_it():
    sc = paper_case(1).with_overrides([*DISTURBED, "sim.h=1e-4"])
    paper, robust = simulate(sc), simulate(sc.with_overrides(ROBUST))
    assert paper.status in ("tube_violated", "diverged"), paper.message
    assert robust.status == "ok", robust.message
    assert robust.metrics()["min_margin_1"] > 0 and robust.metrics()["min_margin_2"] > 0


def test_robust_holds_it_at_a_1_khz_controller_rate_where_the_guard_refuses_the_papers_law():
    settings = [*DISTURBED, "sim.h=1e-3"]
    with pytest.raises(ValueError, match=r"^sim\.h: h\*\(2 mu_max \+ gamma\) = "):
        paper_case(1).with_overrides(settings)
    r = simulate(paper_case(1).with_overrides([*ROBUST, *settings]))
    assert r.status == "ok", r.message


def test_the_explicit_guard_sits_at_its_measured_limit():
    """h (2 mu_max + gamma) < 2: h* = 2/3000 s for the paper's gains."""
    below, above = 0.99 * 2 / 3000, 1.01 * 2 / 3000
    sc = paper_case(1).with_overrides([f"sim.h={below}", "sim.record_every=1e-3", "sim.duration=1.0"])
    assert simulate(sc).status == "ok"
    with pytest.raises(ValueError, match="sim.h"):
        paper_case(1).with_overrides([f"sim.h={above}", "sim.duration=1.0"])


def test_no_chattering_after_the_transient():
    """Total variation of u after 0.3 s stays that of a smooth torque, at every h."""
    tv = {}
    for h in (1e-5, 1e-4, 1e-3):
        df = simulate(paper_case(1).with_overrides([*ROBUST, f"sim.h={h}", "sim.record_every=1e-3"])).to_pandas()
        late = df[df.t >= 0.3]
        tv[h] = float(np.abs(np.diff(late.u1)).sum() + np.abs(np.diff(late.u2)).sum())
    print("total variation of u after 0.3 s:", tv)
    assert max(tv.values()) < 1.3 * min(tv.values())


@pytest.mark.slow
def test_the_sampled_robust_law_converges_to_its_continuous_form():
    """Through the sliding phase (a stiffness error makes the set-valued part work); the 2 s
    figures of docs/robustness.md take the continuous path minutes, this 0.6 s a few seconds."""
    sc = paper_case(1).with_overrides([*ROBUST, "sim.duration=0.6", "mismatch.E=0.99"])
    ref = simulate(sc, method="continuous").to_pandas()
    err = {}
    for h in (1e-4, 5e-5, 2.5e-5, 1.25e-5):
        run = simulate(sc.with_overrides([f"sim.h={h}"])).to_pandas()
        err[h] = max(np.abs(run.theta1 - ref.theta1).max(), np.abs(run.theta2 - ref.theta2).max())
    print("robust, max |d theta| over 0.6 s:", {h: f"{e:.3e}" for h, e in err.items()})
    hs = sorted(err, reverse=True)
    for coarse, fine in itertools.pairwise(hs):
        assert err[fine] <= 0.55 * err[coarse]  # halving h at least halves it


def test_the_papers_law_with_a_disturbance_says_so_in_one_line():
    sc = Scenario.from_dict({"disturbances": {"sines": [[1, 0.01, 0.25, 0.0]]}})
    warnings = sc.warnings()
    assert len(warnings) == 1 and "\n" not in warnings[0] and "robust" in warnings[0]
    assert paper_case(1).warnings() == []
    assert paper_case(1).with_overrides([*ROBUST, "sim.h=2e-3", "sim.record_every=2e-3"]).warnings()


HEARTBEAT_ON_TIP = ['disturbances.components.heart.kind="tip_sine"', "disturbances.components.heart.frequency=1.2",
                    "disturbances.components.heart.direction=[1.0, 0.5]", "sim.duration=2.0"]


def test_a_tip_force_reaches_the_plant_through_every_master():
    """The tip force is an FMU input: recorded as sent, identical on both sampled masters and
    interfaces, and the continuous reference sees the same force."""
    sc = paper_case(1).with_overrides([*HEARTBEAT_ON_TIP, "disturbances.components.heart.amplitude=0.5"])
    fast = simulate(sc, duration=0.05).to_pandas()
    t = fast.t.to_numpy()
    force = 0.5 * np.sin(2 * np.pi * 1.2 * t)
    np.testing.assert_allclose(fast.F_tip_x, force / np.hypot(1, 0.5), rtol=0, atol=1e-15)
    np.testing.assert_allclose(fast.F_tip_z, 0.5 * force / np.hypot(1, 0.5), rtol=0, atol=1e-15)
    assert (fast.d1 == 0).all() and (fast.d2 == 0).all()
    ref = simulate(sc, duration=0.05, method="fmpy").to_pandas()
    cs = simulate(sc.with_overrides(['sim.interface="CoSimulation"']), duration=0.05).to_pandas()
    for other in (ref, cs):
        np.testing.assert_allclose(other.theta2, fast.theta2, rtol=0, atol=1e-13)
    free = simulate(paper_case(1), duration=0.05).to_pandas()
    assert np.abs(free.theta2 - fast.theta2).max() > 1e-6  # the force moved the robot
    cont = simulate(sc, duration=0.05, method="continuous").to_pandas()
    np.testing.assert_allclose(cont.F_tip_x, cont.t.map(lambda s: 0.5 * np.sin(2 * np.pi * 1.2 * s)) / np.hypot(1, 0.5),
                               rtol=0, atol=1e-15)


def test_robust_holds_a_physiological_tip_force_that_the_papers_law_does_not():
    heart = [*HEARTBEAT_ON_TIP, "disturbances.components.heart.amplitude=0.3"]
    proposed = simulate(paper_case(1).with_overrides([*heart, "sim.h=1e-4"]))
    assert proposed.status in ("tube_violated", "diverged")
    for h in (1e-4, 1e-3):
        r = simulate(paper_case(1).with_overrides([*heart, *ROBUST, f"sim.h={h}"]))
        assert r.status == "ok", (h, r.message)


@pytest.mark.parametrize("setting,fragment", [
    ("disturbances.components.heart.direction=[0, 0]", "direction: [0, 0] has no direction"),
    ("disturbances.components.heart.joints=[1]", "heart.joints: unknown field for kind 'tip_sine'"),
    ("disturbances.components.heart.direction=[1, nan]", "direction[1]: nan is not finite"),
])
def test_bad_tip_forces_are_refused_naming_the_field(setting, fragment):
    with pytest.raises(ValueError, match=fragment.replace("[", r"\[").replace("]", r"\]")):
        paper_case(1).with_overrides([*HEARTBEAT_ON_TIP, "disturbances.components.heart.amplitude=0.3", setting])


def test_the_documented_tip_force_presets_are_valid_scenarios():
    text = (Path(__file__).resolve().parents[1] / "docs" / "robustness.md").read_text()
    block = text.split("## Tip forces")[1].split("```toml\n")[1].split("```")[0]
    d = paper_case(1).to_dict()
    d["disturbances"].update(tomllib.loads(block)["disturbances"])
    sc = Scenario.from_dict(d)
    assert {c["kind"] for c in sc.disturbances["components"].values()} == {"tip_sine"}
