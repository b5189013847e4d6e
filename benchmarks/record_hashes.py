"""SHA-256 of the records of a fixed set of runs: every built-in law on the paper's three cases,
both FMI interfaces, the fmpy path, the continuous path, the robust law at 1 kHz with
disturbances, and the rod plant. A restructuring must leave every line of its output the same
on one install:

    python benchmarks/record_hashes.py > before.txt   # ... change ...
    python benchmarks/record_hashes.py | diff before.txt -

``--quick`` shortens every run to 0.5 s (a smoke check, not the full pin).
"""

from __future__ import annotations

import argparse
import hashlib

import numpy as np
from crtube.controller import paper_case, simulate
from crtube.controller.law import LAWS


def digest(result) -> str:
    df = result.to_pandas()
    h = hashlib.sha256()
    for name in df.columns:
        h.update(name.encode() + b"\0" + np.ascontiguousarray(df[name].to_numpy(dtype=np.float64)).tobytes())
    h.update(result.status.encode())
    # wall_time is the one metric that measures the machine, not the run
    h.update(repr(sorted((k, v) for k, v in result.metrics().items() if k != "wall_time")).encode())
    return h.hexdigest()[:16]


def cases(quick: bool):
    for case in (1, 2, 3):
        for law in LAWS:
            yield f"case{case} {law}", paper_case(case), [f"controller.law={law!r}"]
    yield "case1 proposed CS", paper_case(1), ["sim.interface='CoSimulation'"]
    yield "case2 robust h=1e-3 CS", paper_case(2), ["controller.law='robust'", "sim.h=1e-3",
                                                     "sim.interface='CoSimulation'"]
    disturbed = ["controller.law='robust'", "sim.h=1e-3", "disturbances.theta_noise=1e-4",
                 "disturbances.omega_noise=0.1", "disturbances.delay_steps=0",
                 "disturbances.sines=[[1, 0.5, 1.2, 0.0]]", "mismatch.m=1.2", "plant.mounting=1"]
    yield "case1 robust disturbed", paper_case(1), disturbed
    yield "case1 proposed rod N=2", paper_case(1), ["plant.model='rod'", "plant.segments=2", "sim.duration=0.2"]
    yield "case1 proposed fmpy", paper_case(1), ["sim.method='fmpy'", "sim.h=1e-4", "sim.duration=0.3"]
    yield "case1 proposed continuous", paper_case(1), ["sim.method='continuous'", "sim.duration=0.5"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="0.5 s runs")
    args = parser.parse_args()
    for label, sc, sets in cases(args.quick):
        if args.quick:
            sets = [*sets, "sim.duration=0.5"]
        r = simulate(sc.with_overrides(sets))
        print(f"{label:32s} {r.status:14s} {digest(r)}", flush=True)


if __name__ == "__main__":
    main()
