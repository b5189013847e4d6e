"""Report of a finished campaign: a summary by cell, figures that show every axis, an HTML page.

What is drawn how (docs/report.md):

- a *replicate* axis (``sim.seed``, or a grid axis whose values are ``random`` samples) is the only
  one ever aggregated: a point is the mean over it, with ± std error bars, and the title says so;
- a numeric axis is the x axis of line plots or, with a second numeric axis of three values or
  more, the axes of a heat map;
- a categorical axis (text, booleans, a whole table, a list, JSON) is the colour of lines or bars,
  the groups of bars, or panels; the zipped axes together are one categorical axis, its levels
  the zip's labels; a campaign that holds runs of several builds gets a ``build`` axis;
- a run that did not complete (diverged, failed, timeout) never enters a mean: each cell counts
  such runs and the figure marks them ("2 diverged").

Files, in OUT/report/: ``summary.csv``, one PNG (300 dpi) and one SVG per figure, and
``index.html`` with the manifest, the status counts, the summary and every figure.
"""

from __future__ import annotations

import html
import itertools
import json
import math
import re
import textwrap
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from crtube.controller.metrics import METRICS
from crtube.controller.status import Status

from .runner import read_runs

DEFAULT_METRICS = ("settling_time_1", "settling_time_2", "tube_violations", "overshoot_1", "int_u2", "max_abs_u",
                   "steady_max_abs_e_1", "min_margin_1")
STATUSES = tuple(s.value for s in Status)               # the journal's words, in this order everywhere
NOT_COMPLETED = tuple(s.value for s in Status if not s.completed)
REPLICATE_AXES = ("sim.seed",)
CONVERGENCE = "max_dtheta_vs_continuous"
DPI = 300
# the law compared with the proposed one in the tracking figure, when both are levels of controller.law
TRACKING_PAIR = ("proposed", "pt_smc")

# Units of the metrics, for a runs.parquet whose schema carries none (written by an older crtube).
_FALLBACK_UNITS: dict[str, str] = {k: unit for k, (_, unit) in METRICS.items()} | {CONVERGENCE: "rad"}

_NAMES = {
    "settling_time": "settling time", "settling_time_2pct": "settling time (2 % band)", "settled": "settled",
    "overshoot": "overshoot", "violation_samples": "samples outside the tube",
    "violation_duration": "time outside the tube", "violation_depth": "depth outside the tube",
    "min_margin": "smallest margin to the tube", "iae": "IAE", "ise": "ISE", "itae": "ITAE",
    "steady_max_abs_e": "steady-state max |e|", "tube_violations": "samples outside the tube, both joints",
    "int_u2": "control effort ∫uᵀu dt", "int_abs_u": "∫|u| dt", "max_abs_u": "max |u|",
    "tv_u": "total variation of u", CONVERGENCE: "max |Δθ| from the continuous run", "wall_time": "wall time",
}


@dataclass
class Report:
    """``table``: one row per cell (a combination of every axis but the replicate ones), indexed by
    the swept columns, with run counts by status and each metric's mean over the cell's completed
    runs (``_std``, ``_min``, ``_max``, ``_n`` beside it when a replicate axis is aggregated);
    ``summary``: the same, readable (what the command prints); ``figures``: the PNGs, each with an
    SVG of the same name beside it; ``html``: OUT/report/index.html; ``counts``: runs by status;
    ``plots``: each figure's title, axes and the points it draws."""
    table: pd.DataFrame
    figures: list[Path]
    summary: pd.DataFrame = field(default_factory=pd.DataFrame)
    html: Path | None = None
    counts: dict[str, int] = field(default_factory=dict)
    plots: list[Plot] = field(default_factory=list)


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
        return _fmt(v) if self.numeric else str(v)

    def tag(self, v) -> str:
        """"Tp = 0.25 s", as in a panel's title."""
        return f"{self.short} = {self.label(v)}{' ' + self.unit if self.numeric and self.unit else ''}"


@dataclass
class Axes:
    grid: list[str]
    zip: list[str]
    zip_labels: list[str] | None      # given by the campaign file (labels = [...] in [zip])
    random: set[str]                  # grid axes whose values are `random` samples


@dataclass
class Cell:
    runs: int
    counts: dict[str, int]
    values: np.ndarray       # the metric of the completed runs that have one
    undefined: int           # completed runs whose metric is undefined (NaN: never settled, ...)

    @property
    def n(self) -> int:
        return len(self.values)

    @property
    def mean(self) -> float:
        return float(self.values.mean()) if self.n else math.nan

    @property
    def std(self) -> float:
        return float(self.values.std(ddof=1)) if self.n > 1 else math.nan

    def left_out(self) -> list[tuple[str, int]]:
        """(status, runs) of the runs not in the mean; "undefined" for completed runs without a value."""
        out = [(s, self.counts[s]) for s in NOT_COMPLETED if self.counts.get(s)]
        return out + ([("undefined", self.undefined)] if self.undefined else [])

    def note(self, metric: str) -> str:
        """What the mean leaves out, e.g. "2 diverged, 1 never settled" ('' when nothing)."""
        parts = [f"{self.counts[s]} {s}" for s in NOT_COMPLETED if self.counts.get(s)]
        if self.undefined:
            parts.append(f"{self.undefined} {'never settled' if metric.startswith('settling') else 'no value'}")
        return ", ".join(parts)


# ---- reading the campaign ------------------------------------------------------------------------

def _units(path: Path) -> dict[str, str]:
    import pyarrow.parquet as pq
    meta = pq.read_schema(path).metadata or {}
    found = json.loads(meta[b"crtube.units"]) if b"crtube.units" in meta else {}
    return _FALLBACK_UNITS | found


def _pretty_unit(unit: str | None) -> str:
    """"N2.m2.s" -> "N²·m²·s"; "1" and "" -> "" (dimensionless)."""
    if not unit or unit == "1":
        return ""
    sup = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")
    u = re.sub(r"(?<=[A-Za-z])\^?(-?\d+)", lambda m: m.group(1).translate(sup), unit)
    return re.sub(r"(?<=[\w⁰¹²³⁴⁵⁶⁷⁸⁹])\.(?=[A-Za-z])", "·", u)


def _with_unit(text: str, unit: str) -> str:
    return f"{text} [{unit}]" if unit else text


def _axes(out: Path, manifest: dict) -> Axes:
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


def _columns(runs: pd.DataFrame, axis: str) -> list[str]:
    """The columns of an axis (a list axis such as initial.theta, or a whole table, is several)."""
    return [c for c in runs.columns if c == axis or c.startswith((axis + "[", axis + "."))]


def _varying(runs: pd.DataFrame, axis: str) -> list[str]:
    return [c for c in _columns(runs, axis) if runs[c].nunique(dropna=False) > 1]


def _is_number(s: pd.Series) -> bool:
    return pd.api.types.is_numeric_dtype(s) and not pd.api.types.is_bool_dtype(s)


def _missing(v) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def _fmt(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v)).lower()
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        x = float(v)
        return f"{x:.4g}" if not x.is_integer() or abs(x) >= 1e15 else str(int(x))
    return str(v)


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
            by.setdefault((a, f, p), []).append(_fmt(j))
        return "; ".join(f"{_fmt(a)} N·m at {_fmt(f)} Hz" + (f", phase {_fmt(p)} rad" if p else "")
                         + f" (joint{'s' if len(js) > 1 else ''} {'+'.join(js)})" for (a, f, p), js in by.items())
    if rows and axis.endswith("steps") and all(len(r) == 3 for r in rows):
        return "; ".join(f"{_fmt(a)} N·m from {_fmt(t)} s (joint {_fmt(j)})" for j, t, a in rows)
    return json.dumps(value, separators=(",", ":"))


