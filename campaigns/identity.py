"""What a result depends on, as checksums: the run id and the provenance stored beside it.

run_id = SHA-256 of the canonical resolved scenario (a user table's, plant FMU's or controller
FMU's content, not its path), the built-in FMU's content checksum and crtube's code checksum (which
covers the rod plant's sources, so planning never builds it), and for a plug-in law
its identity (package, package version, the law's declared version). An edited install therefore never
resumes into runs of another build. The noise is not in it: a run draws from its scenario's sim.seed.

``inputs`` are the user's files a run reads (plant FMU, controller FMU, reference table) by
content: the run id is made from them when the campaign is planned, and the worker hashes them
again around the run, so a file edited in between is caught before its numbers are journaled
under an id they do not belong to.
"""

from __future__ import annotations

import functools
import json
import platform
from importlib import metadata
from pathlib import Path

from crtube.controller import fmu_session, plugins
from crtube.fmu import __version__
from crtube.fmu.checksum import code_checksum, file_sha256, sha256
from crtube.fmu.fmu_file import fmu_checksum as fmu_file_checksum
from crtube.fmu.fmu_file import resolve_path
from crtube.fmu.provenance import git_state

__all__ = ["build", "code_checksum", "fmu_checksum", "git_state", "input_paths", "inputs", "law_identity",
           "run_id", "scenario_id", "scenario_key", "versions"]

# the fields of a scenario that name a file the run reads, and the key of its checksum in scenario_key
INPUT_FIELDS = ("plant.fmu", "controller.fmu", "reference.path")


def input_paths(scenario) -> dict[str, Path]:
    """field -> path of each user file the scenario's run reads (crtube's own plants are its code)."""
    if isinstance(scenario, dict):
        return {}
    base = scenario.base_dir
    found = {}
    if scenario.plant.get("fmu") and scenario.plant.get("model", "cc") != "rod":
        found["plant.fmu"] = resolve_path(scenario.plant["fmu"], base)
    if scenario.controller.get("fmu"):
        found["controller.fmu"] = resolve_path(scenario.controller["fmu"], base)
    if scenario.reference.get("kind") == "table":
        path = scenario.reference["path"]
        found["reference.path"] = Path(path) if base is None else Path(base) / path
    return found


def inputs(scenario, memo: dict | None = None) -> dict[str, str]:
    """field -> SHA-256 of the content of each file ``input_paths`` names, read now (an FMU by
    its entries, as fmu_file.fmu_checksum; a table by its bytes); a file that cannot be read is
    "unreadable: <why>". ``memo`` (path -> digest) shares the reads of one planning."""
    memo = {} if memo is None else memo
    out = {}
    for name, path in input_paths(scenario).items():
        key = (name, str(path))
        if key not in memo:
            try:
                memo[key] = file_sha256(path) if name == "reference.path" else fmu_file_checksum(path)
            except Exception as exc:  # noqa: BLE001 -- zipfile raises more than OSError; the run says why
                memo[key] = f"unreadable: {getattr(exc, 'strerror', None) or exc}"
        out[name] = memo[key]
    return out


def _canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)


def scenario_key(scenario, checksums: dict[str, str] | None = None) -> dict:
    """The scenario as it identifies a run: each file it reads by its name and content
    (``checksums``, what ``inputs`` gives; read now if None). A campaign cell whose scenario was
    refused is identified by its tables as given (a dict)."""
    if isinstance(scenario, dict):
        return {"refused": True, **scenario}
    checksums = inputs(scenario) if checksums is None else checksums
    d = scenario.to_dict()
    ref = dict(d["reference"])
    if ref.get("kind") == "table":
        ref["path"] = Path(ref["path"]).name
        ref["sha256"] = checksums["reference.path"]
    d["reference"] = ref
    for section in ("plant", "controller"):
        if f"{section}.fmu" in checksums:  # a user's FMU by content, not by path
            d[section] = {**d[section], "fmu": Path(d[section]["fmu"]).name,
                          "fmu_sha256": checksums[f"{section}.fmu"]}
    d.pop("name", None)
    return d


def fmu_checksum() -> str:
    """The built-in plant FMU's content checksum."""
    return fmu_session.builtin_checksum()


def scenario_id(scenario, checksums: dict[str, str] | None = None) -> str:
    """The scenario alone, whatever build runs it: what two builds' runs of one campaign share."""
    return sha256(_canonical(scenario_key(scenario, checksums)))[:20]


def law_identity(scenario) -> dict | None:
    """A plug-in law's identity (plugins.Registered.identity) for a scenario that names one, else
    None (a built-in law is part of crtube's code checksum; a refused cell's tables name none)."""
    return None if isinstance(scenario, dict) else plugins.identity(scenario)


def build(scenarios=()) -> dict:
    """What a run's numbers depend on besides its scenario, and where the code came from: with
    the plug-in laws that ``scenarios`` name, by name."""
    laws = {i["law"]: i for i in map(law_identity, scenarios) if i is not None}
    return {"crtube_version": __version__, "fmu_checksum": fmu_checksum(), "code_checksum": code_checksum(),
            **git_state(), "plugin_laws": dict(sorted(laws.items()))}


def run_id(scenario, checksums: dict[str, str] | None = None) -> str:
    ident = {"scenario": scenario_key(scenario, checksums), "fmu": fmu_checksum(), "code": code_checksum()}
    law = law_identity(scenario)
    if law is not None:
        ident["law"] = law
    payload = _canonical(ident)
    return sha256(payload)[:20]


@functools.cache
def versions() -> dict:
    def v(name):
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return None
    return {"crtube": __version__, "fmpy": v("fmpy"), "numpy": v("numpy"), "numba": v("numba"),
            "scipy": v("scipy"), "pandas": v("pandas"), "pyarrow": v("pyarrow"), "python": platform.python_version(),
            "platform": platform.platform()}
