"""``crtube analyze``: the small-signal stability of a scenario's sampled closed loop."""

from __future__ import annotations

import json

import click

from .errors import reported_errors
from .scenario_args import resolve, scenario_source


@click.command("analyze")
@scenario_source()
@click.option("--at", "at", type=float, default=None, metavar="SECONDS",
              help="Linearise about the reference at this time (at least max(Tp, Tc), the default).")
@click.option("--json", "as_json", is_flag=True, help="Print the analysis as JSON instead of text.")
def analyze_cmd(scenario_file, case, law_name, settings, at, as_json):
    """Linearise the sampled loop (crtube.controller.analyze) of a scenario FILE or --case about the
    tube's centre after Tp: spectral radius (worst over the frozen mu), dominant mode, delay
    margin and the error the scenario's sinusoidal disturbances make (docs/analysis.md). Exit 0,
    or 2 on bad input."""
    from crtube.controller import analyze
    with reported_errors():
        a = analyze(resolve(scenario_file, case, law_name, settings), at=at)
        click.echo(json.dumps(a.to_dict(), indent=2, sort_keys=True) if as_json else a.summary())
