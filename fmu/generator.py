"""The one FMU generator: a variable table (a :class:`ModelSpec`) becomes the C header, the
modelDescription.xml (FMI 2.0 and 3.0) and the GUID of every FMU crtube builds: the two-DoF
plant (:mod:`variables`), the discretised rod (:mod:`rod_variables`) and the controller
(controller/fmu_native.py, its parameters from the scenario's field table). Another FMU (an
actuator or sensor stage) is another table, not another writer.

Value references are the reals from 0 in table order, then the integers, then the booleans, so
appending a variable of a type moves none of that type's. Standard library only: setup.py loads
this file (through build.py) before crtube is installed.
"""

from __future__ import annotations

import re
import uuid
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

try:  # a package module at run time, a loose file when setup.py loads build.py before installation
    from .checksum import named_sha256
except ImportError:
    from checksum import named_sha256  # type: ignore[no-redef]

HERE = Path(__file__).resolve().parent

# Kinds steer what the C glue allows (fmu_core.c's mode masks) and how the XML declares a variable.
INDEPENDENT, STATE, DERIVATIVE, INPUT, OUTPUT, PARAMETER, TUNABLE = (
    "independent", "state", "derivative", "input", "output", "parameter", "tunable")
KIND_C = {INDEPENDENT: "KIND_INDEPENDENT", STATE: "KIND_STATE", DERIVATIVE: "KIND_DERIVATIVE",
          INPUT: "KIND_INPUT", OUTPUT: "KIND_OUTPUT", PARAMETER: "KIND_PARAMETER", TUNABLE: "KIND_TUNABLE"}
CAUSALITY = {INDEPENDENT: "independent", STATE: "output", DERIVATIVE: "local", INPUT: "input", OUTPUT: "output",
             PARAMETER: "parameter", TUNABLE: "parameter"}
REAL, INTEGER, BOOLEAN = "Real", "Integer", "Boolean"
FMI3_TYPE = {REAL: "Float64", INTEGER: "Int32", BOOLEAN: "Boolean"}
C_TYPE = {REAL: ("REAL", "double"), INTEGER: ("INTEGER", "int"), BOOLEAN: ("BOOLEAN", "int")}


@dataclass(frozen=True)
class Variable:
    name: str
    kind: str
    unit: str | None  # None for integers, booleans and text-like values, which FMI gives no unit
    description: str
    start: float | None = None
    nominal: float | None = None
    derivative_of: str | None = None
    depends_on: tuple[str, ...] | None = None  # for outputs and derivatives; None = all knowns
    integer: bool = False
    min: float | None = None
    max: float | None = None
    # FMI's min and max are inclusive; an exclusive bound (l1 > 0) is checked but not declared.
    min_exclusive: bool = False
    max_exclusive: bool = False
    boolean: bool = False

    @property
    def type(self) -> str:
        return BOOLEAN if self.boolean else INTEGER if self.integer else REAL

    @property
    def c_name(self) -> str:
        return self.name.replace("der(", "der_").replace(")", "")

    @property
    def bounded(self) -> bool:
        return self.min is not None or self.max is not None

    @property
    def bounds_problem(self) -> str:
        """What a value outside the bounds is told, e.g. "must be > 0"; the C checks print the same."""
        parts = []
        if self.min is not None:
            parts.append(f"{'>' if self.min_exclusive else '>='} {self.min:.16g}")
        if self.max is not None:
            parts.append(f"{'<' if self.max_exclusive else '<='} {self.max:.16g}")
        if self.integer and len(parts) == 2 and not (self.min_exclusive or self.max_exclusive):
            return f"must be a whole number from {self.min:.16g} to {self.max:.16g}"
        return ("must be a whole number " if self.integer else "must be ") + " and ".join(parts)

    def inside(self, x: float) -> bool:
        """Whether a finite value satisfies the bounds (and is whole, for an integer)."""
        if self.integer and x != int(x):
            return False
        if self.min is not None and not (x > self.min if self.min_exclusive else x >= self.min):
            return False
        return self.max is None or (x < self.max if self.max_exclusive else x <= self.max)

    def value_text(self, x) -> str:
        """A value as the model description writes it."""
        if self.boolean:
            return "true" if x else "false"
        x = 0 if x is None else x
        return str(int(x)) if self.integer else repr(float(x))


