"""A plant FMU of the user's (``plant.fmu``): which of its variables crtube's signals are,
checked against its model description before anything runs.

crtube's side of a plant is fixed: it measures theta1, theta2, omega1, omega2, drives tau1, tau2,
and, where the FMU has them, the disturbance inputs d1, d2 and the tip force F_tip_x, F_tip_z
(the tip position x_tip, z_tip is read when mapped). ``plant.map`` names the FMU's variable for
each signal; a signal left out means the variable of the same name, and an optional one the FMU
lacks is then absent: d1, d2 join the torque crtube sends, a tip force is refused.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from crtube.fmu.variables import FORCES, STATES

MEASURED = STATES                              # read every step
DRIVEN = ("tau1", "tau2")                      # written every step
DISTURBANCES = FORCES[2:]                      # d1, d2, F_tip_x, F_tip_z: written when mapped
TIP = ("x_tip", "z_tip")                       # read when mapped
SIGNALS = (*MEASURED, *DRIVEN, *DISTURBANCES, *TIP)
REQUIRED = (*MEASURED, *DRIVEN)
REAL_TYPES = ("Real", "Float64")               # FMI 2.0, FMI 3.0
PARAMETER_TYPES = {"Real": float, "Float64": float, "Integer": int, "Int32": int, "Boolean": bool}
READABLE = ("output", "local", "parameter", "calculatedParameter")


@dataclass(frozen=True)
class FMUFile:
    """Which FMU a run uses, as plant or controller: what identifies and loads it."""
    path: str                               # absolute
    name: str                               # the file's name, as messages and run ids show it
    checksum: str
    fmi_version: str                        # "2.0" or "3.0"
    guid: str                               # FMI 2.0 guid / FMI 3.0 instantiationToken
    model_identifier: str                   # of the interface in use


@dataclass(frozen=True)
class PlantFMU(FMUFile):
    """A user's plant FMU resolved against its model description: what the loops need of it."""
    interface: str
    n_states: int
    completed_step_needed: bool             # ME: call fmi2CompletedIntegratorStep after each step
    vr: dict                                # signal -> value reference, for each mapped signal
    variables: dict                         # signal -> the FMU's variable name
    parameters: tuple                       # (value reference, type name, value), in the order given
    settable_initial: bool                  # theta, omega have start values crtube may set

    def has(self, signal: str) -> bool:
        return signal in self.vr

    def input_signals(self) -> tuple[str, ...]:
        """The FMU inputs crtube writes each step, in the order of crtube's input vector."""
        return tuple(s for s in (*DRIVEN, *DISTURBANCES) if s in self.vr)


def resolve_path(path: str, base_dir: str | None) -> Path:
    p = Path(path).expanduser()
    return p if p.is_absolute() or base_dir is None else Path(base_dir) / p


@functools.cache
def _read(path: str, mtime_ns: int, size: int):
    """(model description, content checksum) of an FMU file, once per version of the file."""
    import fmpy

    from .plant import fmu_checksum
    return fmpy.read_model_description(path, validate=False), fmu_checksum(path)


def describe(path: Path, field: str = "plant.fmu"):
    """The model description and checksum of the FMU at ``path``, or ValueError naming ``field``."""
    try:
        st = os.stat(path)
    except OSError as exc:
        raise ValueError(f"{field}: {path}: {exc.strerror or exc}") from None
    try:
        return _read(str(path.resolve()), st.st_mtime_ns, st.st_size)
    except Exception as exc:  # noqa: BLE001 - fmpy raises plain Exceptions for a bad archive or XML
        raise ValueError(f"{field}: {path.name} is not a readable FMU ({str(exc).splitlines()[0]})") from None


