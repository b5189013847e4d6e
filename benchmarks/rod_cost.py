"""Cost of one derivative evaluation of the rod plant against the constant-curvature plant, same
process (docs/rod-plant.md, "Cost and N = 20").

    python benchmarks/rod_cost.py [--segments 1 5 20] [--repeat 5]

Each plant FMU does one Co-Simulation doStep of 20,000 RK4 sub-steps (four derivative
evaluations each) from a bent start, through fmpy; the fastest of ``--repeat`` doSteps, divided
by the 80,000 evaluations, and the ratio to the constant-curvature plant's.
"""

import argparse
import tempfile
import time

from crtube.fmu import build
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

SUBSTEPS = 20_000
MAX_STEP = 1e-6


def per_evaluation(spec, start: dict, folder: str, repeat: int) -> float:
    unzipped = extract(str(build.build_fmu(folder, spec=spec)))
    md = read_model_description(unzipped)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="cost")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([vr[k] for k in start] + [vr["max_step"]], [*start.values(), MAX_STEP])
    fmu.exitInitializationMode()
    best, t = float("inf"), 0.0
    for _ in range(repeat):
        t0 = time.perf_counter()
        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=SUBSTEPS * MAX_STEP)
        best = min(best, time.perf_counter() - t0)
        t += SUBSTEPS * MAX_STEP
    fmu.terminate()
    fmu.freeInstance()
    return best / (4 * SUBSTEPS)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--segments", type=int, nargs="+", default=[1, 5, 20])
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        base = per_evaluation(build.PLANT, {"theta1": 0.3}, tmp, a.repeat)
        print(f"{'plant':<28} {'states':>6} {'us/evaluation':>14} {'ratio':>8}")
        print(f"{'constant curvature':<28} {4:>6} {1e6 * base:14.3f} {1.0:8.2f}")
        for n in a.segments:
            cost = per_evaluation(build.rod_spec(n), {"theta1_start": 0.3}, tmp, a.repeat)
            print(f"{f'rod, N = {n}':<28} {4 * n:>6} {1e6 * cost:14.3f} {cost / base:8.2f}", flush=True)


if __name__ == "__main__":
    main()
