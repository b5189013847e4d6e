/* Physics of the two-section continuum robot with its backbone as a discretised rod: each
 * section an inextensible planar Kirchhoff rod cut into N rigid segments joined by torsional
 * springs (a pseudo-rigid-body model that tends to the continuum as N grows); docs/rod-plant.md.
 *
 * Pure functions of parameters and state: no FMI types, no allocation, no globals. The 2N
 * joint angles q (joints 0..N-1 in section 1, N..2N-1 in section 2, from the base) obey
 *     M(q) q'' + h(q, q') + K q + D q' = B (tau + d) + J(q)^T F_tip
 * where B puts section i's torque on each of its joints. Scratch memory comes from the caller
 * (ROD_WORK_SIZE doubles), so the same code serves any N.
 */
#ifndef CRTUBE_ROD_H
#define CRTUBE_ROD_H

#include <stddef.h>

/* The codes of robot.h's RobotMounting, so both plants read the same `mounting`. */
typedef enum { ROD_STANDING = 0, ROD_HANGING = 1, ROD_HORIZONTAL = 2 } RodMounting;

typedef struct {
    int segments;      /* N, per section */
    double l1, l2;     /* section lengths [m] */
    double m1, m2;     /* tip (disk) masses [kg] */
    double rho_l;      /* backbone mass per length [kg/m] */
    double E, I;       /* Young's modulus [Pa], second moment of area [m^4] */
    double J1, J2;     /* rotary inertia of the end disks [kg m^2] */
    double g;          /* gravitational acceleration [m/s^2] */
    double b1, b2;     /* damping of each section's bending angle [N m s/rad] */
    double B_bt;       /* Kelvin-Voigt bending damping of the backbone [N m^2 s]: B_bt/ds per joint */
    int mounting;      /* RodMounting */
} RodParams;

/* Doubles of scratch memory that rod_acceleration and rod_ros2 need for N segments per section. */
#define ROD_WORK_SIZE(N) (12 * (N) * (N) + 48 * (N))

/* Accelerations q'' for section torques tau = (tau1 + d1, tau2 + d2) and a tip force
 * F_tip = (Fx, Fz) [N]. Returns 0, or -1 if M is not positive definite (q'' is then not
 * finite). O(N^2) for M, O(N^3) for its Cholesky factorisation. */
int rod_acceleration(const RodParams *p, const double q[], const double qd[], const double tau[2],
                     const double F_tip[2], double qdd[], double *work);

/* Each section's bending angle (the sum of its joint angles; section 2's relative to section 1)
 * and its rate. */
void rod_sections(const RodParams *p, const double q[], const double qd[], double theta[2], double omega[2]);

/* Tip of section 2 in the x-z plane [m]. */
void rod_tip(const RodParams *p, const double q[], double *x, double *z);

double rod_kinetic_energy(const RodParams *p, const double q[], const double qd[]);

/* Gravity plus elastic energy, zero for the straight rod. */
double rod_potential_energy(const RodParams *p, const double q[]);

/* Viscous damping of joint j [N m s/rad]: N b_i (the section's b_i shared as its springs share
 * the stiffness) plus the backbone's Kelvin-Voigt B_bt/ds_i. */
double rod_joint_damping(const RodParams *p, int j);

/* n steps of length dt on x = (q, q'), 4N values, with tau and F_tip held constant, by the
 * two-stage L-stable Rosenbrock-W method ROS2 (gamma = 1 + 1/sqrt 2; order 2 for any W) with W
 * the Jacobian of the spring-damper part at the step's start, -M(q_n)^-1 (K q + D q'): the stiff
 * part is implicit, the rest explicit (docs/rod-plant.md). Returns the number of completed steps
 * whose result is finite; x holds the last finite state. */
int rod_ros2(const RodParams *p, double x[], const double tau[2], const double F_tip[2], double dt, int n,
             double *work);

#endif