def fmi_interface(md, name: str, interface: str, field: str, interface_field: str, role: str):
    """The model description's ``interface`` ("ModelExchange" or "CoSimulation") of an FMI 2.0 or
    3.0 FMU, or ValueError naming ``field`` (another FMI version) or ``interface_field`` (no such
    interface); ``role`` says what crtube runs ("plants")."""
    if md.fmiVersion not in ("2.0", "3.0"):
        raise ValueError(f"{field}: {name} is FMI {md.fmiVersion}; crtube runs FMI 2.0 and 3.0 {role}")
    kind = md.modelExchange if interface == "ModelExchange" else md.coSimulation
    if kind is None:
        have = [i for i, k in (("ModelExchange", md.modelExchange), ("CoSimulation", md.coSimulation)) if k]
        raise ValueError(f"{interface_field}: {name} has no {interface} interface (it has {', '.join(have) or 'none'})")
    return kind


def real_variable(by_name: dict, where: str, name: str, var_name, wanted: tuple[str, ...]):
    """The FMU's variable ``var_name`` for the signal at ``where`` (plant.map.theta1): a real of
    one of the causalities ``wanted``, or None when it has no such variable; ValueError naming
    ``where`` for a variable of another type or causality."""
    if not isinstance(var_name, str):
        raise ValueError(f"{where}: expected the name of a variable of {name}, got {var_name!r}")
    v = by_name.get(var_name)
    if v is None:
        return None
    if v.type not in REAL_TYPES:
        raise ValueError(f"{where}: {var_name!r} of {name} is {v.type}, not a real")
    if v.causality not in wanted:
        raise ValueError(f"{where}: {var_name!r} of {name} has causality {v.causality}, "
                         f"expected {' or '.join(wanted)}")
    return v


def parameter_values(by_name: dict, where: str, name: str, parameters: dict) -> tuple:
    """The FMU's own parameters ``parameters`` (name -> value) as (value reference, type name,
    value), in the order given; ValueError naming ``where``.KEY for one the FMU does not have or
    cannot take."""
    params = []
    for key, value in parameters.items():
        v = by_name.get(key)
        field = f"{where}.{key}"
        if v is None:
            raise ValueError(f"{field}: {name} has no variable {key!r}")
        if v.causality not in ("parameter", "input") or v.variability == "constant":
            raise ValueError(f"{field}: {key!r} of {name} has causality {v.causality}, variability {v.variability}; "
                             "expected a parameter")
        kind_of = PARAMETER_TYPES.get(v.type)
        if kind_of is None:
            raise ValueError(f"{field}: {key!r} of {name} is {v.type}; crtube sets reals, integers and booleans")
        if kind_of is bool and not isinstance(value, bool) or kind_of is not bool and (
                isinstance(value, bool) or not isinstance(value, int | float)):
            raise ValueError(f"{field}: {value!r} is not a {v.type} value")
        if kind_of is int and value != int(value) or isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"{field}: {value!r} is not a finite {v.type} value")
        params.append((v.valueReference, v.type, kind_of(value)))
    return tuple(params)


def map_signals(by_name: dict, mapping: dict, signals: tuple[str, ...], field: str, name: str,
                causalities: Callable[[str], tuple[str, ...]], required: tuple[str, ...]) -> tuple[dict, dict]:
    """(signal -> value reference, signal -> variable name) of the FMU ``name``: each signal's
    variable is the one ``mapping`` names or the one of its own name; refuses, naming
    ``field``.signal, an unknown signal, a variable of the wrong type or causality, a required or
    explicitly mapped one that is missing."""
    unknown = sorted(set(mapping) - set(signals))
    if unknown:
        raise ValueError(f"{field}.{unknown[0]}: unknown signal (known: {', '.join(signals)})")
    vr, names = {}, {}
    for signal in signals:
        var_name = mapping.get(signal, signal)
        v = real_variable(by_name, f"{field}.{signal}", name, var_name, causalities(signal))
        if v is None:
            if signal in required or signal in mapping:
                raise ValueError(f"{field}.{signal}: {name} has no variable {var_name!r}")
            continue
        vr[signal], names[signal] = v.valueReference, var_name
    return vr, names


