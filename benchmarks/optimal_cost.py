"""Cost of solving the optimal-control problem (crtube.controller.optimal), same process.

    python benchmarks/optimal_cost.py [--cases 1 2 3] [--quick]

The baseline is paper case 1 over 1 s at h = 1e-3 s (1,000 intervals). Then how the solve
grows with the horizon (2.5, 5, 10 s at h = 1e-3) and with 1/h (h = 2e-3, 5e-4 over 1 s), each
as a ratio to the baseline and as the exponent p of cost ∝ size^p, and the three paper cases over
their 10 s at h = 1e-3. Every figure is wall time with the process's CPU time beside it (on a
busy machine the CPU time is what the solve costs); compiling the interval derivatives (once per
machine and structure, cached) is done before the timings. Periods are integrated by RK4 steps of
at most 1 ms, so h = 2 ms has two per period: the work is that of the RK4 steps, N·substeps.
--quick stops at 2.5 s and h = 1e-3.
"""

import argparse
import math
import time

from crtube.controller import paper_case
from crtube.controller.optimal import optimal


def solve(case: int, h: float, duration: float) -> dict:
    c0, t0 = time.process_time(), time.perf_counter()
    r = optimal(paper_case(case), h=h, duration=duration, compiled=True)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    assert r.status == "ok", r.message
    return {"wall": wall, "cpu": cpu, "iterations": r.solver["iterations"], "cost": r.metrics()["int_u2"],
            "intervals": r.solver["intervals"]}


def line(label: str, s: dict, base: dict | None = None) -> str:
    out = (f"{label:<28} {s['intervals']:>7,} intervals  {s['wall']:7.2f} s wall  {s['cpu']:7.2f} s CPU  "
           f"{s['iterations']:3d} iterations  ∫uᵀu = {s['cost']:.6g}")
    if base is not None:
        size = s["intervals"] / base["intervals"]
        ratio = s["cpu"] / base["cpu"]
        out += f"  CPU x{ratio:.2f} (p = {math.log(ratio) / math.log(size):.2f})"
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, nargs="*", default=[1, 2, 3])
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    solve(1, 1e-3, 0.05)  # warm-up: imports, numba, the compiled library
    base = solve(1, 1e-3, 1.0)
    print(line("baseline: case 1, 1 s, 1e-3", base))
    for duration in (2.5,) if a.quick else (2.5, 5.0, 10.0):
        print(line(f"horizon {duration:g} s", solve(1, 1e-3, duration), base))
    if not a.quick:
        for h in (2e-3, 5e-4):
            solve(1, h, 0.05)  # h = 2 ms takes two RK4 steps per period: another library to compile first
            print(line(f"h = {h:g} s over 1 s", solve(1, h, 1.0), base))
        for case in a.cases:
            print(line(f"paper case {case}, 10 s, 1e-3", solve(case, 1e-3, 10.0), base))


if __name__ == "__main__":
    main()
