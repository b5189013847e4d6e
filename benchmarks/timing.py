"""What the benchmarks share: the cost per control step of one run, wall and CPU."""

import time

from crtube.controller import simulate


def per_step(sc, duration: float, method: str | None = None) -> tuple[float, float]:
    """(wall, CPU) microseconds per control step of one completed run of ``sc`` (``method``: the
    scenario's own when None)."""
    c0, t0 = time.process_time(), time.perf_counter()
    r = simulate(sc, duration=duration, method=method)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    assert r.status.completed, r.message
    steps = round(duration / sc.sim["h"])
    return 1e6 * wall / steps, 1e6 * cpu / steps
