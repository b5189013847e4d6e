"""Turning API exceptions into one-line messages with the documented exit codes."""

from __future__ import annotations

import contextlib
import sys

import click

BAD_INPUT, FAILED = 2, 1


@contextlib.contextmanager
def reported_errors():
    """ValueError -> exit 2 (bad input); build, availability and executor errors -> exit 1; no traceback."""
    from crtube.fmu import BuildError, FMUNotAvailable
    try:
        yield
    except ValueError as exc:
        click.echo(f"crtube: error: {exc}", err=True)
        sys.exit(BAD_INPUT)
    except (BuildError, FMUNotAvailable, RuntimeError) as exc:
        click.echo(str(exc) if str(exc).startswith("crtube:") else f"crtube: {exc}", err=True)
        sys.exit(FAILED)
