"""Cost of one control step: the compiled fast path against the plain fmpy master and against
the all-C loop, same process.

    python benchmarks/step_cost.py [--fmpy-duration 0.05] [--repeat 3]

Prints microseconds per control step for each path: the fast path (numba loop calling the
plant FMU's C functions) for the whole 10 s paper case 1 (1e6 steps at h = 1e-5 s) in both
plant interfaces, the plain fmpy master over a short run, and the all-C loop (crtube's C law,
controller/c, with the plant's C physics, fmu/c/robot.c, called directly: no FMI call, no
metrics, no record), which is the speed of light for the fast path. Then the ratios. Every path
is warmed up first, so compilation is not counted; with --repeat each figure is the fastest of
the runs. Each figure is wall time, with the process's CPU time in brackets: on a busy machine
the CPU time is what the step costs, the wall time what it costs there.
"""

import argparse
import ctypes
import hashlib
import tempfile
import time
from pathlib import Path

import numpy as np
from crtube.controller import fmu_native, paper_case, simulate
from crtube.controller.engine import Prepared
from crtube.controller.jit import cache_root
from crtube.fmu import build

HERE = Path(__file__).resolve().parent


def per_step(sc, method, duration):
    """(wall time, us per step, CPU us per step, result) of one run."""
    c0, t0 = time.process_time(), time.perf_counter()
    r = simulate(sc, method=method, duration=duration)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    steps = round(duration / sc.sim["h"])
    return wall, 1e6 * wall / steps, 1e6 * cpu / steps, r


def all_c_library() -> ctypes.CDLL:
    """benchmarks/all_c_loop.c with the controller's and the plant's C sources, compiled with
    the FMU's flags (cached by their checksum)."""
    sources = [HERE / "all_c_loop.c", *(fmu_native._source_path(n) for n in ("robot.c", *fmu_native.LAW_SOURCES))]
    layout = fmu_native.layout_header()
    key = hashlib.sha256(b"".join(p.read_bytes() for p in sources) + layout.encode()
                         + repr(build.CFLAGS).encode()).hexdigest()[:16]
    lib = cache_root() / "benchmarks" / key / "all_c_loop.so"
    if not lib.is_file():
        lib.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            (Path(tmp) / fmu_native.LAYOUT_HEADER).write_text(layout)
            build.compile_library(build.find_compiler(), sources, [Path(tmp), fmu_native.C_DIR, build.C_DIR], lib)
    dll = ctypes.CDLL(str(lib))
    dll.crtube_all_c_loop.restype = ctypes.c_long
    P = ctypes.c_void_p
    dll.crtube_all_c_loop.argtypes = [P, P, P, ctypes.c_int, P, ctypes.c_double, ctypes.c_double, ctypes.c_long,
                                      ctypes.c_int, P, P, P]
    return dll


def all_c(dll, sc, duration):
    """The all-C loop over duration: (wall time, us per step, CPU us per step, final state)."""
    prep = Prepared(sc.with_overrides([f"sim.duration={duration!r}"]))
    from crtube.fmu import variables
    plant = np.array([float(prep.plant[v.name]) for v in variables.PLANT_PARAMETERS])
    x, mem, u = prep.x0.copy(), prep.memory(), np.zeros(2)
    arrays = [np.ascontiguousarray(a, dtype=float) for a in (prep.cp, prep.mp, plant, prep.ref.params)]
    c0, t0 = time.process_time(), time.perf_counter()
    done = dll.crtube_all_c_loop(*(a.ctypes.data for a in arrays[:3]), int(prep.ref.kind), arrays[3].ctypes.data,
                                 prep.h, float(prep.dist.u_max), prep.n_steps, prep.substeps, x.ctypes.data,
                                 mem.ctypes.data, u.ctypes.data)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    assert done == prep.n_steps, "the all-C loop's state stopped being finite"
    return wall, 1e6 * wall / prep.n_steps, 1e6 * cpu / prep.n_steps, x


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fmpy-duration", type=float, default=0.05)
    ap.add_argument("--repeat", type=int, default=1, help="runs of each path; the fastest counts")
    args = ap.parse_args()
    sc = paper_case(1)
    cs = sc.with_overrides(['sim.interface="CoSimulation"'])
    dll = all_c_library()
    simulate(sc, duration=0.01)  # compile the fast loop
    simulate(cs, duration=0.01)
    simulate(sc, method="fmpy", duration=0.001)
    all_c(dll, sc, 0.01)
    duration = sc.sim["duration"]
    fast = min((per_step(sc, "fast", duration) for _ in range(args.repeat)), key=lambda r: r[1])
    fast_cs = min((per_step(cs, "fast", duration) for _ in range(args.repeat)), key=lambda r: r[1])
    c_loop = min((all_c(dll, sc, duration) for _ in range(args.repeat)), key=lambda r: r[1])
    _, us_ref, cpu_ref, _ = per_step(sc, "fmpy", args.fmpy_duration)
    wall_fast, us_fast, cpu_fast, r = fast
    us_c, cpu_c = c_loop[1], c_loop[2]
    final = r.to_pandas()[["theta1", "theta2", "omega1", "omega2"]].to_numpy()[-1]
    print(f"fast path : {us_fast:8.3f} us/step [{cpu_fast:.3f}], {wall_fast:.3f} s for the 10 s case 1 ({r.status}), "
          "ModelExchange")
    print(f"fast path : {fast_cs[1]:8.3f} us/step [{fast_cs[2]:.3f}], {fast_cs[0]:.3f} s, CoSimulation")
    print(f"all-C loop: {us_c:8.3f} us/step [{cpu_c:.3f}], {c_loop[0]:.3f} s (final state "
          f"{np.abs(c_loop[3] - final).max():.1e} from the fast path's)")
    print(f"fmpy path : {us_ref:8.3f} us/step [{cpu_ref:.3f}] (over {args.fmpy_duration} s)")
    print(f"ratio     : fmpy / fast {us_ref / us_fast:.1f}x; fast / all-C {us_fast / us_c:.2f}x [{cpu_fast / cpu_c:.2f}] "
          f"(ModelExchange), {fast_cs[1] / us_c:.2f}x [{fast_cs[2] / cpu_c:.2f}] (CoSimulation)")

if __name__ == "__main__":
    main()
