"""Cost of a control step on a plant FMU of the user's (plant.fmu), against the built-in plant in
the same process.

    python benchmarks/plant_fmu_cost.py [--duration 1.0] [--repeat 3]

Case 1 under the robust law at h = 1e-4 s. The rows: the built-in plant (the baseline); crtube's
own FMI 2.0 plant named by path, so through the mapping (ModelExchange: crtube's RK4 over the
FMU's states; CoSimulation: its doStep); its FMI 3.0 build (ModelExchange, its calls through
fmu/c/fmi3_calls.c); a rigid two-link arm written in Python and exported with pythonfmu
(CoSimulation, 10 RK4 sub-steps in Python per step) on the fast and the fmpy path; and, when the
environment variable CRTUBE_BENCH_ARM_FMU names an FMI 2.0 FMU of that arm with its variable
names (q1, q2, w1, w2, u1, u2) and a ModelExchange interface (the Reference-FMUs build of
docs/interop.md), that FMU on the fast path, ModelExchange and CoSimulation. Each figure is the
fastest of ``--repeat`` runs after a warm-up; CPU time per step in brackets.
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from crtube.controller import Scenario, paper_case, simulate
from crtube.fmu import build_fmu, fmu_path

HERE = Path(__file__).resolve().parent
ARM = HERE.parent / "tests" / "plants" / "two_link_arm.py"


def arm_fmu(folder: Path) -> Path:
    """The test suite's rigid two-link arm, exported with pythonfmu."""
    (folder / "arm.py").write_text(ARM.read_text())
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", "arm.py"], cwd=folder, check=True,
                   capture_output=True)
    return folder / "TwoLinkArm.fmu"


def scenario(plant: dict, interface: str, duration: float) -> Scenario:
    d = paper_case(1).to_dict()
    d["plant"] = plant
    d["controller"] = {"law": "robust"}
    d["sim"] = {"interface": interface, "h": 1e-4, "duration": duration}
    return Scenario.from_dict(d)


def cost(sc: Scenario, method: str, repeat: int) -> tuple[float, float]:
    simulate(sc, method=method, duration=sc.sim["h"] * 10)  # compile and load outside the timing
    best = (float("inf"), float("inf"))
    steps = round(sc.sim["duration"] / sc.sim["h"])
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        r = simulate(sc, method=method)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        assert r.status == "ok", r.message
        best = min(best, (1e6 * wall / steps, 1e6 * cpu / steps))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    arm_map = {"theta1": "q1", "theta2": "q2", "omega1": "w1", "omega2": "w2", "tau1": "u1", "tau2": "u2"}
    with tempfile.TemporaryDirectory() as tmp:
        arm = arm_fmu(Path(tmp))
        fmi3 = build_fmu(Path(tmp) / "fmi3", fmi_version=3)  # its calls through fmu/c/fmi3_calls.c
        rows = [
            ("built-in plant, ModelExchange (baseline)", scenario({}, "ModelExchange", a.duration), "fast"),
            ("built-in plant, CoSimulation", scenario({}, "CoSimulation", a.duration), "fast"),
            ("own FMU by path, ModelExchange", scenario({"fmu": str(fmu_path())}, "ModelExchange", a.duration),
             "fast"),
            ("own FMU by path, CoSimulation", scenario({"fmu": str(fmu_path())}, "CoSimulation", a.duration), "fast"),
            ("own FMU, FMI 3.0, ModelExchange", scenario({"fmu": str(fmi3)}, "ModelExchange", a.duration), "fast"),
            ("pythonfmu arm, CoSimulation, fast path", scenario({"fmu": str(arm), "map": arm_map}, "CoSimulation",
                                                                 a.duration), "fast"),
            ("pythonfmu arm, CoSimulation, fmpy path", scenario({"fmu": str(arm), "map": arm_map}, "CoSimulation",
                                                                 a.duration), "fmpy"),
        ]
        extra = os.environ.get("CRTUBE_BENCH_ARM_FMU")
        if extra:
            for interface in ("ModelExchange", "CoSimulation"):
                rows.append((f"{Path(extra).name}, {interface}, fast path",
                             scenario({"fmu": extra, "map": arm_map}, interface, a.duration), "fast"))
        base = None
        print(f"{'plant':<42} {'us/step':>9} {'(CPU)':>9} {'ratio':>7}")
        for name, sc, method in rows:
            wall, cpu = cost(sc, method, a.repeat)
            base = base or wall
            print(f"{name:<42} {wall:9.3f} {cpu:9.3f} {wall / base:7.2f}", flush=True)


if __name__ == "__main__":
    main()