@dataclass(frozen=True)
class ModelSpec:
    """What one FMU is generated from: its variable table, its C sources, its names."""
    identifier: str  # modelIdentifier: the binary's and the FMU file's name
    model_name: str
    description: str
    variables: tuple[Variable, ...]
    units: dict[str, dict[str, int]]  # unit name -> SI base-unit exponents (FMI <BaseUnit>)
    c_common: tuple[str, ...]  # the C sources beside the FMI glue
    c_headers: tuple[str, ...]
    guid_key: str
    table: str  # where the table comes from, for the generated header's first line
    states: tuple[str, ...] = ()  # in the order of fmi2GetContinuousStates
    defines: tuple[tuple[str, int], ...] = ()  # structural constants for the C side
    interfaces: tuple[str, ...] = ("ModelExchange", "CoSimulation")
    discard: str = "DoStep returning Discard when the state stops being finite"
    c_prefix: str = "CRT"
    header: str = "crtube_variables.h"
    c_includes: tuple[str, ...] = ()  # headers the generated one includes (the controller's law layout)
    c_extra: str = ""  # model-specific C tables, after the generic ones

    @property
    def ordered(self) -> tuple[Variable, ...]:
        """The variables in value-reference order: the reals, the integers, the booleans, each in table order."""
        return tuple(v for t in (REAL, INTEGER, BOOLEAN) for v in self.variables if v.type == t)

    def of_type(self, t: str) -> tuple[Variable, ...]:
        return tuple(v for v in self.variables if v.type == t)

    @property
    def fmu_name(self) -> str:
        return self.identifier + ".fmu"

    def value_references(self) -> dict[str, int]:
        return {v.name: i for i, v in enumerate(self.ordered)}

    def by_name(self, name: str) -> Variable:
        return next(v for v in self.variables if v.name == name)


def source_checksum(spec: ModelSpec, files: list[Path], generated: dict[str, str] | None = None) -> str:
    """SHA-256 over what an FMU's binary is made of: ``files`` (its C sources and the Python that
    compiles them), the generated header without its GUID, other ``generated`` files (name ->
    text) and the table itself."""
    texts = {spec.header: c_header(spec, ""), **(generated or {}), "spec": repr(spec)}
    return named_sha256([*((path.name, path.read_bytes()) for path in [*files, Path(__file__)]),
                         *((name, text.encode()) for name, text in texts.items())])


def guid(spec: ModelSpec, checksum: str) -> str:
    """The GUID (FMI 2.0) and instantiation token (FMI 3.0), from the source checksum: it changes
    exactly when the binary's sources do."""
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"crtube:{spec.guid_key}:{checksum}")) + "}"


def version() -> str:
    init = HERE / "__init__.py"  # read, not imported: setup.py runs this before crtube is installed
    found = re.search(r'^__version__ = "([^"]+)"', init.read_text(), re.MULTILINE)
    if found is None:
        raise RuntimeError(f"crtube: no __version__ in {init}")
    return found.group(1)


# ---- the C header ------------------------------------------------------------------------------------

def _c_double(x: float) -> str:
    return repr(float(x))


