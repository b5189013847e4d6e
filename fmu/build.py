"""Build the plant FMUs from the project's C sources.

A plant is a :class:`ModelSpec`: its variable table and C sources. ``PLANT`` is the two-DoF
ContinuumRobot.fmu (table :mod:`variables`); :func:`rod_spec` the discretised rod with N
segments per section (table :mod:`rod_variables`). For either, one generator writes
``crtube_variables.h`` and ``modelDescription.xml`` from the table, compiles the physics and
the FMI glue with the system C compiler against the FMI headers that ship with the installed
fmpy package, and zips the result with its sources. Imported by ``setup.py`` at install time
(so it depends on the standard library and fmpy only) and by ``crtube fmu build``.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path

try:  # a package module at run time, a loose file when setup.py loads it before installation
    from . import rod_variables as R
    from . import variables as V
    from .atomic_write import replacing
    from .checksum import named_sha256
except ImportError:
    import rod_variables as R  # type: ignore[no-redef]
    import variables as V  # type: ignore[no-redef]
    from atomic_write import replacing  # type: ignore[no-redef]
    from checksum import named_sha256  # type: ignore[no-redef]

HERE = Path(__file__).resolve().parent
C_DIR = HERE / "c"
C_COMMON = ("robot.c", "robot_plant.c", "fmu_core.c", "plant_instance.c")
C_GLUE = {2: "fmi2_glue.c", 3: "fmi3_glue.c"}
C_HEADERS = ("robot.h", "plant_physics.h", "fmu_core.h", "instance.h", "fp_contract.h")
FMI_VERSIONS = tuple(C_GLUE)


@dataclass(frozen=True)
class ModelSpec:
    """What one plant FMU is generated from: its variable table, its C sources, its names."""
    identifier: str  # modelIdentifier: the binary's and the FMU file's name
    model_name: str
    description: str
    variables: tuple[V.Variable, ...]
    states: tuple[str, ...]  # in the order of fmi2GetContinuousStates
    units: dict[str, dict[str, int]]
    c_common: tuple[str, ...]  # beside the FMI glue
    c_headers: tuple[str, ...]
    tables: tuple[str, ...]  # the Python files beside this one that the table comes from
    guid_key: str
    defines: tuple[tuple[str, int], ...] = ()  # structural constants for the C side

    @property
    def reals(self) -> tuple[V.Variable, ...]:
        return tuple(v for v in self.variables if not v.integer)

    @property
    def integers(self) -> tuple[V.Variable, ...]:
        return tuple(v for v in self.variables if v.integer)

    @property
    def fmu_name(self) -> str:
        return self.identifier + ".fmu"

    def value_references(self) -> dict[str, int]:
        """The reals from 0 in table order, then the integers (unique across types)."""
        return {v.name: i for i, v in enumerate(self.reals + self.integers)}

    def by_name(self, name: str) -> V.Variable:
        return next(v for v in self.variables if v.name == name)


PLANT = ModelSpec(V.MODEL_NAME, V.MODEL_NAME, "Planar two-section cable-driven continuum robot (constant curvature), crtube",
                  V.VARIABLES, V.STATES, V.UNITS, C_COMMON, C_HEADERS, ("variables.py",), V.MODEL_NAME,
                  (("CRT_WORK_SIZE", 1),))  # robot.c needs no scratch memory


def rod_spec(segments: int) -> ModelSpec:
    """The discretised-rod plant with ``segments`` rigid segments per section (docs/rod-plant.md)."""
    return ModelSpec(f"ContinuumRobot_rod{segments}", R.MODEL_NAME,
                     f"Planar two-section cable-driven continuum robot, backbone as a discretised rod of N = {segments} "
                     "segments per section, crtube",
                     R.variables(segments), R.states(segments), R.UNITS,
                     ("rod.c", "rod_plant.c", "fmu_core.c", "plant_instance.c"),
                     ("rod.h", "plant_physics.h", "fmu_core.h", "instance.h", "fp_contract.h"),
                     ("variables.py", "rod_variables.py"),
                     f"{R.MODEL_NAME}:{segments}",
                     (("ROD_SEGMENTS", segments), ("CRT_WORK_SIZE", R.work_size(segments))))


def c_sources(fmi_version: int, spec: ModelSpec = PLANT) -> tuple[str, ...]:
    return spec.c_common + (C_GLUE[fmi_version],)

GENERATED_HEADER = "crtube_variables.h"
FMU_NAME = PLANT.fmu_name
# No fused multiply-add, so results do not depend on the compiler: also in buildDescription.xml for
# importers that compile sources/, as clang's -ffp-contract=fast overrides the sources' pragma.
FP_FLAGS = "-ffp-contract=off"
CFLAGS = ("-std=c99", "-O3", "-fno-math-errno", "-fPIC", "-shared", FP_FLAGS, "-fvisibility=hidden",
          "-Wall", "-Wextra", "-Werror=implicit-function-declaration")

_KIND_C = {V.INDEPENDENT: "KIND_INDEPENDENT", V.STATE: "KIND_STATE", V.DERIVATIVE: "KIND_DERIVATIVE",
           V.INPUT: "KIND_INPUT", V.OUTPUT: "KIND_OUTPUT", V.PARAMETER: "KIND_PARAMETER",
           V.TUNABLE: "KIND_TUNABLE"}


class BuildError(RuntimeError):
    """A build failure with a one-line message meant for the user."""


def source_checksum(spec: ModelSpec = PLANT) -> str:
    """SHA-256 over everything the FMU is generated from: C sources, the variable table, this file."""
    return named_sha256((path.name, path.read_bytes())
                        for path in ([C_DIR / f for f in spec.c_common + tuple(C_GLUE.values()) + spec.c_headers]
                                     + [HERE / f for f in spec.tables] + [Path(__file__)]))


def model_guid(checksum: str | None = None, spec: ModelSpec = PLANT) -> str:
    """The FMU's GUID, derived from the source checksum: it changes exactly when the sources do."""
    name = f"crtube:{spec.guid_key}:" + (checksum or source_checksum(spec))
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, name)) + "}"


