"""Direct multiple shooting of  min ∫ uᵀu dt  with box bounds on the node states and on u.

The problem knows nothing of robots: a right-hand side dx/dt = f(x, u; q) written in CasADi,
parameters q, an initial state, a grid of n intervals of length h, bounds on each node's state
and |u_i| <= u_max. Each interval is integrated by ``substeps`` classical RK4 steps, the
arithmetic of crtube's ModelExchange loop, so a sampled optimum replays through the plant FMU
step for step. The torque is held over each interval (``sampled``: the zero-order hold of a
digital controller, cost h Σ uₖᵀuₖ exactly) or linear between the nodes (``continuous``: a
first-order hold converging to the continuous-time optimum, cost (h/3) Σ (uₖ² + uₖuₖ₊₁ + uₖ₊₁²)
exactly). IPOPT solves the NLP.

Speed: one interval's step, its Jacobian and the Hessian of λᵀ·step are three small functions;
the NLP's sparse Jacobian and Hessian are assembled from them mapped over the intervals, so
CasADi never differentiates the whole NLP. A problem with a ``key`` has the three compiled to C
once (h and q are their inputs, so one library serves every scenario of the same structure) and
kept in crtube's cache directory; the compiled code evaluates some 15 times faster than CasADi's
virtual machine.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from crtube.fmu.atomic_write import replacing
from crtube.fmu.build import BuildError, find_compiler
from crtube.fmu.checksum import sha256

from .jit import cache_root

HOLDS = ("sampled", "continuous")
INSTALL_HINT = "pip install 'crtube[optimal]'"
# IPOPT's return statuses, in crtube's vocabulary (controller/status.py); any other is "failed"
_STATUS = {"Solve_Succeeded": "ok", "Solved_To_Acceptable_Level": "ok", "Infeasible_Problem_Detected": "infeasible",
           "Maximum_CpuTime_Exceeded": "timeout", "Maximum_WallTime_Exceeded": "timeout"}
COMPILE_FLAGS = ("-O1", "-fPIC", "-shared", "-ffp-contract=off")
# Compiling takes some 20 s of CPU once per machine and structure (one RK4 step per period), and
# saves some 7 ms of CPU per interval and solve: from this many intervals the first solve pays it back
COMPILE_FROM = 3000
# The feasibility phase: bounds become the penalty SOFT_WEIGHT h Σ miss², and a least miss beyond
# FEASIBILITY_TOL (in the state's units) means that no admissible control keeps them
SOFT_WEIGHT = 1e8
FEASIBILITY_TOL = 1e-6


def casadi():
    """The casadi module, or an ImportError whose message names the extra that installs it."""
    try:
        import casadi as ca
    except ImportError as exc:
        raise ImportError(f"the optimal-control problem needs CasADi with IPOPT: {INSTALL_HINT}") from exc
    return ca


@dataclass
class Problem:
    """One optimal-control problem on the grid t_k = k h, k = 0..n.

    ``rhs(ca, x, u, q)`` returns dx/dt as a CasADi expression, ``q`` its parameters' values;
    ``key`` names the structure of rhs (same key, same expression for any q) so that its compiled
    code can be kept, None to run it uncompiled; ``compiled``: True compiles it now if it is not
    in the cache, False never uses compiled code, None compiles from COMPILE_FROM intervals on. ``lower`` and ``upper`` (n + 1, nx) bound each
    node's state (±inf: free); node 0 is fixed at ``x0``. ``guess_x`` (n + 1, nx) and ``guess_u``
    (controls, nu) start the solver (zeros when None)."""
    rhs: Callable[..., Any]
    x0: np.ndarray
    h: float
    n: int
    nu: int
    lower: np.ndarray
    upper: np.ndarray
    q: np.ndarray = field(default_factory=lambda: np.zeros(0))
    key: str | None = None
    compiled: bool | None = None
    u_max: float = np.inf
    substeps: int = 1
    hold: str = "sampled"
    guess_x: np.ndarray | None = None
    guess_u: np.ndarray | None = None
    tol: float = 1e-10
    max_iter: int = 100  # the paper cases converge in about 20
    names: tuple[str, ...] = ()  # of the state's components, for messages ("x1", ... when empty)
    timeout: float | None = None

    @property
    def nx(self) -> int:
        return len(self.x0)

    def name(self, j: int) -> str:
        return self.names[j] if j < len(self.names) else f"x{j + 1}"

    @property
    def controls(self) -> int:
        """Control values: one per interval (sampled) or one per node (continuous)."""
        return self.n if self.hold == "sampled" else self.n + 1

    @property
    def nz(self) -> int:
        """Variables one interval's step depends on: its start state and its controls."""
        return self.nx + self.nu * (1 if self.hold == "sampled" else 2)


