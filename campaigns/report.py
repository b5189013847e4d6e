"""Report of a finished campaign: a summary grouped by the swept axes, and PNG figures.

Figures, in OUT/report/: for each metric, the metric over each numeric axis (one line per
combination of the other axes) or, with two numeric axes, a heatmap; ``overlay.png`` with the
errors of chosen runs; and, when the campaign holds continuous reference runs
(sim.method = "continuous"), ``convergence.png``: each sampled run's largest |d theta| from
the continuous run with the same other axes, over sim.h.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .runner import read_runs
from .store import Store

DEFAULT_METRICS = ("settling_time_1", "settling_time_2", "tube_violations", "overshoot_1", "int_u2", "max_abs_u",
                   "steady_max_abs_e_1")


@dataclass
class Report:
    table: pd.DataFrame
    figures: list[Path]


def _axis_columns(runs: pd.DataFrame, axes: list[str]) -> list[str]:
    """Columns that carry the swept axes (a list axis such as initial.theta is several columns)."""
    cols = []
    for a in axes:
        cols += [c for c in runs.columns if c == a or c.startswith((a + "[", a + "."))]
    return [c for c in cols if runs[c].nunique(dropna=False) > 1]


def report(out: str | Path, *, metrics=None, overlay=()) -> Report:
    out = Path(out)
    store = Store(out)
    m = store.manifest()
    if m is None or not (out / "runs.parquet").is_file():
        raise ValueError(f"DIR: {out} holds no finished crtube campaign (runs.parquet)")
    runs = read_runs(out)
    metrics = [k for k in (metrics or DEFAULT_METRICS) if k in runs.columns]
    if not metrics:
        raise ValueError(f"--metric: none of the requested metrics is a column of {out}/runs.parquet")
    axes = _axis_columns(runs, m.get("axes", []))
    conv = _convergence(out, runs, axes) if "sim.method" in axes else None
    if conv is not None:
        runs = runs.merge(conv, on="run_id", how="left")
        metrics = metrics + ["max_dtheta_vs_continuous"]
    agg: dict[str, Any] = {k: "mean" for k in metrics}
    agg["status"] = lambda s: ",".join(sorted(set(s)))
    table = runs.groupby(axes, dropna=False).agg(agg) if axes else runs[metrics + ["status"]]
    (out / "report").mkdir(exist_ok=True)
    table.to_csv(out / "report" / "summary.csv")
    figures = _plots(out / "report", runs, axes, metrics)
    if overlay:
        figures.append(_overlay(out, runs, overlay))
    if conv is not None:
        figures.append(_convergence_plot(out / "report", runs))
    return Report(table, figures)


def _pyplot():
    """matplotlib's pyplot on the file-only Agg backend (a report never opens a window)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _numeric(runs, col):
    return pd.api.types.is_numeric_dtype(runs[col]) and runs[col].nunique() > 1


