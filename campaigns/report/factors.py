"""The campaign's axes as the report draws them: each swept axis (or the zip, or the build) is a
Factor with readable levels and a unit; replicate axes are set apart, to be aggregated."""

from __future__ import annotations

import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from crtube.controller.figures import pretty_unit, with_unit
from crtube.controller.metrics import METRICS

REPLICATE_AXES = ("sim.seed",)

# Units of the metrics, for a runs.parquet whose schema carries none (written by an older crtube).
_FALLBACK_UNITS: dict[str, str] = {k: unit for k, (_, unit) in METRICS.items()}


@dataclass
class Factor:
    """One axis as the report draws it: its level of each run is in column ``key`` of the working frame."""
    key: str
    name: str               # key path, "zip" or "build"
    title: str              # axis title, with its unit
    numeric: bool
    levels: list            # drawing order: sorted numbers, or labels in campaign order
    source: list[str]       # the runs.parquet columns it stands for
    unit: str = ""
    short: str = ""
    details: dict = field(default_factory=dict)    # level -> the values it stands for (zip labels)

    def label(self, v) -> str:
        return fmt(v) if self.numeric else str(v)

    def tag(self, v) -> str:
        """"Tp = 0.25 s", as in a panel's title."""
        return f"{self.short} = {self.label(v)}{' ' + self.unit if self.numeric and self.unit else ''}"


@dataclass
class Axes:
    grid: list[str]
    zip: list[str]
    zip_labels: list[str] | None      # given by the campaign file (labels = [...] in [zip])
    random: set[str]                  # grid axes whose values are `random` samples


def read_units(path: Path) -> dict[str, str]:
    """The ``crtube.units`` of a runs.parquet, over the metrics' own."""
    import pyarrow.parquet as pq
    meta = pq.read_schema(path).metadata or {}
    found = json.loads(meta[b"crtube.units"]) if b"crtube.units" in meta else {}
    return _FALLBACK_UNITS | found


def read_axes(out: Path, manifest: dict) -> Axes:
    data: dict = {}
    try:
        data = tomllib.loads((out / "campaign.toml").read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        pass
    grid_t: dict = data["grid"] if isinstance(data.get("grid"), dict) else {}
    zip_t: dict = data["zip"] if isinstance(data.get("zip"), dict) else {}
    grid, zipped = manifest.get("grid_axes"), manifest.get("zip_axes")
    if grid is None or zipped is None:
        if data:
            grid, zipped = list(grid_t), [k for k in zip_t if k != "labels"]
        else:
            grid, zipped = list(manifest.get("axes", [])), []
    labels = zip_t.get("labels")
    labels = [str(x) for x in labels] if isinstance(labels, list) and labels else None
    random = {k for k, v in grid_t.items() if isinstance(v, dict) and "random" in v}
    return Axes(list(grid), list(zipped), labels, random)


def columns(runs: pd.DataFrame, axis: str) -> list[str]:
    """The columns of an axis (a list axis such as initial.theta, or a whole table, is several)."""
    return [c for c in runs.columns if c == axis or c.startswith((axis + "[", axis + "."))]


def varying(runs: pd.DataFrame, axis: str) -> list[str]:
    return [c for c in columns(runs, axis) if runs[c].nunique(dropna=False) > 1]


def _axis_columns(runs: pd.DataFrame, axis: str) -> list[str]:
    """The columns that vary along an axis. A refused run's row holds its tables as given, without
    the defaults a resolved one carries: a field of a table axis varies only if it does among the
    resolved runs, or a refused cell would be a level of its own."""
    cols = varying(runs, axis)
    refused = runs["status"] == "refused" if "status" in runs.columns else pd.Series(False, index=runs.index)
    if cols == [axis] or not refused.any() or refused.all():
        return cols
    resolved = set(varying(runs[~refused], axis))
    return [c for c in cols if c in resolved] or cols


def _is_number(s: pd.Series) -> bool:
    return pd.api.types.is_numeric_dtype(s) and not pd.api.types.is_bool_dtype(s)


def missing(v) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def fmt(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v)).lower()
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        x = float(v)
        return f"{x:.4g}" if not x.is_integer() or abs(x) >= 1e15 else str(int(x))
    return str(v)


def fmt3(v: float) -> str:
    return fmt(v) if float(v).is_integer() else f"{v:.3g}"


def _json_label(axis: str, text: str) -> str:
    """Disturbance rows as words; any other JSON value compacted."""
    try:
        value = json.loads(text)
    except (TypeError, ValueError):
        return text
    if value == []:
        return "none"
    rows = value if isinstance(value, list) and all(isinstance(r, list) for r in value) else None
    if rows and axis.endswith("sines") and all(len(r) == 4 for r in rows):
        by: dict[tuple, list] = {}
        for j, a, f, p in rows:
            by.setdefault((a, f, p), []).append(fmt(j))
        return "; ".join(f"{fmt(a)} N·m at {fmt(f)} Hz" + (f", phase {fmt(p)} rad" if p else "")
                         + f" (joint{'s' if len(js) > 1 else ''} {'+'.join(js)})" for (a, f, p), js in by.items())
    if rows and axis.endswith("steps") and all(len(r) == 3 for r in rows):
        return "; ".join(f"{fmt(a)} N·m from {fmt(t)} s (joint {fmt(j)})" for j, t, a in rows)
    return json.dumps(value, separators=(",", ":"))


def is_json(v) -> bool:
    """A flattened list or table (runs.parquet stores them as JSON text); "" is not one, though
    "" in "[{" holds."""
    return isinstance(v, str) and v[:1] in ("[", "{")


