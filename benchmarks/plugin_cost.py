"""Cost of one control step with a plug-in law: its cfunc on the compiled path and its Python
step on the slow path, against the built-in laws, same process.

    pip install --no-deps docs/examples/crtube-pd-law    # registers pd_gravity, pd_gravity_python
    python benchmarks/plugin_cost.py [--duration 2] [--python-duration 0.2] [--repeat 3]

Runs paper case 1 (h = 1e-5 s, ModelExchange) under the built-in ``proposed`` law (the
baseline), the built-in ``computed_torque_pd`` and the example package's PD law with gravity
compensation, compiled (``pd_gravity``: the loop calls its cfunc) and in Python
(``pd_gravity_python``: the same law on the slow path, over a shorter run). Prints microseconds
per control step, wall time with the process's CPU time in brackets, each the fastest of
--repeat runs after a warm-up that excludes compilation, and each path's ratio to the baseline.
"""

import argparse

from crtube.controller import paper_case, plugins
from timing import per_step

LAWS = (("proposed", "built-in, the baseline"), ("computed_torque_pd", "built-in"),
        ("pd_gravity", "plug-in, cfunc"), ("pd_gravity_python", "plug-in, Python step"))


def law_per_step(law: str, duration: float) -> tuple[float, float]:
    """(wall, CPU) microseconds per control step of one run of ``law``."""
    return per_step(paper_case(1).with_overrides([f'controller.law="{law}"', 'controller.boundary="funnel"',
                                                  'controller.q0="auto"']), duration)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=2.0, help="simulated seconds of the compiled runs")
    ap.add_argument("--python-duration", type=float, default=0.2, help="simulated seconds of the Python-path run")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each law; the fastest counts")
    args = ap.parse_args()
    missing = [law for law, _ in LAWS[2:] if law not in plugins.names()]
    if missing:
        raise SystemExit(f"plugin_cost: {', '.join(missing)} not registered; pip install --no-deps "
                         "docs/examples/crtube-pd-law first")
    results = {}
    for law, _ in LAWS:
        duration = args.python_duration if law == "pd_gravity_python" else args.duration
        law_per_step(law, 0.001)  # compile (or load from the cache) outside the measurement
        results[law] = min((law_per_step(law, duration) for _ in range(args.repeat)), key=lambda r: r[0])
    base_wall, base_cpu = results["proposed"]
    for law, what in LAWS:
        wall, cpu = results[law]
        print(f"{law:18s}: {wall:8.3f} us/step [{cpu:.3f}]  {wall / base_wall:6.2f}x [{cpu / base_cpu:.2f}] "
              f"the baseline  ({what})")


if __name__ == "__main__":
    main()
