"""Measure the largest tip force each law holds in the tube (docs/robustness.md, "Tip forces").

    python docs/scripts/tip_force_limits.py

Case 1, a sine force on the tip at a physiological frequency (respiration 0.25 Hz, heartbeat
1.2 Hz), across the robot (x) or along it (z); the largest amplitude with status ok (no tube
violation, not diverged), bisected in log amplitude from 1e-4 N to 100 N. About 300 runs, two
to four minutes in one process.
"""

from __future__ import annotations

from crtube.controller import paper_case, simulate
from log_bisection import largest_held

LOW, HIGH = 1e-4, 100.0       # N: the bracket; a law that holds HIGH is reported as "> 100"
STEPS = 12                    # bisections: the bracket to within a factor 10**(6/2**12), 0.3 %
PRESETS = {"respiration": 0.25, "heartbeat": 1.2}  # Hz
DIRECTIONS = {"x": [1.0, 0.0], "z": [0.0, 1.0]}
CASES = (("proposed", 1e-4), ("robust", 1e-4), ("robust", 1e-3))


def holds(law: str, h: float, frequency: float, direction, amplitude: float) -> bool:
    c = "disturbances.components.tip"
    sc = paper_case(1).with_overrides([f'controller.law="{law}"', f"sim.h={h}", f'{c}.kind="tip_sine"',
                                       f"{c}.amplitude={amplitude!r}", f"{c}.frequency={frequency}",
                                       f"{c}.direction={direction}"])
    return simulate(sc).status == "ok"


def capacity(law: str, h: float, frequency: float, direction) -> str:
    if not holds(law, h, frequency, direction, LOW):
        return f"< {LOW:g}"
    if holds(law, h, frequency, direction, HIGH):
        return f"> {HIGH:g}"
    return f"{largest_held(lambda a: holds(law, h, frequency, direction, a), LOW, HIGH, STEPS):.3g}"


def main() -> None:
    print("| law | h [s] | " + " | ".join(f"{p} ({f} Hz), {d}" for p, f in PRESETS.items() for d in DIRECTIONS) + " |")
    print("|---|---|" + "---|" * (len(PRESETS) * len(DIRECTIONS)))
    for law, h in CASES:
        cells = [capacity(law, h, f, d) for f in PRESETS.values() for d in DIRECTIONS.values()]
        print(f"| {law} | {h:g} | " + " | ".join(f"{c} N" for c in cells) + " |", flush=True)


if __name__ == "__main__":
    main()
