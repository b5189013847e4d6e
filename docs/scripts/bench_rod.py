"""Measure the tables "The damped rod" of docs/robustness.md: robust_flex on the rod N = 5.

    python docs/scripts/bench_rod.py [--forces | --bench | --seeds | --limits [--matched] | --held | --widths | --calibrate]

Case 2 on the rod of 5 segments per section with its own defaults (disk inertia, Kelvin-Voigt
damping B_bt = 5e-4 N.m2.s), no sensor filter and no tendon drive, at h = 1e-3 s with one sample
of delay, 1 s runs: the analysis and the run at the bandwidth the rule sets and at caps
(controller.mu_max) below it, with the lumped design model and with the backbone's mass. With
--forces: 3 s runs at the rule's bandwidth with the bench's theta noise, encoder and the tip forces
one by one. With --bench: the bench robot's rod, with the tendon drive (T_a = 5 ms) and the sensor's
low-pass (omega_f = 300 rad/s), at the rule's bandwidth, 3 s runs, cases 1-3 with theta noise and
the tip forces on case 3, N = 5, 10, 20, h = 1e-3 and 1e-4 s, and at 1e-4 s without the law's limit to
the tendons' capacity, and with both joints limited by hand to one pair's (disturbances.u_max = 5 N.m).
With --limits: on case 3, the largest respiration and heartbeat force held alone, and the tube's
final width held under both (--matched: with the modal-matched design model, model.J1, J2).
With --seeds: cases 1-3 of --bench (N = 5) with four other draws of the theta noise.
With --held: on cases 1-3 at both h, the largest fraction of the bench targets' tip forces held,
beside the analysis's wall. With --widths: on cases 1-3 at both h, the narrowest tube (its final
width, controller.q_inf) that holds both target forces, bisected, beside the widths at which the
analysis's walls reach the targets. With --calibrate: the bench rod's runs against the continuum limit's
fraction (its calibration).
"""

from __future__ import annotations

import argparse
import math

from bench_targets import status_cell
from crtube.controller import analyze, paper_case, simulate
from forced_response import target_forces

ROD = ['controller.law="robust_flex"', 'plant.model="rod"', "plant.segments=5", "sim.h=1e-3",
       "disturbances.delay_steps=1", "sim.duration=1.0"]
ROWS = (("lumped", []), *((f"lumped, mu_max = {c:g}", [f"controller.mu_max={c}"]) for c in (75, 40, 30, 20)),
        ("backbone's mass", ["model.rho_l=0.0555"]), ("backbone's mass, mu_max = 20", ["model.rho_l=0.0555", "controller.mu_max=20"]),
        ("backbone's mass, Tp = Tc = 0.5 s", ["model.rho_l=0.0555", "controller.Tp=0.5", "controller.Tc=0.5"]))


def main() -> None:
    print("| design model | ω_c [1/s] (limit) | ρ | run | min margin [mrad] |")
    print("|---|---|---|---|---|")
    for name, sets in ROWS:
        sc = paper_case(2).with_overrides([*ROD, *sets])
        d = sc.flex_design()
        r = simulate(sc)
        m = r.metrics()
        run = (f"{r.status} | {_margin(m):.3g}" if r.status.completed
               else f"{r.status} at {m['t_reached']:.3g} s |")
        print(f"| {name} | {d.mu:.3g} ({d.limit}) | {analyze(sc).rho:.4g} | {run} |", flush=True)


NOISE = ["disturbances.theta_noise=1e-4", "sensor.resolution=1e-4", 'sensor.rates="estimated"']
RESP = ['disturbances.components.resp={kind="tip_sine", amplitude=0.5, frequency=0.25}']
HEART = ['disturbances.components.heart={kind="tip_sine", amplitude=0.1, frequency=1.2}']
SLOW = ["controller.Tp=0.5", "controller.Tc=0.5"]


