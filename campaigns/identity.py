"""What a result depends on, as checksums: the run id and the provenance stored beside it.

run_id = SHA-256 of the canonical resolved scenario (a user table's content, not its path),
the FMU's content checksum and crtube's code checksum. An edited install therefore never
resumes into runs of another build. The noise seed derives from the run id.
"""

from __future__ import annotations

import functools
import hashlib
import json
import platform
from importlib import metadata
from pathlib import Path

from crtube.controller import plant

import crtube
from crtube.checksum import code_checksum

__all__ = ["code_checksum", "fmu_checksum", "noise_seed", "run_id", "scenario_key", "versions"]


def _canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)


def scenario_key(scenario) -> dict:
    """The scenario as it identifies a run: a table reference by its file's SHA-256."""
    d = scenario.to_dict()
    ref = dict(d["reference"])
    if ref.get("kind") == "table":
        base = scenario.base_dir
        p = Path(ref["path"]) if base is None else Path(base) / ref["path"]
        ref["path"] = Path(ref["path"]).name
        ref["sha256"] = hashlib.sha256(p.read_bytes()).hexdigest()
    d["reference"] = ref
    d.pop("name", None)
    return d


def fmu_checksum() -> str:
    """The built-in plant FMU's content checksum."""
    return plant.builtin_checksum()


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