@dataclass
class Solution:
    """The NLP's answer: node states x (n + 1, nx), controls u (Problem.controls, nu), the cost,
    a crtube status (ok, infeasible, failed, timeout) and a message with the solver's status."""
    status: str
    message: str
    x: np.ndarray
    u: np.ndarray
    cost: float
    stats: dict = field(default_factory=dict)


def cost_of(u: np.ndarray, h: float, hold: str) -> float:
    """∫ uᵀu dt of controls u under the hold, exactly."""
    if hold == "sampled":
        return float(h * np.sum(u * u))
    a, b = u[:-1], u[1:]
    return float(h / 3.0 * np.sum(a * a + a * b + b * b))


def interval_functions(ca, p: Problem) -> list:
    """step(z, h, q) -> x_next, step_jac(z, h, q) -> d x_next/dz, step_hess(z, h, q, lam) -> the
    Hessian of lamᵀ x_next in z, for z = (x_k, u_k) (sampled) or (x_k, u_k, u_k+1) (continuous)."""
    z = ca.SX.sym("z", p.nz)
    hs, q, lam = ca.SX.sym("h"), ca.SX.sym("q", len(p.q)), ca.SX.sym("lam", p.nx)
    x, ua = z[:p.nx], z[p.nx:p.nx + p.nu]
    ub = ua if p.hold == "sampled" else z[p.nx + p.nu:]
    dt = hs / p.substeps

    def u_at(tau):  # tau: time since the interval's start
        return ua if p.hold == "sampled" else ua + (ub - ua) * (tau / hs)

    y = x
    for j in range(p.substeps):
        t0 = j * dt
        k1 = p.rhs(ca, y, u_at(t0), q)
        k2 = p.rhs(ca, y + (dt / 2.0) * k1, u_at(t0 + dt / 2.0), q)
        k3 = p.rhs(ca, y + (dt / 2.0) * k2, u_at(t0 + dt / 2.0), q)
        k4 = p.rhs(ca, y + dt * k3, u_at(t0 + dt), q)
        y = y + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    jac = ca.densify(ca.jacobian(y, z))
    hess = ca.densify(ca.hessian(ca.dot(lam, y), z)[0])
    return [ca.Function("step", [z, hs, q], [y]), ca.Function("step_jac", [z, hs, q], [jac]),
            ca.Function("step_hess", [z, hs, q, lam], [hess])]


def _compiled(ca, functions: list, tag: str, compile_new: bool) -> tuple[list, str]:
    """The functions compiled to C, from crtube's cache when the same code was compiled before
    (else compiled now if ``compile_new``); the uncompiled ones (and why) otherwise."""
    tag = tag.replace("-", "_")  # the generator's name is a C identifier
    gen = ca.CodeGenerator(f"crtube_optimal_{tag}", {"with_header": False})
    for f in functions:
        gen.add(f)
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(gen.generate(tmp + os.sep))
        digest = sha256(src.read_bytes() + " ".join(COMPILE_FLAGS).encode())[:20]
        lib = cache_root() / "optimal" / f"{tag}_{digest}.so"
        if not lib.is_file():
            if not compile_new:
                return functions, "uncompiled (not worth compiling for this size)"
            try:
                cc = find_compiler()
                lib.parent.mkdir(parents=True, exist_ok=True)
                # a concurrent process sees the whole library or none
                with replacing(lib) as part:
                    subprocess.run([*cc, *COMPILE_FLAGS, str(src), "-o", str(part), "-lm"], check=True,
                                   capture_output=True, timeout=900)
            except (BuildError, OSError, subprocess.SubprocessError) as exc:
                return functions, f"uncompiled ({type(exc).__name__})"
    return [ca.external(f.name(), str(lib)) for f in functions], "compiled"


