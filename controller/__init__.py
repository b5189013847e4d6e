"""The closed loop: controller laws, references, disturbances, scenarios and the co-simulation.

- :mod:`nominal` — the controller's own model of the plant (M, C, K, D)
- :mod:`controller` — :class:`Controller`, one law as an object (reset, step, state)
- :mod:`law` — tube, funnel, prescribed-time gain, error transformation, RBF actor-critic, baselines
- :mod:`references`, :mod:`disturbances` — y_r(t) and what perturbs the loop, seeded
- :mod:`scenario` — one run's validated inputs; :func:`paper_case`; :mod:`choices` — the methods
  and the paper's cases by name, importable without numba, pandas or fmpy
- :mod:`engine`, :mod:`simulate` — the sampled-data masters (compiled fast path, plain fmpy path)
- :mod:`metrics`, :mod:`result` — what a run measured, and the Result object
- :mod:`analyze` — the sampled loop linearised: spectral radius, dominant mode, delay margin;
  :mod:`forced_response` — its steady response to sinusoidal forces, placed in the tube
"""

from typing import TYPE_CHECKING

from crtube.fmu.lazy import lazy_package

if TYPE_CHECKING:
    from .analyze import Analysis, analyze
    from .controller import Controller
    from .result import Result
    from .scenario import Scenario, paper_case
    from .simulate import simulate

# numba, pandas and fmpy are imported with the first of these names used
lazy_package(__name__, {"Analysis": "analyze", "analyze": "analyze", "Controller": "controller", "Result": "result",
                        "Scenario": "scenario", "paper_case": "scenario", "simulate": "simulate"})

__all__ = ["Analysis", "Controller", "Result", "Scenario", "analyze", "paper_case", "simulate"]
