"""The rod plant's first response to the actuator torques against the constant-curvature model's
(docs/rod-plant.md, "In the closed loop").

    python docs/scripts/rod_response.py

At rest, straight, for N = 1, 2, 5, 10, 20, 50: d(omega_i)/dt per unit tau_j of the rod FMU (the sum
of its joints' accelerations, as its theta_i sums their angles) and of the constant-curvature model
the laws are designed with (M^-1 at theta = 0), and their ratio on the diagonal; with the rod's
default end disks (J = 3.06e-7 kg m^2) and with point-mass disks (J = 0).
"""

from __future__ import annotations

import ctypes

import numpy as np
from crtube.controller import fmu_session, nominal, paper_case
from crtube.fmu import rod_variables as R

SEGMENTS = (1, 2, 5, 10, 20, 50)


def rod_response(segments: int, J: float) -> np.ndarray:
    """The 2 x 2 matrix d(omega)/dt per unit tau of the rod at rest, end disks of rotary inertia J."""
    user = paper_case(1).with_overrides(['plant.model="rod"', f"plant.segments={segments}", f"plant.J1={J!r}",
                                         f"plant.J2={J!r}"]).plant_fmu()
    assert user is not None
    fmu, _, _ = fmu_session.start_user(user, np.zeros(4))
    n = user.n_states
    columns = []
    for tau in ((1.0, 0.0), (0.0, 1.0)):
        fmu.setReal([user.vr["tau1"], user.vr["tau2"]], list(tau))
        dx = np.zeros(n)
        fmu.getDerivatives(dx.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), n)
        rates = dx[n // 2:]  # the joints' accelerations, section 1's then section 2's
        columns.append([rates[:segments].sum(), rates[segments:].sum()])
    fmu.setReal([user.vr["tau1"], user.vr["tau2"]], [0.0, 0.0])
    return np.array(columns).T


def main() -> None:
    _, _, m11, m12, m22 = nominal.drift(paper_case(1).model_vector(), 0.0, 0.0, 0.0, 0.0)
    cc = np.linalg.inv(np.array([[m11, m12], [m12, m22]]))
    print(f"constant curvature: d(omega1)/dt per tau1 {cc[0, 0]:.4g}, d(omega2)/dt per tau2 {cc[1, 1]:.4g} rad/s2/(N.m)")
    print("| N | J [kg·m²] | per tau1, joint 1 [rad/s²/(N·m)] | ratio to the model | per tau2, joint 2 | ratio |")
    print("|---|---|---|---|---|---|")
    for J in (R.J_DEFAULT, 0.0):
        for n in SEGMENTS:
            r = rod_response(n, J)
            print(f"| {n} | {J:g} | {r[0, 0]:.3g} | {r[0, 0] / cc[0, 0]:.3g} | {r[1, 1]:.3g} | {r[1, 1] / cc[1, 1]:.3g} |")


if __name__ == "__main__":
    main()
