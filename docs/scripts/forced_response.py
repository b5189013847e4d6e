"""Measure the bench-rod tables of "Sinusoidal disturbances" in docs/analysis.md.

    python docs/scripts/forced_response.py [--map RESULTS]

robust_flex on the bench rod (N = 5, h = 1e-3 s, one sample of delay, the tendon drive, the
sensor's 300 rad/s low-pass and encoder, theta only) with the reference held still, both tip forces
at k times the bench targets (0.5 N respiration at 0.25 Hz, 0.2 N heartbeat at 1.2 Hz): the
analysis's predicted offset and wall against the largest |e| over [2, 6] s of a 6 s run. With
--map: the analysis of a finished bench rod map (campaigns/robustness/bench_rod.toml, its
robust_flex cells at 1 x the targets without theta noise) at t* and at 3 s, against the runs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from crtube.controller import analyze, paper_case, simulate

ROD = ['controller.law="robust_flex"', 'plant.model="rod"', "plant.segments=5", "sim.h=1e-3",
       "disturbances.delay_steps=1", "model.rho_l=0.0555", 'drive.model="tendon"', "drive.T_a=5e-3",
       "sensor.omega_f=300", "sensor.resolution=1e-4", 'sensor.rates="estimated"',
       "reference.slopes=[0.0, 0.0, 0.0, 0.0, 0.0]", "sim.duration=6.0", "sim.record_every=1e-3", 'controller.q0="auto"']


def _forces(k: float) -> list[str]:
    return [f'disturbances.components.resp={{kind="tip_sine", amplitude={0.5 * k:g}, frequency=0.25}}',
            f'disturbances.components.heart={{kind="tip_sine", amplitude={0.2 * k:g}, frequency=1.2}}']


def still() -> None:
    print("| y_r [rad] | k | offset predicted [mrad] | measured [mrad] | run | the wall at |")
    print("|---|---|---|---|---|---|")
    for offset in ((0.325, 0.425), (0.7, 0.8)):
        for k in (0.1, 0.3, 1.0):
            sc = paper_case(3).with_overrides([*ROD, f"reference.offset=[{offset[0]}, {offset[1]}]", *_forces(k)])
            a = analyze(sc)
            r = simulate(sc)
            s = r.series
            w = s.loc[s.t >= 2.0]   # the plant's own angles (e is what the law measured: filtered, counted)
            e = 1e3 * np.abs(w[["theta1", "theta2"]].to_numpy() - w[["yr1", "yr2"]].to_numpy()).max(axis=0)
            o = 1e3 * np.array(a.forced_offset)
            print(f"| {offset[0]}, {offset[1]} | {k:g} | {o[0]:.3g}, {o[1]:.3g} | {e[0]:.3g}, {e[1]:.3g} | {r.status} "
                  f"| {a.force_scale:.3g} × |", flush=True)


def bench_map(results: Path) -> None:
    import pandas as pd
    from crtube.campaigns import spec
    camp = spec.load(results / "campaign.toml")
    runs = pd.read_parquet(results / "runs.parquet").set_index("index")
    print("| N | h [s] | delay | the wall at t* | at 3 s | offset at 3 s [mrad] | run's largest \\|e\\| after t* [mrad] |")
    print("|---|---|---|---|---|---|---|")
    ratios = []
    for run in camp.runs:
        ax = run.axes
        if (run.scenario is None or ax.get("controller.law", run.zip_label) != "robust_flex"
                or ax["disturbances.components"]["resp"]["amplitude"] != 0.5 or ax["disturbances.theta_noise"] != 0
                or run.index not in runs.index):
            continue
        m = runs.loc[run.index]
        start, end = analyze(run.scenario), analyze(run.scenario, at=3.0)
        e = 1e3 * np.array([m.steady_max_abs_e_1, m.steady_max_abs_e_2])
        o = 1e3 * np.array(end.forced_offset)
        ratios.append(e / o)
        print(f"| {ax['plant.segments']} | {ax['sim.h']:g} | {ax['disturbances.delay_steps']} | {start.force_scale:.3g} × "
              f"| {end.force_scale:.3g} × | {o[0]:.3g}, {o[1]:.3g} | {e[0]:.3g}, {e[1]:.3g} |", flush=True)
    q = np.array(ratios)
    print(f"measured / predicted at 3 s: joint 1 {q[:, 0].min():.3f}-{q[:, 0].max():.3f}, "
          f"joint 2 {q[:, 1].min():.3f}-{q[:, 1].max():.3f}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--map", type=Path, help="a finished run of campaigns/robustness/bench_rod.toml")
    args = ap.parse_args()
    bench_map(args.map) if args.map else still()
