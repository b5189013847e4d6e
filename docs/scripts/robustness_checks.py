"""Measure the figures of docs/robustness.md ("Why the paper's law leaves the tube").

    python docs/scripts/robustness_checks.py

190 runs, about 1.5 to 2.5 minutes on two cores, one process. Every figure is printed on a line
of its own, the bisections with the runs they took. The paper's law (controller.law = "proposed") throughout;
case 1 unless said otherwise. "Holds" means status ok: no tube violation, not diverged.

Sections (docs/robustness.md follows the same order):
  1. g* = max over eps of eps (1 - eps) ln(eps/(1 - eps)) and the predicted capacity per delta;
  2. the robot's M^-1 along case 1 and the acceleration of a stiffness error;
  3. the capacity after Tp, measured in the continuous loop (constant reference, constant torque
     on joint 2 from t0 = 1 s), and one sinusoid;
  4. the window before Tp (constant torque from t = 0), whatever delta is;
  5. the sampled loop: the explicit limit h(2 mu + gamma) < 2, and where case 1 diverges;
  6. case 1 with E_ratio 0.98 in the continuous and the sampled loop;
  7. thresholds of case 1 at h = 1e-5 (stiffness error, sine torques on both joints), per delta;
  8. case 1 at h = 1e-3.
"""

from __future__ import annotations

import datetime
import math
import subprocess
import time
from pathlib import Path

import numpy as np
from crtube.controller import law, nominal, paper_case, simulate
from crtube.controller.layouts import ModelParam
from scipy.optimize import minimize_scalar

T0 = 1.0            # s: the constant torque of section 3 starts here, long after the settling
GAMMA = 1000.0      # 1/s: the paper's gamma = (gamma_a + gamma_c)/2
WIDTH = 0.01        # rad: the tube's final width (lambda_lo + lambda_hi) q_inf
DELTAS = (1, 10, 100, 1000)
RUNS = [0]


def num(x) -> str:
    """A number as a --set value."""
    return repr(float(x))


def run(sc, settings, method="fast", refusable=False):
    """(status, Result or None, message) of one run; with ``refusable``, a scenario crtube refuses
    is "refused" (otherwise its ValueError stops the script: a setting is wrong)."""
    RUNS[0] += 1
    try:
        s = sc.with_overrides(settings)
    except ValueError as exc:
        if not refusable:
            raise
        return "refused", None, str(exc)
    r = simulate(s, method=method)
    return str(r.status), r, r.message


def first_out(r) -> float | None:
    """Time of the first recorded sample outside the tube (None: none)."""
    df = r.to_pandas()
    out = df[(df.violated1 > 0) | (df.violated2 > 0)]
    return float(out.t.iloc[0]) if len(out) else None


