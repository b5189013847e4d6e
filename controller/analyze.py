"""``analyze(scenario) -> Analysis``: the small-signal stability of the sampled closed loop.

The loop is linearised about the tube's centre once the tube and the gain have settled
(t* = max(Tp, Tc), on the sample grid), with the reference frozen at its value there: the plant
at rest at θ* = y_r(t*) + the tube's centre, under the torque that holds it against its
stiffness, gravity and the steps of disturbance taken by t* (noise and sinusoids excluded: the
sinusoids are the input of the forced response, about this mean), and the law's memory at the
matching fixed point (the observer's estimate that makes the law give that torque, the previous
sample equal to this one, the actor-critic weights at 0). The state of the linear loop is the
plant FMU's continuous states, the law's memory and the measurement delay line.

Each piece is the code the loop runs, not a model of it:
- the plant: the FMU's own derivatives, linearised by central differences, then stepped over h
  as the loop steps it, RK4 with ``sim.substeps`` sub-steps under the held torque; at a rest
  state the Jacobian of an RK4 step is exactly the RK4 polynomial of the linearised plant;
- the law: ``Controller.step`` (``law.control``, the compiled step), differentiated by central
  differences in the measurement and in its memory;
- the delay: ``disturbances.delay_steps`` samples of the measured (θ, ω), a shift register.

The gain μ is frozen (μ̇ = 0) at each of ``mu_points`` values between its value at t* and
μ_max, and the worst spectral radius over them is the answer. docs/analysis.md has the method,
the choice of the difference steps and the check against simulation.
"""

from __future__ import annotations

import cmath
import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.linalg
import threadpoolctl

from . import delay_roots, engine, fmu_session, forced_response, law, plugins, stiff
from .controller import Controller
from .layouts import FLEX_MAX_DELAY, FlexMemory, Law, Memory, Param
from .scenario import Scenario

# Central differences: the truncation error falls as step^2 and the rounding error grows as
# eps/step, so the step that balances them is about eps^(1/3) of the scale on which the function
# bends. The check repeats everything at CHECK_FACTOR times the step.
STEP = float(np.finfo(float).eps) ** (1.0 / 3.0)  # 6.1e-6
CHECK_FACTOR = 4.0
MU_POINTS = 17
MAX_EXTRA_DELAY = 64
SMALL_LOOP = 64   # rows of a loop matrix whose eigenvalues cost less than the delay margin's sweep
CHUNK = 8   # delays the delay margin's sweep settles at a time: it stops at the first chunk with a root outside
REST_TOLERANCE = 1e-12   # Newton on the plant's rest state stops at a step this small (relative)
REST_ITERATIONS = 30

# The laws whose feedback scales with the prescribed-time gain mu (the rest have none to freeze)
_MU_LAWS = (Law.proposed, Law.no_rl, Law.no_tube, Law.robust)


