"""Energy conservation of the rod plant, unforced and undamped, over 2 s (docs/rod-plant.md).

    python docs/scripts/rod_energy.py [--segments 5 20] [--t-end 2.0] [--rk4-step 5e-8]

From a bent, moving start (the joint angles and rates of tests/test_rod_plant.py's
_bent_moving_state, end disks with J = 3.06e-7 kg m^2, gravity on), scipy's DOP853 at rtol = atol
= 1e-12 integrates the FMU's Model Exchange derivatives, called through ctypes (fmpy's Python calls
are too slow for N = 20's 1.2e5 rad/s stiffest mode); prints the largest relative change of
E_kin + E_pot at 201 instants, the derivative evaluations and the wall time.
"""

import argparse
import ctypes
import time

import fmpy
import numpy as np
from crtube.controller import fmu_session, paper_case
from fmpy.fmi2 import FMU2Slave
from scipy.integrate import solve_ivp

ENERGY_POINTS = 20  # communication points of the RK4 variant


def bent_moving_state(n: int) -> np.ndarray:
    k = np.arange(2 * n)
    return np.concatenate([np.where(k < n, 0.5, -0.3) / n + 0.05 * np.sin(k), np.where(k < n, 0.5, -1.0) / n])


def drift(segments: int, t_end: float) -> tuple[float, int, float]:
    sc = paper_case(1).with_overrides(['plant.model="rod"', f"plant.segments={segments}", "plant.J1=3.06e-7",
                                       "plant.J2=3.06e-7"])
    user = sc.plant_fmu()
    assert user is not None
    fmu, _, _ = fmu_session.start_user(user, np.zeros(4))
    fns, comp, n = fmu_session.library(user).functions, fmu.component, user.n_states
    md_vr = {v.name: v.valueReference for v in fmpy.read_model_description(user.path).modelVariables}
    energy_vr = (ctypes.c_uint * 2)(md_vr["E_kin"], md_vr["E_pot"])
    out = np.zeros(2)

    def rhs(t, x):
        x = np.ascontiguousarray(x)
        dx = np.empty(n)
        fns.set_time(comp, t)
        fns.set_states(comp, x.ctypes.data, n)
        fns.get_derivatives(comp, dx.ctypes.data, n)
        return dx

    def energy(x):
        x = np.ascontiguousarray(x)
        fns.set_states(comp, x.ctypes.data, n)
        fns.get_real(comp, ctypes.addressof(energy_vr), 2, out.ctypes.data)
        return out.sum()

    t0 = time.perf_counter()
    sol = solve_ivp(rhs, (0.0, t_end), bent_moving_state(segments), method="DOP853", rtol=1e-12, atol=1e-12,
                    t_eval=np.linspace(0.0, t_end, 201))
    assert sol.success, sol.message
    e = np.array([energy(x) for x in sol.y.T])
    return float(np.abs(e - e[0]).max() / abs(e[0])), int(sol.nfev), time.perf_counter() - t0


def drift_rk4(segments: int, t_end: float, max_step: float) -> tuple[float, int, float]:
    """The same start through the FMU's own Co-Simulation RK4 at ``max_step`` (for N = 20, where
    DOP853 through Python calls takes hours), the energy read at 20 communication points."""
    path = paper_case(1).with_overrides(['plant.model="rod"', f"plant.segments={segments}"]).plant_fmu()
    assert path is not None
    md = fmpy.read_model_description(path.path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    state_vrs = [d.variable.derivative.valueReference for d in md.derivatives]
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(path.path), modelIdentifier=path.model_identifier,
                    instanceName="energy")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([*state_vrs, vr["J1"], vr["J2"], vr["max_step"]], [*bent_moving_state(segments), 3.06e-7, 3.06e-7,
                                                                    max_step])
    fmu.exitInitializationMode()
    e0 = sum(fmu.getReal([vr["E_kin"], vr["E_pot"]]))
    t0, t, worst = time.perf_counter(), 0.0, 0.0
    for _ in range(ENERGY_POINTS):
        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=t_end / ENERGY_POINTS)
        t += t_end / ENERGY_POINTS
        worst = max(worst, abs(sum(fmu.getReal([vr["E_kin"], vr["E_pot"]])) - e0) / abs(e0))
    fmu.terminate()
    fmu.freeInstance()
    return worst, 4 * round(t_end / max_step), time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--segments", type=int, nargs="+", default=[5, 20])
    ap.add_argument("--t-end", type=float, default=2.0, help="how long to integrate [s]")
    ap.add_argument("--rk4-step", type=float, default=None,
                    help="integrate with the FMU's own RK4 at this max_step [s] instead of DOP853")
    a = ap.parse_args()
    for n in a.segments:
        d, evaluations, wall = drift(n, a.t_end) if a.rk4_step is None else drift_rk4(n, a.t_end, a.rk4_step)
        print(f"N = {n}: relative energy drift over {a.t_end:g} s {d:.2e} ({evaluations:,} evaluations, {wall:.0f} s)",
              flush=True)


if __name__ == "__main__":
    main()
