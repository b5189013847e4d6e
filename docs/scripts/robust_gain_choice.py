"""Measure the table "Why k_ph = 300 rad/s²" of docs/controller.md.

    python docs/scripts/robust_gain_choice.py

For the robust law at k_ph = 300 and 2000 rad/s²: the peak |u| of the nominal cases 1-3, and the
largest sine torque held on both joints on case 1 (10 s; "held": status ok), bisected in log
amplitude over [0.01, 100] N.m in 9 steps, at h = 1e-4 and 1e-3 s, 0.25 and 1.2 Hz, E_ratio 1
and 0.98. The paper's law's peaks for comparison. About 150 runs, a few minutes on one core.
"""

from __future__ import annotations

from crtube.controller import paper_case, simulate
from log_bisection import largest_held

LOW, HIGH, STEPS = 0.01, 100.0, 9
GAINS = (300.0, 2000.0)


def holds(k_ph: float, h: float, frequency: float, amplitude: float, e_ratio: float) -> bool:
    sines = f"[[1, {amplitude!r}, {frequency}, 0.0], [2, {amplitude!r}, {frequency}, 0.0]]"
    sc = paper_case(1).with_overrides(['controller.law="robust"', f"controller.k_ph={k_ph}", f"sim.h={h}",
                                       f"mismatch.E={e_ratio}", f"disturbances.sines={sines}"])
    return simulate(sc).status == "ok"


def capacity(k_ph: float, h: float, frequency: float, e_ratio: float) -> float:
    return largest_held(lambda a: holds(k_ph, h, frequency, a, e_ratio), LOW, HIGH, STEPS)


def peaks(settings: list[str]) -> str:
    return " / ".join(f"{simulate(paper_case(c).with_overrides(settings)).metrics()['max_abs_u']:.2f}"
                      for c in (1, 2, 3))


def main() -> None:
    print("| k_ph [rad/s²] | peak |u| case 1 / 2 / 3 [N·m] | h = 1e-4: 0.25 Hz · 1.2 Hz, E_ratio 1 / 0.98 "
          "| h = 1e-3: 0.25 Hz · 1.2 Hz, E_ratio 1 / 0.98 |")
    for k in GAINS:
        cells = []
        for h in (1e-4, 1e-3):
            by_e = [" · ".join(f"{capacity(k, h, f, e):.3g}" for f in (0.25, 1.2)) for e in (1.0, 0.98)]
            cells.append(" / ".join(by_e) + " N·m")
        robust = ['controller.law="robust"', f"controller.k_ph={k}"]
        print(f"| {k:g} | {peaks(robust)} | " + " | ".join(cells) + " |", flush=True)
    print(f"| paper's law (δ = 1) | {peaks([])} | | |")


if __name__ == "__main__":
    main()
