/* Physics of the discretised-rod continuum robot; see rod.h and docs/rod-plant.md.
 *
 * Geometry. Section i (length l_i, ds_i = l_i/N) has its N joints at the midpoints of N equal
 * pieces, s = (j + 1/2) ds_i from the section's base; each joint lumps the bending stiffness of
 * its piece, k_i = E I/ds_i. Between two joints lies a rigid body (joint j's body reaches to
 * joint j + 1; the last of section 1 is half a piece of each section, the last of section 2 half
 * a piece ending at the tip); the half piece before the first joint is clamped. The midpoint
 * placement makes the polygon of the bodies the arc's midpoint rule: errors fall as 1/N^2.
 *
 * Angles. Body b's absolute angle from the straight robot (+z, towards +x) is
 * phi_b = q_0 + ... + q_b, its tangent t_b = (sin phi_b, cos phi_b) and normal
 * n_b = dt_b/dphi = (cos phi_b, -sin phi_b). Everything is a sum of angles, sines and cosines:
 * nothing divides by an angle, so q = 0 is exact.
 *
 * Each body is lumped, about its own joint, into a mass m, a first moment h along its tangent and
 * a second moment I (the rod's rho L^3/3, a tip mass at its distance squared, a disk's J).
 * M is built by the composite-rigid-body recursion from the tip, the velocity terms and gravity
 * by the recursive Newton-Euler equations at q'' = 0, and M q'' = rhs is solved by Cholesky.
 */
#include <math.h>
#include <stddef.h>

#include "rod.h"

#include "fp_contract.h"

/* Planar moment of a force b at lever a, positive in the sense of the bending angle
 * (from +z towards +x): a_z b_x - a_x b_z. */
static inline double moment(double ax, double az, double bx, double bz) { return az * bx - ax * bz; }

/* Gravity vector (x, z) of the mounting. */
static void gravity(const RodParams *p, double *gx, double *gz) {
    *gx = p->mounting == ROD_HORIZONTAL ? -p->g : 0.0;
    *gz = p->mounting == ROD_HORIZONTAL ? 0.0 : p->mounting == ROD_HANGING ? p->g : -p->g;
}

static double piece(const RodParams *p, int section) { return (section ? p->l2 : p->l1) / p->segments; }

/* Length of body b, and its mass, first and second moment about its joint. */
typedef struct { double L, m, h, I; } Body;

static Body body(const RodParams *p, int b) {
    int N = p->segments;
    double ds1 = piece(p, 0), ds2 = piece(p, 1);
    Body B;
    B.L = b < N - 1 ? ds1 : b == N - 1 ? 0.5 * (ds1 + ds2) : b < 2 * N - 1 ? ds2 : 0.5 * ds2;
    double mr = p->rho_l * B.L;
    B.m = mr;
    B.h = 0.5 * mr * B.L;
    B.I = mr * B.L * B.L / 3.0;
    if (b == N - 1 || b == 2 * N - 1) { /* the end disk of a section, on the backbone at s = l_i */
        double m = b == N - 1 ? p->m1 : p->m2, J = b == N - 1 ? p->J1 : p->J2;
        double d = b == N - 1 ? 0.5 * ds1 : B.L;
        B.m += m;
        B.h += m * d;
        B.I += m * d * d + J;
    }
    return B;
}

/* Rest position of joint 0: the clamped half piece along +z. */
static double base_z(const RodParams *p) { return 0.5 * piece(p, 0); }

/* Sine and cosine of each body's absolute angle, and its angular rate (qd may be NULL). */
static void absolute(int n, const double q[], const double qd[], double s[], double c[], double Om[]) {
    double phi = 0.0, om = 0.0;
    for (int b = 0; b < n; b++) {
        phi += q[b];
        s[b] = sin(phi);
        c[b] = cos(phi);
        if (qd) {
            om += qd[b];
            Om[b] = om;
        }
    }
}

static double joint_stiffness(const RodParams *p, int j) { return p->E * p->I / piece(p, j >= p->segments); }

double rod_joint_damping(const RodParams *p, int j) {
    int section = j >= p->segments;
    return p->segments * (section ? p->b2 : p->b1) + p->B_bt / piece(p, section);
}

/* M(q) (lower triangle, row-major: M[b n + k] for k <= b) and rhs = B tau + J^T F_tip - h - K q - D q'
 * at (q, q'); scratch: 5 n doubles. */