def c_header(spec: ModelSpec, token: str) -> str:
    """The variable table for the C side: value references, kinds, names, start values, the
    states and the parameters' bounds, each array prefixed by the model's ``c_prefix``."""
    P = spec.c_prefix
    vrs = spec.value_references()
    ordered = spec.ordered
    by_type = {t: spec.of_type(t) for t in (REAL, INTEGER, BOOLEAN)}
    first = {t: sum(len(by_type[u]) for u in (REAL, INTEGER, BOOLEAN)[:i]) for i, t in enumerate(by_type)}
    guard = spec.header.upper().replace(".", "_")
    lines = [f"/* Generated by crtube/fmu/generator.py from {spec.table}. Do not edit. */",
             f"#ifndef {guard}", f"#define {guard}", "", "#include <float.h>", "",
             *(f'#include "{h}"' for h in spec.c_includes), *([""] if spec.c_includes else []),
             f'#define {P}_GUID "{token}"',
             f"#define {P}_N_VARIABLES {len(ordered)}",
             f"#define {P}_N_REAL {len(by_type[REAL])}",
             f"#define {P}_N_INTEGER {len(by_type[INTEGER])}",
             f"#define {P}_INTEGER_VR0 {first[INTEGER]}",
             f"#define {P}_N_BOOLEAN {len(by_type[BOOLEAN])}",
             f"#define {P}_BOOLEAN_VR0 {first[BOOLEAN]}",
             f"#define {P}_N_STATES {len(spec.states)}",
             *(f"#define {name} {value}" for name, value in spec.defines), "",
             "enum { " + ", ".join(f"{k} = {i}" for i, k in enumerate(KIND_C.values())) + " };", "",
             *(f"#define VR_{v.c_name} {vrs[v.name]}" for v in ordered), "",
             f"static const unsigned char {P}_KIND[{P}_N_VARIABLES] = {{" + ", ".join(KIND_C[v.kind] for v in ordered)
             + "};",
             f"static const char *const {P}_NAME[{P}_N_VARIABLES] = {{" + ", ".join(f'"{v.name}"' for v in ordered)
             + "};"]
    for t, table in by_type.items():
        if not table:  # C has no empty arrays
            continue
        upper, ctype = C_TYPE[t]
        start = (_c_double(v.start or 0.0) if t == REAL else str(int(v.start or 0)) for v in table)
        lines += [f"static const {ctype} {P}_{upper}_START[{P}_N_{upper}] = {{" + ", ".join(start) + "};",
                  f"static const unsigned char {P}_{upper}_KIND[{P}_N_{upper}] = {{"
                  + ", ".join(KIND_C[v.kind] for v in table) + "};",
                  f"static const char *const {P}_{upper}_NAME[{P}_N_{upper}] = {{"
                  + ", ".join(f'"{v.name}"' for v in table) + "};"]
    if spec.states:
        derivative = {v.derivative_of: v.name for v in spec.variables if v.derivative_of}
        lines += [f"static const double {P}_STATE_NOMINAL[{P}_N_STATES] = {{"
                  + ", ".join(_c_double(spec.by_name(s).nominal or 1.0) for s in spec.states) + "};",
                  f"static const unsigned {P}_STATE_VR[{P}_N_STATES] = {{"
                  + ", ".join(str(vrs[s]) for s in spec.states) + "};",
                  f"static const unsigned {P}_DERIVATIVE_VR[{P}_N_STATES] = {{"
                  + ", ".join(str(vrs[derivative[s]]) for s in spec.states) + "};"]
    bounded = [v for v in ordered if v.bounded]
    bound_type = P.capitalize() + "Bound"

    def bound(v: Variable) -> str:
        # An absent bound is the largest double, inclusive: every finite value satisfies it.
        lo = "-DBL_MAX" if v.min is None else _c_double(v.min)
        hi = "DBL_MAX" if v.max is None else _c_double(v.max)
        return (f'    {{VR_{v.c_name}, {lo}, {hi}, {int(v.min_exclusive)}, {int(v.max_exclusive)}, '
                f'"{v.bounds_problem}"}},')

    lines += ["", "/* Bounds of the parameters; the text is what a value outside them is told. */",
              "typedef struct {", "    unsigned vr;", "    double min, max;",
              "    unsigned char min_exclusive, max_exclusive;", "    const char *problem;", f"}} {bound_type};",
              f"#define {P}_N_BOUNDED {len(bounded)}",
              f"static const {bound_type} {P}_BOUNDS[{P}_N_BOUNDED] = {{", *map(bound, bounded), "};", ""]
    if spec.c_extra:
        lines.append(spec.c_extra)
    lines += ["#endif", ""]
    return "\n".join(lines)


# ---- modelDescription.xml ----------------------------------------------------------------------------

def unit_definitions(root: ET.Element, names, units: dict[str, dict[str, int]]) -> None:
    """<UnitDefinitions> of the units named, each with its SI base-unit exponents (none: dimensionless)."""
    el = ET.SubElement(root, "UnitDefinitions")
    for name in sorted(names):
        ET.SubElement(ET.SubElement(el, "Unit", {"name": name}), "BaseUnit", {k: str(e) for k, e in units[name].items()})


def log_categories(root: ET.Element, discard: str) -> None:
    """<LogCategories> of fmu_core.c, in its order; ``discard`` says when the model discards."""
    cats = ET.SubElement(root, "LogCategories")
    for name, text in (("logStatusError", "Calls that return an error, with the variable and value at fault"),
                       ("logStatusDiscard", discard), ("logCalls", "Every FMI function call (verbose)")):
        ET.SubElement(cats, "Category", {"name": name, "description": text})


