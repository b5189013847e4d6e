"""Report of a finished campaign: a summary by cell, figures that show every axis, an HTML page.

What is drawn how (docs/report.md):

- a *replicate* axis (``sim.seed``, or a grid axis whose values are ``random`` samples) is the only
  one ever aggregated: a point is the mean over it, with ± std error bars, and the title says so;
- a numeric axis is the x axis of line plots or, with a second numeric axis of three values or
  more, the axes of a heat map;
- a categorical axis (text, booleans, a whole table, a list, JSON) is the colour of lines or bars,
  the groups of bars, or panels; the zipped axes together are one categorical axis, its levels
  the zip's labels (a zip that gives each row its own law is the ``controller.law`` axis); a campaign
  that holds runs of several builds gets a ``build`` axis;
- a run that did not complete (diverged, failed, timeout) never enters a mean: each cell counts
  such runs and the figure marks them ("2 diverged").

A per-joint metric named without its joint (``min_margin``) is one figure of both joints, the
joint one more categorical axis.

Files, in OUT/report/: ``summary.csv``, one PNG (300 dpi) and one SVG per figure, and
``index.html``: whether the tube held by law and cell, the status counts, the summary, every
figure and the manifest. Each file is written whole or not at all (``crtube.fmu.atomic_write``);
what a killed report left is swept by the next.

- :mod:`.factors` — the campaign's axes as the report draws them, with readable levels and units
- :mod:`.summary` — the table by cell: counts by status, means and spreads of the completed runs
- :mod:`.figures` — a figure per metric, the tracking figure of compared laws or chosen runs
- :mod:`.robustness_map` — the signed tube margin per (law, h), the largest amplitude held
- :mod:`.optimality` — each law's effort over the cell's optimum, the optimum against the tube's width
- :mod:`.page` — index.html, from the template ``page.html.jinja``
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
from crtube.controller.figures import pretty_unit
from crtube.controller.status import Status
from crtube.fmu.atomic_write import replacing

from ..runner import read_runs
from . import figures, optimality, robustness_map
from .factors import Factor, describe_run, fmt, read_axes, read_factors, read_units, varying
from .figures import Plot
from .page import write_page
from .summary import CONVERGENCE, STATUSES, convergence, held, summary, table

# Figures (and summary columns) by default: a name without a joint stands for both joints'
# columns, drawn in one figure (settling_time: settling_time_1 and settling_time_2).
DEFAULT_METRICS = ("settling_time", "violation_duration", "overshoot", "steady_max_abs_e", "min_margin", "int_u2",
                   "max_abs_u", "torque_hf_rms", "torque_step_max", "small_signal_rho")
# Summary columns only, by default.
SUMMARY_METRICS = ("t_first_violation", "torque_tv")
JOINTS = ("1", "2")


@dataclass
class Report:
    """``table``: one row per cell (a combination of every axis but the replicate ones), indexed by
    the swept columns, with run counts by status and each metric's mean over the cell's completed
    runs (``_std``, ``_min``, ``_max``, ``_n`` beside it when a replicate axis is aggregated);
    ``summary``: the same, readable (what the command prints); ``figures``: the PNGs, each with an
    SVG of the same name beside it; ``html``: OUT/report/index.html; ``counts``: runs by status;
    ``plots``: each figure's title, axes and the points it draws; ``held``: whether the tube held,
    one row per cell of the axes other than controller.law, one column per law (what opens the
    page)."""
    table: pd.DataFrame
    figures: list[Path]
    summary: pd.DataFrame = field(default_factory=pd.DataFrame)
    html: Path | None = None
    counts: dict[str, int] = field(default_factory=dict)
    plots: list[Plot] = field(default_factory=list)
    held: pd.DataFrame = field(default_factory=pd.DataFrame)


def _compared(out: Path, law: Factor | None, compare: Sequence[str] | None) -> list[str]:
    """The laws the tracking figure compares: ``compare``, each a level of controller.law, or by
    default the campaign's first law against its last (in paper.toml, proposed against pt_smc)."""
    if compare is None:
        return [law.levels[0], law.levels[-1]] if law is not None else []
    laws = [str(c).strip() for c in compare]
    if not laws or not all(laws):
        raise ValueError("--compare: give one or more laws, LAW,LAW")
    if law is None:
        raise ValueError(f"--compare: {out} does not sweep controller.law")
    for name in laws:
        if name not in law.levels:
            raise ValueError(f"--compare: {name!r} is not a law of {out} ({', '.join(law.levels)})")
    if len(set(laws)) < len(laws):
        raise ValueError(f"--compare: a law is named twice in {','.join(laws)}")
    return laws


