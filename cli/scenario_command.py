"""``crtube scenario show``: a scenario with every field resolved, as TOML."""

from __future__ import annotations

import click

from .errors import reported_errors
from .scenario_args import resolve, scenario_source


@click.group("scenario")
def scenario() -> None:
    """Inspect scenarios (fields: docs/scenario.md)."""


@scenario.command("show")
@scenario_source()
def show_cmd(scenario_file, case, law_name, settings):
    """Print a scenario FILE or --case, with --controller and --set applied and every field
    resolved, as TOML that `crtube simulate FILE` reads back to the same scenario. Exit 2 on bad input."""
    from crtube.controller.scenario_doc import to_toml
    with reported_errors():
        click.echo(to_toml(resolve(scenario_file, case, law_name, settings)), nl=False)