def _is_json(v) -> bool:
    """A flattened list or table (runs.parquet stores them as JSON text); "" is not one, though
    "" in "[{" holds."""
    return isinstance(v, str) and v[:1] in ("[", "{")


def _value_label(column: str, v) -> str:
    if _is_json(v):
        return _json_label(column, v)
    return _fmt(v)


def _row_labels(runs: pd.DataFrame, axis: str, cols: list[str], short: bool) -> pd.Series:
    """A readable level for each run of a categorical axis."""
    every = _columns(runs, axis)
    if every and all(re.fullmatch(re.escape(axis) + r"\[\d+\]", c) for c in every):      # a list: (0.1, 0.2)
        text = runs[every].apply(lambda r: "(" + ", ".join(_fmt(v) for v in r) + ")", axis=1)
        return text if not short else axis.rsplit(".", 1)[-1] + "=" + text
    if cols == [axis]:
        text = runs[axis].map(lambda v: _value_label(axis, v))
        return text if not short else axis.rsplit(".", 1)[-1] + "=" + text

    cols = sorted(cols, key=lambda c: c != f"{axis}.kind")    # a whole table: its fields that vary, kind first

    def table_row(r):
        return ", ".join(f"{c[len(axis) + 1:]}={_value_label(c, r[c])}" for c in cols if not _missing(r[c]))
    return runs[cols].apply(table_row, axis=1)


def _ordered(values: pd.Series, order: pd.Series) -> list:
    return list(dict.fromkeys(values.iloc[np.argsort(order.to_numpy(), kind="stable")]))


def _factors(runs: pd.DataFrame, w: pd.DataFrame, axes: Axes, units: dict[str, str]) -> tuple[list[Factor], list]:
    """The factors a figure draws, and the replicate axes it aggregates over; adds level columns to ``w``."""
    factors: list[Factor] = []
    replicates = []
    order = runs["index"] if "index" in runs.columns else pd.Series(np.arange(len(runs)), index=runs.index)
    for a in axes.grid:
        cols = _varying(runs, a)
        if not cols:
            continue
        if a in REPLICATE_AXES or a in axes.random:
            replicates.append(a)
            continue
        key = f"__f{len(factors)}"
        unit = _pretty_unit(units.get(a))
        if cols == [a] and _is_number(runs[a]):
            w[key] = runs[a].astype(float)
            factors.append(Factor(key, a, _with_unit(a, unit), True, sorted(w[key].dropna().unique()), [a], unit))
        else:
            w[key] = _row_labels(runs, a, cols, short=False)
            factors.append(Factor(key, a, _with_unit(a, unit if cols == [a] else ""), False,
                                  _ordered(w[key], order), cols, unit))
    zcols = list(dict.fromkeys(c for a in axes.zip for c in _varying(runs, a)))
    if zcols:
        key = f"__f{len(factors)}"
        # made from the zipped values, "kind=sine, amplitude=1, Tp=0.25"
        parts = [_row_labels(runs, a, _varying(runs, a), short=True) for a in axes.zip if _varying(runs, a)]
        made = pd.concat(parts, axis=1).apply(lambda r: ", ".join(x for x in r if x), axis=1)
        if axes.zip_labels and "zip" in runs.columns and runs["zip"].notna().all():
            w[key] = runs["zip"].astype(str)
        elif axes.zip_labels:
            w[key] = [axes.zip_labels[int(i) % len(axes.zip_labels)] for i in order]
        else:
            w[key] = made
        levels = _ordered(w[key], order)
        details = dict(zip(w[key], made, strict=True)) if axes.zip_labels else {}
        if len(levels) > 1:
            factors.append(Factor(key, "zip", ", ".join(axes.zip) + " (zipped)", False, levels, zcols,
                                  details=details))
    builds = [c for c in ("code_checksum", "fmu_checksum") if c in runs.columns]
    if builds and runs[builds].astype(str).drop_duplicates().shape[0] > 1:
        key = f"__f{len(factors)}"
        w[key] = runs[builds].astype(str).apply(
            lambda r: " · ".join(f"{c.split('_')[0]} {v[:8]}" for c, v in r.items()), axis=1)
        factors.append(Factor(key, "build", "build (code, FMU checksums)", False, _ordered(w[key], order), builds))
    shorts = [f.name.rsplit(".", 1)[-1] for f in factors]
    for f, s in zip(factors, shorts, strict=True):
        f.short = s if shorts.count(s) == 1 else f.name
    return factors, replicates


# ---- cells ---------------------------------------------------------------------------------------

def _groups(w: pd.DataFrame, factors: list[Factor]) -> dict[tuple, pd.DataFrame]:
    """The runs of each cell (a combination of the factors' levels), cells in drawing order."""
    groups = w.groupby([f.key for f in factors], sort=False, dropna=False) if factors else [((), w)]
    cells = {(k if isinstance(k, tuple) else (k,)): d for k, d in groups}
    pos = [{v: i for i, v in enumerate(f.levels)} for f in factors]
    order = sorted(cells, key=lambda key: tuple(p.get(v, len(p)) for p, v in zip(pos, key, strict=True)))
    return {k: cells[k] for k in order}


def _cells(w: pd.DataFrame, factors: list[Factor], metric: str) -> dict[tuple, Cell]:
    cells = {}
    for key, d in _groups(w, factors).items():
        v = d.loc[d["__valid"], metric].astype(float).to_numpy()
        counts = {s: int(n) for s, n in d["status"].value_counts().items()}
        cells[key] = Cell(len(d), counts, v[np.isfinite(v)], int((~np.isfinite(v)).sum()))
    return cells


def _table(w: pd.DataFrame, factors: list[Factor], metrics: list[str], aggregated: bool) -> pd.DataFrame:
    """One row per cell, indexed by the runs.parquet columns of the factors."""
    source = list(dict.fromkeys(c for f in factors for c in f.source))
    per_metric = {m: _cells(w, factors, m) for m in metrics}
    rows, index = [], []
    for key, d in _groups(w, factors).items():
        row: dict[str, Any] = {f.name: f.label(v) for f, v in zip(factors, key, strict=True)
                               if f.name in ("zip", "build")}
        row["runs"] = len(d)
        row.update({s: int((d["status"] == s).sum()) for s in STATUSES})
        row["valid"] = int(d["__valid"].sum())
        for m in metrics:
            c = per_metric[m][key]
            row[m] = c.mean
            if aggregated:
                row[f"{m}_std"] = c.std
                row[f"{m}_min"] = float(c.values.min()) if c.n else math.nan
                row[f"{m}_max"] = float(c.values.max()) if c.n else math.nan
                row[f"{m}_n"] = c.n
        rows.append(row)
        index.append(tuple(d.iloc[0][c] for c in source))
    if len(source) > 1:
        idx: pd.Index = pd.MultiIndex.from_tuples(index, names=source)
    elif source:
        idx = pd.Index([i[0] for i in index], name=source[0])
    else:
        idx = pd.RangeIndex(len(rows))
    return pd.DataFrame(rows, index=idx)


def _summary(table: pd.DataFrame, w: pd.DataFrame, factors: list[Factor], metrics: list[str],
             aggregated: bool) -> pd.DataFrame:
    """The table for people: each axis by its level label, counts, metrics as "mean ± std"."""
    keys = list(_groups(w, factors))
    out = pd.DataFrame({f.short or f.name: [f.label(k[i]) for k in keys] for i, f in enumerate(factors)})
    out["runs"] = table["runs"].to_numpy()
    for s in STATUSES:
        if table[s].any():
            out[s] = table[s].to_numpy()
    for m in metrics:
        def cell(i, m=m):
            v = table[m].iloc[i]
            if pd.isna(v):
                return "—"
            text = _fmt(v)
            if aggregated and not pd.isna(table[f"{m}_std"].iloc[i]):
                text += f" ± {table[f'{m}_std'].iloc[i]:.2g}"
            if aggregated and table[f"{m}_n"].iloc[i] < table["runs"].iloc[i]:
                text += f" (n = {table[f'{m}_n'].iloc[i]})"
            return text
        out[m] = [cell(i) for i in range(len(keys))]
    return out


