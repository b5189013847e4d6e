"""CPU seconds per simulated second of the damped rod plant at h = 1e-3 s, against the
constant-curvature plant in the same process (docs/rod-plant.md, "Cost").

    python benchmarks/rod_cost.py [--segments 5 10 20] [--seconds 0.2]

Open loop, from a bent start at rest with a torque held on section 1, the physical defaults
(Kelvin-Voigt B_bt = 5e-4 N m^2 s, end disks of 3.06e-7 kg m^2):
- CoSimulation as crtube runs it (max_step = h/sim.substeps, here one step per h: RK4 for the
  constant-curvature plant, the baseline; ROS2 for the rod), and at the rod FMU's default
  max_step (1e-5 s), as a tool that leaves it alone runs it; the FMU's doStep through fmpy;
- ModelExchange as crtube runs it: controller/stiff.py's ROS2 with a finite-difference
  Jacobian, one step per h, on the FMU's compiled functions.
"""

import argparse
import time

import numpy as np
from crtube.controller import engine, fmu_session, paper_case, stiff
from crtube.controller.status import Stop
from crtube.fmu import loader
from crtube.fmu import rod_variables as R

H = 1e-3


def scenario(segments: int | None):
    rod = [] if segments is None else ['plant.model="rod"', f"plant.segments={segments}"]
    return paper_case(1).with_overrides([*rod, "controller.law='robust'", "initial.theta=[0.4, -0.2]", 'controller.q0="auto"',
                                         "sim.interface='CoSimulation'", f"sim.h={H}"])


def co_simulation(segments: int | None, seconds: float, fmu_default: bool = False) -> float:
    sc = scenario(segments)
    if fmu_default:  # crtube sets max_step = h/substeps
        sc = sc.with_overrides([f"sim.substeps={round(H / R.default_max_step(segments or 1))}"])
    user = sc.plant_fmu()
    if user is None:
        fmu = fmu_session.start("CoSimulation", sc.plant_parameters(), np.array([0.4, -0.2, 0.0, 0.0]), H)
        tau = loader.value_references()["tau1"]
    else:
        fmu, _, _ = fmu_session.start_user(user, np.array([0.4, -0.2, 0.0, 0.0]))
        tau = user.vr["tau1"]
    fmu.setReal([tau], [0.2])
    steps = round(seconds / H)
    c0 = time.process_time()
    for k in range(steps):
        fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
    return (time.process_time() - c0) / seconds


def model_exchange(segments: int, seconds: float) -> float:
    sc = scenario(segments).with_overrides(["sim.interface='ModelExchange'"])
    user = sc.plant_fmu()
    assert user is not None
    fmu, _, xs = fmu_session.start_user(user, np.array([0.4, -0.2, 0.0, 0.0]))
    fmu.setReal([user.vr["tau1"]], [0.2])
    lib = fmu_session.library(user)
    fns, comp, ws = lib.functions, lib.handle(fmu), engine.scratch(1, 0, len(xs), stiff.ROS2)
    stiff.ros2(fns, comp, 0.0, H, xs.copy(), ws)  # compile outside the clock
    steps = round(seconds / H)
    c0 = time.process_time()
    for k in range(steps):
        if stiff.ros2(fns, comp, k * H, H, xs, ws) != Stop.completed:
            raise RuntimeError(f"N = {segments}: ModelExchange step failed at t = {k * H:g}")
    return (time.process_time() - c0) / seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--segments", type=int, nargs="+", default=[5, 10, 20])
    ap.add_argument("--seconds", type=float, default=0.2, help="simulated seconds per measurement")
    a = ap.parse_args()
    base = co_simulation(None, a.seconds)
    print(f"{'plant':<24} {'interface':<14} {'CPU s per simulated s':>22} {'ratio':>8}")
    print(f"{'constant curvature':<24} {'CoSimulation':<14} {base:22.4f} {1.0:8.2f}")
    for n in a.segments:
        for name, cost in (("CoSimulation", co_simulation(n, a.seconds)),
                           ("CS, 1e-5 s", co_simulation(n, a.seconds, fmu_default=True)),
                           ("ModelExchange", model_exchange(n, a.seconds))):
            print(f"{f'rod, N = {n}':<24} {name:<14} {cost:22.4f} {cost / base:8.1f}", flush=True)


if __name__ == "__main__":
    main()
