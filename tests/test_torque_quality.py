"""Torque quality (torque_tv_i, torque_hf_rms_i, torque_step_max_i): the loop's accumulator
against series computed by hand, and a run's figures against its every-step record."""

from __future__ import annotations

import math

import numpy as np
import pytest
from crtube.controller import metrics, paper_case, simulate
from crtube.controller.layouts import Monitor


def accumulated(u: np.ndarray, h: float) -> dict:
    """The metrics of a run whose applied torques were ``u`` (rows k = 0 .. N-1), fed to the loop's
    accumulator one step at a time, then the final sample (whose torque is never applied)."""
    cp = paper_case(1).controller_vector()
    n = u.shape[0]
    acc = metrics.new_accumulator(n * h, h)
    x, yr, mon, e0 = np.zeros(4), np.zeros(2), np.zeros(len(Monitor)), np.array([0.1, 0.1])
    mon[Monitor.b_lo1] = mon[Monitor.b_lo2] = -1.0
    mon[Monitor.b_hi1] = mon[Monitor.b_hi2] = 1.0
    for k in range(n + 1):
        metrics.accumulate(acc, cp, k * h, h, x, yr, u[min(k, n - 1)].copy(), mon, 0.005, e0, 0.0)
    return metrics.finalize(acc, h, n * h, e0)


def by_hand(u: np.ndarray, half: int) -> tuple[float, float, float]:
    """(total variation, largest step, rms about the centred mean of 2 half + 1 samples)."""
    steps = np.abs(np.diff(u))
    width = 2 * half + 1
    means = np.convolve(u, np.ones(width) / width, mode="valid")  # centred on u[half:-half]
    return float(steps.sum()), float(steps.max()), float(np.sqrt(np.mean((u[half:u.size - half] - means) ** 2)))


def test_window_spans_5_ms():
    assert [metrics.hf_half_window(h) for h in (1e-5, 1e-4, 1e-3, 2e-3, 1e-2)] == [250, 25, 2, 1, 1]


def test_an_alternating_torque_and_a_ramp_by_hand():
    # h = 2.5 ms: a window of 3 samples. Joint 1 alternates 0, 1, 0, 1, 0: steps of 1, total 4, and
    # each inner sample sits 2/3 from the mean of its window. Joint 2 ramps: no residual at all.
    u = np.array([[0.0, 0.0], [1.0, 0.5], [0.0, 1.0], [1.0, 1.5], [0.0, 2.0]])
    m = accumulated(u, 2.5e-3)
    assert (m["torque_tv_1"], m["torque_step_max_1"]) == (4.0, 1.0)
    assert m["torque_hf_rms_1"] == pytest.approx(2 / 3, rel=1e-15)
    assert (m["torque_tv_2"], m["torque_step_max_2"]) == (2.0, 0.5)
    assert m["torque_hf_rms_2"] == pytest.approx(0.0, abs=1e-15)
    assert m["tv_u"] == m["torque_tv_1"] + m["torque_tv_2"]


def test_a_long_noisy_torque_by_hand():
    # 2,000 samples at h = 1e-4 (a window of 51, turned 39 times): a sine with jitter
    rng = np.random.default_rng(7)
    t = np.arange(2000) * 1e-4
    u = np.column_stack([2.0 * np.sin(2 * t) + 0.3 * rng.standard_normal(t.size), 0.01 * rng.standard_normal(t.size)])
    m = accumulated(u, 1e-4)
    for j in (1, 2):
        tv, step, hf = by_hand(u[:, j - 1], 25)
        assert m[f"torque_tv_{j}"] == pytest.approx(tv, rel=1e-12)
        assert m[f"torque_step_max_{j}"] == step
        assert m[f"torque_hf_rms_{j}"] == pytest.approx(hf, rel=1e-10)


def test_too_short_for_a_window():
    m = accumulated(np.array([[1.0, 2.0], [1.5, 2.0]]), 1e-3)  # two samples, a window needs five
    assert math.isnan(m["torque_hf_rms_1"]) and m["torque_tv_1"] == 0.5 and m["torque_step_max_2"] == 0.0


def test_a_run_measures_its_own_every_step_torque_and_jitter_shows():
    base = ['controller.law="robust"', "sim.h=1e-3", "sim.record_every=1e-3", "sim.duration=2.0"]
    clean = simulate(paper_case(1).with_overrides(base))
    noisy = simulate(paper_case(1).with_overrides([*base, "disturbances.theta_noise=1e-4",
                                                   "disturbances.omega_noise=0.1"]))
    for r in (clean, noisy):
        m = r.metrics()
        u = r.series[["u1", "u2"]].to_numpy()[:-1]  # the last sample's torque is never applied
        for j in (1, 2):
            tv, step, hf = by_hand(u[:, j - 1], 2)
            assert m[f"torque_tv_{j}"] == pytest.approx(tv, rel=1e-12)
            assert m[f"torque_step_max_{j}"] == step
            assert m[f"torque_hf_rms_{j}"] == pytest.approx(hf, rel=1e-10)
    # both hold the tube; the noisy one's torque jitters by about a newton-metre
    assert clean.status == noisy.status == "ok"
    c, n = clean.metrics(), noisy.metrics()
    assert c["torque_hf_rms_1"] < 0.05 and n["torque_hf_rms_1"] > 1.0
    print(f"\nrobust, case 1, h = 1 ms, 2 s: torque_hf_rms_1 {c['torque_hf_rms_1']:.4g} (clean), "
          f"{n['torque_hf_rms_1']:.4g} N·m (noise); torque_step_max_1 {c['torque_step_max_1']:.4g}, "
          f"{n['torque_step_max_1']:.4g} N·m; torque_tv_1 {c['torque_tv_1']:.4g}, {n['torque_tv_1']:.4g} N·m")
