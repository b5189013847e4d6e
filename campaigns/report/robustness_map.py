"""Robustness maps: the signed tube margin per (law, h) over one or two swept numeric axes, and,
over an amplitude (one, or several scaled together), the largest amplitude held in each cell of
the other axes, with the torque's quality there; over a sine torque's frequency beside the
paper's law's predicted capacity (``crtube.controller.capacity``)."""

from __future__ import annotations

import itertools
import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
from crtube.controller import capacity
from crtube.fmu.atomic_write import replacing

from .factors import Factor, is_json, missing
from .figures import Plot, save

MAP_PANELS = ("controller.law", "sim.h")
_MAP_MARKS = {"diverged": ("0.15", "xx", "white"), "refused": ("0.85", "\\\\\\\\", "0.2"),
              "failed": ("#f0c000", "..", "0.1"), "timeout": ("#f0c000", "++", "0.1")}


def _map_axes(factors: list[Factor]) -> tuple[list[Factor], Factor, Factor | None] | None:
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
        if not isinstance(c, str) or not c.startswith(prefix + ".") or missing(v):
            continue
        key = c[len(prefix) + 1:]
        m = re.fullmatch(r"(\w+)\[(\d+)\]", key)
        if m:
            out.setdefault(m.group(1), {})[int(m.group(2))] = v
        elif "." not in key:
            out[key] = json.loads(v) if is_json(v) else v
    return {k: [v[i] for i in sorted(v)] if isinstance(v, dict) else v for k, v in out.items()}


def capacity_torque(row: pd.Series, frequency) -> np.ndarray:
    """The paper's law's capacity (``capacity.sine_torque``) at ``frequency`` [Hz], for the scenario
    of a runs.parquet row and the joints of its swept component (both when it names none)."""
    joints = [int(v) for k, v in row.items() if isinstance(k, str) and re.fullmatch(
        r"disturbances\.components\.\w+\.joints\[\d+\]", k) and not missing(v)] or [1, 2]
    return capacity.sine_torque(_unflatten(row, "controller"), _unflatten(row, "reference"), _unflatten(row, "model"),
                                joints, frequency)


def _resolved_row(w: pd.DataFrame, law: Factor | None, level) -> pd.Series | None:
    """A run of this law whose scenario was resolved (a refused cell's row has no controller fields)."""
    d = w[(w[law.key] == level) if law is not None else np.ones(len(w), bool)]
    d = d[d["controller.delta"].notna()] if "controller.delta" in d.columns else d.iloc[:0]
    return d.iloc[0] if len(d) else None


def _signed_margin(w: pd.DataFrame) -> pd.Series:
    return np.minimum(w["min_margin_1"], w["min_margin_2"]).where(w["__valid"])


def _map_figure(folder: Path, w: pd.DataFrame, panels: list[Factor], x: Factor, y: Factor | None) -> Plot:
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
    bars = y is None and len(x.levels) < 3   # a strip of one or two cells reads better as bars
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
                if bars:
                    ax.bar(i, arr[j, i], 0.6, color=cmap(norm(arr[j, i])), edgecolor="0.4", lw=0.5)
                    ax.annotate(f"{arr[j, i]:.3g}", (i, arr[j, i]), xytext=(0, 2 if arr[j, i] >= 0 else -2),
                                textcoords="offset points", ha="center", va="bottom" if arr[j, i] >= 0 else "top",
                                fontsize=6)
                continue
            face, hatch, _ = _MAP_MARKS.get(status, ("0.6", "", "black"))
            seen.add(status)
            if bars:
                ax.axvspan(i - 0.3, i + 0.3, facecolor=face, hatch=hatch, edgecolor="0.5", lw=0)
            else:
                ax.fill_between([xe[i], xe[i + 1]], ye[j], ye[j + 1], facecolor=face, hatch=hatch, edgecolor="0.5",
                                lw=0)
        if bars:
            ax.axhline(0, color="0.3", lw=0.6)
            ax.set_xticks(range(len(x.levels)), [x.tag(v).split(" = ", 1)[1] for v in x.levels])
            ax.set_xlim(-0.6, len(x.levels) - 0.4)
            ax.margins(y=0.2)
            ax.set_title(" · ".join(t for t in ((law.tag(lv) if law is not None else ""), hf.tag(hv)) if t),
                         fontsize=8)
            if r == len(rows) - 1:
                ax.set_xlabel(x.title, fontsize=8)
            if k == 0:
                ax.set_ylabel("signed min margin [mrad]", fontsize=8)
            ax.grid(True, axis="y", lw=0.3, alpha=0.5)
            ax.tick_params(labelsize=7)
            continue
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
    fig.suptitle(title + f"\n{'height and ' if bars else ''}colour: min(min_margin_1, min_margin_2), blue inside the "
                 "tube, red outside", fontsize=9)
    return Plot(save(fig, folder, "robustness_map"), title, label, x.title,
                {x.name: "x axis", **({y.name: "map's vertical axis"} if y else {}),
                 **{f.name: "panels" for f in panels}}, pd.DataFrame(points))