def _assembly(ca, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]):
    """The sparsity of the matrix with entries at (rows, cols), duplicates summed, and the constant
    matrix that takes the entries' values (in triplet order) to its nonzeros."""
    sp = ca.Sparsity.triplet(shape[0], shape[1], rows.tolist(), cols.tolist())
    # the position of each triplet among the nonzeros: sp's column-major order, found by lookup
    order = np.lexsort((rows, cols))
    r, c = rows[order], cols[order]
    first = np.ones(len(r), dtype=bool)
    first[1:] = (r[1:] != r[:-1]) | (c[1:] != c[:-1])
    slot = np.empty(len(rows), dtype=np.int64)
    slot[order] = np.cumsum(first) - 1
    gather = ca.DM(ca.Sparsity.triplet(sp.nnz(), len(rows), slot.tolist(), list(range(len(rows)))), 1.0)
    return sp, gather


def _block_indices(p: Problem) -> np.ndarray:
    """(n, nz): the NLP variables each interval's z is made of (w = [vec X, vec U], column-major)."""
    k = np.arange(p.n)[:, None]
    x_idx = k * p.nx + np.arange(p.nx)[None, :]
    base = p.nx * (p.n + 1)
    u_idx = base + k * p.nu + np.arange(p.nu)[None, :]
    if p.hold == "sampled":
        return np.hstack([x_idx, u_idx])
    return np.hstack([x_idx, u_idx, u_idx + p.nu])


def _nlp_functions(ca, p: Problem, symbolic, step, step_jac, step_hess, *, soft: float = 0.0):
    """The NLP's objective, constraints, constraint Jacobian and triangular Hessian of the
    Lagrangian, assembled from the interval functions mapped over the n intervals. The NLP's own
    constraints use the ``symbolic`` step, which CasADi can differentiate (it does, once, for the
    multipliers it reports); the solver's Jacobian and Hessian use ``step_jac`` and ``step_hess``.
    ``soft`` > 0: the node-state bounds become the penalty soft·h·Σ miss² (the feasibility phase)."""
    nx, nu, n, m = p.nx, p.nu, p.n, p.controls
    nw, ng = nx * (n + 1) + nu * m, nx * n
    w, q = ca.MX.sym("w", nw), ca.DM(p.q)
    idx = _block_indices(p)  # (n, nz)
    Z = ca.reshape(w[idx.ravel().tolist()], p.nz, n)  # column k: interval k's z
    X = ca.reshape(w[:nx * (n + 1)], nx, n + 1)
    U = ca.reshape(w[nx * (n + 1):], nu, m)
    g = ca.vec(symbolic.map(n)(Z, p.h, q) - X[:, 1:])
    g_fast = ca.vec(step.map(n)(Z, p.h, q) - X[:, 1:])
    if p.hold == "sampled":
        f = p.h * ca.sumsqr(U)
    else:
        a, b = U[:, :-1], U[:, 1:]
        f = p.h / 3.0 * (ca.sumsqr(a) + ca.sumsqr(b) + ca.sum1(ca.sum2(a * b)))
    # Jacobian of g: each interval's dF/dz, and -I on its end state
    grow = np.arange(ng).reshape(n, nx)
    jr = np.concatenate([np.repeat(grow, p.nz, axis=1).ravel(), grow.ravel()])
    jc = np.concatenate([idx[:, None, :].repeat(nx, axis=1).ravel(), (idx[:, :nx] + nx).ravel()])
    jsp, jgather = _assembly(ca, jr, jc, (ng, nw))
    J = ca.vec(step_jac.map(n)(Z, p.h, q))  # (nx, nz n) by columns: interval k's block is columns k nz ...
    k, i, j = np.meshgrid(np.arange(n), np.arange(nx), np.arange(p.nz), indexing="ij")
    jvals = ca.vertcat(J[((k * p.nz + j) * nx + i).ravel().tolist()], -ca.DM.ones(ng))
    jac = ca.MX(jsp, ca.mtimes(jgather, jvals))
    # Hessian of the Lagrangian: lam_f times the cost's, plus each interval's, upper triangle
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", ng)
    H = step_hess.map(n)(Z, p.h, q, ca.reshape(lam_g, nx, n))  # (nz, nz n)
    iu, ju = np.triu_indices(p.nz)
    hr = idx[:, iu].ravel()
    hc = idx[:, ju].ravel()
    hvals = [ca.vec(H)[(np.arange(n)[:, None] * p.nz * p.nz + ju[None, :] * p.nz + iu[None, :]).ravel().tolist()]]
    base = nx * (n + 1)
    ui = base + np.arange(nu * m)
    if p.hold == "sampled":
        cr, cc_, cv = ui, ui, np.full(len(ui), 2.0 * p.h)
    else:
        node = np.arange(nu * m) // nu
        diag = np.where((node == 0) | (node == m - 1), 2.0 * p.h / 3.0, 4.0 * p.h / 3.0)
        off = ui[:-nu]
        cr = np.concatenate([ui, off])
        cc_ = np.concatenate([ui, off + nu])
        cv = np.concatenate([diag, np.full(len(off), p.h / 3.0)])
    cv = lam_f * ca.DM(cv)
    if soft > 0.0:
        bounded = (np.isfinite(p.lower[1:]) | np.isfinite(p.upper[1:])).ravel()  # node 0 is fixed
        sel = np.arange(nx, nx * (n + 1))[bounded]
        xs = w[sel.tolist()]
        lo, hi = ca.DM(p.lower[1:].ravel()[bounded]), ca.DM(p.upper[1:].ravel()[bounded])
        f = f + soft * p.h * ca.sumsqr(ca.fmax(lo - xs, 0.0) + ca.fmax(xs - hi, 0.0))
        outside = ca.if_else(xs < lo, 1.0, 0.0) + ca.if_else(xs > hi, 1.0, 0.0)
        cr, cc_ = np.concatenate([cr, sel]), np.concatenate([cc_, sel])
        cv = ca.vertcat(cv, lam_f * 2.0 * soft * p.h * outside)
    hsp, hgather = _assembly(ca, np.concatenate([hr, cr]), np.concatenate([hc, cc_]), (nw, nw))
    hvals.append(cv)
    hess = ca.MX(hsp, ca.mtimes(hgather, ca.vertcat(*hvals)))
    empty = ca.MX.sym("p", 0)
    return ({"x": w, "f": f, "g": g},
            {"jac_g": ca.Function("nlp_jac_g", [w, empty], [g_fast, jac], ["x", "p"], ["g", "jac_g_x"]),
             "hess_lag": ca.Function("nlp_hess_l", [w, empty, lam_f, lam_g], [hess],
                                     ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])})


