"""crtube's code checksum: what every run id, and the compiled-code cache, is keyed by."""

from __future__ import annotations

import functools
import hashlib
import importlib.util
from pathlib import Path

SUBPACKAGES = ("crtube.fmu", "crtube.controller", "crtube.campaigns", "crtube.cli")
SOURCE_SUFFIXES = (".py", ".c", ".h")


def package_dirs() -> list[Path]:
    """Where each subpackage's files are (an editable install maps them from the checkout)."""
    dirs = []
    for name in SUBPACKAGES:
        spec = importlib.util.find_spec(name)
        if spec is None or not spec.submodule_search_locations:
            raise ImportError(f"crtube: {name} is not installed; reinstall with pip install .")
        dirs.append(Path(next(iter(spec.submodule_search_locations))).resolve())
    return dirs


@functools.cache
def code_checksum() -> str:
    """SHA-256 over crtube's installed Python and C sources, each named by its package
    (crtube.controller/law.py), so an editable install and a wheel of the same sources agree."""
    h = hashlib.sha256()
    for name, d in zip(SUBPACKAGES, package_dirs(), strict=True):
        for p in sorted(d.rglob("*")):
            if p.suffix in SOURCE_SUFFIXES and "__pycache__" not in p.parts:
                h.update(f"{name}/{p.relative_to(d).as_posix()}".encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()
