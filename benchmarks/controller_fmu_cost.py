"""Cost of one control step with a controller FMU (controller.fmu) against the built-in law it
embeds, same process.

    python benchmarks/controller_fmu_cost.py [--law robust] [--duration 2] [--fmpy-duration 0.2] [--repeat 3]

Exports crtube's native controller FMU (the law in C) for paper case 1 at h = 1e-5 s
(ModelExchange plant) and runs the case under the built-in law (the baseline), the FMU on the
fast path (the loop calls its fmi2SetReal, fmi2GetReal and fmi2DoStep) and the FMU on the fmpy
path (the same calls through fmpy's Python API, over a shorter run). Prints microseconds per
control step, wall time with the process's CPU time in brackets, each the fastest of --repeat
runs after a warm-up that excludes compilation, and each path's ratio to the baseline.
"""

import argparse
import tempfile

from crtube.controller import paper_case
from crtube.controller.fmu_export import export_controller
from timing import per_step


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--law", default="robust", help="the built-in law, and the one the FMU embeds")
    ap.add_argument("--duration", type=float, default=2.0, help="simulated seconds of the fast-path runs")
    ap.add_argument("--fmpy-duration", type=float, default=0.2, help="simulated seconds of the fmpy-path run")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each; the fastest counts")
    args = ap.parse_args()
    built_in = paper_case(1).with_overrides([f'controller.law="{args.law}"'])
    with tempfile.TemporaryDirectory() as tmp:
        fmu = export_controller(tmp, built_in)
        as_fmu = built_in.with_overrides([f'controller.fmu="{fmu}"', "controller.fmu_parameters.use_reference_inputs=true"])
        cases = ((f"{args.law}, built-in (the baseline)", built_in, "fast", args.duration),
                 ("controller FMU, fast path", as_fmu, "fast", args.duration),
                 ("controller FMU, fmpy path", as_fmu, "fmpy", args.fmpy_duration))
        results = []
        for _, sc, method, duration in cases:
            per_step(sc, 0.001, method)  # compile (or load from the cache) outside the measurement
            results.append(min((per_step(sc, duration, method) for _ in range(args.repeat)), key=lambda r: r[0]))
    base_wall, base_cpu = results[0]
    for (what, *_), (wall, cpu) in zip(cases, results, strict=True):
        print(f"{what:32s}: {wall:8.3f} us/step [{cpu:.3f}]  {wall / base_wall:6.2f}x [{cpu / base_cpu:.2f}] "
              "the baseline")


if __name__ == "__main__":
    main()
