"""``crtube simulate``: one closed-loop run of a paper case or a scenario file."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import click

from . import scenario_args
from .errors import reported_errors, writable_file


def _json_safe(m: dict) -> dict:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else
                (v.item() if hasattr(v, "item") else v)) for k, v in m.items()}


@click.command("simulate")
@click.argument("scenario_file", required=False, type=click.Path(dir_okay=False, path_type=Path))
@click.option("--case", type=click.Choice(["paper1", "paper2", "paper3"]), help="One of the paper's cases.")
@scenario_args.overrides
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), help="Write the time series (Parquet).")
@click.option("--metrics", "metrics_out", help="Write the metrics as JSON to this file, or - for stdout.")
@click.option("--plot", type=click.Path(dir_okay=False, path_type=Path), help="Write the paper-style figure (PNG).")
@click.option("--method", type=click.Choice(["fast", "fmpy", "continuous"]),
              help="fast (default): compiled sampled loop; fmpy: the same through fmpy's API; continuous: one ODE.")
@click.option("--strict", is_flag=True, help="Exit 1 on a tube violation too.")
def simulate_cmd(scenario_file, case, law_name, settings, out, metrics_out, plot, method, strict):
    """Run one closed loop. Exit 0 completed (a tube violation is a result), 1 diverged or failed, 2 bad input."""
    from crtube.controller import Scenario, paper_case, simulate
    with reported_errors():
        if bool(scenario_file) == bool(case):
            raise ValueError("give either a scenario file or --case")
        sc = Scenario.load(scenario_file) if scenario_file else paper_case(int(case[-1]))
        for option, target in (("--out", out), ("--plot", plot),
                               ("--metrics", None if metrics_out in (None, "-") else Path(metrics_out))):
            writable_file(option, target)  # before the run, not after it
        sc = scenario_args.apply(sc, law_name, settings)
        for line in sc.warnings():
            click.echo(f"crtube: warning: {line}", err=True)
        result = simulate(sc, method=method)
        if out:
            result.to_parquet(out)
        if plot:
            result.plot(plot)
        m = json.dumps(_json_safe(result.metrics()), indent=2, sort_keys=True)
        if metrics_out == "-":
            click.echo(m)
        elif metrics_out:
            Path(metrics_out).write_text(m + "\n")
        click.echo(f"crtube: {result.status}: {result.message}", err=True)
        sys.exit(0 if result.status.completed and not (strict and result.status == "tube_violated") else 1)
