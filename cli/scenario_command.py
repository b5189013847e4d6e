"""``crtube scenario show``: a scenario with every field resolved, as TOML."""

from __future__ import annotations

from pathlib import Path

import click

from . import scenario_args
from .errors import reported_errors


@click.group("scenario")
def scenario() -> None:
    """Inspect scenarios (fields: docs/scenario.md)."""


@scenario.command("show")
@click.argument("scenario_file", required=False, type=click.Path(dir_okay=False, path_type=Path))
@click.option("--case", type=click.Choice(["paper1", "paper2", "paper3"]), help="One of the paper's cases.")
@scenario_args.overrides
def show_cmd(scenario_file, case, law_name, settings):
    """Print a scenario file or paper case, with --controller and --set applied and every field
    resolved, as TOML that `crtube simulate FILE` reads back to the same scenario. Exit 2 on bad input."""
    from crtube.controller import Scenario, paper_case
    from crtube.controller.scenario_doc import to_toml
    with reported_errors():
        if bool(scenario_file) == bool(case):
            raise ValueError("give either a scenario file or --case")
        sc = Scenario.load(scenario_file) if scenario_file else paper_case(int(case[-1]))
        click.echo(to_toml(scenario_args.apply(sc, law_name, settings)), nl=False)
