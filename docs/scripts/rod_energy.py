"""Energy conservation of the rod plant, unforced and undamped, over 2 s (docs/rod-plant.md).

    python docs/scripts/rod_energy.py [--segments 5 20] [--t-end 2.0]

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
from crtube.controller import paper_case, plant
from scipy.integrate import solve_ivp

DOUBLES = ctypes.POINTER(ctypes.c_double)


def bent_moving_state(n: int) -> np.ndarray:
    k = np.arange(2 * n)
    return np.concatenate([np.where(k < n, 0.5, -0.3) / n + 0.05 * np.sin(k), np.where(k < n, 0.5, -1.0) / n])


def drift(segments: int, t_end: float) -> tuple[float, int, float]:
    sc = paper_case(1).with_overrides(['plant.model="rod"', f"plant.segments={segments}", "plant.J1=3.06e-7",
                                       "plant.J2=3.06e-7"])
    user = sc.plant_fmu()
    assert user is not None
    fmu, _, _ = plant.start_user(user, np.zeros(4))
    fns, comp, n = plant.library(user).functions, fmu.component, user.n_states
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--segments", type=int, nargs="+", default=[5, 20])
    ap.add_argument("--t-end", type=float, default=2.0, help="how long to integrate [s]")
    a = ap.parse_args()
    for n in a.segments:
        d, evaluations, wall = drift(n, a.t_end)
        print(f"N = {n}: relative energy drift over {a.t_end:g} s {d:.2e} ({evaluations:,} evaluations, {wall:.0f} s)",
              flush=True)


if __name__ == "__main__":
    main()
