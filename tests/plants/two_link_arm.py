"""A plant FMU crtube's build does not make, for the tests and benchmarks/plant_fmu_cost.py:
`python -m pythonfmu build -f two_link_arm.py` exports it (Co-Simulation, FMI 2.0)."""
import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real


class TwoLinkArm(Fmi2Slave):
    """A rigid planar two-link arm: point masses at the link ends, joint springs, joint torques."""

    description = "Rigid planar two-link arm"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.q1 = self.q2 = self.w1 = self.w2 = 0.0
        self.u1 = self.u2 = 0.0
        self.m1, self.m2, self.l1, self.l2, self.g, self.k = 0.01, 0.01, 0.3, 0.3, 9.81, 2.779
        self.substeps = 10
        for name in ("q1", "q2", "w1", "w2"):
            self.register_variable(Real(name, causality=Fmi2Causality.output))
        for name in ("u1", "u2"):
            self.register_variable(Real(name, causality=Fmi2Causality.input))
        for name in ("m1", "m2", "l1", "l2", "g", "k"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        self.register_variable(Integer("substeps", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.tunable))

    def f(self, x):
        q1, q2, w1, w2 = x
        m1, m2, l1, l2, g = self.m1, self.m2, self.l1, self.l2, self.g
        c2, s2 = math.cos(q2), math.sin(q2)
        M11 = (m1 + m2) * l1 * l1 + m2 * l2 * l2 + 2 * m2 * l1 * l2 * c2
        M12 = m2 * l2 * l2 + m2 * l1 * l2 * c2
        M22 = m2 * l2 * l2
        h = m2 * l1 * l2 * s2
        # angles from the vertical, standing: gravity tips the arm over, the springs hold it
        G1 = -g * ((m1 + m2) * l1 * math.sin(q1) + m2 * l2 * math.sin(q1 + q2))
        G2 = -g * m2 * l2 * math.sin(q1 + q2)
        r1 = self.u1 + h * (2 * w1 * w2 + w2 * w2) - G1 - self.k * q1
        r2 = self.u2 - h * w1 * w1 - G2 - self.k * q2
        det = M11 * M22 - M12 * M12
        return [w1, w2, (M22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det]

    def do_step(self, current_time, step_size):
        dt = step_size / self.substeps
        x = [self.q1, self.q2, self.w1, self.w2]
        for _ in range(self.substeps):
            k1 = self.f(x)
            k2 = self.f([x[i] + dt / 2 * k1[i] for i in range(4)])
            k3 = self.f([x[i] + dt / 2 * k2[i] for i in range(4)])
            k4 = self.f([x[i] + dt * k3[i] for i in range(4)])
            x = [x[i] + dt / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(4)]
        self.q1, self.q2, self.w1, self.w2 = x
        return all(math.isfinite(v) for v in x)