# the analysis' spectral radius of every run that ran, completed or not (report() sets it)
PREDICTED_RHO = "__small_signal_rho"
# torque quality beside the largest amplitude held (the larger of the two joints')
TORQUE_QUALITY = ("torque_hf_rms", "torque_step_max", "torque_tv")


def _amplitude_axis(w: pd.DataFrame, factors: list[Factor]) -> tuple[Factor, Factor, dict[str, str]] | None:
    """The one axis that sweeps an amplitude: a numeric ``*.amplitude`` axis, or a categorical one
    (a table of components, a zip) whose values that vary are all amplitudes scaled together, which
    their order on every one of them shows. Returns (the axis, the numeric factor that orders its
    levels, {column: its short name} of the amplitudes a linked axis sets); None without one."""
    found: list[tuple[Factor, Factor, dict[str, str]]] = []
    for f in factors:
        if f.numeric and f.name.endswith(".amplitude"):
            found.append((f, f, {}))
            continue
        cols = f.source
        if f.numeric or not cols or not all(c.endswith(".amplitude") and c in w.columns for c in cols):
            continue
        values = w[cols].apply(pd.to_numeric, errors="coerce")
        rows = values.assign(level=w[f.key]).dropna().drop_duplicates()
        if not rows["level"].is_unique or len(rows) != len(f.levels):
            continue
        # scaled together: ordered by one amplitude, every other one rises with it
        rows = rows.sort_values(cols[0])
        if not all(rows[c].is_monotonic_increasing for c in cols):
            continue
        key = f"{f.key}__amplitude"
        w[key] = values[cols[0]].astype(float)
        order = Factor(key, f.name, f.title, True, rows[cols[0]].astype(float).tolist(), cols, short=f.short)
        found.append((f, order, {c: ".".join(c.split(".")[-2:]) for c in cols}))
    return found[0] if len(found) == 1 else None


