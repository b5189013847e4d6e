"""The quick robustness map (campaigns/robustness/quick.toml): the paper's law leaves the tube or
diverges under sine torques the robust law holds, the h guard's cells are kept as refused, and
the report draws the map and the table of the largest amplitude held."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from crtube.campaigns import load, run

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / "campaigns" / "robustness" / "quick.toml"
AMP, FREQ = "disturbances.components.torque.amplitude", "disturbances.components.torque.frequency"


@pytest.fixture(scope="module")
def quick(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("robustness") / "quick"
    outcome = run(load(QUICK), out, workers=2)
    assert outcome.exit_code() in (0, 1)     # 1: the paper's law diverges in some cells, as it should
    return out


def test_the_capacity_is_the_peak_of_the_laws_restoring_force():
    """g* = max of eps (1 - eps) ln(eps / (1 - eps)); at the paper's gains g* delta (delta + gamma) Delta_b
    is 2.241 rad/s^2 (docs/robustness.md)."""
    from crtube.controller import capacity, paper_case
    eps = np.linspace(0.5, 1.0, 200_001)[1:-1]
    assert capacity.G_STAR == pytest.approx(np.max(eps * (1 - eps) * np.log(eps / (1 - eps))), abs=1e-4)
    assert capacity.acceleration(paper_case(1).controller) == pytest.approx(2.241, rel=1e-3)


@pytest.mark.campaign
def test_quick_map_runs(quick):
    runs = pd.read_parquet(quick / "runs.parquet")
    assert len(runs) == 24 and not runs.status.isin(["failed", "timeout"]).any()
    # the explicit law's h guard: h (2 mu_max + gamma) >= 2 at h = 1e-3, kept as a refused cell
    refused = runs[runs.status == "refused"]
    assert set(refused["controller.law"]) == {"proposed"} and set(refused["sim.h"]) == {1e-3} and len(refused) == 6
    assert not refused["valid"].any() and refused["min_margin_1"].isna().all()
    assert refused["message"].str.contains("sim.h").all()
    robust = runs[runs["controller.law"] == "robust"]
    assert (robust.status == "ok").all(), robust[["sim.h", AMP, FREQ, "status"]]
    # where the robust law holds the tube at h = 1e-4, the paper's law leaves it or diverges
    proposed = runs[(runs["controller.law"] == "proposed") & (runs["sim.h"] == 1e-4)]
    lost = proposed[proposed[AMP] >= 0.1]
    assert len(lost) == 4 and lost.status.isin(["tube_violated", "diverged"]).all(), lost.status
    # the analysis' prediction beside every run that ran: the robust law's loop is stable at both h
    ran = runs[runs.status != "refused"]
    assert ran.small_signal_rho.notna().all() and (robust.small_signal_rho < 1).all()
    assert refused.small_signal_rho.isna().all() and refused.force_scale.isna().all()
    # and its forced response: the robust law's wall far beyond every amplitude, the paper law's below the lost ones
    assert (robust.force_scale > 1).all() and (lost.force_scale < 1).all()


@pytest.mark.campaign
def test_quick_map_report(quick):
    from crtube.campaigns import report
    r = report.report(quick)
    plot = next(p for p in r.plots if p.path.name == "robustness_map.png")
    assert plot.path.is_file() and plot.path.with_suffix(".svg").is_file()
    pts = plot.points
    assert len(pts) == 24
    # a cell without a margin is marked by its status, never given a colour value
    bad = pts[pts.signed_margin.isna()]
    assert len(bad) == 10 and set(bad.status) == {"1 refused", "1 diverged"}
    assert (pts[(pts["controller.law"] == "robust")].signed_margin > 0).all()
    held = pd.read_csv(quick / "report" / "amplitude_held.csv")
    robust = held[held["controller.law"] == "robust"]
    assert (robust.largest_amplitude_held == 1.0).all()
    # the torque's jitter where it holds, and the prediction, beside the amplitude
    assert (robust.torque_hf_rms_at_held >= 0).all() and (robust.torque_step_max_at_held > 0).all()
    assert (robust.small_signal_rho < 1).all()
    lost = held[(held["controller.law"] == "proposed") & (held["sim.h"] == 1e-4)]
    assert (lost.largest_amplitude_held < 0.1).all() and (lost.capacity_proposed > 0).all()
    assert (held[held["sim.h"] == 1e-3].query("`controller.law` == 'proposed'").first_not_held_status == "refused").all()
    assert "Largest amplitude held" in r.html.read_text()


COMP = "disturbances.components"


def test_forces_scaled_together_give_the_largest_held_per_cell_of_every_other_axis(tmp_path):
    """A table axis of two tip forces scaled together (bench_rod.toml) is one amplitude axis, its
    levels the same for refused runs (whose rows lack the defaults); a zip that gives each row its
    own law is the law axis. Per (law, N): the largest scale held is the last ok before the first
    run that is not, each force's value there, the torque beside it."""
    from crtube.campaigns.report import robustness_map
    from crtube.campaigns.report.factors import Axes, read_factors
    laws, scales = ["proposed", "robust_flex"], [0.0, 0.1, 1.0]
    status = {("proposed", 5): ["ok", "diverged", "diverged"], ("robust_flex", 5): ["ok", "ok", "diverged"],
              ("proposed", 10): ["refused"] * 3, ("robust_flex", 10): ["ok", "ok", "ok"]}
    rows = [{"controller.law": law, "sensor.rates": "estimated" if law == "robust_flex" else "measured",
             "zip": law, "plant.segments": n, f"{COMP}.resp.amplitude": 0.5 * s, f"{COMP}.heart.amplitude": 0.2 * s,
             f"{COMP}.resp.kind": "tip_sine", f"{COMP}.heart.kind": "tip_sine", "status": status[law, n][k],
             # a refused run's tables as given: no default phase
             f"{COMP}.resp.phase": np.nan if status[law, n][k] == "refused" else 0.0,
             "min_margin_1": 1e-3, "min_margin_2": 1e-3, "small_signal_rho": 0.99 if law == "robust_flex" else 3.0,
             **{f"{m}_{j}": (k + 1) * j * (0.01 if m == "torque_hf_rms" else 1.0)
                for m in robustness_map.TORQUE_QUALITY for j in (1, 2)}}
            for law in laws for n in (5, 10) for k, s in enumerate(scales)]
    runs = pd.DataFrame(rows)
    runs["index"] = range(len(runs))
    # as report() gives it: the prediction of every run, the metric of the completed ones only
    runs[robustness_map.PREDICTED_RHO] = runs["small_signal_rho"]
    runs["small_signal_rho"] = runs["small_signal_rho"].where(runs["status"] == "ok")
    w = runs.copy()
    factors, _ = read_factors(runs, w, Axes(["plant.segments", COMP], ["controller.law", "sensor.rates"], laws,
                                            set()), {})
    law = next(f for f in factors if f.name == "controller.law")
    assert law.levels == laws and law.details["robust_flex"] == "law=robust_flex, rates=estimated"
    plots, tables = robustness_map.robustness(tmp_path, w, factors)
    assert plots == [] and len(tables) == 1
    held = pd.read_csv(tmp_path / "amplitude_held.csv").set_index(["controller.law", "plant.segments"])
    assert held.loc[("proposed", 5), "largest_held_resp.amplitude"] == 0.0
    assert held.loc[("proposed", 5), "first_not_held_heart.amplitude"] == pytest.approx(0.02)
    assert held.loc[("robust_flex", 5), ["largest_held_resp.amplitude", "largest_held_heart.amplitude"]].tolist() \
        == pytest.approx([0.05, 0.02])
    assert held.loc[("robust_flex", 5), "first_not_held_status"] == "diverged"
    comp = next(f for f in factors if f.name == COMP)
    assert len(comp.levels) == 3 and all("phase" not in v for v in comp.levels), comp.levels
    assert np.isnan(held.loc[("proposed", 10), "largest_held_resp.amplitude"])
    assert held.loc[("proposed", 10), "first_not_held_status"] == "refused"
    assert held.loc[("robust_flex", 10), "largest_held_resp.amplitude"] == 0.5      # every scale held
    assert np.isnan(held.loc[("robust_flex", 10), "first_not_held_resp.amplitude"])
    # the larger joint's torque at the largest scale held (the k-th scale's value is (k + 1) x joint)
    assert held.loc[("robust_flex", 5), ["torque_hf_rms_at_held", "torque_step_max_at_held",
                                         "torque_tv_at_held"]].tolist() == pytest.approx([0.04, 4.0, 4.0])
    assert held.loc[("robust_flex", 5), "small_signal_rho"] == 0.99
    assert held.loc[("proposed", 5), "small_signal_rho"] == 3.0        # a diverged run's prediction too