def _version() -> str:
    init = HERE / "__init__.py"  # read, not imported: setup.py runs this before crtube is installed
    found = re.search(r'^__version__ = "([^"]+)"', init.read_text(), re.MULTILINE)
    if found is None:
        raise BuildError(f"crtube: no __version__ in {init}")
    return found.group(1)


def _c_double(x: float) -> str:
    return repr(float(x))


def _c_bound(v: V.Variable) -> str:
    # An absent bound is the largest double, inclusive: every finite value satisfies it.
    lo = "-DBL_MAX" if v.min is None else _c_double(v.min)
    hi = "DBL_MAX" if v.max is None else _c_double(v.max)
    return (f'    {{VR_{v.c_name}, {lo}, {hi}, {int(v.min_exclusive)}, {int(v.max_exclusive)}, '
            f'"{v.bounds_problem}"}},')


def generate_header(guid: str, spec: ModelSpec = PLANT) -> str:
    vrs = spec.value_references()
    reals, ints = spec.reals, spec.integers
    bounded = [v for v in spec.variables if v.min is not None or v.max is not None]
    derivative = {v.derivative_of: v.name for v in spec.variables if v.derivative_of}
    lines = [
        f"/* Generated by crtube/fmu/build.py from crtube/fmu/{spec.tables[-1]}. Do not edit. */",
        "#ifndef CRTUBE_VARIABLES_H", "#define CRTUBE_VARIABLES_H", "", "#include <float.h>", "",
        f'#define CRT_GUID "{guid}"',
        f"#define CRT_N_REAL {len(reals)}",
        f"#define CRT_N_INTEGER {len(ints)}",
        f"#define CRT_INTEGER_VR0 {vrs[ints[0].name]}",
        f"#define CRT_N_STATES {len(spec.states)}",
        *(f"#define {name} {value}" for name, value in spec.defines), "",
        "enum { " + ", ".join(f"{k} = {i}" for i, k in enumerate(_KIND_C.values())) + " };", "",
    ]
    lines += [f"#define VR_{v.c_name} {vrs[v.name]}" for v in spec.variables]
    lines += ["", "static const double CRT_REAL_START[CRT_N_REAL] = {"
              + ", ".join(_c_double(v.start or 0.0) for v in reals) + "};",
              "static const unsigned char CRT_REAL_KIND[CRT_N_REAL] = {"
              + ", ".join(_KIND_C[v.kind] for v in reals) + "};",
              "static const char *const CRT_REAL_NAME[CRT_N_REAL] = {"
              + ", ".join(f'"{v.name}"' for v in reals) + "};",
              "static const int CRT_INTEGER_START[CRT_N_INTEGER] = {"
              + ", ".join(str(int(v.start or 0)) for v in ints) + "};",
              "static const unsigned char CRT_INTEGER_KIND[CRT_N_INTEGER] = {"
              + ", ".join(_KIND_C[v.kind] for v in ints) + "};",
              "static const char *const CRT_INTEGER_NAME[CRT_N_INTEGER] = {"
              + ", ".join(f'"{v.name}"' for v in ints) + "};",
              "static const double CRT_STATE_NOMINAL[CRT_N_STATES] = {"
              + ", ".join(_c_double(spec.by_name(s).nominal or 1.0) for s in spec.states) + "};",
              "static const unsigned CRT_STATE_VR[CRT_N_STATES] = {"
              + ", ".join(str(vrs[s]) for s in spec.states) + "};",
              "static const unsigned CRT_DERIVATIVE_VR[CRT_N_STATES] = {"
              + ", ".join(str(vrs[derivative[s]]) for s in spec.states) + "};", "",
              "/* Bounds of the parameters; the text is what a value outside them is told. */",
              "typedef struct {", "    unsigned vr;", "    double min, max;",
              "    unsigned char min_exclusive, max_exclusive;", "    const char *problem;", "} CrtBound;",
              f"#define CRT_N_BOUNDED {len(bounded)}",
              "static const CrtBound CRT_BOUNDS[CRT_N_BOUNDED] = {", *map(_c_bound, bounded), "};",
              "", "#endif", ""]
    return "\n".join(lines)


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