# ---- figures -------------------------------------------------------------------------------------

@dataclass
class Layout:
    kind: str                       # "bars", "lines" or "heatmap"
    x: Factor | None
    y: Factor | None = None         # the heat map's vertical axis
    hue: Factor | None = None
    panels: list[Factor] = field(default_factory=list)

    def describe(self) -> dict[str, str]:
        roles = {"x": "x axis" if self.kind != "bars" else "groups of bars", "y": "heat map's vertical axis",
                 "hue": "colour"}
        d = {f.name: roles[r] for r, f in (("x", self.x), ("y", self.y), ("hue", self.hue)) if f is not None}
        d |= {f.name: "panels" for f in self.panels}
        return d


def _layout(factors: list[Factor]) -> Layout:
    num = sorted((f for f in factors if f.numeric), key=lambda f: -len(f.levels))
    cat = [f for f in factors if not f.numeric]
    if len(num) >= 2 and len(num[1].levels) >= 3:
        x, y = num[0], num[1]
        return Layout("heatmap", x, y, None, [f for f in factors if f is not x and f is not y])
    if num:
        x = num[0]
        rest = [f for f in factors if f is not x]
        hue = next((f for f in rest if not f.numeric), rest[0] if rest else None)
        return Layout("lines", x, None, hue, [f for f in rest if f is not hue])
    if len(cat) >= 2:
        return Layout("bars", cat[1], None, cat[0], cat[2:])
    return Layout("bars", cat[0] if cat else None)


def _colors(f: Factor | None) -> list:
    from matplotlib import colormaps
    n = len(f.levels) if f else 1
    if f is not None and (f.numeric or n > 20):
        return [colormaps["viridis"](i / max(n - 1, 1) * 0.9) for i in range(n)]
    return [colormaps["tab10" if n <= 10 else "tab20"](i) for i in range(n)]


def _wrap(text: str, width: int = 22) -> str:
    """A long level label on several lines, broken after its commas."""
    lines: list[str] = []
    for part in text.split(", "):
        if lines and len(lines[-1]) + len(part) + 2 <= width:
            lines[-1] += ", " + part
        else:
            lines.append(part)
    return ",\n".join(lines)


def _metric_title(metric: str) -> str:
    m = re.fullmatch(r"(.+)_([12])", metric)
    if m and m.group(1) in _NAMES:
        return f"{_NAMES[m.group(1)]}, joint {m.group(2)}"
    return _NAMES.get(metric, metric)


def _save(fig, folder: Path, name: str) -> Path:
    """The figure as PNG (300 dpi) and SVG (its text kept as text, editable); the layout is
    computed once, for the PNG."""
    import matplotlib
    png = folder / f"{name}.png"
    fig.savefig(png, dpi=DPI, metadata={"Software": None})
    fig.set_layout_engine("none")
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        fig.savefig(folder / f"{name}.svg", metadata={"Date": None})
    return png


@dataclass
class Plot:
    """One figure: its PNG (an SVG beside it), title, y label, what each axis is drawn as, and
    ``points``: one row per cell drawn (its levels, mean, std, number of values, left-out runs)."""
    path: Path
    title: str
    ylabel: str = ""
    xlabel: str = ""
    roles: dict[str, str] = field(default_factory=dict)
    points: pd.DataFrame = field(default_factory=pd.DataFrame)


_MARKS = {"diverged": "x", "failed": "s", "timeout": "v", "refused": "_", "undefined": "o"}
STRIP_ROW = 0.07    # height of one colour's row of marks for left-out runs, in axes fractions


class _Drawing:
    """The panels of one metric's figure, and the record of every cell drawn."""

    def __init__(self, w: pd.DataFrame, factors: list[Factor], layout: Layout, metric: str, aggregated: bool):
        self.cells = _cells(w, factors, metric)
        self.factors, self.layout, self.metric, self.aggregated = factors, layout, metric, aggregated
        self.order = {f.key: i for i, f in enumerate(factors)}
        self.colors = _colors(layout.hue)
        self.marks: set[str] = set()
        self.points: list[dict] = []
        means = [c.mean for c in self.cells.values() if c.n]
        self.scale = (min(means), max(means)) if means else (0.0, 1.0)

    def panels(self) -> list[dict]:
        panel = self.layout.panels
        combos = [dict(zip((f.key for f in panel), c, strict=True)) for c in itertools.product(*(f.levels
                                                                                                for f in panel))]
        return [c for c in combos if any(all(k[self.order[f]] == v for f, v in c.items()) for k in self.cells)]

    def cell(self, assign: dict[str, Any]) -> Cell | None:
        key: list = [None] * len(self.factors)
        for k, v in assign.items():
            key[self.order[k]] = v
        c = self.cells.get(tuple(key))
        if c is not None:
            f = {f.key: f for f in self.factors}
            self.points.append({f[k].name: v for k, v in assign.items()}
                               | {"mean": c.mean, "std": c.std, "n": c.n, "runs": c.runs,
                                  "left_out": c.note(self.metric)})
        return c

    def lines(self, ax, combo: dict) -> None:
        x, hue = self.layout.x, self.layout.hue
        assert x is not None
        for j, hv in enumerate(hue.levels if hue else [None]):
            xs, ms, sd = [], [], []
            for xv in x.levels:
                c = self.cell({**combo, x.key: xv} | ({hue.key: hv} if hue else {}))
                if c is None:
                    continue
                xs.append(xv)
                ms.append(c.mean)      # NaN where no run has a value: the line breaks there
                sd.append(c.std)
                if c.left_out():
                    self.mark(ax, xv, j, c, self.colors[j])
            if self.aggregated:
                ax.errorbar(xs, ms, yerr=sd, fmt="o-", color=self.colors[j], ms=4, lw=1.2, capsize=3)
            else:
                ax.plot(xs, ms, "o-", color=self.colors[j], ms=4, lw=1.2)
        lv = np.asarray(x.levels, dtype=float)
        if lv.min() > 0 and lv.max() / lv.min() > 50:
            ax.set_xscale("log")
        if len(lv) <= 8:
            ax.set_xticks(lv, [_fmt(v) for v in lv])
            ax.minorticks_off()

    def mark(self, ax, x, slot: int, cell: Cell, color) -> None:
        """The runs left out of the point at x, in a strip along the bottom of the panel: one
        marker per status (a number beside it when the cell holds more than one run)."""
        from matplotlib.transforms import offset_copy
        y = 0.035 + STRIP_ROW * slot
        for m, (status, n) in enumerate(cell.left_out()):
            t = offset_copy(ax.get_xaxis_transform(), fig=ax.figure, x=9 * m, units="points")
            ax.plot([x], [y], marker=_MARKS[status], color=color, mfc=color if status == "diverged" else "none",
                    ms=4.5, ls="", transform=t, clip_on=False)
            if n > 1 or cell.runs > 1:
                ax.annotate(str(n), (x, y), xycoords=t, xytext=(3, 0), textcoords="offset points", fontsize=5.5,
                            color=color, va="center")
            self.marks.add(status)

    def bars(self, ax, combo: dict) -> None:
        x, hue = self.layout.x, self.layout.hue
        levels = x.levels if x else [None]
        hues = hue.levels if hue else [None]
        width = 0.8 / len(hues)
        for j, hv in enumerate(hues):
            for i, xv in enumerate(levels):
                c = self.cell(combo | ({x.key: xv} if x else {}) | ({hue.key: hv} if hue else {}))
                if c is None:
                    continue
                pos = i - 0.4 + width * (j + 0.5)
                color = self.colors[j] if hue else "C0"
                if c.n:
                    ax.bar(pos, c.mean, width * 0.92, color=color, capsize=2, error_kw={"lw": 0.8},
                           yerr=c.std if self.aggregated and c.n > 1 else None)
                    if not self.aggregated:
                        ax.annotate(_fmt3(c.mean), (pos, c.mean), xytext=(0, 2 if c.mean >= 0 else -2),
                                    textcoords="offset points", rotation=90, fontsize=5, ha="center",
                                    va="bottom" if c.mean >= 0 else "top", color="0.25")
                else:
                    ax.axvspan(pos - width * 0.46, pos + width * 0.46, facecolor="none", edgecolor=color,
                               hatch="///", lw=0.6)
                    self.marks.add("none")
                note = c.note(self.metric)
                if note:
                    ax.text(pos, 0.02, note, transform=ax.get_xaxis_transform(), rotation=90, fontsize=5.5,
                            ha="center", va="bottom", color="0.15")
        ax.axhline(0, color="0.3", lw=0.6)
        ax.margins(y=0.12 if self.aggregated else 0.2)
        ax.set_xticks(range(len(levels)), [_wrap(x.label(v)) for v in levels] if x else ["all runs"])
        ax.set_xlim(-0.6, len(levels) - 0.4)

    def heatmap(self, ax, combo: dict):
        from matplotlib.patches import Rectangle
        x, y = self.layout.x, self.layout.y
        assert x is not None and y is not None
        arr = np.full((len(y.levels), len(x.levels)), np.nan)
        drawn = []
        for (k, yv), (i, xv) in itertools.product(enumerate(y.levels), enumerate(x.levels)):
            c = self.cell({**combo, x.key: xv, y.key: yv})
            if c is not None:
                arr[k, i] = c.mean
                drawn.append((i, k, c))
        lo, hi = self.scale
        im = ax.imshow(np.ma.masked_invalid(arr), origin="lower", aspect="auto", cmap="viridis", vmin=lo, vmax=hi)
        for i, k, c in drawn:
            if c.n == 0:
                ax.add_patch(Rectangle((i - 0.5, k - 0.5), 1, 1, facecolor="0.92", edgecolor="0.4", hatch="///",
                                       lw=0))
                self.marks.add("none")
            if len(arr.flat) > 100:
                continue
            text = (_fmt3(c.mean) + (f"\n±{c.std:.2g}" if self.aggregated and c.n > 1 else "")) if c.n else ""
            text = "\n".join(s for s in (text, c.note(self.metric)) if s)
            dark = c.n and (c.mean - lo) / ((hi - lo) or 1) < 0.6
            ax.text(i, k, text, ha="center", va="center", fontsize=5.5, color="white" if dark else "black",
                    bbox=None if c.n else {"facecolor": "white", "edgecolor": "none", "pad": 1})
        ax.set_xticks(range(len(x.levels)), [_fmt(v) for v in x.levels], rotation=45 if len(x.levels) > 6 else 0)
        ax.set_yticks(range(len(y.levels)), [_fmt(v) for v in y.levels])
        return im


