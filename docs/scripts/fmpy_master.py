"""The closed loop in a plain fmpy master: crtube's plant FMU and controller FMU, nothing else.

    python docs/scripts/fmpy_master.py [OUT_DIR]

Master order at each communication point t_k: set theta_k -> read tau_k -> plant step ->
controller step, h = 1e-5 s. Prints how far the result is from ``crtube simulate``.
"""

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

H, STEPS = 1e-5, 20_000
STATES = ["theta1", "theta2", "omega1", "omega2"]


def load(path, name):
    md = read_model_description(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=name)
    fmu.instantiate()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}


def main(out: Path) -> None:
    for cmd in (["fmu", "build", "--out", str(out)], ["fmu", "export-controller", "--out", str(out), "--case", "paper1"]):
        subprocess.run([str(Path(sys.executable).parent / "crtube"), *cmd], check=True, capture_output=True)
    plant, pv = load(out / "ContinuumRobot.fmu", "plant")
    ctl, cv = load(out / "CrtubeController.fmu", "controller")
    plant.setupExperiment(startTime=0.0)
    plant.enterInitializationMode()
    plant.setReal([pv["max_step"]], [H])  # one RK4 sub-step per communication step
    plant.exitInitializationMode()
    ctl.setupExperiment(startTime=0.0)
    ctl.enterInitializationMode()
    ctl.setReal([cv[s] for s in STATES], plant.getReal([pv[s] for s in STATES]))
    ctl.exitInitializationMode()  # the tube's side is decided on e(0) here
    record = []
    for k in range(STEPS + 1):
        t = k * H
        x = plant.getReal([pv[s] for s in STATES])
        ctl.setReal([cv[s] for s in STATES], x)
        tau = ctl.getReal([cv["tau1"], cv["tau2"]])
        if k % 100 == 0:
            record.append([t, *x, *tau])
        if k == STEPS:
            break
        plant.setReal([pv["tau1"], pv["tau2"]], tau)
        plant.doStep(currentCommunicationPoint=t, communicationStepSize=H)
        ctl.doStep(currentCommunicationPoint=t, communicationStepSize=H)
    for fmu in (ctl, plant):
        fmu.terminate()
        fmu.freeInstance()
    record = np.array(record)

    from crtube.controller import paper_case, simulate
    ref = simulate(paper_case(1).with_overrides(['sim.interface="CoSimulation"']), duration=STEPS * H).to_pandas()
    worst = max(np.abs(ref[c].to_numpy()[:len(record)] - record[:, j + 1]).max() / max(1, np.abs(ref[c]).max())
                for j, c in enumerate(STATES + ["u1", "u2"]))
    print(f"{STEPS} steps, t = {record[-1, 0]:.2f} s: theta = ({record[-1, 1]:.6f}, {record[-1, 2]:.6f}) rad; "
          f"largest scaled difference from crtube simulate: {worst:.1e}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp()))