def resolve(path: str, base_dir: str | None, mapping: dict, parameters: dict, interface: str) -> PlantFMU:
    """Check a user's plant FMU for use as crtube's plant: refuses, naming the field, a missing
    interface, event indicators, a mapped variable that is missing or of the wrong causality or
    type, and a parameter the FMU does not have or cannot take."""
    p = resolve_path(path, base_dir)
    md, checksum = describe(p)
    name = p.name
    kind = fmi_interface(md, name, interface, "plant.fmu", "sim.interface", "plants")
    if interface == "ModelExchange" and (md.numberOfEventIndicators or 0) > 0:
        raise ValueError(f"plant.fmu: {name} declares {md.numberOfEventIndicators} event indicators; crtube's "
                         "masters do not handle state events yet (use its CoSimulation interface)")
    by_name = {v.name: v for v in md.modelVariables}
    vr, names = map_signals(by_name, mapping, SIGNALS, "plant.map", name,
                            lambda signal: ("input",) if signal in DRIVEN + DISTURBANCES else READABLE, REQUIRED)
    for pair in (("d1", "d2"), ("F_tip_x", "F_tip_z")):
        if (pair[0] in vr) != (pair[1] in vr):
            present, missing = pair if pair[0] in vr else pair[::-1]
            raise ValueError(f"plant.map.{missing}: {name} has {names[present]!r} for {present} but nothing for "
                             f"{missing}; map both or neither")
    params = parameter_values(by_name, "plant.parameters", name, parameters)
    settable = all(by_name[names[s]].start is not None and by_name[names[s]].variability != "constant"
                   for s in MEASURED)
    return PlantFMU(str(p.resolve()), name, checksum, md.fmiVersion, md.guid, kind.modelIdentifier, interface,
                    len(md.derivatives) if interface == "ModelExchange" else 0,
                    # fmpy reads FMI 2.0's completedIntegratorStepNotNeeded into needsCompletedIntegratorStep too
                    interface == "ModelExchange" and getattr(kind, "needsCompletedIntegratorStep", True),
                    vr, names, params, settable)


@dataclass(frozen=True)
class Check:
    """``check``'s answer: per interface the resolved plant, or why it cannot serve."""
    path: str
    fmi_version: str
    by_interface: dict          # "ModelExchange" / "CoSimulation" -> PlantFMU or the refusal (str)

    @property
    def usable(self) -> bool:
        return any(isinstance(v, PlantFMU) for v in self.by_interface.values())

    def lines(self) -> list[str]:
        """What ``crtube fmu check`` prints."""
        out = [f"{self.path}: FMI {self.fmi_version}"]
        for interface, r in self.by_interface.items():
            if not isinstance(r, PlantFMU):
                out.append(f"{interface}: no — {r}")
                continue
            states = f", {r.n_states} continuous states" if interface == "ModelExchange" else ""
            out.append(f"{interface}: yes{states}, on the fast and fmpy paths")
            for signal in SIGNALS:
                if r.has(signal):
                    out.append(f"  {signal:<8} -> {r.variables[signal]} (vr {r.vr[signal]})")
                else:
                    out.append(f"  {signal:<8} -> absent" + (" (the disturbance torque joins tau)" if signal in (
                        "d1", "d2") else " (tip forces are refused)" if signal.startswith("F_tip") else ""))
            if not r.settable_initial:
                out.append("  initial.* cannot be set (theta, omega have no start values): runs must start where "
                           "the FMU does")
        return out


def check(path: str | Path, mapping: dict | None = None, parameters: dict | None = None) -> Check:
    """Whether the FMU at ``path`` can serve as crtube's plant, per interface, and what the
    mapping resolves to. Raises ValueError only when the file is not a readable FMU."""
    p = Path(path)
    md, _ = describe(p)
    answers: dict = {}
    for interface in ("ModelExchange", "CoSimulation"):
        try:
            answers[interface] = resolve(str(p), None, mapping or {}, parameters or {}, interface)
        except ValueError as exc:
            answers[interface] = str(exc)
    return Check(str(p), md.fmiVersion, answers)