def _fmt3(v: float) -> str:
    return _fmt(v) if float(v).is_integer() else f"{v:.3g}"


def _metric_figure(folder: Path, w: pd.DataFrame, factors: list[Factor], layout: Layout, metric: str,
                   unit: str, aggregation: str) -> Plot:
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, Rectangle
    d = _Drawing(w, factors, layout, metric, bool(aggregation))
    combos = d.panels() or [{}]
    n = len(combos)
    ncols = min(n, 3 if layout.kind == "bars" else 4)
    nrows = math.ceil(n / ncols)
    nx = len(layout.x.levels) if layout.x else 1
    nh = len(layout.hue.levels) if layout.hue else 1
    pw = max(3.6, 0.2 * nx * nh + 1.2) if layout.kind == "bars" else 3.6
    legend_w = 2.4 if layout.hue is not None or layout.kind == "heatmap" else 0.6
    fig = Figure(figsize=(ncols * pw + legend_w, nrows * 3.1 + 1.0), layout="constrained")
    axs = fig.subplots(nrows, ncols, squeeze=False, sharex=layout.kind == "lines",
                       sharey=layout.kind != "heatmap").ravel()
    for ax in axs[n:]:
        ax.set_visible(False)
    ylabel = _with_unit(_metric_title(metric), unit)
    im = None
    for ax, combo in zip(axs, combos, strict=False):
        ax.set_title(" · ".join(f.tag(combo[f.key]) for f in layout.panels), fontsize=8)
        if layout.kind == "heatmap":
            im = d.heatmap(ax, combo)
        else:
            getattr(d, layout.kind)(ax, combo)
            ax.grid(True, axis="y", lw=0.3, alpha=0.5)
        spec = ax.get_subplotspec()
        if spec.is_first_col():
            ax.set_ylabel(ylabel if layout.kind != "heatmap" else layout.y.title if layout.y else "", fontsize=8)
        if spec.is_last_row() or layout.kind != "lines":
            ax.set_xlabel(layout.x.title if layout.x else "", fontsize=8)
        ax.tick_params(labelsize=7)
    handles: list = []
    if layout.hue is not None:
        handles = [Line2D([], [], color=c, marker="o" if layout.kind == "lines" else "s",
                          ls="-" if layout.kind == "lines" else "", label=layout.hue.label(v))
                   for c, v in zip(d.colors, layout.hue.levels, strict=True)]
    words = {"undefined": "never settled" if metric.startswith("settling") else "no value"}
    handles += [Line2D([], [], color="0.3", marker=_MARKS[s], mfc="0.3" if s == "diverged" else "none", ls="",
                       label=f"{words.get(s, s)}: left out") for s in _MARKS if s in d.marks]
    if "none" in d.marks:
        handles.append(Patch(facecolor="none", edgecolor="0.3", hatch="///", label="no value in the cell"))
    values = np.array([c.mean for c in d.cells.values() if c.n])
    log = layout.kind == "lines" and len(values) > 1 and values.min() > 0 and values.max() / values.min() > 100
    if log:
        axs[0].set_yscale("log")
    if layout.kind == "lines" and d.marks & set(_MARKS):   # room for the strip of marks below the data
        lo, hi = axs[0].get_ylim()
        ticks = [t for t in axs[0].get_yticks() if lo <= t <= hi]
        strip = 0.02 + STRIP_ROW * nh
        if log:
            axs[0].set_ylim(lo * (lo / hi) ** (strip / (1 - strip)), hi)
        else:
            axs[0].set_ylim(lo - strip / (1 - strip) * (hi - lo), hi)
        axs[0].set_yticks(ticks)
        for ax in axs[:n]:
            ax.add_patch(Rectangle((0, 0), 1, strip, transform=ax.transAxes, color="0.95", lw=0, zorder=0))
    if handles:
        fig.legend(handles=handles, loc="outside right center", fontsize=7, frameon=False, alignment="left",
                   title=layout.hue.title if layout.hue is not None else None, title_fontsize=7)
    if im is not None:
        fig.colorbar(im, ax=list(axs[:n]), shrink=0.8).set_label(ylabel, fontsize=8)
    subtitle = f"{aggregation or 'one run per point'}; runs that did not complete are counted, never averaged"
    title = f"{_metric_title(metric)} ({metric})\n{subtitle}"
    fig.suptitle(f"{_metric_title(metric)} ({metric})\n" + textwrap.fill(subtitle, int(fig.get_figwidth() * 11)),
                 fontsize=9)
    return Plot(_save(fig, folder, metric), title, ylabel, layout.x.title if layout.x else "", layout.describe(),
                pd.DataFrame(d.points))


# ---- time series: tracking, tube, torque ---------------------------------------------------------

def _series_path(out: Path, run_id: str) -> Path:
    return out / "timeseries" / f"run_id={run_id}" / "part-0.parquet"


