"""The delay margin: the sweep of the loop gain (controller/delay_roots.py) against the loop's matrix
at every delay, and the analysis's margin against the plain scan of the matrix over every extra sample."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from crtube.controller import analyze, delay_roots, paper_case

an = importlib.import_module("crtube.controller.analyze")

BENCH_ROD = ['controller.law="robust_flex"', 'plant.model="rod"', "plant.segments=5", "sim.h=1e-3",
             "disturbances.delay_steps=1", "model.rho_l=0.0555", 'drive.model="tendon"', "drive.T_a=5e-3",
             "sensor.omega_f=300", "controller.mu_max=20"]
SCENARIOS = {   # name: (case, settings, the margin the scan gives)
    "unstable at its delay": (1, ['controller.law="robust"', "sim.h=1e-3", "disturbances.delay_steps=1"], 0),
    "no loss within the search": (1, ['controller.law="computed_torque_pd"', "sim.h=1e-4"], None),
    "bench rod, large margin": (2, BENCH_ROD, 9),
    "17 frozen gains": (1, ["sim.h=1e-4"], 4),
    "robust_flex on the paper plant": (1, ['controller.law="robust_flex"', "sim.h=1e-3",
                                           "disturbances.delay_steps=1"], 2),
}


def _loop(case: int, settings: list[str]):
    sc = paper_case(case).with_overrides(settings)
    prep, point, rest, mus = an._set_up(sc, an.MU_POINTS)
    return sc, prep.dist.delay, an._linear_loop(prep, point, rest, mus, an.STEP)


def _plain_scan(blocks, delay: int, rho: float) -> int | None:
    """The definition: the first extra sample at which the loop's matrix has rho >= 1 at some frozen mu."""
    if rho >= 1.0:
        return 0
    for extra in range(1, an.MAX_EXTRA_DELAY + 1):
        if any(an.spectral_radius(b, delay + extra) >= 1.0 for b in blocks):
            return extra
    return None


def _roots_outside(blocks, delay: int) -> np.ndarray:
    return np.array([[int(np.sum(np.abs(np.linalg.eigvals(an.closed_loop(b, delay + e))) >= 1.0))
                      for e in range(1, an.MAX_EXTRA_DELAY + 1)] for b in blocks])


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_the_delay_margin_is_the_plain_scans(name):
    case, settings, margin = SCENARIOS[name]
    sc, delay, loop = _loop(case, settings)
    assert _plain_scan(loop.blocks, delay, loop.rho) == margin
    assert analyze(sc).delay_margin == margin


def test_the_bench_rod_is_searched_by_the_sweep_beyond_its_small_matrices():
    # so that the margin above is the sweep's, confirmed, and not the matrix's alone
    _, delay, loop = _loop(2, BENCH_ROD)
    rows = an.loop_size(loop.blocks[0], delay)
    assert (an.SMALL_LOOP - rows) // 4 < SCENARIOS["bench rod, large margin"][2]


@pytest.mark.parametrize("case, settings", [
    (2, BENCH_ROD),
    # the two joints nearly alike: pairs of roots a 1e-4 from the circle, 4e-5 rad apart
    (1, ['controller.law="robust"', "sim.h=1e-4"]),
])
def test_the_sweep_counts_the_roots_of_the_loops_matrix_outside_the_circle(case, settings):
    _, delay, loop = _loop(case, settings)
    sweep = delay_roots.Sweep(loop.blocks, delay, delay + an.MAX_EXTRA_DELAY)
    counts = sweep.roots(np.arange(delay + 1, delay + an.MAX_EXTRA_DELAY + 1))
    expected = _roots_outside(loop.blocks, delay)
    assert expected.any() and counts is not None
    assert np.array_equal(counts, expected)


def test_the_matrix_decides_where_the_sweep_does_not_settle_or_is_not_confirmed(monkeypatch):
    sc = paper_case(2).with_overrides(BENCH_ROD)
    margin = SCENARIOS["bench rod, large margin"][2]
    with monkeypatch.context() as m:
        m.setattr(delay_roots, "REFINE_ROUNDS", 0)   # no sweep settles
        assert analyze(sc).delay_margin == margin
    for wrong in (lambda shifts: shifts >= 0,            # a root outside at every delay
                  lambda shifts: shifts < 0):            # none at any
        def roots(self, shifts, wrong=wrong):
            return np.broadcast_to(wrong(shifts).astype(int), (len(self._gains.ly), shifts.size))
        with monkeypatch.context() as m:
            m.setattr(delay_roots.Sweep, "roots", roots)
            assert analyze(sc).delay_margin == margin