@dataclass(frozen=True)
class Analysis:
    """What ``analyze`` found; ``summary()`` says it in a few lines."""
    rho: float                # spectral radius of the sampled loop, worst over the frozen mu
    mu: float                 # the frozen mu [1/s] where it is worst (nan: a law without mu)
    eigenvalue: complex       # the dominant closed-loop eigenvalue (per sample)
    frequency: float          # [Hz] of the dominant mode (1/(2h) for a negative real eigenvalue)
    damping: float            # its damping ratio, from s = ln(eigenvalue)/h (< 0: growing)
    delay_margin: int | None  # extra samples of delay that first make rho >= 1 (0: rho >= 1 already); None: > max
    delay: int                # the scenario's measurement delay [samples]
    h: float                  # control period [s]
    t: float                  # the operating time t* [s]
    theta: tuple[float, float]  # the operating point theta* [rad]
    torque: tuple[float, float]  # the torque that holds it [N.m]
    states: int               # size of the linear loop
    rho_by_mu: tuple[tuple[float, float], ...]  # (mu, rho) over the frozen range
    step_check: float         # |rho at CHECK_FACTOR x the difference steps - rho| / rho
    noise: tuple[float, float, float]  # per-sample std of the law's theta, omega input [rad, rad/s], encoder step [rad]
    torque_noise: tuple[float, float]  # stationary rms of u_i those make in the linear loop [N.m] (nan: rho >= 1)
    # The scenario's sinusoidal disturbances (torques and tip forces), nan where rho >= 1 (an error of 0
    # without any):
    forced_error: tuple[float, float]   # peak |theta_i - theta*_i| they make in the linear loop [rad]
    forced_offset: tuple[float, float]  # that peak through the law's transformation, from the tube's centre [rad] (inf: beyond its reach)
    half_width: tuple[float, float]     # the tube's half-width at t* [rad]
    force_scale: float                  # the factor on their amplitudes at which the peak reaches the wall (inf: none)

    @property
    def stable(self) -> bool:
        return self.rho < 1.0

    @property
    def time_constant(self) -> float:
        """[s] of the slowest mode, h/(-ln rho): the forced response is the steady state a run
        reaches some of these after t* (inf: rho >= 1; 0: a deadbeat loop, rho = 0)."""
        if not self.rho < 1.0:
            return math.inf
        return self.h / -math.log(self.rho) if self.rho > 0.0 else 0.0

    def to_dict(self) -> dict:
        """Plain values (JSON) with ``time_constant``: the eigenvalue as [real, imaginary], a nan mu as None."""
        d = dataclasses.asdict(self)
        d["eigenvalue"] = [self.eigenvalue.real, self.eigenvalue.imag]
        d["mu"] = None if math.isnan(self.mu) else self.mu
        d["rho_by_mu"] = [list(p) for p in self.rho_by_mu]
        # JSON has no inf: an offset beyond the transformation's reach, a scale without sinusoids
        d["forced_offset"] = [None if math.isinf(x) else x for x in self.forced_offset]
        d["force_scale"] = None if math.isinf(self.force_scale) else self.force_scale
        d["time_constant"] = None if math.isinf(self.time_constant) else self.time_constant
        return d

    def summary(self) -> str:
        mus = [m for m, _ in self.rho_by_mu]
        if math.isnan(self.mu):
            mu_text = ""
        elif len(mus) == 1:
            mu_text = f" (mu frozen at {self.mu:.4g} 1/s)"
        else:
            mu_text = f" (worst over mu in [{min(mus):.4g}, {max(mus):.4g}] 1/s, at mu = {self.mu:.4g} 1/s)"
        if self.delay_margin is None:
            margin = f"more than {MAX_EXTRA_DELAY} samples"
        elif self.delay_margin == 0:
            margin = "0 samples (unstable at the scenario's delay)"
        else:
            margin = f"{self.delay_margin} sample{'s' if self.delay_margin > 1 else ''} " \
                     f"(rho >= 1 at disturbances.delay_steps = {self.delay + self.delay_margin})"
        digits = 4 if abs(self.rho - 1.0) > 1e-3 else 7  # near 1, enough to tell which side
        noise = []
        if any(x > 0 for x in self.noise):
            noise = [(f"measurement noise (theta {self.noise[0]:.3g} rad with the encoder's {self.noise[2]:.3g} rad "
                      f"as uniform noise, omega {self.noise[1]:.3g} rad/s): torque rms ({self.torque_noise[0]:.3g}, "
                      f"{self.torque_noise[1]:.3g}) N.m")]
        forced = []
        if math.isnan(self.force_scale) and math.isnan(self.forced_error[0]):
            forced = ["sinusoidal disturbances: no forced response (the loop is unstable)"]
        elif math.isfinite(self.force_scale):
            at = ", ".join("beyond the transformation's reach" if math.isinf(o) else f"{1e3 * o:.3g}"
                           for o in self.forced_offset)
            forced = [(f"sinusoidal disturbances: peak error ({1e3 * self.forced_error[0]:.3g}, "
                       f"{1e3 * self.forced_error[1]:.3g}) mrad in the linear loop, ({at}) mrad from the tube's centre "
                       f"through the law's transformation, in a half-width of ({1e3 * self.half_width[0]:.3g}, "
                       f"{1e3 * self.half_width[1]:.3g}) mrad: the wall at {self.force_scale:.3g} x their amplitudes, "
                       f"in the steady state (the slowest mode's time constant {self.time_constant:.3g} s)")]
        return "\n".join([
            f"spectral radius: {self.rho:.{digits}g}{mu_text}",
            (f"dominant mode: {self.frequency:.4g} Hz, damping ratio {self.damping:.3g} "
            f"(eigenvalue {self.eigenvalue.real:.4g}{self.eigenvalue.imag:+.4g}j per sample)"),
            f"delay margin: {margin}",
            (f"about theta = ({self.theta[0]:.4g}, {self.theta[1]:.4g}) rad held by u = ({self.torque[0]:.4g}, "
            f"{self.torque[1]:.4g}) N.m at t = {self.t:.4g} s, h = {self.h:g} s, delay {self.delay} samples, "
            f"{self.states} states; difference-step check {self.step_check:.1e}"),
            *noise,
            *forced,
        ])


class Period(NamedTuple):
    """The plant over one control period, linearised at rest: x' = phi x + gamma u + gamma_d d,
    y = c x (what the law measures), theta = c_theta x (the plant's own angles, which the tube
    bounds); d = (d1, d2 [N.m], the tip force's x, z [N]), held over the period as the loop holds it."""
    phi: np.ndarray
    gamma: np.ndarray
    c: np.ndarray
    gamma_d: np.ndarray
    c_theta: np.ndarray


class Blocks(NamedTuple):
    """The linear loop's pieces: x' = phi x + gamma u, y = c x (plant over one period); u = ly y + lm m,
    m' = my y + mm m (law, its active memory m)."""
    phi: np.ndarray
    gamma: np.ndarray
    c: np.ndarray
    ly: np.ndarray
    lm: np.ndarray
    my: np.ndarray
    mm: np.ndarray


