"""``crtube optimal``: the least-effort control that keeps a scenario's tube (crtube.controller.optimal)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import click

from .errors import BAD_INPUT, reported_errors, writable_file
from .scenario_args import TableChoice, resolve, scenario_source


def _json_safe(v):
    """JSON has no NaN: a value that is not finite is null."""
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_json_safe(x) for x in v]
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _holds():
    from crtube.controller.transcription import HOLDS
    return HOLDS


@click.command("optimal")
@scenario_source()
@click.option("--h", "h", type=float, help="Control period of the optimum [s] (default sim.h; 1e-3 for a 10 s run).")
@click.option("--substeps", type=int, help="RK4 steps per period (default: steps of at most 1 ms).")
@click.option("--margin", type=float, default=0.01, show_default=True,
              help="Fraction of the tube's width kept clear on each side.")
@click.option("--hold", type=TableChoice(_holds), default="sampled", show_default=True,
              help="sampled: torque held over each period; continuous: linear between nodes.")
@click.option("--duration", type=float, help="Shorten the horizon [s].")
@click.option("--timeout", type=float, help="Solver wall-time budget [s].")
@click.option("--compare", is_flag=True, help="Also run every built-in law on the scenario and print the table.")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), help="Write the optimal trajectory (Parquet).")
@click.option("--plot", type=click.Path(dir_okay=False, path_type=Path), help="Write the paper-style figure (PNG).")
@click.option("--json", "json_out", help="Write the cost, efforts and solver figures as JSON to this file, or -.")
def optimal_cmd(scenario_file, case, law_name, settings, h, substeps, margin, hold, duration, timeout, compare, out,
                plot, json_out):
    """The least-effort control inside the tube (crtube.controller.optimal.optimal) of a scenario FILE
    or --case: min ∫uᵀu dt. Exit 0 solved, 1 infeasible or not solved, 2 bad input."""
    with reported_errors():
        try:
            from crtube.controller import optimal as opt
            from crtube.controller.transcription import casadi
            casadi()
        except ImportError as exc:
            click.echo(f"crtube: error: {exc}", err=True)
            sys.exit(BAD_INPUT)
        for option, target in (("--out", out), ("--plot", plot),
                               ("--json", None if json_out in (None, "-") else Path(json_out))):
            writable_file(option, target)
        sc = resolve(scenario_file, case, law_name, settings)
        result = opt.optimal(sc, h=h, substeps=substeps, margin=margin, hold=hold, duration=duration, timeout=timeout)
        if out and result.success:
            result.to_parquet(out)
        if plot and result.success:
            result.plot(plot)
        m, s = result.metrics(), result.solver
        summary = {"status": str(result.status), "message": result.message, "int_u2": m.get("int_u2"),
                   "holding_int_u2": m.get("holding_int_u2"), "above_holding": m.get("above_holding"),
                   **{k: s.get(k) for k in ("return_status", "iterations", "wall_time", "cpu_time", "h", "substeps",
                                            "hold", "margin", "dynamics", "code")}}
        if result.success:
            click.echo(f"optimal ∫uᵀu = {m['int_u2']:.6g} N²m²s; holding ∫u_sᵀu_s = {m['holding_int_u2']:.6g}; "
                       f"above holding {m['above_holding']:+.6g}")
        click.echo(f"solver: {s.get('return_status')}, {s.get('iterations')} iterations, "
                   f"{s.get('wall_time', math.nan):.3g} s wall, {s.get('cpu_time', math.nan):.3g} s CPU "
                   f"(h = {s.get('h', math.nan):g} s, {s.get('substeps')} RK4 steps each, {s.get('hold')}, "
                   f"{s.get('dynamics')})")
        if compare and result.success:
            table = opt.compare(sc, result)
            summary["compare"] = table.drop(columns="message").to_dict(orient="records")
            click.echo(table.drop(columns="message").to_string(index=False, float_format=lambda v: f"{v:.6g}"))
        if json_out:
            text = json.dumps(_json_safe(summary), indent=2, default=str)
            click.echo(text) if json_out == "-" else Path(json_out).write_text(text + "\n")
        click.echo(f"crtube: {result.status}: {result.message}", err=True)
        sys.exit(0 if result.success else 1)
