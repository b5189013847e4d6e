"""Entry point and error policy of the ``crtube`` command.

Exit codes: 0 success, 1 a run or build failed, 2 bad input (one line naming the field).
"""

from __future__ import annotations

import click

from . import report_command  # noqa: F401 -- registers `campaign report`
from .campaign_commands import campaign
from .fmu_commands import fmu
from .scenario_command import scenario
from .simulate_command import simulate_cmd


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="crtube", prog_name="crtube")
def cli() -> None:
    """Co-simulate a safe prescribed-time RL controller with a continuum-robot plant FMU."""


cli.add_command(fmu)
cli.add_command(simulate_cmd)
cli.add_command(campaign)
cli.add_command(scenario)


def main() -> None:
    cli(prog_name="crtube")
