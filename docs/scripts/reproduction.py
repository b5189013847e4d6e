"""Print the table of docs/reproduction.md: the paper's cases under every law, 10 s each.

    python docs/scripts/reproduction.py
"""

from crtube.controller import paper_case, simulate

LAWS = ("proposed", "no_rl", "const_mu", "no_tube", "computed_torque_pd", "pt_smc")


def main():
    print("| case | law | status | settling 1 / 2 [s] | overshoot 1 / 2 [rad] | tube violations [samples] "
          "| ∫uᵀu dt | ∫|u| dt | max |u| [N·m] | steady max |e| 1 / 2 [rad] |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for case in (1, 2, 3):
        for law in LAWS:
            r = simulate(paper_case(case).with_overrides([f'controller.law="{law}"']))
            m = r.metrics()
            print(f"| {case} | {law} | {r.status} | {m['settling_time_1']:.4f} / {m['settling_time_2']:.4f} "
                  f"| {m['overshoot_1']:.2e} / {m['overshoot_2']:.2e} | {m['tube_violations']} "
                  f"| {m['int_u2']:.2f} | {m['int_abs_u']:.2f} | {m['max_abs_u']:.3f} "
                  f"| {m['steady_max_abs_e_1']:.2e} / {m['steady_max_abs_e_2']:.2e} |")


if __name__ == "__main__":
    main()