def _refusal(p: Problem) -> str:
    """Why the bounds admit no trajectory at all (x0 outside its node's bounds, lower > upper)."""
    lo, hi = p.lower[0], p.upper[0]
    for j in range(p.nx):
        if not lo[j] <= p.x0[j] <= hi[j]:
            miss = lo[j] - p.x0[j] if p.x0[j] < lo[j] else p.x0[j] - hi[j]
            return (f"the initial state {p.name(j)}(0) = {p.x0[j]:.6g} is outside its bounds "
                    f"[{lo[j]:.6g}, {hi[j]:.6g}] by {miss:.3g}")
    bad = np.argwhere(p.lower > p.upper)
    if len(bad):
        k, j = bad[0]
        return f"the bounds on {p.name(j)} are empty at t = {k * p.h:.6g} s"
    return ""


def solve(p: Problem) -> Solution:
    """Transcribe and solve ``p``; never raises for an infeasible or failed solve (the status says)."""
    if p.hold not in HOLDS:
        raise ValueError(f"hold: {p.hold!r} is not one of {', '.join(HOLDS)}")
    ca = casadi()
    nx, nu, n, m = p.nx, p.nu, p.n, p.controls
    refusal = _refusal(p)
    if refusal:
        return Solution("infeasible", refusal, np.full((n + 1, nx), np.nan), np.full((m, nu), np.nan), np.nan,
                        {"return_status": "not solved: empty bounds"})
    started, cpu0 = time.perf_counter(), time.process_time()
    functions = symbolic = interval_functions(ca, p)
    code = "uncompiled"
    if p.key is not None and p.compiled is not False:
        functions, code = _compiled(ca, symbolic, f"{p.key}_{p.hold}_{p.substeps}",
                                    p.compiled or p.n >= COMPILE_FROM)
    prepared = time.perf_counter()
    gx = np.zeros((n + 1, nx)) if p.guess_x is None else np.clip(p.guess_x, p.lower, p.upper)
    gx[0] = p.x0
    gu = np.zeros((m, nu)) if p.guess_u is None else np.clip(p.guess_u, -p.u_max, p.u_max)
    w0 = np.concatenate([gx.ravel(), gu.ravel()])
    ret, iters, wv, defect = _run(ca, p, symbolic[0], functions, w0, 0.0)
    status, message = _STATUS.get(ret, "failed"), f"IPOPT: {ret} after {iters} iterations"
    if status == "failed":
        status, message, wv = _feasibility(ca, p, symbolic[0], functions, w0, ret, iters, wv)
    x = wv[:nx * (n + 1)].reshape(n + 1, nx)
    u = wv[nx * (n + 1):].reshape(m, nu)
    wall, cpu = time.perf_counter() - started, time.process_time() - cpu0
    info = {"solver": "ipopt", "return_status": ret, "iterations": iters, "wall_time": wall, "cpu_time": cpu,
            "prepare_time": prepared - started, "code": code, "intervals": n, "max_defect": defect}
    return Solution(status, message, x, u, cost_of(u, p.h, p.hold), info)