def _series(out: Path, run_id: str) -> pd.DataFrame:
    return pd.read_parquet(_series_path(out, run_id))


def _tracking_figure(out: Path, folder: Path, chosen: list[tuple[str, str]], title: str, name: str) -> Plot:
    """θ against y_r, the error in its tube (over the funnel's shrinking, then zoomed on the final
    band) and the torque of each chosen run (run_id, label), joint 1 and joint 2: the paper's
    Figs. 4-6 in one. The first run is drawn on top."""
    from crtube.controller.result import Result
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch
    series = [_series(out, rid) for rid, _ in chosen]
    units = {k: _pretty_unit(v) for k, v in Result.units(_series_path(out, chosen[0][0])).items()}
    fig = Figure(figsize=(12, 10), layout="constrained")
    axs = fig.subplots(4, 2)
    s0 = series[0]
    t_end = max(float(s.t.iloc[-1]) for s in series)
    same_tube = all(np.array_equal(s[b].to_numpy(), s0[b].to_numpy()) for s in series
                    for b in ("b_lo1", "b_hi1", "b_lo2", "b_hi2") if len(s) == len(s0))
    for c, i in enumerate((1, 2)):
        lo, hi = f"b_lo{i}", f"b_hi{i}"
        final = max(max(abs(s[lo].iloc[-1]), abs(s[hi].iloc[-1])) for s in series)
        # the funnel's shrinking: until the tube is within 1 % of its final width, three times over
        width = (s0[hi] - s0[lo]).to_numpy()
        wide = np.flatnonzero(width > 1.01 * width[-1])
        t_early = min(t_end, 3 * float(s0.t.iloc[wide[-1]])) if len(wide) and wide[-1] > 0 else t_end
        axs[0, c].plot(s0.t, s0[f"yr{i}"], "k--", lw=1.0, label="reference $y_r$", zorder=10)
        for r in (1, 2):
            if same_tube:
                axs[r, c].fill_between(s0.t, s0[lo], s0[hi], color="0.85", lw=0)
            axs[r, c].axhline(0, color="0.5", lw=0.5)
        for k, (s, (_, label)) in reversed(list(enumerate(zip(series, chosen, strict=True)))):
            style = {"color": f"C{k}", "lw": 1.1, "zorder": 5 - k if k < 5 else 0}
            axs[0, c].plot(s.t, s[f"theta{i}"], label=label, **style)
            for r in (1, 2):
                axs[r, c].plot(s.t, s[f"e{i}"], **style)
                if not same_tube:
                    axs[r, c].plot(s.t, s[lo], color=f"C{k}", lw=0.7, ls=":")
                    axs[r, c].plot(s.t, s[hi], color=f"C{k}", lw=0.7, ls=":")
            axs[3, c].plot(s.t, s[f"u{i}"], **style)
        axs[1, c].set_xlim(0, t_early)
        for r in (0, 2, 3):
            axs[r, c].set_xlim(0, t_end)
        if final > 0:
            axs[2, c].set_ylim(-2.5 * final, 2.5 * final)
        t_label = _with_unit("t", units.get("t", "s"))
        axs[0, c].set_title(f"joint {i}", fontsize=10)
        axs[0, c].set_ylabel(_with_unit(f"θ{i}, $y_{{r,{i}}}$", units.get(f"theta{i}", "")))
        axs[1, c].set_ylabel(_with_unit(f"e{i}, first {t_early:.3g} s", units.get(f"e{i}", "")))
        axs[2, c].set_ylabel(_with_unit(f"e{i}, zoom on the final band", units.get(f"e{i}", "")))
        axs[3, c].set_ylabel(_with_unit(f"torque u{i}", units.get(f"u{i}", "")))
        axs[1, c].set_xlabel(t_label, fontsize=8)
        axs[3, c].set_xlabel(t_label)
    handles, labels = axs[0, 0].get_legend_handles_labels()
    order = [labels.index("reference $y_r$")] + [labels.index(lab) for _, lab in chosen]
    handles = [handles[j] for j in order]
    handles.append(Patch(color="0.85", label="tube [$b_{lo}$, $b_{hi}$]") if same_tube else
                   Patch(facecolor="none", edgecolor="0.4", ls=":", label="each run's tube (dotted)"))
    fig.legend(handles=handles, loc="outside right center", fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=10)
    return Plot(_save(fig, folder, name), title, xlabel="t [s]", roles={"t": "x axis"},
                points=pd.DataFrame({"run_id": [r for r, _ in chosen], "label": [lab for _, lab in chosen]}))


def _describe_run(r: pd.Series, factors: list[Factor], skip: tuple[str, ...] = ()) -> str:
    return ", ".join(f.label(r[f.key]) if f.name in ("zip", "build") else f.tag(r[f.key])
                     for f in factors if f.name not in skip)


def _tracking_pair(out: Path, folder: Path, w: pd.DataFrame, factors: list[Factor], replicates: list) -> Plot | None:
    """The proposed law against pt_smc in the first cell of every other axis (case 1 of paper.toml)."""
    law = next((f for f in factors if f.name == "controller.law"), None)
    if law is None or not all(v in law.levels for v in TRACKING_PAIR):
        return None
    sel = w
    for f in factors:
        if f is not law:
            sel = sel[sel[f.key] == f.levels[0]]
    sel = sel.sort_values("index") if "index" in sel.columns else sel
    chosen = []
    for name in TRACKING_PAIR:
        rows = sel[sel[law.key] == name]
        if rows.empty or not _series_path(out, rows.run_id.iloc[0]).is_file():
            return None
        r = rows.iloc[0]
        chosen.append((r.run_id, f"{name} ({r.status})"))
    where = _describe_run(sel.iloc[0], factors, skip=("controller.law",))
    if replicates:
        where += (", " if where else "") + ", ".join(f"{a} = {_fmt(sel.iloc[0][a])}" for a in replicates
                                                        if a in sel.columns)
    title = f"{TRACKING_PAIR[0]} against {TRACKING_PAIR[1]}" + (f" — {where}" if where else "")
    return _tracking_figure(out, folder, chosen, title, f"tracking_{TRACKING_PAIR[0]}_vs_{TRACKING_PAIR[1]}")


def _overlay(out: Path, folder: Path, w: pd.DataFrame, factors: list[Factor], prefixes) -> Plot:
    chosen = []
    for prefix in prefixes:
        match = w[w.run_id.str.startswith(prefix)]
        if len(match) != 1:
            raise ValueError(f"--overlay: {prefix!r} matches {len(match)} runs")
        r = match.iloc[0]
        if not _series_path(out, r.run_id).is_file():
            raise ValueError(f"--overlay: run {r.run_id} has no time series (campaign.record = false?)")
        desc = _describe_run(r, factors)
        chosen.append((r.run_id, f"{r.run_id[:8]}: {desc} ({r.status})" if desc else f"{r.run_id[:8]} ({r.status})"))
    return _tracking_figure(out, folder, chosen, "tracking, error in its tube and torque of the chosen runs",
                            "overlay")


# ---- convergence to the continuous run -----------------------------------------------------------

def _convergence(out: Path, runs: pd.DataFrame, columns: list[str]) -> pd.DataFrame | None:
    """max |Δθ| of each completed sampled run against the completed continuous run sharing its other axes."""
    others = [c for c in columns if c not in ("sim.method", "sim.h")]
    ok = runs[runs["__valid"]]
    cont = ok[ok["sim.method"] == "continuous"]
    if cont.empty:
        return None
    rows = []
    for _, r in ok[ok["sim.method"] != "continuous"].iterrows():
        match = cont
        for a in others:
            match = match[(match[a] == r[a]) | (match[a].isna() & _missing(r[a]))]
        if len(match) != 1 or not _series_path(out, r.run_id).is_file():
            continue
        a, b = _series(out, r.run_id), _series(out, match.run_id.iloc[0])
        n = min(len(a), len(b))
        d = max(np.abs(a.theta1[:n] - b.theta1[:n]).max(), np.abs(a.theta2[:n] - b.theta2[:n]).max())
        rows.append({"run_id": r.run_id, CONVERGENCE: d})
    return pd.DataFrame(rows, columns=["run_id", CONVERGENCE])