def generate_model_description(guid: str, fmi_version: int = 2, spec: ModelSpec = PLANT) -> str:
    """modelDescription.xml for FMI 2.0 or 3.0: the same variables, each version's vocabulary."""
    v3 = fmi_version == 3
    vrs = spec.value_references()
    # FMI 2.0 ModelStructure names variables by 1-based position, FMI 3.0 by value reference
    ref = {v.name: str(vrs[v.name] if v3 else i + 1) for i, v in enumerate(spec.variables)}
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0" if v3 else "2.0", "modelName": spec.model_name,
        ("instantiationToken" if v3 else "guid"): guid, "description": spec.description,
        "author": "crtube developers", "version": _version(), "license": "MIT",
        "generationTool": f"crtube {_version()}", "variableNamingConvention": "structured",
        **({} if v3 else {"numberOfEventIndicators": "0"})})
    state_ = "FMUState" if v3 else "FMUstate"
    common = {"modelIdentifier": spec.identifier, f"canGetAndSet{state_}": "true", f"canSerialize{state_}": "true",
              "canBeInstantiatedOnlyOncePerProcess": "false",
              ("providesDirectionalDerivatives" if v3 else "providesDirectionalDerivative"): "false"}
    if v3:
        interfaces = (("ModelExchange", {"needsCompletedIntegratorStep": "false"}),
                      ("CoSimulation", {"canHandleVariableCommunicationStepSize": "true", "hasEventMode": "false",
                                        "maxOutputDerivativeOrder": "0", "providesIntermediateUpdate": "false",
                                        "canReturnEarlyAfterIntermediateUpdate": "false"}))
    else:
        common["canNotUseMemoryManagementFunctions"] = "false"
        interfaces = (("ModelExchange", {"completedIntegratorStepNotNeeded": "true"}),
                      ("CoSimulation", {"canHandleVariableCommunicationStepSize": "true",
                                        "canInterpolateInputs": "false", "maxOutputDerivativeOrder": "0",
                                        "canRunAsynchronuously": "false"}))
    for tag, extra in interfaces:
        el = ET.SubElement(root, tag, {**common, **extra})
        if not v3:  # FMI 3.0 lists sources in sources/buildDescription.xml instead
            files = ET.SubElement(el, "SourceFiles")
            for f in c_sources(2, spec):
                ET.SubElement(files, "File", {"name": f})
    unit_definitions(root, {v.unit for v in spec.variables if v.unit}, spec.units)
    log_categories(root, "DoStep returning Discard when the state stops being finite")
    ET.SubElement(root, "DefaultExperiment", {"startTime": "0.0", "stopTime": "1.0",
                                              "tolerance": "1e-08",
                                              "stepSize": repr(float(spec.by_name("max_step").start or 0.0))})
    mv = ET.SubElement(root, "ModelVariables")
    causality = {V.INDEPENDENT: "independent", V.STATE: "output", V.DERIVATIVE: "local", V.INPUT: "input",
                 V.OUTPUT: "output", V.PARAMETER: "parameter", V.TUNABLE: "parameter"}
    for v in spec.variables:
        attrs = {"name": v.name, "valueReference": str(vrs[v.name]), "description": v.description,
                 "causality": causality[v.kind]}
        attrs["variability"] = {V.PARAMETER: "fixed", V.TUNABLE: "tunable"}.get(v.kind, "continuous")
        if v.kind in (V.STATE, V.PARAMETER, V.TUNABLE):
            attrs["initial"] = "exact"
        t = {}
        if v.kind in (V.STATE, V.INPUT, V.PARAMETER, V.TUNABLE):
            t["start"] = str(int(v.start or 0)) if v.integer else repr(float(v.start or 0.0))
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
            ET.SubElement(mv, "Int32" if v.integer else "Float64", {**attrs, **t})
        else:
            ET.SubElement(ET.SubElement(mv, "ScalarVariable", attrs), "Integer" if v.integer else "Real", t)
    ms = ET.SubElement(root, "ModelStructure")

    def unknowns(tag2: str, tag3: str, selected, with_deps: bool) -> None:
        parent = ms if v3 else ET.SubElement(ms, tag2)
        for v in selected:
            attrs = {("valueReference" if v3 else "index"): ref[v.name]}
            if with_deps and v.depends_on is not None:
                attrs["dependencies"] = " ".join(ref[d] for d in v.depends_on)
            ET.SubElement(parent, tag3 if v3 else "Unknown", attrs)

    unknowns("Outputs", "Output", [v for v in spec.variables if v.kind in (V.STATE, V.OUTPUT)], True)
    unknowns("Derivatives", "ContinuousStateDerivative", [v for v in spec.variables if v.kind == V.DERIVATIVE],
             True)
    # Initial unknowns also depend on parameters, so they keep FMI's default: all knowns.
    unknowns("InitialUnknowns", "InitialUnknown",
             [v for v in spec.variables if v.kind in (V.OUTPUT, V.DERIVATIVE)], False)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def generate_build_description(fmi_version: int = 3, model_identifier: str = V.MODEL_NAME,
                               sources: tuple[str, ...] | None = None) -> str:
    """sources/buildDescription.xml: how another tool compiles sources/. Its schema is FMI 3.0's;
    an FMI 2.0 FMU may ship it beside <SourceFiles>, over which it then takes precedence. It is
    the one place for a compiler option (-ffp-contract=off, in GCC's and Clang's spelling).
    The plant's sources unless ``sources`` names others (the controller FMU's)."""
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    config = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": model_identifier})
    fileset = ET.SubElement(config, "SourceFileSet", {"language": "C99", "compilerOptions": FP_FLAGS})
    for f in sources or c_sources(fmi_version):
        ET.SubElement(fileset, "SourceFile", {"name": f})
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def find_compiler() -> list[str]:
    """$CC if set, else the first of cc, gcc, clang on PATH."""
    candidates = [shlex.split(os.environ["CC"])] if os.environ.get("CC", "").strip() else [["cc"], ["gcc"], ["clang"]]
    for cc in candidates:
        if shutil.which(cc[0]):
            return cc
    raise BuildError("crtube: no C compiler found (set CC)")


