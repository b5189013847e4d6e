"""A controller as a small object: ``reset()``, ``step(...)`` -> torques, ``state`` to save.

Every law (the paper's, its ablations, the baselines) is this one class with another
``controller.law``: the object holds the parameter vector, the nominal model and what the
controller remembers (actor and critic weights), and each step calls ``law.control``, the
same compiled function the co-simulation loops use. It is what a host that is not crtube
(an FMI master through the controller FMU, a user's own loop) drives.
"""

from __future__ import annotations

import numpy as np

from . import engine, law
from .scenario import Scenario


class Controller:
    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.cp = scenario.controller_vector()
        self.mp = np.array([float(scenario.model_parameters()[k]) for k in law.nominal.PARAMS])
        self.neurons = int(scenario.controller["neurons"])
        self._ws, _ = engine.workspace(self.neurons, 0)
        self.phi, self.mon, *_ = engine.workspace_views(self._ws, self.neurons)
        self.reset()

    @property
    def law(self) -> str:
        return self.scenario.controller["law"]

    def reset(self) -> None:
        self.Wa = np.zeros((self.neurons, 2))
        self.Wc = np.zeros((self.neurons, 2))
        self._dWa = np.zeros_like(self.Wa)
        self._dWc = np.zeros_like(self.Wc)

    def step(self, t: float, theta, omega, yr, dyr, ddyr, h: float, learn: bool = True) -> tuple[float, float]:
        """Torques (u1, u2) for the measured state at time t; with ``learn`` the weights take
        one step of length h. ``monitor()`` then holds e, the bounds, eps, z, s and mu."""
        return law.control(self.cp, self.mp, float(h), float(t), np.asarray(theta, dtype=float),
                           np.asarray(omega, dtype=float), np.asarray(yr, dtype=float), np.asarray(dyr, dtype=float),
                           np.asarray(ddyr, dtype=float), self.Wa, self.Wc, self._dWa, self._dWc, self.phi,
                           self.mon, learn)

    def monitor(self) -> dict[str, float]:
        return dict(zip(law.MONITOR, self.mon.tolist()))

    @property
    def state(self) -> np.ndarray:
        """Everything the controller remembers, flat: W_a then W_c."""
        return np.concatenate([self.Wa.ravel(), self.Wc.ravel()])

    @state.setter
    def state(self, flat) -> None:
        flat = np.asarray(flat, dtype=float)
        n = self.neurons * 2
        self.Wa[:] = flat[:n].reshape(self.neurons, 2)
        self.Wc[:] = flat[n:2 * n].reshape(self.neurons, 2)