def _convergence_figure(folder: Path, w: pd.DataFrame, factors: list[Factor]) -> Plot:
    from matplotlib.figure import Figure
    s = w.dropna(subset=[CONVERGENCE]).sort_values("sim.h")
    others = [f for f in factors if f.name not in ("zip", "sim.method", "sim.h")]
    fig = Figure(figsize=(7.5, 4.5), layout="constrained")
    ax = fig.subplots()
    groups = s.groupby([f.key for f in others], sort=False) if others else [((), s)]
    for k, (_, g) in enumerate(groups):
        label = _describe_run(g.iloc[0], others) or "sampled loop against the continuous one"
        ax.loglog(g["sim.h"], g[CONVERGENCE], "o-", color=f"C{k}", label=label)
    h = s["sim.h"].to_numpy(dtype=float)
    c = float(np.median(s[CONVERGENCE].to_numpy(dtype=float) / h))
    ax.loglog(h, c * h, "k--", lw=0.8, label=f"first order: {c:.3g}·h")
    ax.set_xlabel("communication step h [s]")
    ax.set_ylabel("max |Δθ| from the continuous run [rad]")
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    fig.legend(loc="outside right center", fontsize=7, frameon=False)
    title = "convergence of the sampled loop to the continuous one (completed runs)"
    fig.suptitle(title, fontsize=9)
    return Plot(_save(fig, folder, "convergence"), title, "max |Δθ| from the continuous run [rad]",
                "communication step h [s]", {"sim.h": "x axis"}, s[["run_id", "sim.h", CONVERGENCE]].reset_index(drop=True))


# ---- the page ------------------------------------------------------------------------------------

_CSS = """body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;font-size:13px;margin:0.5em 0 1.5em}td,th{border:1px solid #ccc;padding:3px 7px;
text-align:left;vertical-align:top}th{background:#f3f3f3}td.n{text-align:right;font-variant-numeric:tabular-nums}
figure{margin:1.5em 0}img{max-width:100%;border:1px solid #eee}pre{margin:0;white-space:pre-wrap;font-size:12px}
.bad{color:#a00}"""


def _h(x) -> str:
    return html.escape(str(x))


