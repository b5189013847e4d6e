"""Measure the table "The difference steps" of docs/analysis.md.

    python docs/scripts/analysis_steps.py

The spectral radius of four loops (the robust law on the paper plant at h = 1e-3 s without and
with one sample of delay, the paper's law at h = 1e-4 s, the robust law on the rod N = 5 at
h = 1e-4 s) for central-difference steps from 1e-9 to 1e-3 (relative).
A few seconds.
"""

from __future__ import annotations

from crtube.controller import analyze, paper_case
from crtube.controller.analyze import STEP

LOOPS = {
    "robust, h = 1e-3": (1, ['controller.law="robust"', "sim.h=1e-3"]),
    "robust, h = 1e-3, delay 1": (1, ['controller.law="robust"', "sim.h=1e-3", "disturbances.delay_steps=1"]),
    "proposed, h = 1e-4": (1, ["sim.h=1e-4"]),
    "robust, rod N = 5, h = 1e-4": (2, ['controller.law="robust"', 'plant.model="rod"', "plant.segments=5",
                                        "sim.h=1e-4"]),
}
STEPS = (1e-9, 1e-7, STEP, 1e-4, 1e-3)


def main() -> None:
    print("| loop | " + " | ".join(f"step {s:.1e}" for s in STEPS) + " |")
    print("|---|" + "---|" * len(STEPS))
    for name, (case, settings) in LOOPS.items():
        sc = paper_case(case).with_overrides(settings)
        print(f"| {name} | " + " | ".join(f"{analyze(sc, step=s).rho:.10g}" for s in STEPS) + " |")


if __name__ == "__main__":
    main()