def bisect(holds, lo, hi, rel=0.01, geometric=True):
    """The edge between lo (holds) and hi (does not), to a relative width rel; both ends are run
    first and the bracket is widened (x2 or /2) until they are what they should be."""
    for _ in range(8):
        if holds(lo):
            break
        lo = lo / 2 if geometric else lo - (hi - lo)
    else:
        raise RuntimeError(f"bisect: nothing holds down to {lo!r}")
    for _ in range(8):
        if not holds(hi):
            break
        hi = hi * 2 if geometric else hi + (hi - lo)
    else:
        raise RuntimeError(f"bisect: everything holds up to {hi!r}")
    while hi / lo - 1 > rel:
        mid = math.sqrt(lo * hi) if geometric else 0.5 * (lo + hi)
        if holds(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi


def say(name, value, note=""):
    print(f"{name}: {value}" + (f"   ({note})" if note else ""), flush=True)


def g_star():
    res = minimize_scalar(lambda e: -e * (1 - e) * math.log(e / (1 - e)), bounds=(0.5, 1 - 1e-12),
                          method="bounded", options={"xatol": 1e-12})
    return -res.fun, res.x


def minv(p, th1, th2):
    M11, M12, M22, *_ = nominal.terms(p, th1, th2, 0.0, 0.0)
    return np.linalg.inv([[M11, M12], [M12, M22]])


def section_capacity_theory():
    print("\n## 1. g* and the predicted capacity after Tp")
    g, eps = g_star()
    say("g*", f"{g:.5f} at eps = {eps:.4f}")
    for d in DELTAS:
        say(f"predicted capacity, delta = {d}", f"{g * d * (d + GAMMA) * WIDTH:.4g} rad/s^2")
    return g


def section_light_robot():
    print("\n## 2. The light robot: M^-1 along case 1")
    sc = paper_case(1)
    p = sc.model_vector()
    _, r, _ = run(sc, ["sim.duration=3.2"])  # one period (pi s) of the reference after the settling
    th = r.to_pandas()[["theta1", "theta2"]].to_numpy()
    inv = np.array([minv(p, a, b) for a, b in th])
    ei = p[ModelParam.E] * p[ModelParam.I]
    stiff = np.abs(np.einsum("kij,kj->ki", inv, np.column_stack([ei / p[ModelParam.l1] * th[:, 0],
                                                                  ei / p[ModelParam.l2] * th[:, 1]])))
    both = inv[:, 1, 0] + inv[:, 1, 1]
    say("theta along case 1", f"{th.min(axis=0).round(3)} .. {th.max(axis=0).round(3)} rad")
    say("joint 2's acceleration per N.m on both joints (M^-1_21 + M^-1_22)",
        f"{both.min():.3g} .. {both.max():.3g} rad/s^2")
    say("  so 0.01 N.m on both joints", f"{0.01 * both.min():.0f} .. {0.01 * both.max():.0f} rad/s^2")
    say("M^-1_22 (per N.m on joint 2 alone)", f"{inv[:, 1, 1].min():.3g} .. {inv[:, 1, 1].max():.3g} rad/s^2")
    say("stiffness error: max |M^-1 (EI/l theta)| per joint", f"{stiff.max(axis=0).round(-2)} rad/s^2",
        "times (1 - E_ratio)")
    op = minv(p, 0.2, 0.3)
    say("M^-1 at the operating point theta = (0.2, 0.3)", f"[[{op[0, 0]:.5g}, {op[0, 1]:.5g}], "
        f"[{op[1, 0]:.5g}, {op[1, 1]:.5g}]] rad/s^2 per N.m")
    return float(op[1, 1]), float(stiff.max(axis=0)[1]), (float(both.min()), float(both.max()))


def section_capacity_measured(g, m22):
    print("\n## 3. The capacity after Tp, continuous loop, constant reference (0.2, 0.3), torque on joint 2")
    base = paper_case(1).with_overrides(["reference.amplitude=0.0"])
    for d in DELTAS:
        pred = g * d * (d + GAMMA) * WIDTH
        # Just above the capacity the error drifts out slowly (1 % above it takes some 36/delta s):
        # a finite run over-estimates the capacity, so run 30 time constants 1/delta, 1 s at least.
        T = T0 + max(30.0 / d, 1.0)
        log = {}

        def holds(a, d=d, T=T, log=log):
            st, r, _ = run(base, [f"controller.delta={d}", f"sim.duration={T}",
                                  f"disturbances.steps=[[2, {T0}, {num(a / m22)}]]"], "continuous")
            log[a] = first_out(r)
            return st == "ok"
        lo, hi = bisect(holds, 0.98 * pred, 1.06 * pred, rel=0.01)
        say(f"measured capacity, delta = {d}", f"{lo:.4g} rad/s^2 ({lo / m22:.4g} N.m) holds, {hi:.4g} "
            f"({hi / pred:.3f} x predicted) leaves at t = {log[hi]:.4g} s; predicted {pred:.4g}",
            f"{T:g} s runs, {len(log)} runs")
    # a sinusoid at 0.25 Hz, delta = 1: small-signal factor |j w + delta|/delta
    w = 2 * math.pi * 0.25
    pred_s = g * (1 + GAMMA) * WIDTH * abs(complex(1.0, w))
    n = [0]

    def holds_sine(a):
        st, _, _ = run(base, ["controller.delta=1", "sim.duration=13",
                              f"disturbances.sines=[[2, {num(a / m22)}, 0.25, 0.0]]"], "continuous")
        n[0] += 1
        return st == "ok"
    lo, hi = bisect(holds_sine, 1.3 * pred_s, 1.5 * pred_s, rel=0.02)
    say("sine 0.25 Hz, delta = 1: amplitude held", f"{lo:.3g} rad/s^2 holds, {hi:.3g} does not "
        f"({lo / pred_s:.2f}-{hi / pred_s:.2f} x the small-signal {pred_s:.3g} = g* delta (delta + gamma) Delta_b "
        f"|jw + delta|/delta, factor {abs(complex(1, w)):.3f})", f"13 s runs (3 periods), {n[0]} runs")


def section_window(g, m22, stiff2):
    print("\n## 4. The window before Tp: constant torque on joint 2 from t = 0, continuous loop")
    # the quasi-static bound g* mu (mu + gamma) Delta_b(t) of section 1 while mu and the tube change
    ts = np.linspace(0.0, 0.2499, 25000)
    mus = np.minimum(1.0 / (0.25 - ts), 1000.0)
    widths = np.array([law.tube_q(t, 2.0, 0.01, 1.0, 0.25)[0] for t in ts])  # (lambda_lo + lambda_hi) q
    bound = g * mus * (mus + GAMMA) * widths
    k = int(np.argmin(bound))
    say("quasi-static bound before Tp", f"lowest {bound[k]:.3g} rad/s^2 at t = {ts[k]:.3f} s "
        f"(mu = {mus[k]:.3g} 1/s, Delta_b = {widths[k]:.4g} rad)")
    base = paper_case(1).with_overrides(["reference.amplitude=0.0", "sim.duration=1.0"])
    for d in (100, 1000, 10000):
        def holds(a, d=d):
            st, _, _ = run(base, [f"controller.delta={d}", f"disturbances.steps=[[2, 0.0, {num(a / m22)}]]"],
                           "continuous")
            return st == "ok"
        lo, hi = bisect(holds, 120.0, 200.0, rel=0.005)
        _, r, _ = run(base, [f"controller.delta={d}", f"disturbances.steps=[[2, 0.0, {num(hi / m22)}]]"], "continuous")
        say(f"window, delta = {d}", f"{lo:.4g} rad/s^2 holds, {hi:.4g} does not; the latter leaves at "
            f"t = {first_out(r):.4g} s",
            f"= the stiffness error 1 - E_ratio = {100 * lo / stiff2:.2f} % at its largest along case 1")
    below = ts[bound < lo]
    say("quasi-static bound below the measured window", f"from t = {below.min():.3f} to {below.max():.3f} s")


def section_sampled():
    print("\n## 5. The sampled loop: case 1 nominal, 10 s")
    h_star = 2.0 / (2 * 1000.0 + GAMMA)
    say("h* = 2/(2 mu_max + gamma)", f"{h_star:.5g} s")
    sc = paper_case(1)
    for d in (1, 1000):
        for h in (4e-4, 4.5e-4, 6e-4, 6.5e-4, 6.6e-4, 6.65e-4, 6.7e-4, 7e-4, 8e-4):
            st, r, msg = run(sc, [f"controller.delta={d}", f"sim.h={h}", f"sim.record_every={h}"], refusable=True)
            first = first_out(r) if r is not None else None
            say(f"delta = {d}, h = {h:g}", f"{st}: {msg}" + (f"; first outside at t = {first:.6g} s" if first else ""))

    for d, lo, hi in ((1, 4e-4, 4.5e-4), (1000, 6.6e-4, 6.65e-4)):
        def bounded(h, d=d):
            st, _, _ = run(sc, [f"controller.delta={d}", f"sim.h={num(h)}"], refusable=True)
            return st in ("ok", "tube_violated")
        a, b = bisect(bounded, lo, hi, rel=1e-3, geometric=False)
        say(f"delta = {d}: largest h that does not diverge", f"{a:.5g} s (diverges at {b:.5g} s)")


def section_e098():
    print("\n## 6. Case 1 with E_ratio 0.98")
    sc = paper_case(1).with_overrides(["mismatch.E=0.98"])
    st, rc, _ = run(sc, ["sim.h=1e-6", "sim.record_every=1e-6", "sim.duration=0.18"], "continuous")
    t_out = first_out(rc)
    mu = rc.to_pandas().set_index("t").mu
    say("continuous: first sample outside (1e-6 s grid)", f"t = {t_out:.6g} s, mu = {mu.loc[t_out]:.3g} 1/s")
    st, rc10, msg = run(sc, ["sim.record_every=1e-4"], "continuous")
    df = rc10.to_pandas()
    de2 = (df.omega2 - df.dyr2).to_numpy()
    turn = df.t.to_numpy()[1:][(de2[:-1] > 0) & (de2[1:] <= 0)]
    say("continuous, 10 s", f"{st}: {msg}; e2' last turns negative at t = {turn[-1]:.6g} s")
    _, rs, msg = run(sc, ["sim.record_every=1e-5", "sim.duration=0.3"])
    say("sampled h = 1e-5", f"{msg}; first outside at t = {first_out(rs):.6g} s")
    # the two records on their common grid (every 1e-5 s) up to t = 0.17 s
    a, b = (x.to_pandas().assign(k=lambda df: (df.t * 1e5).round().astype(int)) for x in (rc, rs))
    a = a[np.abs(a.t * 1e5 - a.k) < 1e-3]
    both = a.merge(b, on="k", suffixes=("_c", "_h"))
    both = both[both.t_c <= 0.17]
    dth = np.abs(both[["theta1_c", "theta2_c"]].to_numpy() - both[["theta1_h", "theta2_h"]].to_numpy())
    say("max |theta_h - theta_cont| for t <= 0.17 s", f"{dth.max():.2g} rad")
    for h in (5e-6, 2e-6):
        _, r, _ = run(sc, [f"sim.h={h}", f"sim.record_every={h}", "sim.duration=0.2"])
        _, _, msg = run(sc, [f"sim.h={h}", "sim.duration=3"])
        say(f"sampled h = {h:g}", f"first outside at t = {first_out(r):.6g} s; over 3 s: {msg}")


def section_thresholds(g, stiff2, both):
    print("\n## 7. Thresholds, case 1, h = 1e-5 (sampled)")
    sc = paper_case(1).with_overrides(["sim.duration=5"])
    for d in (1, 10, 100, 1000, 10000):
        def holds(x, d=d):
            st, _, _ = run(sc, [f"controller.delta={d}", f"mismatch.E={num(1 - x)}"])
            return st == "ok"
        lo, hi = bisect(holds, 1e-5, 2e-2, rel=0.02)
        cap = g * d * (d + GAMMA) * WIDTH * abs(complex(d, 2.0)) / d  # the reference moves at 2 rad/s
        say(f"delta = {d}: stiffness error held", f"1 - E_ratio = {lo:.3g} holds, {hi:.3g} does not "
            f"(E_ratio {1 - lo:.5f} / {1 - hi:.5f}); its largest acceleration {lo * stiff2:.3g} rad/s^2, "
            f"against the capacity after Tp x |2j + delta|/delta = {cap:.3g}")
    for d, e in ((1, 0.9999), (1, 0.9995), (1000, 0.9955), (1000, 0.995)):
        st, r, msg = run(sc, [f"controller.delta={d}", f"mismatch.E={e}"])
        say(f"delta = {d}, E_ratio {e}", f"{st}: {msg}")
    _, r, _ = run(sc, ["controller.delta=1000", "mismatch.E=0.995", "sim.duration=0.3", "sim.record_every=1e-5"])
    t_out = first_out(r)
    say("delta = 1000, E_ratio 0.995: first outside", f"t = {t_out:.6g} s, "
        f"mu = {r.to_pandas().set_index('t').mu.loc[t_out]:.3g} 1/s")
    for f in (0.25, 1.2):
        def holds_sine(a, f=f):
            st, _, _ = run(sc, [f"disturbances.sines=[[1, {num(a)}, {f}, 0.0], [2, {num(a)}, {f}, 0.0]]"])
            return st == "ok"
        lo, hi = bisect(holds_sine, 1e-5, 1e-2, rel=0.02)
        say(f"delta = 1: sine torque on both joints at {f} Hz held", f"{lo:.3g} N.m holds, {hi:.3g} does not; "
            f"joint 2's acceleration amplitude {lo * both[0]:.3g} .. {lo * both[1]:.3g} rad/s^2 along case 1")
    for f, a in ((0.25, 3e-4), (1.2, 9.6e-4)):
        st, r, msg = run(sc, [f"disturbances.sines=[[1, {a}, {f}, 0.0], [2, {a}, {f}, 0.0]]"])
        say(f"delta = 1, sine {a:g} N.m at {f} Hz", f"{st}: {msg}")


def section_1khz():
    print("\n## 8. Case 1 at h = 1e-3 (a 1 kHz controller), 5 s")
    cells = {"nominal": [], "E_ratio 0.9999": ["mismatch.E=0.9999"], "E_ratio 0.9955": ["mismatch.E=0.9955"],
             "sine 3e-4 N.m at 0.25 Hz": ["disturbances.sines=[[1, 3e-4, 0.25, 0.0], [2, 3e-4, 0.25, 0.0]]"],
             "sine 9.6e-4 N.m at 1.2 Hz": ["disturbances.sines=[[1, 9.6e-4, 1.2, 0.0], [2, 9.6e-4, 1.2, 0.0]]"]}
    sc, at_1khz = paper_case(1), ["sim.duration=5", "sim.h=1e-3"]
    st, _, msg = run(sc, at_1khz, refusable=True)
    say("as the paper sets it (mu_max = 1000)", f"{st}: {msg}")
    # mu_max = 400 passes the guard, (gamma + mu_max) h < 2 as well as h (2 mu_max + gamma) < 2
    for d in (1, 1000):
        for name, settings in cells.items():
            st, _, msg = run(sc, [*at_1khz, "controller.mu_max=400", f"controller.delta={d}", *settings],
                             refusable=True)
            say(f"mu_max = 400, delta = {d}, {name}", f"{st}: {msg}")


def main():
    started = time.perf_counter()
    here = Path(__file__).resolve().parent

    def git(*args):
        return subprocess.run(["git", *args], cwd=here, capture_output=True, text=True, check=False).stdout.strip()
    commit, dirty = git("rev-parse", "--short", "HEAD"), git("status", "--porcelain", "--untracked-files=no")
    print(f"crtube commit {commit or '?'}{' (modified tree)' if dirty else ''}, "
          f"{datetime.date.today().isoformat()}")
    g = section_capacity_theory()
    m22, stiff2, both = section_light_robot()
    section_capacity_measured(g, m22)
    section_window(g, m22, stiff2)
    section_sampled()
    section_e098()
    section_thresholds(g, stiff2, both)
    section_1khz()
    print(f"\n{RUNS[0]} runs in {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