def _run(ca, p: Problem, symbolic, functions, w0: np.ndarray, soft: float) -> tuple[str, int, np.ndarray, float]:
    """One IPOPT solve from w0: its return status, iterations, solution and largest defect."""
    step, step_jac, step_hess = functions
    nlp, derivatives = _nlp_functions(ca, p, symbolic, step, step_jac, step_hess, soft=soft)
    opts: dict[str, Any] = {**derivatives, "ipopt.tol": p.tol, "ipopt.max_iter": p.max_iter,
                            "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
                            # iterates stay strictly inside the bounds: the tube is kept, not relaxed by 1e-8
                            "ipopt.bound_relax_factor": 0.0, "ipopt.mu_strategy": "adaptive",
                            # the multipliers of p would differentiate the whole NLP once more; there is no p
                            "calc_lam_p": False}
    if p.timeout is not None:
        opts["ipopt.max_wall_time"] = float(p.timeout)
    solver = ca.nlpsol("optimal", "ipopt", nlp, opts)
    free = soft > 0.0  # the feasibility phase: the penalty replaces the bounds
    lo = np.full_like(p.lower, -np.inf) if free else p.lower.copy()
    hi = np.full_like(p.upper, np.inf) if free else p.upper.copy()
    lo[0] = hi[0] = p.x0
    umax = np.full((p.controls, p.nu), p.u_max)
    # w = [vec X, vec U]: node by node, then control by control
    lbw = np.concatenate([lo.ravel(), (-umax).ravel()])
    ubw = np.concatenate([hi.ravel(), umax.ravel()])
    sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=0.0, ubg=0.0)
    stats = solver.stats()
    defect = float(np.max(np.abs(np.asarray(sol["g"])))) if p.n else 0.0
    return (str(stats.get("return_status", "unknown")), int(stats.get("iter_count", -1)),
            np.asarray(sol["x"]).ravel(), defect)


def _feasibility(ca, p: Problem, symbolic, functions, w0, ret: str, iters: int, wv) -> tuple[str, str, np.ndarray]:
    """After a failed solve, the feasibility phase: the bounds on the node states become a steep
    penalty (so every control is admissible), and the least miss says whether any control with
    |u| <= u_max keeps them. A miss beyond FEASIBILITY_TOL is ``infeasible``, naming where and by
    how much; otherwise the problem stays ``failed`` with IPOPT's status."""
    soft_ret, _, ws, _ = _run(ca, p, symbolic, functions, w0, SOFT_WEIGHT)
    x = ws[:p.nx * (p.n + 1)].reshape(p.n + 1, p.nx)
    miss = np.maximum(np.maximum(p.lower - x, x - p.upper), 0.0)
    k, j = (int(i) for i in np.unravel_index(int(np.argmax(miss)), miss.shape))
    if _STATUS.get(soft_ret) == "ok" and miss[k, j] > FEASIBILITY_TOL:
        return "infeasible", (f"no control with |u| <= {p.u_max:g} keeps the bounds: the closest trajectory misses "
                              f"those on {p.name(j)} by {miss[k, j]:.3g} at t = {k * p.h:.6g} s "
                              f"(IPOPT: {ret} after {iters} iterations; feasibility phase: {soft_ret})"), ws
    return "failed", f"IPOPT: {ret} after {iters} iterations (feasibility phase: {soft_ret})", wv
