"""Measure the bench-rod tables of "Sinusoidal disturbances" in docs/analysis.md.

    python docs/scripts/forced_response.py [--map RESULTS | --design | --check]

robust_flex on the bench rod (N = 5, h = 1e-3 s, one sample of delay, the tendon drive, the
sensor's 300 rad/s low-pass and encoder, theta only) with the reference held still, both tip forces
at k times the bench targets (0.5 N respiration at 0.25 Hz, 0.2 N heartbeat at 1.2 Hz): the
analysis's predicted offset and wall against the largest |e| over [2, 6] s of a 6 s run. With
--map: the analysis of a finished bench rod map (campaigns/robustness/bench_rod.toml, its
robust_flex cells at 1 x the targets without theta noise) at t* and at 3 s, against the runs. With
--design: what bounds the wall of the bench targets on case 3 (moving reference, theta noise):
robust_flex's rule with its three factors swept (the continuum fraction, gamma / omega_c, the
observer's poles / omega_c), for each of h = 1e-3 and 1e-4 s and the sensor at 300 and 1000 rad/s,
the three loops with the farthest wall (the worse of t* and 3 s) among those that decay at 1/s or
faster (rho < e^-h). With --check: the analysis's walls of the forces of `bench_rod.py --limits`
(case 3, h = 1e-3 s, theta noise), and runs of the rule and of the farthest wall at h = 1e-3 s (3 s,
cases 1-3 and case 3 under 0.2-0.6 x the targets) beside the analysis's wall.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import math
from pathlib import Path

import numpy as np
from crtube.controller import analyze, paper_case, robust_flex, simulate

ROD = ['controller.law="robust_flex"', 'plant.model="rod"', "plant.segments=5", "sim.h=1e-3",
       "disturbances.delay_steps=1", "model.rho_l=0.0555", 'drive.model="tendon"', "drive.T_a=5e-3",
       "sensor.omega_f=300", "sensor.resolution=1e-4", 'sensor.rates="estimated"',
       "reference.slopes=[0.0, 0.0, 0.0, 0.0, 0.0]", "sim.duration=6.0", "sim.record_every=1e-3", 'controller.q0="auto"']


def target_forces(k: float) -> list[str]:
    """Both tip forces at k times the bench targets (0.5 N of respiration, 0.2 N of heartbeat)."""
    return [f'disturbances.components.resp={{kind="tip_sine", amplitude={0.5 * k:g}, frequency=0.25}}',
            f'disturbances.components.heart={{kind="tip_sine", amplitude={0.2 * k:g}, frequency=1.2}}']


def still() -> None:
    print("| y_r [rad] | k | offset predicted [mrad] | measured [mrad] | run | the wall at |")
    print("|---|---|---|---|---|---|")
    for offset in ((0.325, 0.425), (0.7, 0.8)):
        for k in (0.1, 0.3, 1.0):
            sc = paper_case(3).with_overrides([*ROD, f"reference.offset=[{offset[0]}, {offset[1]}]", *target_forces(k)])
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


RULE = ("CONTINUUM_FRACTION", "GAMMA_FACTOR", "OBSERVER_FACTOR")  # robust_flex's rule factors swept


@contextlib.contextmanager
def rule_factors():
    """(the rule's factors, a setter of them): the setter's values hold until the block ends."""
    rule = tuple(getattr(robust_flex, name) for name in RULE)

    def set_factors(values) -> None:
        for name, value in zip(RULE, values, strict=True):
            setattr(robust_flex, name, value)
    try:
        yield rule, set_factors
    finally:
        set_factors(rule)


def design() -> None:
    print("| h [s] | ω_f [rad/s] | fraction, γ/ω_c, ω_o/ω_c | ω_c [1/s] (limit) | ρ | the wall at t*, at 3 s |")
    print("|---|---|---|---|---|---|")
    base = [*ROD[:11], "sim.duration=3.0", "disturbances.theta_noise=1e-4", *target_forces(1.0)]
    with rule_factors() as (rule, set_factors):
        for h, wf in itertools.product((1e-3, 1e-4), (300, 1000)):
            found = []
            grid = list(itertools.product((0.4, 0.5, 0.6, 0.7, 0.8, 1.0, 1.2), (0.5, 1.0, 1.5, 2.0, 3.0),
                                          (1.5, 2.0, 3.0, 4.0, 6.0)))
            for factors in grid + ([] if rule in grid else [rule]):
                set_factors(factors)
                sc = paper_case(3).with_overrides([*base, f"sim.h={h}", f"sensor.omega_f={wf}"])
                a = analyze(sc)
                if a.rho < math.exp(-h):
                    b = analyze(sc, at=3.0)
                    found.append((min(a.force_scale, b.force_scale), a.force_scale, b.force_scale, factors,
                                  sc.flex_design(), a.rho, factors == rule))
            found.sort(key=lambda f: f[0], reverse=True)
            shown = found[:3] + [f for f in found if f[6]]   # and the rule as it is
            for _, t0, t3, (frac, g, o), d, rho, is_rule in shown:
                print(f"| {h:g} | {wf} | {frac:g}, {g:g}, {o:g}{' (the rule)' if is_rule else ''} | {d.mu:.3g} ({d.limit}) "
                      f"| {rho:.4f} | {t0:.3g} ×, {t3:.3g} × |", flush=True)


def check() -> None:
    base = [*ROD[:11], "sim.duration=3.0", "disturbances.theta_noise=1e-4"]
    print("| on case 3, with θ noise and encoder | the wall at t*, at 3 s |")
    print("|---|---|")
    for name, comp in (("respiration 0.2 N", 'resp={kind="tip_sine", amplitude=0.2, frequency=0.25}'),
                       ("heartbeat 0.05 N", 'heart={kind="tip_sine", amplitude=0.05, frequency=1.2}'),
                       ("heartbeat 0.1 N", 'heart={kind="tip_sine", amplitude=0.1, frequency=1.2}')):
        sc = paper_case(3).with_overrides([*base, f"disturbances.components.{comp}"])
        print(f"| {name} | {analyze(sc).force_scale:.3g} ×, {analyze(sc, at=3.0).force_scale:.3g} × |", flush=True)
    print()
    print("| fraction, γ/ω_c, ω_o/ω_c | case | × the targets | the wall at t*, at 3 s | run | min margin [mrad] "
          "| torque_hf_rms_1, _2 [N·m] |")
    print("|---|---|---|---|---|---|---|")
    with rule_factors() as (rule, set_factors):
        for factors in (rule, (0.8, 1.5, 2.0)):
            set_factors(factors)
            for case, k in ((1, 0.0), (2, 0.0), (3, 0.0), (3, 0.2), (3, 0.3), (3, 0.4), (3, 0.5), (3, 0.6)):
                sc = paper_case(case).with_overrides([*base, *(target_forces(k) if k else [])])
                r = simulate(sc)
                m = r.metrics()
                # the wall in multiples of the targets (the analysis's factor is on this run's k x them)
                walls = f"{analyze(sc).force_scale * k:.3g} ×, {analyze(sc, at=3.0).force_scale * k:.3g} ×" if k else ""
                print(f"| {', '.join(f'{x:g}' for x in factors)} | {case} | {k:g} | {walls} | {r.status} "
                      f"| {1e3 * min(m['min_margin_1'], m['min_margin_2']):.3g} "
                      f"| {m['torque_hf_rms_1']:.3g}, {m['torque_hf_rms_2']:.3g} |", flush=True)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--map", type=Path, help="a finished run of campaigns/robustness/bench_rod.toml")
    mode.add_argument("--design", action="store_true")
    mode.add_argument("--check", action="store_true")
    args = ap.parse_args()
    bench_map(args.map) if args.map else design() if args.design else check() if args.check else still()
