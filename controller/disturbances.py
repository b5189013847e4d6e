"""Disturbances and imperfections on their own time base: seeded, independent of h.

Torque noise and measurement noise are Gaussian samples on grids of their own period
(``noise_dt``, ``meas_noise_dt``), linearly interpolated at t, so a change of the control period
does not change the realisation; torque noise is thereby band-limited to about 1/(2 noise_dt).

Named components (``disturbances.components.NAME``, a sine or a step on some joints) are rows of
the same sines and steps arrays as ``disturbances.sines`` and ``steps``; naming them lets a
campaign sweep one of their fields.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from .fields import CHOICE, JOINTS, NUMBER, REQUIRED, Field

if TYPE_CHECKING:
    from .scenario import Scenario

COMPONENT = "disturbances.components.NAME"
COMPONENT_FIELDS: tuple[Field, ...] = (
    Field(COMPONENT, "kind", CHOICE, None, REQUIRED, "a sinusoidal torque or a step of torque", choices=("sine", "step")),
    Field(COMPONENT, "amplitude", NUMBER, "N.m", REQUIRED, "torque amplitude (sine) or height (step)",
          kinds=("sine", "step")),
    Field(COMPONENT, "frequency", NUMBER, "Hz", REQUIRED, "amplitude sin(2 pi frequency t + phase)", ge=0,
          kinds=("sine",)),
    Field(COMPONENT, "phase", NUMBER, "rad", 0.0, "phase of the sine at t = 0", kinds=("sine",)),
    Field(COMPONENT, "time", NUMBER, "s", REQUIRED, "when the step comes on (and stays)", ge=0, kinds=("step",)),
    Field(COMPONENT, "joints", JOINTS, None, REQUIRED, "the joints it acts on, each with the full amplitude",
          kinds=("sine", "step")),
)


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


def component_rows(components: dict) -> tuple[list, list]:
    """Named components as [joint, amplitude, frequency, phase] and [joint, time, amplitude] rows."""
    sines, steps = [], []
    # by name: the order of the torques' sum, and so its last bit, follows the run id (which sorts keys)
    for name in sorted(components):
        c = components[name]
        for j in c["joints"]:
            if c["kind"] == "sine":
                sines.append([j, c["amplitude"], c["frequency"], c["phase"]])
            else:
                steps.append([j, c["time"], c["amplitude"]])
    return sines, steps


def build(sc: Scenario, t_end: float, noise_seed: int | None = None) -> Disturbances:
    d = sc.disturbances
    # one generator per noise source, so adding one source leaves the others' realisations alone
    seeds = np.random.SeedSequence(int(sc.sim["seed"] if noise_seed is None else noise_seed)).spawn(3)
    rngs = [np.random.default_rng(s) for s in seeds]
    sines, steps = component_rows(d.get("components", {}))
    return Disturbances(
        np.array([*d["sines"], *sines], dtype=float).reshape(-1, 4),
        np.array([*d["steps"], *steps], dtype=float).reshape(-1, 3),
        _samples(rngs[0], d["torque_noise"], d["noise_dt"], t_end), float(d["noise_dt"]),
        _samples(rngs[1], d["theta_noise"], d["meas_noise_dt"], t_end),
        _samples(rngs[2], d["omega_noise"], d["meas_noise_dt"], t_end), float(d["meas_noise_dt"]),
        int(d["delay_steps"]), float(d["u_max"]))