static void rod_terms(const RodParams *p, const double q[], const double qd[], const double tau[2],
                      const double F_tip[2], double M[], double rhs[], double *scratch) {
    const int N = p->segments, n = 2 * N;
    double *s = scratch, *c = s + n, *Om = c + n, *apx = Om + n, *apz = apx + n;
    double gx, gz;
    gravity(p, &gx, &gz);
    absolute(n, q, qd, s, c, Om);

    /* Forward: acceleration of each joint at q'' = 0 (centripetal only, as every phi'' is 0). */
    double ax = 0.0, az = 0.0;
    for (int b = 0; b < n; b++) {
        apx[b] = ax;
        apz[b] = az;
        double w = Om[b] * Om[b] * body(p, b).L;
        ax -= w * s[b];
        az -= w * c[b];
    }

    /* Backward from the tip: the composite of bodies b..n-1 about joint b (mass Mc, first
     * moment S, second moment Ic) gives M's column b; the net of inertial force minus gravity and
     * tip force beyond joint b (Fx, Fz) and its moment about the joint give h_b. The tip force
     * enters as minus an inertial force. */
    double Mc = 0.0, Sx = 0.0, Sz = 0.0, Ic = 0.0, Fx = -F_tip[0], Fz = -F_tip[1], Nb = 0.0;
    for (int b = n - 1; b >= 0; b--) {
        Body B = body(p, b);
        double dx = B.L * s[b], dz = B.L * c[b]; /* joint b to joint b + 1 */
        Ic += 2.0 * (dx * Sx + dz * Sz) + Mc * B.L * B.L + B.I;
        Sx += Mc * dx + B.h * s[b];
        Sz += Mc * dz + B.h * c[b];
        Mc += B.m;
        /* M[k][b] for k <= b: Ic + (p_b - p_k) . S, the lever summed body by body. */
        double ex = 0.0, ez = 0.0;
        M[b * n + b] = Ic;
        for (int k = b - 1; k >= 0; k--) {
            double L = body(p, k).L;
            ex += L * s[k];
            ez += L * c[k];
            M[b * n + k] = Ic + ex * Sx + ez * Sz;
        }
        double rx = apx[b] - gx, rz = apz[b] - gz, w = Om[b] * Om[b] * B.h;
        Nb += moment(dx, dz, Fx, Fz) + B.h * moment(s[b], c[b], rx, rz);
        Fx += B.m * rx - w * s[b];
        Fz += B.m * rz - w * c[b];
        rhs[b] = tau[b >= N] - Nb - joint_stiffness(p, b) * q[b] - rod_joint_damping(p, b) * qd[b];
    }
}

/* Cholesky A = L L^T in place (lower triangle, row-major); 0, or -1 if A is not positive definite. */
static int cholesky(int n, double A[]) {
    for (int j = 0; j < n; j++) {
        double *Aj = A + j * n;
        for (int k = 0; k < j; k++) {
            double *Ak = A + k * n, sum = Aj[k];
            for (int i = 0; i < k; i++) sum -= Aj[i] * Ak[i];
            Aj[k] = sum / Ak[k];
        }
        double d = Aj[j];
        for (int i = 0; i < j; i++) d -= Aj[i] * Aj[i];
        if (!(d > 0.0)) return -1;
        Aj[j] = sqrt(d);
    }
    return 0;
}

/* x <- (L L^T)^-1 x, the two triangular solves. */
static void cholesky_solve(int n, const double L[], double x[]) {
    for (int j = 0; j < n; j++) {
        double sum = x[j];
        for (int i = 0; i < j; i++) sum -= L[j * n + i] * x[i];
        x[j] = sum / L[j * n + j];
    }
    for (int j = n - 1; j >= 0; j--) {
        double sum = x[j];
        for (int i = j + 1; i < n; i++) sum -= L[i * n + j] * x[i];
        x[j] = sum / L[j * n + j];
    }
}

int rod_acceleration(const RodParams *p, const double q[], const double qd[], const double tau[2],
                     const double F_tip[2], double qdd[], double *work) {
    const int n = 2 * p->segments;
    double *M = work, *scratch = M + n * n;
    rod_terms(p, q, qd, tau, F_tip, M, qdd, scratch);
    if (cholesky(n, M) != 0) {
        for (int i = 0; i < n; i++) qdd[i] = NAN;
        return -1;
    }
    cholesky_solve(n, M, qdd);
    return 0;
}

void rod_sections(const RodParams *p, const double q[], const double qd[], double theta[2], double omega[2]) {
    const int N = p->segments;
    for (int i = 0; i < 2; i++) {
        double t = 0.0, w = 0.0;
        for (int j = i * N; j < (i + 1) * N; j++) {
            t += q[j];
            w += qd[j];
        }
        theta[i] = t;
        omega[i] = w;
    }
}

void rod_tip(const RodParams *p, const double q[], double *x, double *z) {
    double phi = 0.0, px = 0.0, pz = base_z(p);
    for (int b = 0; b < 2 * p->segments; b++) {
        double L = body(p, b).L;
        phi += q[b];
        px += L * sin(phi);
        pz += L * cos(phi);
    }
    *x = px;
    *z = pz;
}

double rod_kinetic_energy(const RodParams *p, const double q[], const double qd[]) {
    /* Body b: its joint moves at v, it turns at Om: T_b = m v.v/2 + Om h (v . n_b) + I Om^2/2. */
    double phi = 0.0, om = 0.0, vx = 0.0, vz = 0.0, T = 0.0;
    for (int b = 0; b < 2 * p->segments; b++) {
        Body B = body(p, b);
        phi += q[b];
        om += qd[b];
        double nx = cos(phi), nz = -sin(phi);
        T += 0.5 * B.m * (vx * vx + vz * vz) + om * B.h * (vx * nx + vz * nz) + 0.5 * B.I * om * om;
        vx += om * B.L * nx;
        vz += om * B.L * nz;
    }
    return T;
}