def _plots(folder: Path, runs: pd.DataFrame, axes: list[str], metrics: list[str]) -> list[Path]:
    plt = _pyplot()
    numeric = [a for a in axes if _numeric(runs, a)]
    figures = []
    for metric in metrics:
        if len(numeric) == 2:
            pivot = runs.pivot_table(index=numeric[0], columns=numeric[1], values=metric, aggfunc="mean")
            fig, ax = plt.subplots(figsize=(6, 4.5))
            im = ax.imshow(pivot.to_numpy(dtype=float), origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(pivot.columns)), [f"{v:.3g}" for v in pivot.columns], rotation=45)
            ax.set_yticks(range(len(pivot.index)), [f"{v:.3g}" for v in pivot.index])
            ax.set_xlabel(numeric[1])
            ax.set_ylabel(numeric[0])
            fig.colorbar(im, ax=ax, label=metric)
        elif numeric:
            x = numeric[0]
            others = [a for a in axes if a != x]
            fig, ax = plt.subplots(figsize=(6.5, 4.5))
            groups = runs.groupby(others, dropna=False) if others else [((), runs)]
            for key, g in list(groups)[:12]:
                g = g.groupby(x)[metric].mean()
                label = ", ".join(f"{a}={v}" for a, v in zip(others, key if isinstance(key, tuple) else (key,), strict=True))
                ax.plot(g.index, g.to_numpy(), "o-", label=label or metric)
            if runs[x].min() > 0 and runs[x].max() / runs[x].min() > 50:
                ax.set_xscale("log")
            ax.set_xlabel(x)
            ax.set_ylabel(metric)
            if others:
                ax.legend(fontsize=7)
        else:
            fig, ax = plt.subplots(figsize=(max(6, 0.5 * len(runs)), 4.5))
            labels = [", ".join(str(r[a]) for a in axes) or r["run_id"][:8] for _, r in runs.iterrows()]
            ax.bar(range(len(runs)), runs[metric].to_numpy(dtype=float))
            ax.set_xticks(range(len(runs)), labels, rotation=70, fontsize=7)
            ax.set_ylabel(metric)
        ax.set_title(metric)
        fig.tight_layout()
        path = folder / f"{metric}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        figures.append(path)
    return figures


def _series(out: Path, run_id: str) -> pd.DataFrame:
    return pd.read_parquet(out / "timeseries" / f"run_id={run_id}" / "part-0.parquet")


def _overlay(out: Path, runs: pd.DataFrame, chosen) -> Path:
    plt = _pyplot()
    fig, axs = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for prefix in chosen:
        match = runs[runs.run_id.str.startswith(prefix)]
        if len(match) != 1:
            raise ValueError(f"--overlay: {prefix!r} matches {len(match)} runs")
        rid = match.run_id.iloc[0]
        s = _series(out, rid)
        for i, ax in enumerate(axs, start=1):
            ax.plot(s.t, s[f"e{i}"], label=rid[:10])
            ax.set_ylabel(f"e{i} [rad]")
    axs[0].legend(fontsize=8)
    axs[1].set_xlabel("t [s]")
    path = out / "report" / "overlay.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _convergence(out: Path, runs: pd.DataFrame, axes: list[str]) -> pd.DataFrame | None:
    """max |d theta| of each sampled run against the continuous run sharing its other axes."""
    others = [a for a in axes if a not in ("sim.method", "sim.h")]
    cont = runs[runs["sim.method"] == "continuous"]
    if cont.empty:
        return None
    rows = []
    for _, r in runs[runs["sim.method"] != "continuous"].iterrows():
        match = cont
        for a in others:
            match = match[match[a] == r[a]]
        if len(match) != 1 or not (out / "timeseries" / f"run_id={r.run_id}").is_dir():
            continue
        a, b = _series(out, r.run_id), _series(out, match.run_id.iloc[0])
        n = min(len(a), len(b))
        d = max(np.abs(a.theta1[:n] - b.theta1[:n]).max(), np.abs(a.theta2[:n] - b.theta2[:n]).max())
        rows.append({"run_id": r.run_id, "max_dtheta_vs_continuous": d})
    return pd.DataFrame(rows, columns=["run_id", "max_dtheta_vs_continuous"])


def _convergence_plot(folder: Path, runs: pd.DataFrame) -> Path:
    plt = _pyplot()
    s = runs.dropna(subset=["max_dtheta_vs_continuous"]).sort_values("sim.h")
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.loglog(s["sim.h"], s["max_dtheta_vs_continuous"], "o-", label="sampled vs continuous")
    h = s["sim.h"].to_numpy()
    ax.loglog(h, 34 * h, "k--", lw=0.8, label="34 h")
    ax.set_xlabel("communication step h [s]")
    ax.set_ylabel("max |Δθ| [rad]")
    ax.legend()
    fig.tight_layout()
    path = folder / "convergence.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