def _value_label(column: str, v) -> str:
    if is_json(v):
        return _json_label(column, v)
    return fmt(v)


def _row_labels(runs: pd.DataFrame, axis: str, cols: list[str], short: bool) -> pd.Series:
    """A readable level for each run of a categorical axis."""
    every = columns(runs, axis)
    if every and all(re.fullmatch(re.escape(axis) + r"\[\d+\]", c) for c in every):      # a list: (0.1, 0.2)
        text = runs[every].apply(lambda r: "(" + ", ".join(fmt(v) for v in r) + ")", axis=1)
        return text if not short else axis.rsplit(".", 1)[-1] + "=" + text
    if cols == [axis]:
        text = runs[axis].map(lambda v: _value_label(axis, v))
        return text if not short else axis.rsplit(".", 1)[-1] + "=" + text

    cols = sorted(cols, key=lambda c: c != f"{axis}.kind")    # a whole table: its fields that vary, kind first

    def table_row(r):
        return ", ".join(f"{c[len(axis) + 1:]}={_value_label(c, r[c])}" for c in cols if not missing(r[c]))
    return runs[cols].apply(table_row, axis=1)


def _ordered(values: pd.Series, order: pd.Series) -> list:
    return list(dict.fromkeys(values.iloc[np.argsort(order.to_numpy(), kind="stable")]))


def read_factors(runs: pd.DataFrame, w: pd.DataFrame, axes: Axes, units: dict[str, str]) -> tuple[list[Factor], list]:
    """The factors a figure draws, and the replicate axes it aggregates over; adds level columns to ``w``."""
    found: list[Factor] = []
    replicates = []
    order = runs["index"] if "index" in runs.columns else pd.Series(np.arange(len(runs)), index=runs.index)
    for a in axes.grid:
        cols = _axis_columns(runs, a)
        if not cols:
            continue
        if a in REPLICATE_AXES or a in axes.random:
            replicates.append(a)
            continue
        key = f"__f{len(found)}"
        unit = pretty_unit(units.get(a))
        if cols == [a] and _is_number(runs[a]):
            w[key] = runs[a].astype(float)
            found.append(Factor(key, a, with_unit(a, unit), True, sorted(w[key].dropna().unique()), [a], unit))
        else:
            w[key] = _row_labels(runs, a, cols, short=False)
            found.append(Factor(key, a, with_unit(a, unit if cols == [a] else ""), False,
                                _ordered(w[key], order), cols, unit))
    zcols = list(dict.fromkeys(c for a in axes.zip for c in _axis_columns(runs, a)))
    if zcols:
        key = f"__f{len(found)}"
        # made from the zipped values, "kind=sine, amplitude=1, Tp=0.25"
        parts = [_row_labels(runs, a, _axis_columns(runs, a), short=True) for a in axes.zip
                 if _axis_columns(runs, a)]
        made = pd.concat(parts, axis=1).apply(lambda r: ", ".join(x for x in r if x), axis=1)
        if axes.zip_labels and "zip" in runs.columns and runs["zip"].notna().all():
            w[key] = runs["zip"].astype(str)
        elif axes.zip_labels:
            w[key] = [axes.zip_labels[int(i) % len(axes.zip_labels)] for i in order]
        else:
            w[key] = made
        levels = _ordered(w[key], order)
        details = dict(zip(w[key], made, strict=True)) if axes.zip_labels else {}
        if _one_law_a_row(runs, axes.zip, w[key]):
            # each zip row is one law with the settings it runs on: the law axis, its settings the levels' details
            w[key] = runs["controller.law"].astype(str)
            found.append(Factor(key, "controller.law", "controller.law", False, _ordered(w[key], order), zcols,
                                details=dict(zip(w[key], made, strict=True))))
        elif len(levels) > 1:
            found.append(Factor(key, "zip", ", ".join(axes.zip) + " (zipped)", False, levels, zcols,
                                details=details))
    builds = [c for c in ("code_checksum", "fmu_checksum") if c in runs.columns]
    if builds and runs[builds].astype(str).drop_duplicates().shape[0] > 1:
        key = f"__f{len(found)}"
        w[key] = runs[builds].astype(str).apply(
            lambda r: " · ".join(f"{c.split('_')[0]} {v[:8]}" for c, v in r.items()), axis=1)
        found.append(Factor(key, "build", "build (code, FMU checksums)", False, _ordered(w[key], order), builds))
    shorts = [f.name.rsplit(".", 1)[-1] for f in found]
    for f, s in zip(found, shorts, strict=True):
        f.short = s if shorts.count(s) == 1 else f.name
    return found, replicates


def _one_law_a_row(runs: pd.DataFrame, zipped: list[str], rows: pd.Series) -> bool:
    """Whether the zip sets controller.law, a different law in each of its (several) rows."""
    if "controller.law" not in zipped or "controller.law" not in runs.columns:
        return False
    pairs = pd.DataFrame({"row": rows.to_numpy(), "law": runs["controller.law"].astype(str).to_numpy()})
    pairs = pairs.drop_duplicates()
    return len(pairs) > 1 and pairs["row"].is_unique and pairs["law"].is_unique


def describe_run(r: pd.Series, factors: list[Factor], skip: tuple[str, ...] = ()) -> str:
    """A run's cell in words: "controller.law = proposed, case 1"."""
    return ", ".join(f.label(r[f.key]) if f.name in ("zip", "build") else f.tag(r[f.key])
                     for f in factors if f.name not in skip)
