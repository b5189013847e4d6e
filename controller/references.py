"""Reference trajectories y_r(t) with their first and second derivatives, numba-evaluable.

Every reference becomes a kind code, a parameter vector and (for tables) spline coefficients,
so the compiled loop evaluates it at t_k = k h without calling back into Python.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .jit import hot

SINE, STEP_RAMP, MULTISINE, MIN_JERK, TABLE = range(5)
KINDS = {"sine": SINE, "step_ramp": STEP_RAMP, "multisine": MULTISINE, "min_jerk": MIN_JERK, "table": TABLE}

# The paper's case 2 gives no levels; these are ours (docs/controller.md): slopes per segment.
STEP_RAMP_CORNERS = (2.0, 4.0, 6.0, 8.0)
STEP_RAMP_SLOPES = (0.25, 0.0, -0.25, 0.0, 0.25)


class ReferenceArrays(NamedTuple):
    """What the compiled loop evaluates: a kind code, its parameters, spline breaks/coefficients."""
    kind: int
    params: np.ndarray
    breaks: np.ndarray
    coeffs: np.ndarray


class Reference:
    """A reference as the compiled loop sees it: ``kind``, ``params`` and spline ``breaks``/``coeffs``."""

    def __init__(self, kind: int, params, breaks=None, coeffs=None, corners=()):
        self.kind = kind
        self.params = np.asarray(params, dtype=float)
        self.breaks = np.zeros(1) if breaks is None else np.asarray(breaks, dtype=float)
        self.coeffs = np.zeros((1, 4, 2)) if coeffs is None else np.asarray(coeffs, dtype=float)
        self.corners = tuple(corners)  # times where y_r' jumps: the continuous reference restarts there
        self.arrays = ReferenceArrays(self.kind, self.params, self.breaks, self.coeffs)

    def __call__(self, t: float):
        yr, dyr, ddyr = np.empty(2), np.empty(2), np.empty(2)
        evaluate(self.kind, self.params, self.breaks, self.coeffs, t, yr, dyr, ddyr)
        return yr, dyr, ddyr


FIELDS = {"sine": {"offset", "amplitude", "omega"}, "step_ramp": {"offset", "slopes", "corners"},
          "multisine": {"offset", "components"}, "min_jerk": {"offset", "start", "stop", "t0", "duration"},
          "table": {"path"}}


def _numbers(path: str, value, n: int | None = None) -> list:
    ok = isinstance(value, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                                         for v in value)
    if not ok or (n is not None and len(value) != n):
        raise ValueError(f"{path}: expected a list of {n or 'some'} finite numbers, got {value!r}")
    return value


def _number(path: str, value, positive=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{path}: expected a finite number, got {value!r}")
    if positive and not value > 0:
        raise ValueError(f"{path}: {value!r} must be > 0")
    return value


def validate(spec: dict) -> None:
    """Refuse a reference table with a field, type or value it cannot take, naming the field."""
    if not isinstance(spec, dict):
        raise ValueError(f"reference: expected a table, got {spec!r}")
    kind = spec.get("kind")
    if not isinstance(kind, str) or kind not in KINDS:
        raise ValueError(f"reference.kind: {kind!r} is not one of {', '.join(KINDS)}")
    unknown = sorted(set(spec) - FIELDS[kind] - {"kind", "_base_dir"})
    if unknown:
        raise ValueError(f"reference.{unknown[0]}: unknown field for kind {kind!r} "
                         f"(known: {', '.join(sorted(FIELDS[kind]))})")
    for key in ("offset", "start", "stop"):
        if key in spec:
            _numbers(f"reference.{key}", spec[key], 2)
    for key in ("amplitude", "omega", "t0"):
        if key in spec:
            _number(f"reference.{key}", spec[key])
    if kind == "min_jerk":
        if "stop" not in spec or "duration" not in spec:
            raise ValueError("reference: min_jerk needs stop = [y1, y2] and duration")
        _number("reference.duration", spec["duration"], positive=True)
    if kind == "step_ramp":
        corners = _numbers("reference.corners", spec.get("corners", list(STEP_RAMP_CORNERS)))
        _numbers("reference.slopes", spec.get("slopes", list(STEP_RAMP_SLOPES)), len(corners) + 1)
        if any(b <= a for a, b in itertools.pairwise(corners)) or (corners and corners[0] <= 0):
            raise ValueError(f"reference.corners: {corners!r} must be positive and increasing")
    if kind == "multisine":
        comps = spec.get("components")
        if not isinstance(comps, list) or not comps:
            raise ValueError("reference.components: expected [[amplitude, omega, phase], ...]")
        for j, c in enumerate(comps):
            _numbers(f"reference.components[{j}]", c, 3)
    if kind == "table" and not isinstance(spec.get("path"), str):
        raise ValueError(f"reference.path: expected a file name, got {spec.get('path')!r}")


def build(spec: dict, base_dir: str | Path | None = None) -> Reference:
    """A Reference from its scenario table (refused with a ValueError naming the field if bad)."""
    validate(spec)
    kind = spec["kind"]
    off = spec.get("offset", [0.2, 0.3])
    if kind == "sine":
        return Reference(SINE, [off[0], off[1], spec.get("amplitude", 1.0), spec.get("omega", 2.0)])
    if kind == "step_ramp":
        slopes = spec.get("slopes", list(STEP_RAMP_SLOPES))
        corners = spec.get("corners", list(STEP_RAMP_CORNERS))
        return Reference(STEP_RAMP, [off[0], off[1], len(corners), *corners, *slopes], corners=corners)
    if kind == "multisine":
        comps = spec["components"]  # [[amplitude, omega, phase], ...] applied to both joints
        return Reference(MULTISINE, [off[0], off[1], len(comps), *np.ravel(comps)])
    if kind == "min_jerk":
        start, stop = spec.get("start", off), spec["stop"]
        return Reference(MIN_JERK, [start[0], start[1], stop[0], stop[1], spec.get("t0", 0.0),
                                    spec["duration"]])
    return table_reference(Path(spec["path"]) if base_dir is None else Path(base_dir) / spec["path"])


def table_reference(path: Path) -> Reference:
    """A user table (CSV or Parquet: t, y_r1, y_r2), interpolated by a not-a-knot cubic spline,
    whose first and second derivatives are y_r' and y_r''."""
    import pandas as pd
    from scipy.interpolate import CubicSpline
    if not path.is_file():
        raise ValueError(f"reference.path: {path} does not exist")
    df = pd.read_parquet(path) if path.suffix in (".parquet", ".pq") else pd.read_csv(path)
    missing = {"t", "y_r1", "y_r2"} - set(df.columns)
    if missing:
        raise ValueError(f"reference.path: {path} lacks column(s) {', '.join(sorted(missing))}")
    t = df["t"].to_numpy(float)
    if len(t) < 4 or not np.all(np.diff(t) > 0) or not np.isfinite(df[["y_r1", "y_r2"]].to_numpy()).all():
        raise ValueError(f"reference.path: {path} needs >= 4 rows, strictly increasing t and finite values")
    spline = CubicSpline(t, df[["y_r1", "y_r2"]].to_numpy(float), bc_type="not-a-knot")
    # scipy's c[k, j] multiplies (t - x_j)^(3-k); store as coeffs[j, k, joint]
    return Reference(TABLE, [t[0], t[-1]], breaks=spline.x, coeffs=np.transpose(spline.c, (1, 0, 2)))