def forces() -> None:
    print("| with | run | min margin [mrad] | torque_hf_rms_1 [N·m] |")
    print("|---|---|---|---|")
    for name, sets in (("θ noise and encoder", NOISE), ("and 0.5 N of respiration", NOISE + RESP),
                       ("and 0.1 N of heartbeat", NOISE + HEART), ("0.5 N of respiration alone", RESP),
                       ("θ noise and encoder, Tp = Tc = 0.5 s", NOISE + SLOW),
                       ("and 0.5 N of respiration, Tp = Tc = 0.5 s", NOISE + RESP + SLOW)):
        sc = paper_case(2).with_overrides([*ROD[:-1], "sim.duration=3.0", "model.rho_l=0.0555", *sets])
        r = simulate(sc)
        m = r.metrics()
        run = str(r.status) if r.status.completed else f"{r.status} at {m['t_reached']:.3g} s"
        print(f"| {name} | {run} | {_margin(m):.3g} | {m['torque_hf_rms_1']:.2g} |"
              if r.status.completed else f"| {name} | {run} | | |", flush=True)


DRIVE_FILTER = ['drive.model="tendon"', "drive.T_a=5e-3", "sensor.omega_f=300"]
HEART2 = ['disturbances.components.heart={kind="tip_sine", amplitude=0.2, frequency=1.2}']


def _bench_rod(case: int, sets: list[str]):
    """The bench robot's rod (the drive, the filter, the backbone's mass in the design model), 3 s."""
    return paper_case(case).with_overrides([*ROD[:-1], "sim.duration=3.0", "model.rho_l=0.0555", *DRIVE_FILTER, *sets])


def _margin(m: dict) -> float:
    """The run's smaller joint margin [mrad]."""
    return 1e3 * min(m["min_margin_1"], m["min_margin_2"])


def _row(name: str, case: int, sets: list[str], unlimited: bool = False) -> None:
    sc = _bench_rod(case, sets)
    from crtube.controller import robust_flex
    capacity = robust_flex.pair_capacity
    if unlimited:  # the law's commands not limited to what the drive delivers
        robust_flex.pair_capacity = lambda *a: 0.0  # type: ignore[assignment]
    try:
        d = sc.flex_design()
        r = simulate(sc)
    finally:
        robust_flex.pair_capacity = capacity
    m = r.metrics()
    if r.status.completed:
        run = (f"{r.status} | {_margin(m):.3g} | "
               f"{m['torque_hf_rms_1']:.3g}, {m['torque_hf_rms_2']:.3g}")
    else:
        run = f"{r.status} at {m['t_reached']:.3g} s | |"
    print(f"| {name} | {case} | {d.mu:.3g} ({d.limit}) | {analyze(sc).rho:.4g} | {run} |", flush=True)


def bench() -> None:
    """The bench robot's rod: the drive and the filter, robust_flex at the rule's bandwidth, 3 s runs."""
    print("| with the drive and the filter | case | ω_c [1/s] (limit) | ρ | run | min margin [mrad] "
          "| torque_hf_rms_1, _2 [N·m] |")
    print("|---|---|---|---|---|---|---|")
    for case in (1, 2, 3):
        _row("no noise, no force", case, [])
    for n in (5, 10, 20):
        for h in ("1e-3", "1e-4"):
            where = [f"plant.segments={n}", f"sim.h={h}"]
            for case in (1, 2, 3):
                _row(f"θ noise and encoder, θ only, N = {n}, h = {h} s", case, [*NOISE, *where])
            _row(f"and both tip forces, N = {n}, h = {h} s", 3, [*NOISE, *RESP, *HEART2, *where])
    # the law's commands without its limits to the drive (flex_pair = 0: neither the tendons' capacity
    # nor the overdrive), and with both joints held to one pair's capacity by hand (disturbances.u_max = d T_max)
    for case in (2, 3):
        _row("θ noise and encoder, θ only, h = 1e-4 s, no drive limits in the law", case,
             [*NOISE, "sim.h=1e-4"], unlimited=True)
        _row("θ noise and encoder, θ only, h = 1e-4 s, u_max = 5 N·m", case,
             [*NOISE, "sim.h=1e-4", "disturbances.u_max=5"])


# the modal-matched design model (docs/rod-plant.md): its first two modes are the rod's
MATCHED = ["model.J1=2.155e-4", "model.J2=1.161e-4"]


