/* Physics of the planar two-section constant-curvature continuum robot.
 *
 * Pure functions of parameters and state: no FMI types, no allocation, no globals, so the
 * same code serves the FMI 2.0 glue, any later FMI version and a native test harness.
 * The equations are those of docs/plant-model.md:  M(th) th'' + C(th, om) + K(th) + D om = tau + d.
 */
#ifndef CRTUBE_ROBOT_H
#define CRTUBE_ROBOT_H

typedef enum { MOUNT_STANDING = 0, MOUNT_HANGING = 1, MOUNT_HORIZONTAL = 2 } RobotMounting;

typedef struct {
    double l1, l2;   /* section lengths [m] */
    double m1, m2;   /* tip masses [kg] */
    double E, I;     /* Young's modulus [Pa], second moment of area of the backbone [m^4] */
    double J1, J2;   /* rotary inertia of the end disks [kg m^2] */
    double g;        /* gravitational acceleration [m/s^2] */
    double b1, b2;   /* viscous joint damping [N m s/rad] */
    int mounting;    /* RobotMounting */
} RobotParams;

/* Smooth kernels of constant-curvature kinematics, exact through theta = 0:
 * alpha = (1 - cos t)/t^2, beta = (t - sin t)/t^2, their derivatives, and
 * p = d/dt[(1 - cos t)/t], q = d/dt[sin t / t] with p', q'. */
typedef struct { double a, b, da, db, p, q, dp, dq, s, c; } RobotKernel;

void robot_kernel(double theta, RobotKernel *k);

/* Symmetric inertia matrix, entries M11, M12, M22. */
void robot_mass(const RobotParams *p, const double th[2], double M[3]);

/* Partial derivatives of the inertia entries: dM[0..1] = dM11/dth1, dM11/dth2;
 * dM[2..3] = dM12/dth1, dM12/dth2; dM[4] = dM22/dth2 (M22 does not depend on th1). */
void robot_mass_gradient(const RobotParams *p, const double th[2], double dM[5]);

/* Coriolis/centrifugal vector C(th, om). */
void robot_coriolis(const RobotParams *p, const double th[2], const double om[2], double C[2]);

/* Elastic plus gravity vector K(th) = dU/dth. */
void robot_stiffness(const RobotParams *p, const double th[2], double K[2]);

/* Accelerations for generalised force F = tau + d on the joints and the force tip = (F_x, F_z)
 * on the tip of section 2 (NULL: none), which acts through J^T tip with J = d(x_tip, z_tip)/d(th).
 * Returns 0, or -1 if M is singular. */
int robot_acceleration(const RobotParams *p, const double th[2], const double om[2],
                       const double F[2], const double tip[2], double acc[2]);

/* The drift f = -M^-1 (C + K + D om) and M (entries M11, M12, M22), from one kernel evaluation:
 * what a model-based controller needs (controller/c/ctl_law.c, with its own parameters).
 * Returns 0, or -1 if M is singular (f is then not finite). */
int robot_drift(const RobotParams *p, const double th[2], const double om[2], double f[2], double M[3]);

/* Tip of section 2 in the x-z plane [m]. */
void robot_tip(const RobotParams *p, const double th[2], double *x, double *z);

/* Its Jacobian J = [dx/dth1, dx/dth2, dz/dth1, dz/dth2]: a tip force F does the virtual work of
 * joint torques J^T F. */
void robot_tip_jacobian(const RobotParams *p, const double th[2], double J[4]);

double robot_kinetic_energy(const RobotParams *p, const double th[2], const double om[2]);

/* Gravity plus elastic energy, zero at th = 0. */
double robot_potential_energy(const RobotParams *p, const double th[2]);

/* n classic RK4 steps of length dt on x = (th1, th2, om1, om2) with F and tip held constant.
 * The arithmetic order is fixed (crtube's Python ModelExchange master repeats it exactly).
 * Returns the number of completed steps whose result is finite; x holds the last finite state. */
int robot_rk4(const RobotParams *p, double x[4], const double F[2], const double tip[2], double dt, int n);

#endif