double rod_potential_energy(const RodParams *p, const double q[]) {
    /* Displacements from the straight rod, with cos(phi) - 1 = -2 sin^2(phi/2): nothing cancels. */
    const int N = p->segments;
    double gx, gz;
    gravity(p, &gx, &gz);
    double phi = 0.0, dx = 0.0, dz = 0.0, Ug = 0.0, Ue = 0.0;
    for (int b = 0; b < 2 * N; b++) {
        Body B = body(p, b);
        phi += q[b];
        double h = sin(0.5 * phi), tx = sin(phi), tz = -2.0 * h * h;
        Ug -= gx * (B.m * dx + B.h * tx) + gz * (B.m * dz + B.h * tz);
        dx += B.L * tx;
        dz += B.L * tz;
        Ue += 0.5 * p->E * p->I / piece(p, b >= N) * q[b] * q[b];
    }
    return Ug + Ue;
}

static int all_finite(const double x[], int n) {
    for (int i = 0; i < n; i++)
        if (!isfinite(x[i])) return 0;
    return 1;
}

/* One ROS2 step from x = (q, v), n joints. With W = [[0, I], [-M0^-1 K, -M0^-1 D]] (M0 = M(q_n)),
 * each stage solves (I - g dt W) k = r; its velocity half is
 *     (M0 + g dt D + (g dt)^2 K) k_v = M0 r_v - g dt K r_q,   k_q = r_q + g dt k_v,
 * with one Cholesky factor S of that SPD matrix for both stages (K, D diagonal). Stage 1 needs
 * M0 r_v = rhs(x_n) only; stage 2 evaluates the full dynamics at x_n + dt k1. */
static int ros2_step(const RodParams *p, const double x[], const double tau[2], const double F[2], double dt,
                     double xn[], double *work) {
    const int n = 2 * p->segments, nx = 2 * n;
    const double g = 1.0 + 1.0 / sqrt(2.0), gdt = g * dt;
    double *M0 = work, *S = M0 + n * n, *My = S + n * n, *k1 = My + n * n, *k2 = k1 + nx, *y = k2 + nx;
    double *r = y + nx, *a = r + n, *scratch = a + n;
    const double *v = x + n;
    rod_terms(p, x, v, tau, F, M0, r, scratch);
    for (int j = 0; j < n; j++) {
        for (int k = 0; k <= j; k++) S[j * n + k] = M0[j * n + k];
        S[j * n + j] += gdt * rod_joint_damping(p, j) + gdt * gdt * joint_stiffness(p, j);
    }
    if (cholesky(n, S) != 0) return -1;

    double *kq1 = k1, *kv1 = k1 + n, *kq2 = k2, *kv2 = k2 + n;
    for (int j = 0; j < n; j++) kv1[j] = r[j] - gdt * joint_stiffness(p, j) * v[j];
    cholesky_solve(n, S, kv1);
    for (int j = 0; j < n; j++) kq1[j] = v[j] + gdt * kv1[j];

    for (int i = 0; i < nx; i++) y[i] = x[i] + dt * k1[i];
    rod_terms(p, y, y + n, tau, F, My, a, scratch);
    if (cholesky(n, My) != 0) return -1;
    cholesky_solve(n, My, a);
    /* r_q = v(y) - 2 k1_q into kq2, r_v = a(y) - 2 k1_v into a; then M0 r_v - g dt K r_q. */
    for (int j = 0; j < n; j++) {
        kq2[j] = y[n + j] - 2.0 * kq1[j];
        a[j] -= 2.0 * kv1[j];
    }
    for (int j = 0; j < n; j++) {
        double sum = 0.0;
        for (int k = 0; k < n; k++) sum += (k <= j ? M0[j * n + k] : M0[k * n + j]) * a[k];
        kv2[j] = sum - gdt * joint_stiffness(p, j) * kq2[j];
    }
    cholesky_solve(n, S, kv2);
    for (int j = 0; j < n; j++) kq2[j] += gdt * kv2[j];
    for (int i = 0; i < nx; i++) xn[i] = x[i] + (1.5 * dt) * k1[i] + (0.5 * dt) * k2[i];
    return 0;
}

int rod_ros2(const RodParams *p, double x[], const double tau[2], const double F[2], double dt, int steps,
             double *work) {
    const int nx = 4 * p->segments;
    double *xn = work, *scratch = xn + nx;
    for (int step = 0; step < steps; step++) {
        if (ros2_step(p, x, tau, F, dt, xn, scratch) != 0 || !all_finite(xn, nx)) return step;
        for (int i = 0; i < nx; i++) x[i] = xn[i];
    }
    return steps;
}