@hot
def evaluate_at(ref, t, yr, dyr, ddyr):
    """y_r, y_r', y_r'' at t of a ``ReferenceArrays``, into the three 2-vectors."""
    evaluate(ref.kind, ref.params, ref.breaks, ref.coeffs, t, yr, dyr, ddyr)


@hot
def evaluate(kind, p, breaks, coeffs, t, yr, dyr, ddyr):
    if kind == SINE:
        s, c = math.sin(p[3] * t), math.cos(p[3] * t)
        for i in range(2):
            yr[i] = p[i] + p[2] * s
            dyr[i] = p[2] * p[3] * c
            ddyr[i] = -p[2] * p[3] * p[3] * s
    elif kind == STEP_RAMP:
        n = int(p[2])
        for i in range(2):
            y, prev = p[i], 0.0
            seg = 0
            for j in range(n):
                if t >= p[3 + j]:
                    y += p[3 + n + j] * (p[3 + j] - prev)
                    prev = p[3 + j]
                    seg = j + 1
            slope = p[3 + n + seg]
            yr[i] = y + slope * (t - prev)
            dyr[i] = slope  # right-continuous; the impulse in y_r'' at a corner is ignored
            ddyr[i] = 0.0
    elif kind == MULTISINE:
        n = int(p[2])
        for i in range(2):
            yr[i], dyr[i], ddyr[i] = p[i], 0.0, 0.0
        for j in range(n):
            a, w, ph = p[3 + 3 * j], p[4 + 3 * j], p[5 + 3 * j]
            s, c = math.sin(w * t + ph), math.cos(w * t + ph)
            for i in range(2):
                yr[i] += a * s
                dyr[i] += a * w * c
                ddyr[i] -= a * w * w * s
    elif kind == MIN_JERK:
        T = p[5]
        tau = min(max((t - p[4]) / T, 0.0), 1.0)
        shape = tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
        dshape = 30.0 * tau * tau * (1.0 - tau) ** 2 / T
        ddshape = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (T * T)
        for i in range(2):
            d = p[2 + i] - p[i]
            yr[i] = p[i] + d * shape
            dyr[i] = d * dshape
            ddyr[i] = d * ddshape
    else:  # TABLE: held at its ends outside [t0, t_end]
        tc = min(max(t, p[0]), p[1])
        j = min(max(np.searchsorted(breaks, tc, side="right") - 1, 0), breaks.shape[0] - 2)
        x = tc - breaks[j]
        inside = 1.0 if p[0] <= t <= p[1] else 0.0
        for i in range(2):
            c0, c1, c2, c3 = coeffs[j, 0, i], coeffs[j, 1, i], coeffs[j, 2, i], coeffs[j, 3, i]
            yr[i] = ((c0 * x + c1) * x + c2) * x + c3
            dyr[i] = inside * ((3.0 * c0 * x + 2.0 * c1) * x + c2)
            ddyr[i] = inside * (6.0 * c0 * x + 2.0 * c1)
