"""A co-simulation FMU as the controller (``controller.fmu``): which of its variables crtube's
controller signals are, checked against its model description before anything runs.

crtube's side of a controller is fixed: it writes the measured theta1, theta2, omega1, omega2
and, where the FMU has them, the reference yr1, yr2, dyr1, dyr2, ddyr1, ddyr2; it reads the
torques tau1, tau2. ``controller.fmu_map`` names the FMU's variable for each signal; a signal
left out means the variable of the same name, and a reference signal the FMU lacks is then not
sent. The FMU's own parameters are ``controller.fmu_parameters``. The checks are fmu_file's,
shared with a plant FMU; the calls the loop makes of it are controller/controller_fmu.py's.
"""

from __future__ import annotations

from dataclasses import dataclass

from .fmu_file import FMUFile, describe, fmi_interface, map_signals, parameter_values, resolve_path

FIELD = "controller.fmu"
MAP_FIELD = "controller.fmu_map"
MEASURED = ("theta1", "theta2", "omega1", "omega2")       # written every step
REFERENCE = ("yr1", "yr2", "dyr1", "dyr2", "ddyr1", "ddyr2")  # written every step when the FMU has them
INPUTS = (*MEASURED, *REFERENCE)                           # the loop's signal vector, in this order
OUTPUTS = ("tau1", "tau2")                                 # read every step
SIGNALS = (*INPUTS, *OUTPUTS)
INTERFACE = "CoSimulation"                                 # crtube steps the controller, it does not integrate it


@dataclass(frozen=True)
class ControllerFMU(FMUFile):
    """A controller FMU resolved against its model description: what the loops need of it."""
    vr: dict                                # signal -> value reference, for each signal the FMU has
    variables: dict                         # signal -> the FMU's variable name

    def input_signals(self) -> tuple[str, ...]:
        """The FMU inputs crtube writes each step, in the order of INPUTS."""
        return tuple(s for s in INPUTS if s in self.vr)


def resolve(path: str, base_dir: str | None, mapping: dict, parameters: dict) -> ControllerFMU:
    """Check an FMU for use as crtube's controller: refuses, naming the field, another FMI
    version, no CoSimulation interface, a mapped variable that is missing or of the wrong
    causality or type, and a parameter the FMU does not have or cannot take."""
    p = resolve_path(path, base_dir)
    md, checksum = describe(p, FIELD)
    name = p.name
    kind = fmi_interface(md, name, INTERFACE, FIELD, FIELD, "controllers")
    by_name = {v.name: v for v in md.modelVariables}
    vr, names = map_signals(by_name, mapping, SIGNALS, MAP_FIELD, name,
                            lambda signal: ("output",) if signal in OUTPUTS else ("input",),
                            tuple(s for s in SIGNALS if s not in REFERENCE))
    params = parameter_values(by_name, "controller.fmu_parameters", name, parameters)
    return ControllerFMU(str(p.resolve()), name, checksum, md.fmiVersion, md.guid, kind.modelIdentifier, INTERFACE,
                         params, vr, names)