def _columns(runs: pd.DataFrame, name: str) -> list[str]:
    """The runs.parquet columns of a metric: itself, or both joints' (``name``_1, ``name``_2)."""
    if name in runs.columns:
        return [name]
    pair = [f"{name}_{j}" for j in JOINTS]
    return pair if all(c in runs.columns for c in pair) else []


def _by_joint(w: pd.DataFrame, factors: list[Factor], name: str) -> tuple[pd.DataFrame, list[Factor]]:
    """Both joints' values of a metric in one column ``name``, a row per run and joint, and the
    factors with the joint as one more categorical axis."""
    joint = Factor("__joint", "joint", "joint", False, list(JOINTS), [], short="joint")
    both = pd.concat([w.assign(**{name: w[f"{name}_{j}"], "__joint": j}) for j in JOINTS], ignore_index=True)
    return both, [*factors, joint]


def _sweep(folder: Path) -> None:
    """Remove what a killed report left: the temporary files (``atomic_write``) of writers that
    are no longer running (a report running beside this one keeps its own)."""
    for p in folder.glob(".*.tmp*"):
        pid = p.name.rsplit(".tmp", 1)[-1]
        if not pid.isdigit():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            p.unlink(missing_ok=True)
        except PermissionError:     # alive, someone else's
            pass