def _one_blas_thread(f):
    """Runs ``f`` on one BLAS thread. Its matrices (tens to a few hundred rows) gain nothing from
    more, and lose seconds waiting on threads when the cores are busy (docs/analysis.md, "Cost");
    and one thread gives the same bits on any machine load, in the CLI, the API and a campaign's
    worker alike."""
    @functools.wraps(f)
    def on_one_thread(*args, **kwargs):
        with threadpoolctl.threadpool_limits(limits=1, user_api="blas"):
            return f(*args, **kwargs)
    return on_one_thread


@_one_blas_thread
def analyze(scenario: Scenario | dict, *, at: float | None = None, mu_points: int = MU_POINTS,
            step: float = STEP) -> Analysis:
    """The spectral radius, dominant mode, delay margin and forced response of the scenario's
    sampled loop (module doc). ``at``: the operating time [s], t* unless given (at least t*: the
    reference there, the tube settled). ``step``: the central differences' relative step
    (``step_check`` repeats them at CHECK_FACTOR times it)."""
    prep, point, rest, mus = _set_up(scenario, mu_points, at)
    base = _linear_loop(prep, point, rest, mus, step)
    check = _linear_loop(prep, point, rest, (base.mu,), step * CHECK_FACTOR)
    lam = base.eigenvalue
    noise = _noise(prep)
    k = [float(m) for m in mus].index(base.mu) if base.has_mu else 0
    worst = base.blocks[k]
    torque_noise = _torque_noise(worst, base.loops[k], prep.dist.delay, noise) if base.rho < 1.0 else (math.nan, math.nan)
    forced = _forced(base, prep, point.t)
    s = cmath.log(lam) / prep.h if lam != 0 else complex(-math.inf, 0.0)
    frequency = abs(s.imag) / (2.0 * math.pi)
    damping = -s.real / abs(s) if abs(s) > 0 and math.isfinite(abs(s)) else 1.0
    return Analysis(
        rho=base.rho, mu=base.mu if base.has_mu else math.nan, eigenvalue=lam, frequency=frequency, damping=damping,
        delay_margin=_delay_margin(base.blocks, prep.dist.delay, base.rho, worst),
        delay=prep.dist.delay, h=prep.h, t=point.t, theta=(float(point.theta[0]), float(point.theta[1])),
        torque=(float(rest.u[0]), float(rest.u[1])), states=base.states,
        rho_by_mu=tuple((float(m), float(r)) for m, r in zip(mus, base.rho_by_mu, strict=True)) if base.has_mu else (),
        step_check=abs(check.rho - base.rho) / base.rho, noise=noise, torque_noise=torque_noise, **forced._asdict())


def _noise(prep: engine.Prepared) -> tuple[float, float, float]:
    """The per-sample standard deviations of the law's theta and omega input (the noise is drawn on
    its own grid and interpolated: at a sample on that grid it is white, of the scenario's std)
    and the encoder's resolution, whose rounding the analysis takes as uniform noise of variance q^2/12."""
    d, q = prep.scenario.disturbances, float(prep.scenario.sensor["resolution"])
    omega = 0.0 if prep.scenario.sensor["rates"] == "estimated" else float(d["omega_noise"])
    return float(d["theta_noise"]), omega, q


def _torque_noise(b: Blocks, a: np.ndarray, delay: int, noise: tuple[float, float, float]) -> tuple[float, float]:
    """The stationary rms of the torque the linear loop (``a``: ``closed_loop(b, delay)``) makes
    from white measurement noise at the law's input (a discrete Lyapunov equation): the torque's
    jitter in the scenario's noise."""
    th, om, q = noise
    w = np.diag([th ** 2 + q ** 2 / 12.0] * 2 + [om ** 2] * 2)
    if not np.any(w):
        return 0.0, 0.0
    n, m = b.phi.shape[0], b.mm.shape[0]
    bn = np.zeros((a.shape[0], 4))   # the noise joins the measurement the law reads
    bn[:n] = b.gamma @ b.ly
    bn[n:n + m] = b.my
    cu = np.zeros((2, a.shape[0]))
    cu[:, n:n + m] = b.lm
    if delay == 0:
        cu[:, :n] = b.ly @ b.c
    else:
        line = n + m + 4 * (delay - 1)
        cu[:, line:line + 4] = b.ly
    p = scipy.linalg.solve_discrete_lyapunov(a, bn @ w @ bn.T)
    var = np.diag(cu @ p @ cu.T + b.ly @ w @ b.ly.T)
    return float(math.sqrt(max(var[0], 0.0))), float(math.sqrt(max(var[1], 0.0)))


class _Forced(NamedTuple):
    forced_error: tuple[float, float]
    forced_offset: tuple[float, float]
    half_width: tuple[float, float]
    force_scale: float