def fmi_header_dir() -> Path:
    import fmpy
    path = Path(fmpy.__file__).parent / "c-code"
    if not (path / "fmi2Functions.h").is_file():
        raise BuildError(f"crtube: fmpy at {path.parent} ships no FMI headers (c-code/fmi2Functions.h)")
    return path


def binary_dir(fmi_version: int = 2) -> tuple[str, str]:
    """Platform folder (FMI 2.0 'linux64', FMI 3.0 'x86_64-linux') and shared-library suffix
    of this machine, as fmpy names them."""
    import fmpy
    return (fmpy.platform if fmi_version == 2 else fmpy.platform_tuple), fmpy.sharedLibraryExtension


def write_zip(path: Path, files: dict[str, bytes]) -> None:
    """An FMU (or SSP) archive of ``files`` (name -> bytes), written atomically."""
    # Fixed timestamps and order: the same sources and compiler give the same archive.
    with replacing(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(files):
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, files[name])


def compile_library(cc: list[str], sources: list[Path], include_dirs: list[Path], lib: Path) -> None:
    """Compile C ``sources`` into the shared library ``lib`` with crtube's flags, against the FMI
    headers; a failure is a BuildError (the compiler's output goes to stderr)."""
    cmd = [*cc, *CFLAGS, *[f"-I{d}" for d in include_dirs], f"-I{fmi_header_dir()}", *map(str, sources),
           "-o", str(lib), "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    except OSError as exc:
        raise BuildError(f"crtube: cannot run the C compiler {cc[0]!r}: {exc.strerror} (set CC)") from None
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        raise BuildError(f"crtube: compiling the FMU failed ({' '.join(cmd)})")


def build_fmu(out_dir: str | os.PathLike, *, fmi_version: int = 2, cc: list[str] | None = None,
              spec: ModelSpec = PLANT) -> Path:
    """Compile a plant FMU (FMI 2.0 or 3.0; the two-DoF ContinuumRobot.fmu unless ``spec`` says
    another) into ``out_dir/<modelIdentifier>.fmu``; return its path."""
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(f"--fmi-version: {fmi_version!r} is not one of {', '.join(map(str, FMI_VERSIONS))}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cc = cc or find_compiler()
    guid = model_guid(source_checksum(spec), spec)
    header, xml = generate_header(guid, spec), generate_model_description(guid, fmi_version, spec)
    platform, suffix = binary_dir(fmi_version)
    sources = c_sources(fmi_version, spec)
    with tempfile.TemporaryDirectory(prefix="crtube-build-") as tmp_name:
        tmp = Path(tmp_name)
        (tmp / GENERATED_HEADER).write_text(header)
        lib = tmp / (spec.identifier + suffix)
        compile_library(cc, [C_DIR / f for f in sources], [tmp, C_DIR], lib)
        files = {"modelDescription.xml": xml.encode(), f"binaries/{platform}/{lib.name}": lib.read_bytes(),
                 f"sources/{GENERATED_HEADER}": header.encode()}
        for f in sources + spec.c_headers:
            files[f"sources/{f}"] = (C_DIR / f).read_bytes()
        files["sources/buildDescription.xml"] = generate_build_description(fmi_version, spec.identifier,
                                                                           sources).encode()
    fmu = out_dir / spec.fmu_name
    write_zip(fmu, files)
    return fmu


def main(argv: list[str] | None = None) -> int:
    """``python fmu/build.py OUT_DIR``: the entry point setup.py and a plain shell can both use."""
    out = (argv or sys.argv[1:] or ["."])[0]
    try:
        print(build_fmu(out))
    except BuildError as exc:
        print(exc, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