def model_description(spec: ModelSpec, token: str, fmi_version: int, sources: tuple[str, ...],
                      experiment: dict[str, str], starts: dict | None = None) -> str:
    """modelDescription.xml for FMI 2.0 or 3.0: the same variables, each version's vocabulary.
    ``sources`` are the C files an FMI 2.0 importer compiles; ``starts`` replaces the table's
    start values (the controller FMU carries a scenario's)."""
    v3 = fmi_version == 3
    vrs = spec.value_references()
    ordered = spec.ordered
    # FMI 2.0 ModelStructure names variables by 1-based position, FMI 3.0 by value reference
    ref = {v.name: str(vrs[v.name] if v3 else i + 1) for i, v in enumerate(ordered)}
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0" if v3 else "2.0", "modelName": spec.model_name,
        ("instantiationToken" if v3 else "guid"): token, "description": spec.description,
        "author": "crtube developers", "version": version(), "license": "MIT",
        "generationTool": f"crtube {version()}", "variableNamingConvention": "structured",
        **({} if v3 else {"numberOfEventIndicators": "0"})})
    state_ = "FMUState" if v3 else "FMUstate"
    common = {"modelIdentifier": spec.identifier, f"canGetAndSet{state_}": "true", f"canSerialize{state_}": "true",
              "canBeInstantiatedOnlyOncePerProcess": "false",
              ("providesDirectionalDerivatives" if v3 else "providesDirectionalDerivative"): "false"}
    if v3:
        extras = {"ModelExchange": {"needsCompletedIntegratorStep": "false"},
                  "CoSimulation": {"canHandleVariableCommunicationStepSize": "true", "hasEventMode": "false",
                                   "maxOutputDerivativeOrder": "0", "providesIntermediateUpdate": "false",
                                   "canReturnEarlyAfterIntermediateUpdate": "false"}}
    else:
        common["canNotUseMemoryManagementFunctions"] = "false"
        extras = {"ModelExchange": {"completedIntegratorStepNotNeeded": "true"},
                  "CoSimulation": {"canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "false",
                                   "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false"}}
    for tag in spec.interfaces:
        el = ET.SubElement(root, tag, {**common, **extras[tag]})
        if not v3:  # FMI 3.0 lists sources in sources/buildDescription.xml instead
            files = ET.SubElement(el, "SourceFiles")
            for f in sources:
                ET.SubElement(files, "File", {"name": f})
    unit_definitions(root, {v.unit for v in spec.variables if v.unit}, spec.units)
    log_categories(root, spec.discard)
    ET.SubElement(root, "DefaultExperiment", experiment)
    mv = ET.SubElement(root, "ModelVariables")
    for v in ordered:
        attrs = {"name": v.name, "valueReference": str(vrs[v.name]), "description": v.description,
                 "causality": CAUSALITY[v.kind]}
        attrs["variability"] = {PARAMETER: "fixed", TUNABLE: "tunable"}.get(
            v.kind, "discrete" if v.boolean else "continuous")
        if v.kind in (STATE, PARAMETER, TUNABLE):
            attrs["initial"] = "exact"
        t = {}
        if v.kind in (STATE, INPUT, PARAMETER, TUNABLE):
            t["start"] = v.value_text(v.start if starts is None else starts[v.name])
        if v.unit:
            t["unit"] = v.unit
        if v.nominal is not None:
            t["nominal"] = repr(float(v.nominal))
        if v.derivative_of:
            t["derivative"] = ref[v.derivative_of]
        for bound in ("min", "max"):  # FMI's bounds are inclusive: an exclusive one is only checked
            value = getattr(v, bound)
            if value is not None and not getattr(v, bound + "_exclusive"):
                t[bound] = str(int(value)) if v.integer else repr(float(value))
        if v3:  # one element per variable, typed by its tag
            ET.SubElement(mv, FMI3_TYPE[v.type], {**attrs, **t})
        else:
            ET.SubElement(ET.SubElement(mv, "ScalarVariable", attrs), v.type, t)
    ms = ET.SubElement(root, "ModelStructure")

    def unknowns(tag2: str, tag3: str, kinds: tuple[str, ...], with_deps: bool) -> None:
        selected = [v for v in ordered if v.kind in kinds]
        if not selected:  # FMI 2.0 wants no empty list
            return
        parent = ms if v3 else ET.SubElement(ms, tag2)
        for v in selected:
            attrs = {("valueReference" if v3 else "index"): ref[v.name]}
            if with_deps and v.depends_on is not None:
                attrs["dependencies"] = " ".join(ref[d] for d in v.depends_on)
            ET.SubElement(parent, tag3 if v3 else "Unknown", attrs)

    unknowns("Outputs", "Output", (STATE, OUTPUT), True)
    unknowns("Derivatives", "ContinuousStateDerivative", (DERIVATIVE,), True)
    # Initial unknowns also depend on parameters, so they keep FMI's default: all knowns.
    unknowns("InitialUnknowns", "InitialUnknown", (OUTPUT, DERIVATIVE), False)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
