"""Run metrics, accumulated inside the loop on every control step (never from the record).

One definition, used by ``simulate`` and the campaign runner; docs/metrics.md states every
band, window and undefined case. Integrals of u are exact for the zero-order hold (u is
constant over each period); those of e use the left rectangle rule at the control rate.
"""

from __future__ import annotations

import math

import numpy as np
from .jit import hot

from . import law

JOINT = ("iae", "ise", "itae", "last_out_abs", "last_out_rel", "overshoot", "violation_samples",
         "violation_depth", "min_margin", "steady_max_abs_e", "final_abs_e")
GLOBAL = ("int_u2", "int_abs_u", "max_abs_u", "tv_u", "prev_u1", "prev_u2", "have_prev", "t_end")
J = {k: i for i, k in enumerate(JOINT)}
G = {k: 2 * len(JOINT) + i for i, k in enumerate(GLOBAL)}
SIZE = 2 * len(JOINT) + len(GLOBAL)
STEADY_WINDOW = 1.0  # [s]: steady state is the last second (the second half of runs under 2 s)


def settle_band(cp) -> float:
    """The absolute settling band: the tube's final band, min(lambda_lo, lambda_hi) q_inf (0.005 rad)."""
    return min(cp[law.I_lambda_lo], cp[law.I_lambda_hi]) * cp[law.I_q_inf]


def steady_window_start(t_end: float) -> float:
    return t_end - STEADY_WINDOW if t_end >= 2 * STEADY_WINDOW else t_end / 2


def new_accumulator(t_end: float) -> np.ndarray:
    acc = np.zeros(SIZE)
    for i in range(2):
        acc[i * len(JOINT) + J["last_out_abs"]] = -1.0
        acc[i * len(JOINT) + J["last_out_rel"]] = -1.0
        acc[i * len(JOINT) + J["min_margin"]] = math.inf
    acc[G["t_end"]] = t_end
    return acc


@hot
def accumulate(acc, cp, t, h, x, yr, dyr, u, mon, band, e0, t_ss):
    """One step; the tube bounds at t come from the law's monitor vector (computed once)."""
    nj = 11
    held = t < acc[2 * nj + 7] - 0.5 * h  # the last sample's u is never applied
    for i in range(2):
        o = i * nj
        e = x[i] - yr[i]
        a = abs(e)
        if held:
            acc[o + 0] += a * h
            acc[o + 1] += e * e * h
            acc[o + 2] += t * a * h
        if a > band:
            acc[o + 3] = t
        if e0[i] != 0.0 and a > 0.02 * abs(e0[i]):
            acc[o + 4] = t
        if e0[i] > 0.0:
            over = -e - cp[law.I_lambda_lo] * cp[law.I_q_inf]
        elif e0[i] < 0.0:
            over = e - cp[law.I_lambda_hi] * cp[law.I_q_inf]
        else:
            over = a - band
        acc[o + 5] = max(acc[o + 5], over)
        b_lo, b_hi = mon[law.O_b_lo1 + 2 * i], mon[law.O_b_hi1 + 2 * i]
        margin = min(e - b_lo, b_hi - e)
        if margin <= 0.0 or not math.isfinite(e):
            acc[o + 6] += 1.0
            acc[o + 7] = max(acc[o + 7], -margin)
        acc[o + 8] = min(acc[o + 8], margin)
        if t >= t_ss:
            acc[o + 9] = max(acc[o + 9], a)
        acc[o + 10] = a
    g = 2 * nj
    if held:
        acc[g + 0] += (u[0] * u[0] + u[1] * u[1]) * h
        acc[g + 1] += (abs(u[0]) + abs(u[1])) * h
        acc[g + 2] = max(acc[g + 2], abs(u[0]), abs(u[1]))
        if acc[g + 6] > 0.0:
            acc[g + 3] += abs(u[0] - acc[g + 4]) + abs(u[1] - acc[g + 5])
        acc[g + 4], acc[g + 5], acc[g + 6] = u[0], u[1], 1.0


def finalize(acc: np.ndarray, h: float, t_last: float, e0) -> dict:
    """The metrics of docs/metrics.md from the accumulator of a run that reached t_last."""
    out = {}
    nj = len(JOINT)
    for i in range(2):
        a = acc[i * nj:(i + 1) * nj]
        n = i + 1
        for key, j in (("settling_time", J["last_out_abs"]), ("settling_time_2pct", J["last_out_rel"])):
            last = a[j]
            if key == "settling_time_2pct" and e0[i] == 0.0:
                out[f"{key}_{n}"] = math.nan  # no 2 % band of a zero initial error
            elif last < 0:
                out[f"{key}_{n}"] = 0.0
            elif last >= t_last - 0.5 * h:
                out[f"{key}_{n}"] = math.nan  # never settled
            else:
                out[f"{key}_{n}"] = last + h
        out[f"settled_{n}"] = not math.isnan(out[f"settling_time_{n}"])
        out[f"overshoot_{n}"] = max(0.0, a[J["overshoot"]])
        out[f"violation_samples_{n}"] = int(a[J["violation_samples"]])
        out[f"violation_duration_{n}"] = a[J["violation_samples"]] * h
        out[f"violation_depth_{n}"] = a[J["violation_depth"]]
        out[f"min_margin_{n}"] = a[J["min_margin"]]
        out[f"iae_{n}"], out[f"ise_{n}"], out[f"itae_{n}"] = a[J["iae"]], a[J["ise"]], a[J["itae"]]
        out[f"steady_max_abs_e_{n}"] = a[J["steady_max_abs_e"]]
    out["tube_violations"] = out["violation_samples_1"] + out["violation_samples_2"]
    out["int_u2"] = acc[G["int_u2"]]
    out["int_abs_u"] = acc[G["int_abs_u"]]
    out["max_abs_u"] = acc[G["max_abs_u"]]
    out["tv_u"] = acc[G["tv_u"]]
    return out