def limits(design: list[str]) -> None:
    """What the bench rod holds on case 3: each tip force alone, and the tube's final width under both."""
    print("| on case 3, with θ noise and encoder | ω_c [1/s] | run | min margin [mrad] | torque_hf_rms_1, _2 [N·m] |")
    print("|---|---|---|---|---|")
    rows = [(f"respiration {a} N", [(f'disturbances.components.resp={{kind="tip_sine", amplitude={a}, '
                                    'frequency=0.25}')]) for a in (0.2, 0.5, 1.0)]
    rows += [(f"heartbeat {a} N", [(f'disturbances.components.heart={{kind="tip_sine", amplitude={a}, '
                                   'frequency=1.2}')]) for a in (0.02, 0.05, 0.1, 0.2)]
    rows += [(f"both forces, q_inf = {q} (final width {q:g} rad)", [*RESP, *HEART2, f"controller.q_inf={q}"])
             for q in (0.01, 0.02, 0.05, 0.1)]
    for name, sets in rows:
        sc = _bench_rod(3, [*NOISE, *sets, *design])
        r = simulate(sc)
        m = r.metrics()
        run = (f"{r.status} | {_margin(m):.3g} | {m['torque_hf_rms_1']:.3g}, "
               f"{m['torque_hf_rms_2']:.3g}") if r.status.completed else f"{r.status} at {m['t_reached']:.3g} s | |"
        print(f"| {name} | {sc.flex_design().mu:.3g} | {run} |", flush=True)


FRACTIONS = (0.05, 0.1, 0.2, 0.3, 0.4)


def held() -> None:
    """The largest fraction of the bench targets' tip forces held on each case, beside the analysis's
    wall of the targets at t* and at the run's end (3 s)."""
    print("| case | h [s] | the wall at t*, at 3 s | largest held (min margin [mrad]) | first lost (min margin [mrad]) |")
    print("|---|---|---|---|---|")
    for h in ("1e-3", "1e-4"):
        for case in (1, 2, 3):
            runs = {}
            for k in FRACTIONS:
                r = simulate(_bench_rod(case, [*NOISE, f"sim.h={h}", *target_forces(k)]))
                runs[k] = (r.status == "ok", _margin(r.metrics()))
            at = _bench_rod(case, [*NOISE, f"sim.h={h}", *target_forces(1.0)])
            walls = f"{analyze(at).force_scale:.3g} ×, {analyze(at, at=3.0).force_scale:.3g} ×"
            ok = [k for k in FRACTIONS if runs[k][0]]
            lost = [k for k in FRACTIONS if not runs[k][0]]
            best = f"{max(ok):g} × ({runs[max(ok)][1]:.3g})" if ok else f"none of {FRACTIONS[0]:g} × and above"
            first = f"{min(lost):g} × ({runs[min(lost)][1]:.3g})" if lost else "none"
            print(f"| {case} | {h} | {walls} | {best} | {first} |", flush=True)


WIDTHS = (0.01, 0.2)  # q_inf's bracket [rad]: the paper's final width, and one every case holds
BISECTIONS = 6        # in log q_inf: the bracket's ratio 20 to within 20**(1/64), 5 %


def _narrowest(holds) -> tuple[float, float]:
    """(widest q_inf not held, narrowest held) within WIDTHS, by bisection in log q_inf."""
    lo, hi = WIDTHS
    for _ in range(BISECTIONS):
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if holds(mid) else (mid, hi)
    return lo, hi


def _forced_tube(case: int, h: str, q: float):
    """The bench rod under both target forces with the tube's final size q_inf = q."""
    return _bench_rod(case, [*NOISE, f"sim.h={h}", *target_forces(1.0), f"controller.q_inf={q:.6g}"])


def _width_row(case: int, h: str) -> str:
    walls = [_narrowest(lambda q, t=t: analyze(_forced_tube(case, h, q), at=t).force_scale >= 1.0)[1]
             for t in (None, 3.0)]
    runs: dict[float, tuple[bool, float]] = {}

    def held_at(q: float) -> bool:
        r = simulate(_forced_tube(case, h, q))
        runs[q] = (r.status == "ok", _margin(r.metrics()))
        return runs[q][0]
    if not held_at(WIDTHS[1]) or held_at(WIDTHS[0]):
        return f"| {case} | {h} | | outside {WIDTHS[0]:g}-{WIDTHS[1]:g} rad: {runs} | |"
    lost, kept = _narrowest(held_at)
    final = 2.0 * max(analyze(_forced_tube(case, h, kept), at=3.0).half_width)
    return (f"| {case} | {h} | {walls[0]:.3g}, {walls[1]:.3g} | {kept:.3g} ({final:.3g}, {runs[kept][1]:.3g}) | "
            f"{lost:.3g} ({runs[lost][1]:.3g}) |")


