"""The plant session: each FMU binary loaded once per process, its function table, one instance
per thread and interface, and the initialisation every path shares.

Libraries are keyed by the FMU's content checksum, so another plant FMU can sit beside the
built-in one. A library is never unloaded: compiled loops hold its function addresses.
"""

from __future__ import annotations

import atexit
import ctypes
import functools
import hashlib
import threading
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from crtube.fmu import loader
from crtube.fmu.variables import FORCES, STATES

FMI_OK = 0

_vp, _size, _double, _int = ctypes.c_void_p, ctypes.c_size_t, ctypes.c_double, ctypes.c_int
# The FMI 2.0 calls the compiled loops make; the fmpy path's callbacks use the same prototypes,
# so numba compiles (and caches) one loop for both.
PROTOTYPES = {
    "set_real": ctypes.CFUNCTYPE(_int, _vp, _vp, _size, _vp),
    "get_real": ctypes.CFUNCTYPE(_int, _vp, _vp, _size, _vp),
    "set_states": ctypes.CFUNCTYPE(_int, _vp, _vp, _size),
    "get_derivatives": ctypes.CFUNCTYPE(_int, _vp, _vp, _size),
    "do_step": ctypes.CFUNCTYPE(_int, _vp, _double, _double, _int),
    "set_time": ctypes.CFUNCTYPE(_int, _vp, _double),
}
_FMI2_NAMES = {"set_real": "fmi2SetReal", "get_real": "fmi2GetReal", "set_states": "fmi2SetContinuousStates",
               "get_derivatives": "fmi2GetDerivatives", "do_step": "fmi2DoStep", "set_time": "fmi2SetTime"}


# The loop's clock (for a run's time budget): libc's clock_gettime(clockid, timespec*); the loop
# (engine.seconds) names the clock.
_clock_gettime = ctypes.CFUNCTYPE(_int, _int, _vp)(("clock_gettime", ctypes.CDLL(None)))


class FunctionTable(NamedTuple):
    """The external calls of a compiled loop, as ctypes function pointers (numba takes them as
    arguments, so one compiled loop serves any binary): the plant's FMI calls and a clock."""
    set_real: Any
    get_real: Any
    set_states: Any
    get_derivatives: Any
    do_step: Any
    set_time: Any
    clock_gettime: Any


@dataclass(frozen=True)
class PlantLibrary:
    checksum: str
    cdll: ctypes.CDLL
    functions: FunctionTable


def fmu_checksum(path: str | Path) -> str:
    """SHA-256 over an FMU's entries (binary, modelDescription, sources), not the zip's bytes."""
    h = hashlib.sha256()
    with zipfile.ZipFile(path) as zf:
        for name in sorted(zf.namelist()):
            h.update(name.encode() + b"\0" + zf.read(name) + b"\0")
    return h.hexdigest()


_LIBRARIES: dict[str, PlantLibrary] = {}
_LOCK = threading.Lock()


@functools.cache
def builtin_checksum() -> str:
    return fmu_checksum(loader.fmu_path())


def library() -> PlantLibrary:
    """The built-in plant's binary, loaded once for the life of the process."""
    key = builtin_checksum()
    with _LOCK:
        lib = _LIBRARIES.get(key)
        if lib is None:
            cdll = ctypes.CDLL(str(next((loader.unzip_dir() / "binaries").glob("*/ContinuumRobot.*"))))
            functions = FunctionTable(**{k: PROTOTYPES[k]((_FMI2_NAMES[k], cdll)) for k in PROTOTYPES},
                                      clock_gettime=_clock_gettime)
            lib = _LIBRARIES[key] = PlantLibrary(key, cdll, functions)
    return lib


class _Instances(threading.local):
    def __init__(self) -> None:
        self.by_interface: dict[str, Any] = {}


_PER_THREAD = _Instances()
_ALL: list = []  # every instance of every thread, freed at exit


@atexit.register
def _free_all() -> None:
    with _LOCK:
        while _ALL:
            _ALL.pop().freeInstance()


def start(interface: str, plant: dict, x0, co_simulation_step: float):
    """This thread's fmpy instance of ``interface``, reset, initialised with the plant
    parameters and the initial state, and ready to step (ME: continuous-time mode).

    An instance is reused between runs of one thread: a fresh fmpy instance loads the library
    and resolves its functions again, which costs milliseconds per run."""
    fmu = _PER_THREAD.by_interface.get(interface)
    if fmu is None:
        fmu = loader.instantiate(interface, instance_name="crtube-plant")
        _PER_THREAD.by_interface[interface] = fmu
        with _LOCK:
            _ALL.append(fmu)
    else:
        fmu.reset()
    vr = loader.value_references()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    loader.set_values(fmu, plant)
    fmu.setReal([vr[n] for n in STATES], [float(v) for v in x0])
    if interface == "CoSimulation":
        fmu.setReal([vr["max_step"]], [co_simulation_step])
    fmu.exitInitializationMode()
    if interface == "ModelExchange":
        fmu.enterContinuousTimeMode()
    return fmu


def fmpy_functions(fmu) -> FunctionTable:
    """The same calls made through fmpy's Python API (the reference path): each is a ctypes
    callback with the FMI prototype, returning Error where fmpy raises."""
    from fmpy.fmi1 import FMICallException

    P = ctypes.POINTER(ctypes.c_double)

    def guarded(call):
        def wrapper(*args):
            try:
                call(*args)
            except FMICallException as exc:
                return int(exc.status)  # Discard stays Discard: the fast path tells them apart too
            return FMI_OK
        return wrapper

    def set_real(_c, vr, n, values):
        fmu.setReal(list((ctypes.c_uint * n).from_address(vr)), list((ctypes.c_double * n).from_address(values)))

    def get_real(_c, vr, n, values):
        (ctypes.c_double * n).from_address(values)[:] = fmu.getReal(list((ctypes.c_uint * n).from_address(vr)))

    def set_states(_c, x, n):
        fmu.setContinuousStates(ctypes.cast(x, P), n)

    def get_derivatives(_c, dx, n):
        fmu.getDerivatives(ctypes.cast(dx, P), n)

    def do_step(_c, t, h, no_prior):
        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h,
                   noSetFMUStatePriorToCurrentPoint=bool(no_prior))

    def set_time(_c, t):
        fmu.setTime(t)

    calls = {"set_real": set_real, "get_real": get_real, "set_states": set_states,
             "get_derivatives": get_derivatives, "do_step": do_step, "set_time": set_time}
    return FunctionTable(**{k: PROTOTYPES[k](guarded(f)) for k, f in calls.items()}, clock_gettime=_clock_gettime)


def input_references():
    """Value references of the inputs (tau1, tau2, d1, d2, F_tip_x, F_tip_z) and states, as the loops take them."""
    vr = loader.value_references()
    return (np.array([vr[n] for n in FORCES], dtype=np.uint32), np.array([vr[n] for n in STATES], dtype=np.uint32))
