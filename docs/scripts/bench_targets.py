"""Measure the tables of docs/robustness.md, "The bench robot": robust_flex on the paper plant.

    python docs/scripts/bench_targets.py [--nominal | --drive]

The bench targets (h = 1e-3 s, one sample of delay, theta noise 1e-4 rad, an encoder of 1e-4 rad,
theta only, 0.5 N of respiration at 0.25 Hz and 0.2 N of heartbeat at 1.2 Hz at the tip) on cases
1-3, with the analysis beside each run; the robust law on the same. With --nominal: the paper's
nominal cases, robust_flex's and the paper law's integral of u'u at the default h. With --drive:
robust_flex through the tendon drive (T_a = 5 ms) on cases 1-3, without disturbances and under the
bench targets, at h = 1e-3 and 1e-4 s with one sample of delay, at the rule's bandwidth (also with
the sensor's 300 rad/s low-pass) and capped below it (controller.mu_max), 3 s runs. Minutes.
"""

from __future__ import annotations

import argparse

from crtube.controller import analyze, paper_case, simulate

TIP = ['disturbances.components.resp={kind="tip_sine", amplitude=0.5, frequency=0.25}',
       'disturbances.components.heart={kind="tip_sine", amplitude=0.2, frequency=1.2}']
BENCH = ["sim.h=1e-3", "disturbances.delay_steps=1", "disturbances.theta_noise=1e-4", "sensor.resolution=1e-4",
         *TIP]


def _rho(sc) -> str:
    try:
        return f"{analyze(sc).rho:.4g}"
    except ValueError as exc:
        return f"refused ({exc})"


def bench() -> None:
    print("| law | case | status | torque_hf_rms_1, _2 [N·m] | torque_step_max_1 [N·m] | min margin 1, 2 [mrad] "
          "| ρ | predicted torque noise 1, 2 [N·m] |")
    print("|---|---|---|---|---|---|---|---|")
    for law, rates in (("robust_flex", ['sensor.rates="estimated"']), ("robust", [])):
        for case in (1, 2, 3):
            sc = paper_case(case).with_overrides([f'controller.law="{law}"', *BENCH, *rates])
            r = simulate(sc)
            m = r.metrics()
            if r.status.completed:
                a = analyze(sc)
                noise = f"{a.torque_noise[0]:.3g}, {a.torque_noise[1]:.3g}"
                print(f"| {law} | {case} | {r.status} | {m['torque_hf_rms_1']:.3g}, {m['torque_hf_rms_2']:.3g} | "
                      f"{m['torque_step_max_1']:.3g} | {1e3 * m['min_margin_1']:.3g}, {1e3 * m['min_margin_2']:.3g} | "
                      f"{a.rho:.4g} | {noise} |", flush=True)
            else:
                print(f"| {law} | {case} | {r.status} at {m['t_reached']:.3g} s | | | | {_rho(sc)} | |", flush=True)


DRIVE = ['controller.law="robust_flex"', "disturbances.delay_steps=1", "sim.duration=3.0", 'drive.model="tendon"']
TARGETS = ["disturbances.theta_noise=1e-4", "sensor.resolution=1e-4", 'sensor.rates="estimated"', *TIP]


def status_cell(sc) -> str:
    """A run's cell: status, smaller joint margin and joint 1's torque_hf_rms, or where it stopped."""
    r = simulate(sc)
    m = r.metrics()
    if not r.status.completed:
        return f"{r.status} at {m['t_reached']:.3g} s"
    margin = 1e3 * min(m["min_margin_1"], m["min_margin_2"])
    return f"{r.status}, {margin:.3g} mrad, {m['torque_hf_rms_1']:.2g} N·m"


def drive() -> None:
    """robust_flex through the tendon drive on the paper plant: where its drive limits, calibrated on
    the bench rod, do not serve (each cell: status, min margin, torque_hf_rms_1)."""
    print("| h [s] | bandwidth | ω_c [1/s] | case 1 | case 2 | case 3 | case 1, targets | case 2, targets "
          "| case 3, targets |")
    print("|---|---|---|---|---|---|---|---|---|")
    for h in ("1e-3", "1e-4"):
        for name, sets in (("the rule's", []), ("the rule's, with the 300 rad/s filter", ["sensor.omega_f=300"]),
                           *((f"capped at {c}", [f"controller.mu_max={c}"]) for c in (150, 120, 100, 80, 60))):
            runs = [paper_case(case).with_overrides([*DRIVE, f"sim.h={h}", *sets, *extra])
                    for extra in ([], TARGETS) for case in (1, 2, 3)]
            print(f"| {h} | {name} | {runs[0].flex_design().mu:.3g} | {' | '.join(status_cell(sc) for sc in runs)} |",
                  flush=True)


def nominal() -> None:
    print("| case | proposed ∫uᵀu | robust_flex ∫uᵀu | ratio |")
    print("|---|---|---|---|")
    for case in (1, 2, 3):
        paper = simulate(paper_case(case)).metrics()["int_u2"]
        flex = simulate(paper_case(case).with_overrides(['controller.law="robust_flex"'])).metrics()["int_u2"]
        print(f"| {case} | {paper:.5g} | {flex:.5g} | {flex / paper:.4f} |", flush=True)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--nominal", action="store_true")
    mode.add_argument("--drive", action="store_true")
    args = ap.parse_args()
    (nominal if args.nominal else drive if args.drive else bench)()
