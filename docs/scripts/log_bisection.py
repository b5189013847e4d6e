"""The bisection the capacity scripts share (robust_gain_choice.py, tip_force_limits.py)."""

import math


def largest_held(holds, low: float, high: float, steps: int) -> float:
    """The largest amplitude that ``holds`` (amplitude -> bool) is found to hold, bisecting in
    log amplitude between ``low`` and ``high`` in ``steps`` halvings; ``low`` when none held."""
    lo, hi = math.log10(low), math.log10(high)
    for _ in range(steps):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if holds(10**mid) else (lo, mid)
    return 10**lo
