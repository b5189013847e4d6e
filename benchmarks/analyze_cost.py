"""Cost of one small-signal analysis (docs/analysis.md, "Cost"), against the constant-curvature
plant's in the same process.

    OPENBLAS_NUM_THREADS=1 python benchmarks/analyze_cost.py [--segments 5 20] [--repeat 5]

The robust law on case 2 at h = 1e-4 s: the paper plant, then the rod of N segments per section
(its defaults: one ROS2 step per period). Each is analysed once first (the FMU built and loaded,
the law compiled); the fastest of ``--repeat`` analyses, and the ratio to the paper plant's.
"""

import argparse
import math
import time

from crtube.controller import analyze, paper_case

ROBUST = ['controller.law="robust"', "sim.h=1e-4"]


def fastest(sc, repeat: int) -> tuple[float, int]:
    states = analyze(sc).states
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        analyze(sc)
        best = min(best, time.perf_counter() - t0)
    return best, states


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--segments", type=int, nargs="+", default=[5, 20])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    base, states = fastest(paper_case(2).with_overrides(ROBUST), args.repeat)
    print(f"{'plant':<28} {'states':>6} {'analysis [s]':>13} {'ratio':>7}")
    print(f"{'constant curvature':<28} {states:>6} {base:13.3f} {1.0:7.2f}", flush=True)
    for n in args.segments:
        sc = paper_case(2).with_overrides([*ROBUST, 'plant.model="rod"', f"plant.segments={n}"])
        cost, states = fastest(sc, args.repeat)
        print(f"{f'rod, N = {n}':<28} {states:>6} {cost:13.3f} {cost / base:7.2f}", flush=True)


if __name__ == "__main__":
    main()