def _forced(loop: _LoopAt, prep: engine.Prepared, t: float) -> _Forced:
    """The linear loop's steady response to the scenario's sinusoids, worst over the frozen mu, and
    where it puts the error in the tube (docs/analysis.md, "Sinusoidal disturbances")."""
    w1, w2 = (0.5 * float(law.bounds(prep.cp, i, t)[4]) for i in range(2))
    phasors = forced_response.sinusoids(prep.dist)
    if loop.rho >= 1.0:  # no steady response; without a sinusoid, no forced error either
        error = (math.nan, math.nan) if phasors else (0.0, 0.0)
        return _Forced(error, error, (w1, w2), math.nan)
    peak = np.zeros(2)
    if phasors:
        for a in loop.loops:
            peak = np.maximum(peak, forced_response.peak(a, loop.period.gamma_d,
                                                         loop.period.c_theta, prep.h, phasors))
    kind = int(prep.cp[Param.law])
    reach = forced_response.reach(kind)
    p1, p2 = float(peak[0]), float(peak[1])
    scale = min((reach * 2.0 * w / p if p > 0.0 else math.inf) for p, w in ((p1, w1), (p2, w2)))
    offset = forced_response.offset
    return _Forced((p1, p2), (offset(p1 / (2.0 * w1), kind) * 2.0 * w1, offset(p2 / (2.0 * w2), kind) * 2.0 * w2),
                   (w1, w2), scale)


class Prediction(NamedTuple):
    rho: float          # Analysis.rho
    force_scale: float  # Analysis.force_scale


@_one_blas_thread
def predictions(scenario: Scenario) -> Prediction:
    """``analyze(scenario)``'s rho and force_scale without the rest of the analysis (the delay
    margin's search, the step check, the noise), or nan for a loop the analysis does not take (a
    controller FMU, a plug-in law, a plant without a rest state to linearise): the predictions a
    campaign stores beside each run."""
    try:
        prep, point, rest, mus = _set_up(scenario, MU_POINTS)
        loop = _linear_loop(prep, point, rest, mus, STEP)
        return Prediction(loop.rho, _forced(loop, prep, point.t).force_scale)
    except (ValueError, RuntimeError, np.linalg.LinAlgError):
        return Prediction(math.nan, math.nan)


def _set_up(scenario: Scenario | dict, mu_points: int, at: float | None = None):
    """The resolved scenario, its operating point, the plant at rest there and the frozen gains."""
    sc = scenario if isinstance(scenario, Scenario) else Scenario.from_dict(scenario)
    _refuse(sc)
    prep = engine.Prepared(sc)
    point = _operating_point(prep, at)
    rest = _PlantAtRest(prep, point)
    if np.max(np.abs(rest.u)) >= prep.dist.u_max:
        raise ValueError(f"disturbances.u_max: holding the tube's centre at t = {point.t:.4g} s takes u = "
                         f"({rest.u[0]:.4g}, {rest.u[1]:.4g}) N.m, at or beyond the actuators' limit "
                         f"{prep.dist.u_max:g} N.m: the loop has no rest state to linearise there")
    return prep, point, rest, _mu_range(prep.cp, point.t, mu_points)


def _refuse(sc: Scenario) -> None:
    """What the analysis cannot linearise, refused naming the field."""
    if sc.controller["fmu"]:
        raise ValueError("controller.fmu: the analysis differentiates crtube's built-in laws, not a controller FMU")
    if plugins.is_plugin(sc.controller["law"]):
        raise ValueError(f"controller.law: {sc.controller['law']!r} is a plug-in law; the analysis differentiates "
                         "crtube's built-in laws")
    user = sc.plant_fmu()
    if user is not None and user.n_states == 0:
        raise ValueError(f"plant.fmu: {user.name} has no continuous states to linearise")


class _Point(NamedTuple):
    t: float
    theta: np.ndarray     # theta* = y_r(t*) + the tube's centre
    yr: np.ndarray        # the reference the law sees, frozen at y_r(t*)
    d: np.ndarray         # the disturbances at t* (torques d1, d2, tip force), noise and sinusoids excluded


def _operating_point(prep: engine.Prepared, at: float | None = None) -> _Point:
    cp, h = prep.cp, prep.h
    settled = max(cp[Param.Tp], cp[Param.Tc])
    if at is not None and not (math.isfinite(at) and at >= settled - 1e-9):
        raise ValueError(f"at: {at!r} s is before t* = max(Tp, Tc) = {settled:g} s, where the tube and the gain "
                         "have settled (or not a number)")
    t = math.ceil(max(settled, at or 0.0) / h - 1e-9) * h
    yr, _, _ = prep.ref(t)
    centre = np.array([0.5 * sum(law.bounds(cp, i, t)[:2]) for i in range(2)])
    d = np.zeros(engine.N_DISTURBANCES)
    empty = np.zeros((0, 2))
    engine.disturbance(t, prep.dist._replace(torque=empty, theta=empty, omega=empty, sines=np.zeros((0, 4)),
                                             tip_sines=np.zeros((0, 5))), d)
    return _Point(t, yr + centre, yr, d)


