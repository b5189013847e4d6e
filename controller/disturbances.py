"""Disturbances and imperfections on their own time base: seeded, independent of h.

Torque noise and measurement noise are Gaussian samples on grids of their own period
(``noise_dt``, ``meas_noise_dt``), linearly interpolated at t, so a change of the control period
does not change the realisation; torque noise is thereby band-limited to about 1/(2 noise_dt).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .scenario import Scenario


class Disturbances(NamedTuple):
    """A run's disturbances resolved into arrays, passed to the compiled loop as they are."""
    sines: np.ndarray       # rows [joint, amplitude N.m, frequency Hz, phase rad]
    steps: np.ndarray       # rows [joint, time s, amplitude N.m]
    torque: np.ndarray      # torque noise samples (n x 2), every torque_dt
    torque_dt: float
    theta: np.ndarray       # measurement noise samples, every meas_dt
    omega: np.ndarray
    meas_dt: float
    delay: int              # whole control periods
    u_max: float


def _samples(rng, std, dt, t_end):
    if std == 0:
        return np.zeros((0, 2))
    return std * rng.standard_normal((int(np.ceil(t_end / dt)) + 2, 2))


def build(sc: Scenario, t_end: float, noise_seed: int | None = None) -> Disturbances:
    d = sc.disturbances
    # one generator per noise source, so adding one source leaves the others' realisations alone
    seeds = np.random.SeedSequence(int(sc.sim["seed"] if noise_seed is None else noise_seed)).spawn(3)
    rngs = [np.random.default_rng(s) for s in seeds]
    return Disturbances(
        np.array(d["sines"], dtype=float).reshape(-1, 4), np.array(d["steps"], dtype=float).reshape(-1, 3),
        _samples(rngs[0], d["torque_noise"], d["noise_dt"], t_end), float(d["noise_dt"]),
        _samples(rngs[1], d["theta_noise"], d["meas_noise_dt"], t_end),
        _samples(rngs[2], d["omega_noise"], d["meas_noise_dt"], t_end), float(d["meas_noise_dt"]),
        int(d["delay_steps"]), float(d["u_max"]))
