"""The paper's law against the least-effort control, over Tp and the tube's final width.

    python docs/scripts/optimality_map.py [--duration 10] [--h 1e-3]

For each final tube size q_inf the optimum (crtube.controller.optimal, sampled, h, default
margin) is solved once: it does not depend on Tp, a parameter of the law only. For each (Tp, q_inf)
the proposed law runs at its own sim.h = 1e-5 s. Prints one table: the optimum's ∫uᵀu per q_inf
(the price of a narrow tube) and the law's ratio to it per cell, with its status.
"""

import argparse

from crtube.controller import paper_case, simulate
from crtube.controller.optimal import optimal

TP = (0.15, 0.25, 0.5)
Q_INF = (0.005, 0.01, 0.02)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--h", type=float, default=1e-3)
    a = ap.parse_args()
    print(f"paper case 1 over {a.duration:g} s; optimum at h = {a.h:g} s, the law at h = 1e-5 s")
    print(f"{'q_inf':>7} {'optimum':>9} {'holding':>9}  " + "  ".join(f"{'Tp = ' + str(tp):>22}" for tp in TP))
    for q in Q_INF:
        sc = paper_case(1).with_overrides([f"controller.q_inf={q}"])
        best = optimal(sc, h=a.h, duration=a.duration)
        assert best.status == "ok", best.message
        m = best.metrics()
        cells = []
        for tp in TP:
            r = simulate(sc.with_overrides([f"controller.Tp={tp}"]), duration=a.duration)
            cells.append(f"{r.metrics()['int_u2'] / m['int_u2']:.4f} ({r.status})" if r.status.completed
                         else str(r.status))
        print(f"{q:>7g} {m['int_u2']:>9.4f} {m['holding_int_u2']:>9.4f}  " + "  ".join(f"{c:>22}" for c in cells))


if __name__ == "__main__":
    main()
