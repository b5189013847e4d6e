"""``crtube campaign report``: the summary, figures and HTML page of a campaign folder."""

from __future__ import annotations

from pathlib import Path

import click

from .campaign_commands import campaign
from .errors import reported_errors


@campaign.command("report")
@click.argument("out", type=click.Path(file_okay=False, path_type=Path))
@click.option("--metric", "metrics", multiple=True, help="Metric to summarise (repeatable; default: a standard set).")
@click.option("--overlay", multiple=True, help="run_id (or prefix) whose error to overlay in overlay.png (repeatable).")
def report_cmd(out, metrics, overlay):
    """Summary table grouped by the swept axes, and PNG figures in OUT/report/."""
    from crtube.campaigns import report
    with reported_errors():
        r = report.report(out, metrics=metrics or None, overlay=overlay)
        click.echo(r.table.to_string())
        for p in r.figures:
            click.echo(f"crtube: wrote {p}", err=True)