class _PlantAtRest:
    """The plant FMU (ModelExchange) at rest at theta*: its states, the torque that holds them, and
    its derivatives and measured outputs as functions of (states, torque)."""

    def __init__(self, prep: engine.Prepared, point: _Point):
        sc = prep.scenario
        if sc.sim["interface"] != "ModelExchange":
            # a built-in plant's co-simulation step is RK4 with max_step = h/substeps: the same map
            sc = sc.with_overrides(['sim.interface="ModelExchange"'])
        user = sc.plant_fmu()
        if user is None:
            fmu = fmu_session.start("ModelExchange", prep.plant, prep.x0, prep.h / prep.substeps)
            xs = prep.x0.copy()
        else:
            if user.interface != "ModelExchange":
                raise ValueError(f"plant.fmu: {user.name} has no ModelExchange interface, whose derivatives the "
                                 "analysis linearises")
            fmu, _, xs = fmu_session.start_user(user, prep.x0)
        lib = fmu_session.library(user)
        self.fns, self.comp = lib.functions, lib.handle(fmu)
        self.wires = fmu_session.wiring(user)
        self.t, self.d, self.drive, self.pair = point.t, point.d, sc.drive, sc.pair_capacity()
        self.n = xs.size
        self._inputs = np.zeros(engine.N_INPUTS)
        self._u = np.zeros(2)
        self._dx = np.zeros(self.n)
        self._y = np.zeros(6)
        self._x = np.zeros(self.n)
        self.live = self._live(xs)
        self.xs, self.u = self._rest(xs, point.theta)

    def evaluate(self, xs: np.ndarray, u: np.ndarray, d: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(derivatives, outputs) of the plant at states xs under u and the disturbances d (those of
        t* unless given): the outputs are what the law measures (theta1, theta2, omega1, omega2: the
        sensor's outputs where the plant has a sensor stage), then the plant's own theta1, theta2,
        which the tube bounds."""
        fns, comp, w = self.fns, self.comp, self.wires
        self._u[:] = u
        self._x[:] = xs
        engine.fill_inputs(self._inputs, w.sel, w.fold, self._u, self.d if d is None else d)
        st = fns.set_real(comp, w.vr_in.ctypes.data, w.vr_in.shape[0], self._inputs.ctypes.data)
        st |= fns.set_time(comp, self.t)
        st |= fns.set_states(comp, self._x.ctypes.data, self.n)
        st |= fns.get_derivatives(comp, self._dx.ctypes.data, self.n)
        st |= fns.get_real(comp, w.vr_x.ctypes.data, 4, self._y.ctypes.data)
        self._y[4:] = self._y[:2]
        if w.sensed:  # the law reads the sensor stage's outputs: its filter's lag is part of the loop
            st |= fns.get_real(comp, w.vr_m.ctypes.data, 4, self._y.ctypes.data)
        if st != 0:
            raise RuntimeError("crtube: analyze: the plant FMU refused a state near the operating point")
        return self._dx.copy(), self._y.copy()

    def jacobian(self, xs: np.ndarray, u: np.ndarray, step: float,
                 disturbances: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Central differences of (derivatives, outputs) in (states, torque), and with
        ``disturbances`` in the disturbances of t* too: two matrices with n + 2 (+ N_DISTURBANCES)
        columns. States, torques and forces bend on a scale of 1 (rad, rad/s, N.m, N)."""
        z = np.concatenate([xs, u, self.d] if disturbances else [xs, u])
        n = self.n
        jf = np.empty((n, z.size))
        jy = np.empty((6, z.size))
        for j in range(z.size):
            dz = step * max(1.0, abs(z[j]))
            zp, zm = z.copy(), z.copy()
            zp[j] += dz
            zm[j] -= dz
            fp, yp = self.evaluate(zp[:n], zp[n:n + 2], zp[n + 2:] if disturbances else None)
            fm, ym = self.evaluate(zm[:n], zm[n:n + 2], zm[n + 2:] if disturbances else None)
            jf[:, j] = (fp - fm) / (2.0 * dz)
            jy[:, j] = (yp - ym) / (2.0 * dz)
        return jf, jy

    def _live(self, xs: np.ndarray) -> np.ndarray:
        """The states that take part in the plant's dynamics. A bench build carries the tendon
        drive's tensions and the sensor filter's states whether or not the scenario has the drive
        or the filter; the one it lacks has derivative 0 and is read by nothing. Such a state is
        not part of the loop: Newton cannot fix it (its rows and columns are zero) and the linear
        loop would show it as an eigenvalue 1 that no input or output touches. It is held where
        the plant starts it."""
        jf, jy = self.jacobian(xs, np.zeros(2), STEP)
        n = self.n
        inert = [j for j in range(n) if not (np.any(jf[j]) or np.any(jf[:, j]) or np.any(jy[:, j]))]
        return np.array([j for j in range(n) if j not in inert], dtype=int)

    def _rest(self, xs: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Newton on (live states, torque): their derivatives 0 and measured theta = theta*
        (live + 2 equations). The plant's equations are nearly linear about rest, so it converges
        in a few steps."""
        u = np.zeros(2)
        live = self.live
        n = live.size
        xs = xs.copy()
        rows = np.concatenate([live, [self.n, self.n + 1]])
        for _ in range(REST_ITERATIONS):
            f, y = self.evaluate(xs, u)
            jf, jy = self.jacobian(xs, u, STEP)
            try:
                dz = np.linalg.solve(np.vstack([jf[np.ix_(live, rows)], jy[:2, rows]]),
                                     np.concatenate([f[live], y[:2] - theta]))
            except np.linalg.LinAlgError:
                self._refuse_drive(u)
                raise RuntimeError(f"crtube: analyze: the plant's rest state at theta = ({theta[0]:.4g}, "
                                   f"{theta[1]:.4g}) rad has a singular Newton matrix (a state that neither the torque nor theta fixes)") from None
            xs[live], u = xs[live] - dz[:n], u - dz[n:]
            # the derivatives' rounding (1e-8 of a stiff rod's accelerations) bounds the residual, not the step
            if np.max(np.abs(dz)) <= REST_TOLERANCE * max(1.0, float(np.max(np.abs(xs)))):
                return xs, u
        raise RuntimeError(f"crtube: analyze: the plant found no rest state at theta = ({theta[0]:.4g}, "
                           f"{theta[1]:.4g}) rad (Newton did not converge)")

    def _refuse_drive(self, u: np.ndarray) -> None:
        """Newton's matrix turns singular where the tendon drive's tensions saturate (the torque no
        longer moves the plant): said as the drive's limit when the torque Newton reached is past
        what a pair delivers (section 2's pair carries u2, section 1's u1 - u2)."""
        drive, pair = self.drive, self.pair
        if drive["model"] == "tendon" and max(abs(u[1]), abs(u[0] - u[1])) > pair:
            raise ValueError(f"drive.T_max: holding the tube's centre at t = {self.t:.4g} s takes more torque than "
                             f"the {pair:.4g} N.m a tendon pair delivers (drive.d = {drive['d']:g}, T0 = "
                             f"{drive['T0']:g}, T_max = {drive['T_max']:g}; the rest state's search reached u = "
                             f"({u[0]:.4g}, {u[1]:.4g}) N.m): the loop has no rest state to linearise there")

    def one_period(self, h: float, substeps: int, integrator: int, step: float) -> Period:
        """The plant's live states over one control period as the loop steps it, linearised at rest.

        At rest every stage of a step sits at the rest state (the derivatives vanish there), so one
        step of dt is exactly linear in (x, u): RK4's x' = R(dt A) x + dt S(dt A) B u with
        R(Z) = I + Z + Z^2/2 + Z^3/6 + Z^4/24, S(Z) = I + Z/2 + Z^2/6 + Z^3/24; ROS2's two stages
        with W = A (stiff.ros2). ``substeps`` of them under the held torque compose."""
        jf, jy = self.jacobian(self.xs, self.u, step, disturbances=True)
        live, n = self.live, self.live.size
        # the torque and the disturbances (held over the period alike) as one input
        a, b = jf[np.ix_(live, live)], jf[live, self.n:]
        dt = h / substeps
        eye = np.eye(n)
        if integrator == stiff.ROS2:
            inv = np.linalg.inv(eye - stiff.GAMMA * dt * a)
            k1x, k1u = inv @ a, inv @ b
            k2x, k2u = inv @ (a @ (eye + dt * k1x) - 2.0 * k1x), inv @ (dt * a @ k1u + b - 2.0 * k1u)
            r, g = eye + dt * (1.5 * k1x + 0.5 * k2x), dt * (1.5 * k1u + 0.5 * k2u)
        else:
            z = dt * a
            z2 = z @ z
            z3 = z2 @ z
            r = eye + z + z2 / 2.0 + z3 / 6.0 + z3 @ z / 24.0
            g = dt * (eye + z / 2.0 + z2 / 6.0 + z3 / 24.0) @ b
        # x after m sub-steps: r^m x + (r^(m-1) + ... + 1) g u, by doubling
        phi, gamma = np.eye(n), np.zeros_like(g)
        power, total, m = r, g, substeps
        while m:
            if m & 1:
                phi, gamma = power @ phi, power @ gamma + total
            total = power @ total + total
            power = power @ power
            m >>= 1
        return Period(phi, gamma[:, :2], jy[:4, live], gamma[:, 2:], jy[4:, live])


def _integrator(sc: Scenario) -> int:
    """The step the loop takes the plant by (simulate's choice): on ModelExchange sim.integrator;
    a Co-Simulation plant of crtube's steps itself the same way, RK4 for the constant-curvature
    plant, ROS2 for the rod (whose doStep's W is the spring-damper part of the Jacobian, not all of it)."""
    rod = sc.plant.get("model") == "rod"
    if sc.sim["interface"] == "ModelExchange":
        return stiff.integrator(sc.sim["integrator"], rod)
    return stiff.ROS2 if rod else stiff.RK4


def _mu_range(cp: np.ndarray, t: float, points: int) -> np.ndarray:
    """The frozen gains: from mu at t* (delta after Tp) to mu_max, geometrically spaced."""
    code = int(cp[Param.law])
    if code not in _MU_LAWS:
        return np.array([math.nan])
    mu_t, _ = law.gain(cp, t)
    lo, hi = sorted((float(mu_t), float(cp[Param.mu_max])))
    return np.array([lo]) if hi <= lo else np.geomspace(lo, hi, max(points, 2))


class _LoopAt(NamedTuple):
    rho: float
    mu: float
    has_mu: bool
    eigenvalue: complex
    states: int
    blocks: tuple[Blocks, ...]    # at each frozen mu
    loops: tuple[np.ndarray, ...]  # closed_loop of each block at the scenario's delay
    rho_by_mu: tuple[float, ...]
    period: Period


def _linear_loop(prep: engine.Prepared, point: _Point, rest: _PlantAtRest, mus, step: float) -> _LoopAt:
    """The linear loop at each frozen mu, at the scenario's delay; the worst of them."""
    period = rest.one_period(prep.h, prep.substeps, _integrator(prep.scenario), step)
    ctl = Controller(prep.scenario)
    best: _LoopAt | None = None
    rhos, all_blocks, loops = [], [], []
    for mu in mus:
        blocks = Blocks(period.phi, period.gamma, period.c, *_law_jacobian(ctl, prep, point, rest, float(mu), step))
        all_blocks.append(blocks)
        loops.append(closed_loop(blocks, prep.dist.delay))
        eig = np.linalg.eigvals(loops[-1])
        k = int(np.argmax(np.abs(eig)))
        rho = float(abs(eig[k]))
        rhos.append(rho)
        if best is None or rho > best.rho:
            lam = complex(eig[k])
            best = _LoopAt(rho, float(mu), not math.isnan(mu), complex(lam.real, abs(lam.imag)), len(eig), (), (),
                           (), period)
    assert best is not None
    return best._replace(blocks=tuple(all_blocks), loops=tuple(loops), rho_by_mu=tuple(rhos))


def _law_jacobian(ctl: Controller, prep: engine.Prepared, point: _Point, rest: _PlantAtRest, mu: float,
                  step: float):
    """(ly, lm, my, mm): central differences of the law's step (torque, next memory) in the measurement
    (theta, omega) and in its memory, at the fixed point, with mu frozen at ``mu``.

    The memory's ``primed`` flag is not a state (held at 1). A memory entry that neither the
    torque nor any other entry depends on (a field another law uses) is dropped: it cannot act on
    the loop, and kept it would show as a spurious eigenvalue 1."""
    cp = prep.cp.copy()
    if not math.isnan(mu):
        cp[Param.delta] = mu  # t* >= Tp: law.gain returns delta, with d mu/dt = 0
    ctl.cp = cp
    mem0 = _fixed_memory(ctl, prep, point, rest)
    y0 = np.array([point.theta[0], point.theta[1], 0.0, 0.0])
    zero = np.zeros(2)
    width = min(law.bounds(cp, i, point.t)[4] for i in range(2))
    states = [j for j in range(mem0.size) if j != Memory.primed]

    def step_law(y, mem):
        ctl.memory = mem
        u = ctl.step(point.t, y[:2], y[2:], point.yr, zero, zero, prep.h, learn=True)
        return np.array(u), ctl.memory.copy()

    def column(vary, x0, j, scale):
        dx = step * max(scale, abs(x0[j]))
        xp, xm = x0.copy(), x0.copy()
        xp[j] += dx
        xm[j] -= dx
        up, mp = vary(xp)
        um, mm_ = vary(xm)
        return (up - um) / (2.0 * dx), (mp - mm_)[states] / (2.0 * dx)

    m = len(states)
    ly, my = np.empty((2, 4)), np.empty((m, 4))
    for j in range(4):
        # theta bends on the scale of the tube's width (z = ln(eps/(1 - eps))), the rest on 1
        ly[:, j], my[:, j] = column(lambda y: step_law(y, mem0.copy()), y0, j, width if j < 2 else 1.0)
    lm, mm = np.empty((2, m)), np.empty((m, m))
    full = mem0.copy()
    for k, j in enumerate(states):
        lm[:, k], mm[:, k] = column(lambda mem: step_law(y0, mem), full, j, 1.0)
    off = mm - np.diag(np.diag(mm))
    active = [k for k in range(m) if np.any(lm[:, k] != 0.0) or np.any(off[:, k] != 0.0)]
    return ly, lm[:, active], my[active], mm[np.ix_(active, active)]


def _fixed_memory(ctl: Controller, prep: engine.Prepared, point: _Point, rest: _PlantAtRest) -> np.ndarray:
    """The law's memory at the operating point: primed on the same sample, the held torque as the
    previous one, weights 0 (their fixed point at s = 0), and the observer's estimate that makes
    the nominal model's acceleration under the held torque vanish (the plant is at rest)."""
    mem = np.zeros(ctl.memory.size)
    th = point.theta
    a1, a2 = law.predicted_acceleration(prep.mp, th[0], th[1], 0.0, 0.0, rest.u[0], rest.u[1])
    if int(ctl.cp[Param.law]) == Law.robust_flex:
        # its observer at the measured state, the held torque over every period of its history
        base = Memory.WEIGHTS + 4 * ctl.neurons
        mem[base + FlexMemory.theta1], mem[base + FlexMemory.theta2] = th
        mem[base + FlexMemory.dist1], mem[base + FlexMemory.dist2] = -a1, -a2
        mem[base + FlexMemory.samples] = 1.0 + FLEX_MAX_DELAY
        mem[base + FlexMemory.drive1], mem[base + FlexMemory.drive2] = rest.u
        for j in range(FLEX_MAX_DELAY + 1):
            mem[base + FlexMemory.U + 2 * j], mem[base + FlexMemory.U + 2 * j + 1] = rest.u
        return mem
    mem[Memory.obs1], mem[Memory.obs2] = -a1, -a2
    mem[Memory.theta_prev1], mem[Memory.theta_prev2] = th
    mem[Memory.u_prev1], mem[Memory.u_prev2] = rest.u
    mem[Memory.primed] = 1.0
    return mem


def closed_loop(b: Blocks, delay: int) -> np.ndarray:
    """The linear loop's one-period matrix with ``delay`` samples of measurement delay: state
    (plant, memory, the measurements of the last ``delay`` samples, newest first)."""
    n, m = b.phi.shape[0], b.mm.shape[0]
    size = loop_size(b, delay)
    a = np.zeros((size, size))
    x, mem, line = slice(0, n), slice(n, n + m), n + m
    if delay == 0:
        a[x, x] = b.phi + b.gamma @ b.ly @ b.c
        a[mem, x] = b.my @ b.c
    else:
        last = slice(line + 4 * (delay - 1), line + 4 * delay)  # y_(k - delay), what the law measures
        a[x, x] = b.phi
        a[x, last] = b.gamma @ b.ly
        a[mem, last] = b.my
        a[line:line + 4, x] = b.c
        for j in range(1, delay):
            a[line + 4 * j:line + 4 * (j + 1), line + 4 * (j - 1):line + 4 * j] = np.eye(4)
    a[x, mem] = b.gamma @ b.lm
    a[mem, mem] = b.mm
    return a


def loop_size(b: Blocks, delay: int) -> int:
    """Rows of ``closed_loop(b, delay)``: the plant's states, the law's memory, 4 measurements per sample of delay."""
    return b.phi.shape[0] + b.mm.shape[0] + 4 * delay


def spectral_radius(b: Blocks, delay: int) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(closed_loop(b, delay)))))


def _delay_margin(blocks: tuple[Blocks, ...], delay: int, rho: float, worst: Blocks) -> int | None:
    """The fewest extra samples of delay that make rho >= 1 at some frozen mu (``worst``: the block
    of the largest rho at the scenario's delay).

    The loop's matrix decides each extra delay at which it has at most SMALL_LOOP rows (its
    eigenvalues cost less there than the sweep). Beyond, a sweep of the loop gain counts the roots
    outside the unit circle at each delay (delay_roots), CHUNK delays at a time, and the matrix
    confirms the first delay with one: rho >= 1 there and < 1 a sample before it (none up to
    MAX_EXTRA_DELAY: rho < 1 there on the worst block). Where the sweep does not settle or the
    matrix does not confirm it, the matrix decides each of those delays in turn."""
    if rho >= 1.0:
        return 0
    rows = loop_size(blocks[0], delay)
    small = min(max(0, (SMALL_LOOP - rows) // 4), MAX_EXTRA_DELAY)
    found = _scan(blocks, delay, 1, small)
    if found is not None or small == MAX_EXTRA_DELAY:
        return found
    sweep = delay_roots.Sweep(blocks, delay, delay + MAX_EXTRA_DELAY)
    for lo in range(small + 1, MAX_EXTRA_DELAY + 1, CHUNK):
        extras = np.arange(lo, min(lo + CHUNK, MAX_EXTRA_DELAY + 1))
        counts = sweep.roots(delay + extras)
        if counts is None:
            return _scan(blocks, delay, lo, MAX_EXTRA_DELAY)
        unstable = np.flatnonzero(np.any(counts > 0, axis=0))
        if unstable.size:
            extra, first = int(extras[unstable[0]]), blocks[int(np.argmax(counts[:, unstable[0]] > 0))]
            confirmed = spectral_radius(first, delay + extra) >= 1.0 and (
                extra == small + 1 or not _unstable_at(blocks, delay + extra - 1))
            return extra if confirmed else _scan(blocks, delay, small + 1, MAX_EXTRA_DELAY)
    last = spectral_radius(worst, delay + MAX_EXTRA_DELAY) < 1.0
    return None if last else _scan(blocks, delay, small + 1, MAX_EXTRA_DELAY)


def _unstable_at(blocks: tuple[Blocks, ...], delay: int) -> bool:
    return any(spectral_radius(b, delay) >= 1.0 for b in blocks)


def _scan(blocks: tuple[Blocks, ...], delay: int, first: int, last: int) -> int | None:
    """The first extra delay in first..last with rho >= 1 at some frozen mu, by the loop's matrix at each."""
    for extra in range(first, last + 1):
        if _unstable_at(blocks, delay + extra):
            return extra
    return None
