"""What a result depends on, as checksums: the run id and the provenance stored beside it.

run_id = SHA-256 of the canonical resolved scenario (a user table's content, not its path),
the FMU's content checksum and crtube's code checksum. An edited install therefore never
resumes into runs of another build. The noise seed derives from the run id.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import json
import platform
import zipfile
from importlib import metadata
from pathlib import Path

import crtube
from crtube.fmu import loader


def _canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)


def scenario_key(scenario) -> dict:
    """The scenario as it identifies a run: a table reference by its file's SHA-256."""
    d = scenario.to_dict()
    ref = dict(d["reference"])
    base = ref.pop("_base_dir", None)
    if ref.get("kind") == "table":
        p = Path(ref["path"]) if base is None else Path(base) / ref["path"]
        ref["path"] = Path(ref["path"]).name
        ref["sha256"] = hashlib.sha256(p.read_bytes()).hexdigest()
    d["reference"] = ref
    d.pop("name", None)
    return d


@functools.cache
def fmu_checksum() -> str:
    """SHA-256 over the FMU's entries (binary, modelDescription, sources), not the zip's bytes."""
    h = hashlib.sha256()
    with zipfile.ZipFile(loader.fmu_path()) as zf:
        for name in sorted(zf.namelist()):
            h.update(name.encode() + b"\0" + zf.read(name) + b"\0")
    return h.hexdigest()


@functools.cache
def code_checksum() -> str:
    """SHA-256 over crtube's installed Python and C sources."""
    # an editable install maps the subpackages from elsewhere: follow each one
    dirs = [Path(importlib.import_module(name).__file__).resolve().parent
            for name in ("crtube", "crtube.fmu", "crtube.controller", "crtube.campaigns", "crtube.cli")]
    h = hashlib.sha256()
    seen = set()
    for d in dirs:
        for p in sorted(d.rglob("*")):
            if p.suffix in (".py", ".c", ".h") and p not in seen and "__pycache__" not in p.parts:
                seen.add(p)
                h.update(p.relative_to(d).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def run_id(scenario) -> str:
    payload = _canonical({"scenario": scenario_key(scenario), "fmu": fmu_checksum(), "code": code_checksum()})
    return hashlib.sha256(payload.encode()).hexdigest()[:20]


def noise_seed(rid: str) -> int:
    return int(rid[:15], 16)


@functools.cache
def versions() -> dict:
    def v(name):
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return None
    return {"crtube": crtube.__version__, "fmpy": v("fmpy"), "numpy": v("numpy"), "numba": v("numba"),
            "scipy": v("scipy"), "pandas": v("pandas"), "pyarrow": v("pyarrow"), "python": platform.python_version(),
            "platform": platform.platform()}