def _html_table(df: pd.DataFrame, header: list[str] | None = None) -> str:
    cols = header or [str(c) for c in df.columns]
    head = "".join(f"<th>{_h(c)}</th>" for c in cols)
    body = []
    for row in df.itertuples(index=False):
        tds = []
        for v in row:
            num = isinstance(v, (int, float, np.integer, np.floating)) or (isinstance(v, str) and re.fullmatch(
                r"[-+0-9.e ±—]+", v) is not None)
            tds.append(f"<td{' class=n' if num else ''}>{_h(v)}</td>")
        body.append("<tr>" + "".join(tds) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def _manifest_html(manifest: dict) -> str:
    rows = []
    for k, v in manifest.items():
        if k == "run_ids":
            v = f"{len(v)} run ids"
        text = json.dumps(v, indent=1) if isinstance(v, (dict, list)) else str(v)
        rows.append(f"<tr><th>{_h(k)}</th><td><pre>{_h(text)}</pre></td></tr>")
    return f"<table>{''.join(rows)}</table>"


def _page(folder: Path, manifest: dict, counts: dict[str, int], axes_rows: pd.DataFrame, summary: pd.DataFrame,
          units: dict[str, str], metrics: list[str], left_out: pd.DataFrame, plots: list[Plot],
          notes: list[str], tables: tuple | list = ()) -> Path:
    name = manifest.get("name", folder.parent.name)
    parts = [(f"<!doctype html><html><head><meta charset='utf-8'><title>crtube report: {_h(name)}</title>"
              f"<style>{_CSS}</style></head><body><h1>{_h(name)}</h1>")]
    if manifest.get("description"):
        parts.append(f"<p>{_h(manifest['description'])}</p>")
    total = sum(counts.values())
    parts.append("<h2>Runs by status</h2>")
    parts.append(_html_table(pd.DataFrame({"status": [*counts, "total"], "runs": [*counts.values(), total]})))
    parts.append("<h2>Axes</h2>" + _html_table(axes_rows))
    header = [c if c not in metrics else _with_unit(c, _pretty_unit(units.get(c))) for c in summary.columns]
    parts.append("<h2>Summary</h2><p>One row per cell: a combination of the levels of every axis drawn. "
                 "Metrics are over the cell's completed runs (ok, tube_violated); — : no completed run "
                 "has a value.</p>" + _html_table(summary, header))
    if len(left_out):
        parts.append("<h2 class=bad>Runs that did not complete</h2><p>Counted above, left out of every mean.</p>"
                     + _html_table(left_out))
    for heading, text, df in tables:
        parts.append(f"<h2>{_h(heading)}</h2><p>{_h(text)}</p>"
                     + _html_table(df.map(lambda v: _fmt3(v) if isinstance(v, float) and not math.isnan(v)
                                          else ("—" if isinstance(v, float) else v))))
    parts.append("<h2>Figures</h2>")
    for note in notes:
        parts.append(f"<p>{_h(note)}</p>")
    for plot in plots:
        png, svg = plot.path.name, plot.path.with_suffix(".svg").name
        caption = plot.title.replace("\n", " — ")
        parts.append(f"<figure><a href='{_h(svg)}'><img src='{_h(png)}' alt='{_h(caption)}'></a>"
                     f"<figcaption>{_h(caption)} — <a href='{_h(png)}'>PNG (300 dpi)</a>, "
                     f"<a href='{_h(svg)}'>SVG</a></figcaption></figure>")
    parts.append("<h2>Manifest</h2>" + _manifest_html(manifest) + "</body></html>\n")
    path = folder / "index.html"
    path.write_text("".join(parts), encoding="utf-8")
    return path


# ---- robustness maps: the signed tube margin per (law, h) over the swept axes -------------------

MAP_PANELS = ("controller.law", "sim.h")
# max over eps of eps (1 - eps) ln(eps / (1 - eps)): the largest restoring acceleration per unit of
# mu (mu + gamma) Delta_b that the paper's law produces after Tp (docs/robustness.md)
G_STAR = 0.2238
_MAP_MARKS = {"diverged": ("0.15", "xx", "white"), "refused": ("0.85", "\\\\\\\\", "0.2"),
              "failed": ("#f0c000", "..", "0.1"), "timeout": ("#f0c000", "++", "0.1")}


def _robustness_axes(factors: list[Factor]) -> tuple[list[Factor], Factor, Factor | None] | None:
    """(panel factors, x, y) when the campaign is a robustness map: sim.h swept (controller.law too,
    or not), and one or two numeric axes besides, nothing else."""
    names = [f.name for f in factors]
    if "sim.h" not in names:
        return None
    panels = [f for f in factors if f.name in MAP_PANELS]
    rest = [f for f in factors if f.name not in MAP_PANELS]
    if not 1 <= len(rest) <= 2 or not all(f.numeric for f in rest):
        return None
    if len(rest) == 1:
        return panels, rest[0], None
    x, y = rest
    if x.name.endswith(".amplitude") and not y.name.endswith(".amplitude"):    # amplitude goes up the map
        x, y = y, x
    return panels, x, y


def _edges(levels: list[float]) -> tuple[np.ndarray, bool]:
    """Cell edges around each level (geometric midpoints on a log axis) and whether the axis is log."""
    v = np.asarray(levels, dtype=float)
    log = len(v) > 1 and v.min() > 0 and v.max() / v.min() > 4      # a positive axis over a factor of 4
    if len(v) == 1:
        return (np.array([v[0] * 0.5, v[0] * 1.5]) if v[0] > 0 else np.array([v[0] - 0.5, v[0] + 0.5])), False
    t = np.log(v) if log else v
    mid = (t[1:] + t[:-1]) / 2
    e = np.concatenate([[t[0] - (mid[0] - t[0])], mid, [t[-1] + (t[-1] - mid[-1])]])
    return (np.exp(e) if log else e), log


def _unflatten(row: pd.Series, prefix: str) -> dict:
    """The fields ``prefix.*`` of a runs.parquet row as a dict, list columns ``a[0]``, ``a[1]`` as lists."""
    out: dict = {}
    for c, v in row.items():
        if not isinstance(c, str) or not c.startswith(prefix + ".") or _missing(v):
            continue
        key = c[len(prefix) + 1:]
        m = re.fullmatch(r"(\w+)\[(\d+)\]", key)
        if m:
            out.setdefault(m.group(1), {})[int(m.group(2))] = v
        elif "." not in key:
            out[key] = json.loads(v) if _is_json(v) else v
    return {k: [v[i] for i in sorted(v)] if isinstance(v, dict) else v for k, v in out.items()}


def capacity_torque(row: pd.Series, frequency) -> np.ndarray:
    """The paper's law's capacity as a sine torque amplitude [N·m] on the joints of the swept
    component, at ``frequency`` [Hz]: g*·δ(δ+γ)·Δb of disturbance acceleration after Tp, through the
    nominal M at θ = y_r(0), divided by the attenuation δ/|jω+δ| of a sine on the way to the error."""
    from crtube.controller import nominal, references
    c = _unflatten(row, "controller")
    delta, gamma = float(c["delta"]), (float(c["gamma_a"]) + float(c["gamma_c"])) / 2
    db = (float(c["lambda_lo"]) + float(c["lambda_hi"])) * float(c["q_inf"])
    accel = G_STAR * delta * (delta + gamma) * db
    yr, _, _ = references.build(_unflatten(row, "reference"))(0.0)
    p = nominal.parameter_vector(_unflatten(row, "model"))
    m11, m12, m22, *_ = nominal.terms(p, float(yr[0]), float(yr[1]), 0.0, 0.0)
    joints = [int(v) for k, v in row.items() if isinstance(k, str) and re.fullmatch(
        r"disturbances\.components\.\w+\.joints\[\d+\]", k) and not _missing(v)] or [1, 2]
    unit = np.zeros(2)
    unit[[j - 1 for j in joints]] = 1.0
    per_nm = np.abs(np.linalg.solve(np.array([[m11, m12], [m12, m22]]), unit)).max()   # rad/s² per N·m
    w = 2 * np.pi * np.asarray(frequency, dtype=float)
    return accel / per_nm * np.abs(1j * w + delta) / delta


def _resolved_row(w: pd.DataFrame, law: Factor | None, level) -> pd.Series | None:
    """A run of this law whose scenario was resolved (a refused cell's row has no controller fields)."""
    d = w[(w[law.key] == level) if law is not None else np.ones(len(w), bool)]
    d = d[d["controller.delta"].notna()] if "controller.delta" in d.columns else d.iloc[:0]
    return d.iloc[0] if len(d) else None


def _signed_margin(w: pd.DataFrame) -> pd.Series:
    return np.minimum(w["min_margin_1"], w["min_margin_2"]).where(w["__valid"])


def _robustness_figure(folder: Path, w: pd.DataFrame, panels: list[Factor], x: Factor, y: Factor | None) -> Plot:
    from matplotlib import colormaps
    from matplotlib.colors import TwoSlopeNorm
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    w = w.assign(__margin=_signed_margin(w) * 1e3)             # mrad
    law = next((f for f in panels if f.name == "controller.law"), None)
    hf = next(f for f in panels if f.name == "sim.h")
    rows = law.levels if law is not None else [None]
    xe, xlog = _edges(x.levels)
    ye, ylog = _edges(y.levels) if y is not None else (np.array([0.0, 1.0]), False)
    values = w["__margin"].dropna()
    lo, hi = (float(values.min()), float(values.max())) if len(values) else (-1.0, 1.0)
    norm = TwoSlopeNorm(vcenter=0.0, vmin=min(lo, -1e-3), vmax=max(hi, 1e-3))
    cmap = colormaps["RdBu"]
    fig = Figure(figsize=(3.3 * len(hf.levels) + 1.8, 2.9 * len(rows) + 1.1), layout="constrained")
    axs = fig.subplots(len(rows), len(hf.levels), squeeze=False, sharex=True, sharey=True)
    points, seen, mesh = [], set(), None
    capacity = x.name.endswith(".frequency") and y is not None and y.name.endswith(".amplitude")
    for (r, lv), (k, hv) in itertools.product(enumerate(rows), enumerate(hf.levels)):
        ax = axs[r, k]
        d = w[(w[hf.key] == hv) & ((w[law.key] == lv) if law is not None else True)]
        arr = np.full((len(y.levels) if y is not None else 1, len(x.levels)), np.nan)
        for (j, yv), (i, xv) in itertools.product(enumerate(y.levels if y is not None else [None]),
                                                  enumerate(x.levels)):
            c = d[(d[x.key] == xv) & ((d[y.key] == yv) if y is not None else True)]
            if c.empty:
                continue
            ok = c["__margin"].dropna()
            status = c["status"].value_counts().idxmax() if ok.empty else ""
            points.append({"controller.law": lv, "sim.h": hv, x.name: xv, **({y.name: yv} if y else {}),
                           "signed_margin": float(ok.mean()) / 1e3 if len(ok) else math.nan,
                           "status": ", ".join(f"{n} {s}" for s, n in c["status"].value_counts().items())})
            if len(ok):
                arr[j, i] = ok.mean()
                continue
            face, hatch, _ = _MAP_MARKS.get(status, ("0.6", "", "black"))
            seen.add(status)
            ax.fill_between([xe[i], xe[i + 1]], ye[j], ye[j + 1], facecolor=face, hatch=hatch, edgecolor="0.5",
                            lw=0)
        mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(arr), cmap=cmap, norm=norm, edgecolors="0.7", lw=0.3)
        if capacity and lv == "proposed" and (ref := _resolved_row(w, law, lv)) is not None:
            f = np.geomspace(xe[0], xe[-1], 200) if xlog else np.linspace(xe[0], xe[-1], 200)
            ax.plot(f, capacity_torque(ref, f), color="black", lw=1.4, ls="--")
        if xlog:
            ax.set_xscale("log")
        if ylog:
            ax.set_yscale("log")
        ax.set_xlim(xe[0], xe[-1])
        ax.set_ylim(ye[0], ye[-1])
        ax.set_title(" · ".join(t for t in ((law.tag(lv) if law is not None else ""), hf.tag(hv)) if t),
                     fontsize=8)
        if r == len(rows) - 1:
            ax.set_xlabel(x.title, fontsize=8)
        if k == 0:
            ax.set_ylabel(y.title if y is not None else "", fontsize=8)
        if y is None:
            ax.set_yticks([])
        ax.tick_params(labelsize=7)
    handles: list = [Patch(facecolor=_MAP_MARKS[s][0], hatch=_MAP_MARKS[s][1], edgecolor="0.5", label=s)
                     for s in _MAP_MARKS if s in seen]
    if capacity and "proposed" in rows:
        handles.append(Line2D([], [], color="black", ls="--", lw=1.4, label="capacity of the paper's law\n"
                              "g*·δ(δ+γ)·Δb through M,\n× |jω+δ|/δ"))
    if handles:
        fig.legend(handles=handles, loc="outside right upper", fontsize=7, frameon=False,
                   title="no margin (run did not complete)", title_fontsize=7)
    label = "signed min tube margin, both joints [mrad] (< 0: depth outside)"
    if mesh is not None:
        fig.colorbar(mesh, ax=list(axs.ravel()), shrink=0.8, location="right").set_label(label, fontsize=8)
    title = f"robustness map: {x.short}{' × ' + y.short if y is not None else ''} per (law, h)"
    fig.suptitle(title + "\ncolour: min(min_margin_1, min_margin_2), blue inside the tube, red outside", fontsize=9)
    return Plot(_save(fig, folder, "robustness_map"), title, label, x.title,
                {x.name: "x axis", **({y.name: "map's vertical axis"} if y else {}),
                 **{f.name: "panels" for f in panels}}, pd.DataFrame(points))


