"""``Sweep(blocks, delay, longest).roots(shifts)``: how many roots of the linear loop lie outside the
unit circle at each delay in ``shifts`` (samples), from one sweep of its loop gain.

A uniform delay of D samples gives the loop the characteristic equation det(I - z^-D L(z)) = 0,
L(z) = K(z) P(z) the loop gain broken at the torque (the plant P from torque to measurement, the law
K from measurement to torque): z^-D commutes with K, so it is the same equation whether the D
samples sit on the measurements or the torques, and the same nonzero roots as the loop's one-period
matrix. With f_D(z) = det(I - z^-D L(z)) and the loop stable at the scenario's delay D0, the
argument principle gives the roots of the loop at D outside the circle as minus the winding of
g_D = f_D / f_D0 about 0 along |z| = 1 (f_D and f_D0 share their poles, L's, so the ratio
has none: a law's integrator at z = 1 cancels). The system is real, so half the circle, z = e^(j theta)
with theta in [0, pi], carries half the winding.

The sweep is refined until no sample-to-sample step of log g_D (its phase and its magnitude)
exceeds STEP: a root near the circle turns the phase by about pi within its distance from it, which
a coarser grid shows as a large step. What the sweep cannot settle (a step that will not shrink, a
count that is not a whole non-negative number) is None: the caller decides those delays by the
loop's matrix.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

THETA_MIN = 1e-5          # [rad] the sweep starts this far from z = 1, where an integrator puts L's pole
STEP = math.pi / 4        # the largest step of log g_D (phase and magnitude) of a settled sweep
NEAR_POLE = 0.1           # a pole of L this close to the circle gets sweep points on its own scale
REFINE_ROUNDS = 48        # halvings of a step before the sweep gives up
WHOLE = 0.1               # a half-circle phase change within this many pi of a whole count is settled


class Sweep:
    """The loop gains of ``blocks`` (``analyze.Blocks``, loops stable at ``delay``) on half the unit
    circle, refined as the delays asked about need; ``roots`` counts."""

    def __init__(self, blocks, delay: int, longest: int):
        self._gains = _Gains(blocks)
        self.delay = delay
        self.theta = _first_grid(longest, self._gains.poles)
        self.tr, self.det = self._gains(self.theta)

    def roots(self, shifts: np.ndarray) -> np.ndarray | None:
        """(blocks, shifts) integers: the roots outside the unit circle at each delay in ``shifts``
        (all > the loops' delay, at most ``longest``); None where the sweep does not settle."""
        g = self._ratio(self.theta, self.tr, self.det, shifts)
        steps = np.log(g[..., 1:] / g[..., :-1])
        for _ in range(REFINE_ROUNDS):
            if not np.all(np.isfinite(steps)):
                return None
            rough = np.any(np.abs(steps) > STEP, axis=(0, 1))
            # and the steps beside a rough one: two roots near the circle at one place turn the phase
            # by 2 pi within one step, which looks like none, while their magnitude dips beside it
            split = np.flatnonzero(rough | np.r_[False, rough[:-1]] | np.r_[rough[1:], False])
            if split.size == 0:
                turns = steps.imag.sum(axis=-1) / math.pi   # half the winding in half turns: the winding
                count = -np.rint(turns)
                if np.max(np.abs(turns + count)) > WHOLE or np.any(count < 0):
                    return None
                return count.astype(int)
            mid = 0.5 * (self.theta[split] + self.theta[split + 1])
            tr, det = self._gains(mid)
            gm = self._ratio(mid, tr, det, shifts)
            left, right = np.log(gm / g[..., split]), np.log(g[..., split + 1] / gm)
            at = split + 1
            self.theta = np.insert(self.theta, at, mid)
            self.tr, self.det = np.insert(self.tr, at, tr, axis=-1), np.insert(self.det, at, det, axis=-1)
            g = np.insert(g, at, gm, axis=-1)
            steps[..., split] = left
            steps = np.insert(steps, at, right, axis=-1)
        return None

    def _ratio(self, theta: np.ndarray, tr: np.ndarray, det: np.ndarray, shifts: np.ndarray) -> np.ndarray:
        """g_D = f_D / f_delay, (blocks, shifts, theta), from L's trace and determinant (blocks, theta)."""
        base = np.exp(-1j * self.delay * theta)
        turn = np.exp(-1j * np.outer(shifts, theta))       # z^-D
        f0 = 1.0 - base * tr + base ** 2 * det
        return (1.0 - turn * tr[:, None] + turn ** 2 * det[:, None]) / f0[:, None]


def _first_grid(longest: int, poles: np.ndarray) -> np.ndarray:
    """theta in [THETA_MIN, pi]: steps of at most pi/(8 longest) (z^-D turns by pi/8 or less between
    samples), geometric towards z = 1, and points on each near pole's own scale (its distance from the circle)."""
    uniform = np.linspace(0.0, math.pi, 8 * longest + 1)[1:]
    towards_one = np.geomspace(THETA_MIN, uniform[0], 24)
    near = []
    scale = 2.0 ** np.arange(-2, 7)
    for p in poles:
        r = abs(1.0 - abs(p))
        if r < NEAR_POLE:
            arg = abs(float(np.angle(p)))
            width = max(r, THETA_MIN)
            near.append(np.concatenate([[arg], arg + width * scale, arg - width * scale]))
    theta = np.concatenate([towards_one, uniform, *near])
    return np.unique(theta[(theta >= THETA_MIN) & (theta <= math.pi)])


class _Resolvent:
    """out_b (zI - a_b)^-1 inp_b at many z for a stack of equal-sized systems b, by a complex Schur
    form of each a_b: a triangular solve per z that is as accurate as a direct one (a is not
    diagonalised: a law's history and its integrators are Jordan blocks). The loops are numpy's own
    (einsum), not BLAS calls, whose threads only wait on each other at these sizes."""

    def __init__(self, systems: list[tuple[np.ndarray, np.ndarray, np.ndarray]]):
        k = systems[0][0].shape[0]
        self.t = np.zeros((len(systems), k, k), complex)
        self.inp = np.zeros((len(systems), k, systems[0][1].shape[1]), complex)
        self.out = np.zeros((len(systems), systems[0][2].shape[0], k), complex)
        for j, (a, inp, out) in enumerate(systems):
            if k:
                t, q = scipy.linalg.schur(a, output="complex")
                self.t[j], self.inp[j], self.out[j] = t, q.conj().T @ inp, out @ q
        self.poles = np.diagonal(self.t, axis1=1, axis2=2).ravel()

    def __call__(self, z: np.ndarray) -> np.ndarray:
        """(systems, z, outputs, inputs)."""
        n, k, r = self.inp.shape
        x = np.empty((k, n, z.size, r), complex)
        for i in range(k - 1, -1, -1):
            acc = self.inp[:, i, None, :] + np.einsum("bj,jbzr->bzr", self.t[:, i, i + 1:], x[i + 1:])
            x[i] = acc / (z[None, :] - self.t[:, i, i, None])[..., None]
        return np.einsum("bpk,kbzr->bzpr", self.out, x)


class _Gains:
    """The trace and determinant of each block's 2 x 2 loop gain L = K P at z = e^(j theta), (blocks, theta)."""

    def __init__(self, blocks):
        self.ly = np.array([b.ly for b in blocks])
        self.plant = _Resolvent([(blocks[0].phi, blocks[0].gamma, blocks[0].c)])  # the blocks differ in the law only
        sizes = sorted({b.mm.shape[0] for b in blocks})
        self.groups = [[j for j, b in enumerate(blocks) if b.mm.shape[0] == m] for m in sizes]
        self.laws = [_Resolvent([(blocks[j].mm, blocks[j].my, blocks[j].lm) for j in g]) for g in self.groups]
        self.poles = np.concatenate([self.plant.poles, *(k.poles for k in self.laws)])

    def __call__(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = np.exp(1j * theta)
        p = self.plant(z)[0]                                 # (z, 4, 2)
        k = np.empty((self.ly.shape[0], z.size, 2, 4), complex)
        for group, law in zip(self.groups, self.laws, strict=True):
            k[group] = self.ly[group, None] + law(z)
        loop = np.einsum("bzij,zjk->bzik", k, p)
        tr = loop[..., 0, 0] + loop[..., 1, 1]
        return tr, loop[..., 0, 0] * loop[..., 1, 1] - loop[..., 0, 1] * loop[..., 1, 0]
