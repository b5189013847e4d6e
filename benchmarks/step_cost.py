"""Cost of one control step: the compiled fast path against the plain fmpy master, same process.

    python benchmarks/step_cost.py [--fmpy-duration 0.05]

Prints microseconds per control step for each path, the fast path's wall time for the whole
10 s paper case 1 (1e6 steps at h = 1e-5 s) and the ratio. Both paths are warmed up first so
compilation is not counted.
"""

import argparse
import time

from crtube.controller import paper_case, simulate


def per_step(sc, method, duration):
    t0 = time.perf_counter()
    r = simulate(sc, method=method, duration=duration)
    wall = time.perf_counter() - t0
    steps = round(duration / sc.sim["h"])
    return wall, 1e6 * wall / steps, r


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fmpy-duration", type=float, default=0.05)
    args = ap.parse_args()
    sc = paper_case(1)
    simulate(sc, duration=0.01)  # compile the fast loop
    simulate(sc, method="fmpy", duration=0.001)
    wall_fast, us_fast, r = per_step(sc, "fast", sc.sim["duration"])
    _, us_ref, _ = per_step(sc, "fmpy", args.fmpy_duration)
    print(f"fast path : {us_fast:8.3f} us/step, {wall_fast:.3f} s for the 10 s case 1 ({r.status})")
    print(f"fmpy path : {us_ref:8.3f} us/step (over {args.fmpy_duration} s)")
    print(f"ratio     : {us_ref / us_fast:8.1f}x")


if __name__ == "__main__":
    main()
