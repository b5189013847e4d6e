"""The options every command that starts from a scenario shares: --controller and --set."""

from __future__ import annotations

import click

LAW_OPTION = click.option("--controller", "law_name", help="Control law (proposed, no_rl, const_mu, no_tube, "
                                                            "computed_torque_pd, pt_smc, robust, or a plug-in "
                                                            "law's registered name).")
SET_OPTION = click.option("--set", "settings", multiple=True, metavar="KEY=VALUE",
                          help="Override a field, e.g. controller.Tp=0.5.")


def overrides(f):
    """Decorate a command with --controller and --set."""
    return LAW_OPTION(SET_OPTION(f))


def apply(scenario, law_name: str | None, settings: tuple[str, ...]):
    """The scenario with --controller (a shorthand for --set controller.law=...) and --set applied."""
    if law_name:
        settings = (f'controller.law="{law_name}"', *settings)
    return scenario.with_overrides(list(settings)) if settings else scenario
