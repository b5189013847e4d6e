"""How the hot path is compiled.

Numba counts references on every array passed between compiled functions: with some twenty
arrays crossing each control step that was ~0.8 us of atomic increments and decrements per
step (measured with benchmarks/step_cost.py). The per-step functions allocate nothing, so they
are compiled without the runtime's reference counting (numba's ``_nrt=False``). Arrays are
allocated in Python and passed in.
"""

from numba import njit

hot = njit(cache=True, _nrt=False)
