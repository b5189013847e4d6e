"""Open-loop runs of the plant through its CoSimulation interface (torques held constant)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from . import loader

RECORDED = ("theta1", "theta2", "omega1", "omega2", "x_tip", "z_tip", "E_kin", "E_pot")


def simulate_open_loop(stop_time: float = 1.0, *, step: float = 1e-3, tau=(0.0, 0.0),
                       parameters: Mapping[str, float] | None = None,
                       initial: Mapping[str, float] | None = None) -> pd.DataFrame:
    """Advance the plant FMU by ``fmi2DoStep`` with constant actuator torques ``tau``.

    Returns one row per communication point: ``t`` and the states, tip position and energies.
    """
    if not (np.isfinite(stop_time) and stop_time > 0):
        raise ValueError(f"stop_time: {stop_time!r} must be finite and > 0")
    if not (np.isfinite(step) and 0 < step <= stop_time):
        raise ValueError(f"step: {step!r} must be finite, > 0 and <= stop_time")
    vr = loader.value_references()
    start = {**(parameters or {}), **(initial or {})}
    unknown = sorted(set(start) - set(vr))
    if unknown:
        raise ValueError(f"{unknown[0]}: not a variable of the plant FMU")
    fmu = loader.instantiate("CoSimulation")
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        loader.set_values(fmu, start)
        fmu.setReal([vr["tau1"], vr["tau2"]], [float(tau[0]), float(tau[1])])
        fmu.exitInitializationMode()
        n = round(stop_time / step)
        refs = [vr[name] for name in RECORDED]
        rows = np.empty((n + 1, len(RECORDED) + 1))
        rows[0] = [0.0, *fmu.getReal(refs)]
        for k in range(n):
            fmu.doStep(currentCommunicationPoint=k * step, communicationStepSize=step)
            rows[k + 1] = [(k + 1) * step, *fmu.getReal(refs)]
        fmu.terminate()
    finally:
        fmu.freeInstance()
    return pd.DataFrame(rows, columns=["t", *RECORDED])
