"""Cost of one small-signal analysis (docs/analysis.md, "Cost"), against the constant-curvature
plant's in the same process.

    OPENBLAS_NUM_THREADS=1 python benchmarks/analyze_cost.py [--segments 5 20] [--repeat 5]

The robust law on case 2 at h = 1e-4 s: the paper plant, then the rod of N segments per section
(its defaults: one ROS2 step per period). Then robust_flex on the bench rod of N segments (damped,
with the backbone's mass in the design model, the tendon drive, the sensor filter, one sample of
delay, h = 1e-3 s), whose delay margin is the longest search. Each is analysed once first (the FMU
built and loaded, the law compiled); the fastest of ``--repeat`` analyses, and the ratio to the
paper plant's.
"""

import argparse
import math
import time

from crtube.controller import analyze, paper_case

ROBUST = ['controller.law="robust"', "sim.h=1e-4"]
BENCH = ['controller.law="robust_flex"', 'plant.model="rod"', "sim.h=1e-3", "disturbances.delay_steps=1",
         "model.rho_l=0.0555", 'drive.model="tendon"', "drive.T_a=5e-3", "sensor.omega_f=300", "controller.mu_max=20"]


def fastest(sc, repeat: int) -> tuple[float, int, int | None]:
    a = analyze(sc)
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        analyze(sc)
        best = min(best, time.perf_counter() - t0)
    return best, a.states, a.delay_margin


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--segments", type=int, nargs="+", default=[5, 20])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    base, states, margin = fastest(paper_case(2).with_overrides(ROBUST), args.repeat)
    print(f"{'plant':<34} {'states':>6} {'margin':>6} {'analysis [s]':>13} {'ratio':>7}")

    def row(name: str, states: int, margin: int | None, cost: float) -> None:
        print(f"{name:<34} {states:>6} {'> 64' if margin is None else margin:>6} {cost:13.3f} {cost / base:7.2f}",
              flush=True)

    row("constant curvature", states, margin, base)
    for n in args.segments:
        sc = paper_case(2).with_overrides([*ROBUST, 'plant.model="rod"', f"plant.segments={n}"])
        cost, states, margin = fastest(sc, args.repeat)
        row(f"rod, N = {n}", states, margin, cost)
    for n in args.segments:
        sc = paper_case(2).with_overrides([*BENCH, f"plant.segments={n}"])
        cost, states, margin = fastest(sc, args.repeat)
        row(f"robust_flex, bench rod, N = {n}", states, margin, cost)


if __name__ == "__main__":
    main()