def amplitude_held(w: pd.DataFrame, keys: list[Factor], y: Factor, linked: dict[str, str] | None = None) -> pd.DataFrame:
    """Per cell of the ``keys`` axes: the largest amplitude held (status ok at it and at every
    smaller one) and the first amplitude that is not held, with its status. ``linked``: the
    amplitudes an axis scales together (column: short name), each given its own columns."""
    rows = []
    linked = linked or {}
    for key, d in w.groupby([f.key for f in keys], sort=True):
        key = key if isinstance(key, tuple) else (key,)
        d = d.sort_values(y.key)
        held, first, why, quality = math.nan, math.nan, "", {}
        at_held: dict = {f"largest_held_{n}": math.nan for n in linked.values()}
        at_first: dict = {f"first_not_held_{n}": math.nan for n in linked.values()}
        for a, c in d.groupby(y.key, sort=True):
            if (c["status"] == "ok").all():
                held = a
                at_held = {f"largest_held_{n}": float(c[col].iloc[0]) for col, n in linked.items()}
                # how the torque looks at the largest amplitude held: a hold with 1 N.m of jitter is not a clean one
                quality = {m: float(c[[f"{m}_1", f"{m}_2"]].max(axis=1).max()) for m in TORQUE_QUALITY
                           if {f"{m}_1", f"{m}_2"} <= set(c.columns)}
                continue
            first, why = a, ", ".join(sorted(set(c["status"])))
            at_first = {f"first_not_held_{n}": float(c[col].iloc[0]) for col, n in linked.items()}
            break
        rho_col = PREDICTED_RHO if PREDICTED_RHO in d.columns else "small_signal_rho"
        rho = float(d[rho_col].max()) if rho_col in d.columns else math.nan
        amplitudes = {**at_held, **at_first} if linked else {"largest_amplitude_held": held, "first_not_held": first}
        rows.append({**{f.name: v for f, v in zip(keys, key, strict=True)}, **amplitudes,
                     "first_not_held_status": why,
                     **{f"{m}_at_held": quality.get(m, math.nan) for m in TORQUE_QUALITY}, "small_signal_rho": rho})
    return pd.DataFrame(rows)


def robustness(folder: Path, w: pd.DataFrame, factors: list[Factor]) -> tuple[list[Plot], list[tuple]]:
    """The map, when the campaign is a robustness map (sim.h and one or two numeric axes); and,
    when one axis sweeps an amplitude, the table of the largest amplitude held per cell of every
    other axis (also amplitude_held.csv), as (heading, text, table) for the page; nothing otherwise."""
    if not {"min_margin_1", "min_margin_2"} <= set(w.columns):
        return [], []
    found = _map_axes(factors)
    plots = [_map_figure(folder, w, *found)] if found is not None else []
    amplitude: tuple[Factor, Factor, dict[str, str]] | None = None
    if found is not None and found[2] is not None and found[2].name.endswith(".amplitude"):
        amplitude = found[2], found[2], {}
    else:
        amplitude = _amplitude_axis(w, factors)
    if amplitude is None:
        return plots, []
    axis, y, linked = amplitude
    # the law and h first, as the map's panels
    keys = sorted((f for f in factors if f is not axis), key=lambda f: f.name not in MAP_PANELS)
    held = amplitude_held(w, keys, y, linked)
    x = found[1] if found is not None else None
    if "controller.law" in held.columns and x is not None and x.name.endswith(".frequency"):
        law_f = next(f for f in factors if f.name == "controller.law")
        ref = _resolved_row(w, law_f, "proposed") if "proposed" in law_f.levels else None
        held["capacity_proposed"] = [
            float(capacity_torque(ref, r[x.name])) if ref is not None and r["controller.law"] == "proposed"
            else math.nan for _, r in held.iterrows()]
    with replacing(folder / "amplitude_held.csv") as tmp:
        held.to_csv(tmp, index=False)
    what = (f"the amplitudes {', '.join(linked.values())} scaled together (largest_held_* and first_not_held_*: "
            "each one's value there)" if linked else f"the largest {y.short}")
    return plots, [("Largest amplitude held",
                    (f"Per cell of the other axes ({', '.join(f.short or f.name for f in keys)}): {what} at which "
                     "the run, and every run at a smaller one, stays in the tube (status ok), and the first that does "
                     "not; over a frequency, capacity_proposed is the paper's law's predicted limit (the dashed line "
                     "of the map); torque_hf_rms_at_held, torque_step_max_at_held and torque_tv_at_held [N·m] the "
                     "torque's jitter, largest step and total variation there (the larger joint's), small_signal_rho "
                     "the analysis' spectral radius (the largest of the cell's runs, diverged ones too: it is "
                     "computed before each run). Also in amplitude_held.csv."),
                    held)]
