"""The ``crtube`` command: a thin layer over the Python API (``crtube.fmu``, ...)."""

from .main import main

__all__ = ["main"]