def amplitude_held(w: pd.DataFrame, panels: list[Factor], x: Factor, y: Factor) -> pd.DataFrame:
    """Per (law, h, frequency): the largest amplitude held (status ok at it and at every smaller one)
    and the first amplitude that is not held, with its status."""
    rows = []
    keys = [f.key for f in panels] + [x.key]
    for key, d in w.groupby(keys, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        d = d.sort_values(y.key)
        held, first, why = math.nan, math.nan, ""
        for a, c in d.groupby(y.key, sort=True):
            if (c["status"] == "ok").all():
                held = a
                continue
            first, why = a, ", ".join(sorted(set(c["status"])))
            break
        rows.append({**{f.name: v for f, v in zip([*panels, x], key, strict=True)},
                     "largest_amplitude_held": held, "first_not_held": first, "first_not_held_status": why})
    return pd.DataFrame(rows)


# ---- the report ----------------------------------------------------------------------------------

def report(out: str | Path, *, metrics=None, overlay=()) -> Report:
    """Summary, figures and index.html of the campaign in ``out``, written to ``out``/report/."""
    out = Path(out)
    manifest_path = out / "manifest.json"
    if not manifest_path.is_file() or not (out / "runs.parquet").is_file():
        raise ValueError(f"DIR: {out} holds no finished crtube campaign (runs.parquet)")
    manifest = json.loads(manifest_path.read_text())
    runs = read_runs(out).reset_index(drop=True)
    units = _units(out / "runs.parquet")
    axes = _axes(out, manifest)
    for m in metrics or ():
        if m not in runs.columns and m != CONVERGENCE:
            raise ValueError(f"--metric: {m!r} is not a column of {out}/runs.parquet")
    metric_cols = [m for m in (metrics or DEFAULT_METRICS) if m in runs.columns]
    counts_kind = {m for m in metric_cols if pd.api.types.is_integer_dtype(runs[m])
                   or pd.api.types.is_bool_dtype(runs[m])}
    valid = runs["valid"] if "valid" in runs.columns else runs["status"].isin(
        [s.value for s in Status if s.completed])
    runs["__valid"] = valid.fillna(False).astype(bool).to_numpy()
    for m in metric_cols:    # a run that did not complete has no metric, whatever an older runner wrote
        runs[m] = pd.to_numeric(runs[m], errors="coerce").astype(float).where(runs["__valid"])
    w = runs.copy()
    factors, replicates = _factors(runs, w, axes, units)
    columns = list(dict.fromkeys(c for a in [*axes.grid, *axes.zip] for c in _varying(runs, a)))
    conv = _convergence(out, runs, columns) if "sim.method" in columns else None
    if conv is not None:
        w = w.merge(conv, on="run_id", how="left")
        metric_cols.append(CONVERGENCE)
    if not metric_cols:
        raise ValueError(f"--metric: none of the requested metrics is a column of {out}/runs.parquet")
    sizes = w.groupby([f.key for f in factors], dropna=False).size() if factors else pd.Series([len(w)])
    aggregation = ""
    if replicates:
        n = f"{sizes.max()} runs" if sizes.min() == sizes.max() else f"{sizes.min()}–{sizes.max()} runs"
        aggregation = f"each point: mean ± std (error bars) over {', '.join(replicates)} ({n} per point)"
    layout = _layout(factors)
    folder = out / "report"
    plots: list[Plot] = []
    notes: list[str] = []
    try:
        folder.mkdir(exist_ok=True)
        table = _table(w, factors, metric_cols, bool(replicates))
        if not replicates:   # one run per cell: a count stays a whole number
            for m in counts_kind:
                table[m] = table[m].round().astype("Int64")
        table.to_csv(folder / "summary.csv")
        for m in metric_cols:
            if m != CONVERGENCE:
                plots.append(_metric_figure(folder, w, factors, layout, m, _pretty_unit(units.get(m)), aggregation))
        law = next((f for f in factors if f.name == "controller.law"), None)
        if law is not None and all(v in law.levels for v in TRACKING_PAIR):
            pair = _tracking_pair(out, folder, w, factors, replicates)
            if pair is None:
                notes.append("No tracking figure: the runs have no time series (campaign.record = false).")
            else:
                plots.append(pair)
        tables: list[tuple[str, str, pd.DataFrame]] = []
        rob = _robustness_axes(factors)
        if rob is not None and {"min_margin_1", "min_margin_2"} <= set(w.columns):
            panels, x, y = rob
            plots.append(_robustness_figure(folder, w, panels, x, y))
            if y is not None and x.name.endswith(".frequency") and y.name.endswith(".amplitude"):
                held = amplitude_held(w, panels, x, y)
                if "controller.law" in held.columns:
                    law_f = next(f for f in panels if f.name == "controller.law")
                    ref = _resolved_row(w, law_f, "proposed") if "proposed" in law_f.levels else None
                    held["capacity_proposed"] = [
                        float(capacity_torque(ref, r[x.name])) if ref is not None and r["controller.law"] == "proposed"
                        else math.nan for _, r in held.iterrows()]
                held.to_csv(folder / "amplitude_held.csv", index=False)
                tables.append(("Largest amplitude held",
                               (f"Per (law, h, {x.short}): the largest {y.short} [N·m] at which the run, and every "
                               "run at a smaller one, stays in the tube (status ok), and the first that does not; "
                               "capacity_proposed is the paper's law's predicted limit (the dashed line of the map). "
                               "Also in amplitude_held.csv."), held))
        if overlay:
            plots.append(_overlay(out, folder, w, factors, overlay))
        if conv is not None and not conv.empty:
            plots.append(_convergence_figure(folder, w, factors))
        counts = {s: int((runs["status"] == s).sum()) for s in STATUSES}
        summary = _summary(table, w, factors, metric_cols, bool(replicates))
        roles = layout.describe()
        axes_rows = pd.DataFrame(
            [{"axis": f.name, "levels": "; ".join(f"{v}: {f.details[v]}" for v in f.levels) if f.details else
              ", ".join(f.label(v) for v in f.levels), "drawn as": roles.get(f.name, "")} for f in factors]
            + [{"axis": a, "levels": ", ".join(_fmt(v) for v in dict.fromkeys(runs[a])) if a in runs.columns else "",
                "drawn as": "aggregated: mean ± std (min, max and n in summary.csv)"} for a in replicates],
            columns=["axis", "levels", "drawn as"])
        left = w[~w["__valid"]].sort_values("index") if "index" in w.columns else w[~w["__valid"]]
        left_out = pd.DataFrame({"run_id": left.run_id, "status": left.status,
                                 "cell": [_describe_run(r, factors) for _, r in left.iterrows()],
                                 "message": left["message"] if "message" in left.columns else ""})
        page = _page(folder, manifest, counts, axes_rows, summary, units, metric_cols, left_out, plots, notes,
                     tables)
    except OSError as exc:
        raise ValueError(f"DIR: cannot write the report in {folder}: {exc.strerror or exc}") from None
    return Report(table, [p.path for p in plots], summary, page, counts, plots)