def report(out: str | Path, *, metrics=None, overlay=(), compare: Sequence[str] | None = None) -> Report:
    """Summary, figures and index.html of the campaign in ``out``, written to ``out``/report/.

    ``compare``: the laws (levels of controller.law) whose runs the tracking figure draws, in the
    first cell of every other axis; by default the campaign's first law and its last."""
    out = Path(out)
    manifest_path = out / "manifest.json"
    if not manifest_path.is_file() or not (out / "runs.parquet").is_file():
        raise ValueError(f"DIR: {out} holds no finished crtube campaign (runs.parquet)")
    try:
        manifest = json.loads(manifest_path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"DIR: {manifest_path} is not a crtube manifest ({exc})") from None
    if not isinstance(manifest, dict):
        raise ValueError(f"DIR: {manifest_path} is not a crtube manifest")
    runs = read_runs(out).reset_index(drop=True)
    units = {CONVERGENCE: "rad"} | read_units(out / "runs.parquet")
    axes = read_axes(out, manifest)
    for m in metrics or ():
        if not _columns(runs, m) and m != CONVERGENCE:
            raise ValueError(f"--metric: {m!r} is not a column of {out}/runs.parquet, nor a metric of both joints "
                             f"({m}_1, {m}_2)")
    figure_metrics = [m for m in (metrics or DEFAULT_METRICS) if _columns(runs, m)]
    metric_cols = list(dict.fromkeys(c for m in [*figure_metrics, *(() if metrics else SUMMARY_METRICS)]
                                     for c in _columns(runs, m)))
    counts_kind = {m for m in metric_cols if pd.api.types.is_integer_dtype(runs[m])
                   or pd.api.types.is_bool_dtype(runs[m])}
    valid = runs["valid"] if "valid" in runs.columns else runs["status"].isin(
        [s.value for s in Status if s.completed])
    runs["__valid"] = valid.fillna(False).astype(bool).to_numpy()
    first = runs["t_first_violation"] if "t_first_violation" in runs.columns else pd.Series(math.nan, runs.index)
    runs["__t_first_violation"] = pd.to_numeric(first, errors="coerce")  # a diverged run's too
    # the analysis' prediction, made before the run: a diverged run has one, which the table of the
    # largest amplitude held shows (the figures and the summary keep to completed runs)
    rho = runs["small_signal_rho"] if "small_signal_rho" in runs.columns else pd.Series(math.nan, runs.index)
    runs[robustness_map.PREDICTED_RHO] = pd.to_numeric(rho, errors="coerce")
    for m in metric_cols:    # a run that did not complete has no metric, whatever an older runner wrote
        runs[m] = pd.to_numeric(runs[m], errors="coerce").astype(float).where(runs["__valid"])
    w = runs.copy()
    factors, replicates = read_factors(runs, w, axes, units)
    law = next((f for f in factors if f.name == "controller.law"), None)
    laws = _compared(out, law, compare)
    columns = list(dict.fromkeys(c for a in [*axes.grid, *axes.zip] for c in varying(runs, a)))
    conv = convergence(out, runs, columns) if "sim.method" in columns else None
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
    layout = figures.choose_layout(factors)
    folder = out / "report"
    plots: list[Plot] = []
    notes: list[str] = []
    try:
        folder.mkdir(exist_ok=True)
        _sweep(folder)
        by_cell = table(w, factors, metric_cols, bool(replicates))
        if not replicates:   # one run per cell: a count stays a whole number
            for m in counts_kind:
                by_cell[m] = by_cell[m].round().astype("Int64")
        with replacing(folder / "summary.csv") as tmp:
            by_cell.to_csv(tmp)
        for m in figure_metrics:
            if m in w.columns:
                plots.append(figures.metric_figure(folder, w, factors, layout, m, pretty_unit(units.get(m)),
                                                   aggregation))
            else:
                both, with_joint = _by_joint(w, factors, m)
                by_joint = figures.choose_layout(with_joint)
                by_joint.panels.sort(key=lambda f: f.key != "__joint")     # joint 1's panels, then joint 2's
                plots.append(figures.metric_figure(folder, both, with_joint, by_joint, m,
                                                   pretty_unit(units.get(f"{m}_1")), aggregation))
        if laws:
            assert law is not None
            drawn = figures.tracking(out, folder, w, factors, replicates, law, laws)
            if isinstance(drawn, str):
                notes.append(drawn)
            else:
                plots.append(drawn)
        maps, tables = robustness_map.robustness(folder, w, factors)
        plots += maps
        optimum_plots, optimum_tables = optimality.optimality(folder, w, factors, layout, aggregation)
        plots, tables = plots + optimum_plots, tables + optimum_tables
        if overlay:
            plots.append(figures.overlay(out, folder, w, factors, overlay))
        if conv is not None and not conv.empty:
            plots.append(figures.convergence_figure(folder, w, factors))
        counts = {s: int((runs["status"] == s).sum()) for s in STATUSES}
        readable = summary(by_cell, w, factors, metric_cols, bool(replicates))
        roles = layout.describe()
        axes_rows = pd.DataFrame(
            [{"axis": f.name, "levels": "; ".join(f"{v}: {f.details[v]}" for v in f.levels) if f.details else
              ", ".join(f.label(v) for v in f.levels), "drawn as": roles.get(f.name, "")} for f in factors]
            + [{"axis": a, "levels": ", ".join(fmt(v) for v in dict.fromkeys(runs[a])) if a in runs.columns else "",
                "drawn as": "aggregated: mean ± std (min, max and n in summary.csv)"} for a in replicates],
            columns=["axis", "levels", "drawn as"])
        left = w[~w["__valid"]].sort_values("index") if "index" in w.columns else w[~w["__valid"]]
        left_out = pd.DataFrame({"run_id": left.run_id, "status": left.status,
                                 "cell": [describe_run(r, factors) for _, r in left.iterrows()],
                                 "left the tube at [s]": [fmt(t) if pd.notna(t) else "never"
                                                          for t in left["__t_first_violation"]],
                                 "message": left["message"] if "message" in left.columns else ""})
        note = (f"{aggregation or 'One run per point'}; runs that did not complete are counted, never averaged. "
                "A metric named without a joint is drawn for both joints.")
        headline = held(w, factors)
        page = write_page(folder, manifest, counts, headline, axes_rows, readable,
                          [f.short or f.name for f in factors], units, metric_cols, left_out, plots, note, notes,
                          tables)
    except OSError as exc:
        raise ValueError(f"DIR: cannot write the report in {folder}: {exc.strerror or exc}") from None
    return Report(by_cell, [p.path for p in plots], readable, page, counts, plots, headline)
