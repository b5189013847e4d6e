"""crtube: co-simulation of a safe prescribed-time RL controller with a continuum-robot plant FMU.

The code lives in subpackages: :mod:`crtube.fmu` (the plant FMU, its build and loader),
:mod:`crtube.controller` (the closed loop), :mod:`crtube.campaigns` and :mod:`crtube.cli`.
"""

__version__ = "0.1.0"