def widths() -> None:
    """The narrowest tube held under both target forces on each case: q_inf bisected (in log)
    between the paper's 0.01 rad and 0.2 rad, beside the q_inf at which the analysis's walls at t*
    and at the run's end (3 s) reach 1 x the targets (the same bisection on force_scale)."""
    print("| case | h [s] | the walls reach the targets at q_inf (t*, 3 s) "
          "| narrowest held: q_inf (final width [rad], min margin [mrad]) | widest lost: q_inf (min margin [mrad]) |")
    print("|---|---|---|---|---|")
    for h in ("1e-3", "1e-4"):
        for case in (1, 2, 3):
            print(_width_row(case, h), flush=True)


def seeds() -> None:
    """Cases 1-3 of the bench table (N = 5, theta noise and the encoder) with four other draws of
    the theta noise (sim.seed 1-4) at both h: the margins are not one draw's."""
    print("| h [s] | case | sim.seed 1 | 2 | 3 | 4 |")
    print("|---|---|---|---|---|---|")
    for h in ("1e-3", "1e-4"):
        for case in (1, 2, 3):
            cells = []
            for seed in (1, 2, 3, 4):
                r = simulate(_bench_rod(case, [*NOISE, f"sim.h={h}", f"sim.seed={seed}"]))
                cells.append(f"{r.status}, {_margin(r.metrics()):.3g} mrad")
            print(f"| {h} | {case} | {' | '.join(cells)} |", flush=True)


def calibrate() -> None:
    """The continuum limit's fraction (robust_flex.CONTINUUM_FRACTION) against what the bench rod
    holds: for bandwidths from 20 to 40 s^-1, cases 1-3 with theta noise and the encoder at h = 1e-3
    and 1e-4 s, and case 3 with 0.2 N of heartbeat beside them, 3 s runs."""
    from crtube.controller import robust_flex
    print("| ω_c [1/s] | fraction | h [s] | ρ (case 2) | case 1 | case 2 | case 3 | case 3, heartbeat 0.2 N |")
    print("|---|---|---|---|---|---|---|---|")
    per_fraction = robust_flex.CONTINUUM_FRACTION / paper_case(2).with_overrides(
        [*ROD, "model.rho_l=0.0555", *DRIVE_FILTER]).flex_design().mu
    default = robust_flex.CONTINUUM_FRACTION
    try:
        for wc in (20, 26.4, 28, 30.1, 32, 35, 40):
            robust_flex.CONTINUUM_FRACTION = wc * per_fraction
            for h in ("1e-3", "1e-4"):
                runs = [_bench_rod(case, [f"sim.h={h}", *sets])
                        for case, sets in ((1, NOISE), (2, NOISE), (3, NOISE), (3, NOISE + HEART2))]
                cells = [status_cell(sc) for sc in runs]
                d = runs[1].flex_design()
                print(f"| {d.mu:.3g} ({d.limit}) | {robust_flex.CONTINUUM_FRACTION:.3g} | {h} | "
                      f"{analyze(runs[1]).rho:.4g} | {' | '.join(cells)} |", flush=True)
    finally:
        robust_flex.CONTINUUM_FRACTION = default


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--forces", action="store_true")
    mode.add_argument("--bench", action="store_true")
    mode.add_argument("--limits", action="store_true")
    mode.add_argument("--calibrate", action="store_true")
    mode.add_argument("--held", action="store_true")
    mode.add_argument("--seeds", action="store_true")
    mode.add_argument("--widths", action="store_true")
    ap.add_argument("--matched", action="store_true", help="--limits with the modal-matched design model")
    args = ap.parse_args()
    if args.limits:
        limits(MATCHED if args.matched else [])
    elif args.calibrate:
        calibrate()
    elif args.held:
        held()
    elif args.seeds:
        seeds()
    elif args.widths:
        widths()
    else:
        (forces if args.forces else bench if args.bench else main)()
