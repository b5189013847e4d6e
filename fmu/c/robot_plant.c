/* The two-DoF constant-curvature plant's physics (robot.c) behind the shared instance
 * (plant_physics.h). */
#include "crtube_variables.h"
#include "plant_physics.h"
#include "robot.h"

#include "fp_contract.h"

static RobotParams params_of(const double *r, const int *i) {
    /* B_bt, the backbone's Kelvin-Voigt damping, is a damping of theta_i = l_i kappa_i: B_bt/l_i. */
    RobotParams p = {r[VR_l1], r[VR_l2], r[VR_m1], r[VR_m2], r[VR_E], r[VR_I], r[VR_J1], r[VR_J2], r[VR_g],
                     r[VR_b1] + r[VR_B_bt] / r[VR_l1], r[VR_b2] + r[VR_B_bt] / r[VR_l2],
                     i[VR_mounting - CRT_INTEGER_VR0]};
    return p;
}

int plant_derivatives(const double *r, const int *i, const double x[], const double F[2], const double tip[2],
                      double dx[], double *work) {
    (void)work;
    RobotParams p = params_of(r, i);
    dx[0] = x[2];
    dx[1] = x[3];
    return robot_acceleration(&p, x, x + 2, F, tip, dx + 2);
}

void plant_outputs(double *r, const int *i, const double x[], double *work) {
    (void)work;
    RobotParams p = params_of(r, i);
    robot_tip(&p, x, &r[VR_x_tip], &r[VR_z_tip]);
    r[VR_E_kin] = robot_kinetic_energy(&p, x, x + 2);
    r[VR_E_pot] = robot_potential_energy(&p, x);
}

int plant_steps(const double *r, const int *i, double x[], const double F[2], const double tip[2], double dt, int n,
                double *work) {
    (void)work;
    RobotParams p = params_of(r, i);
    return robot_rk4(&p, x, F, tip, dt, n);
}

void plant_sections(const double *r, const int *i, const double x[], double theta[2], double omega[2]) {
    (void)r;
    (void)i;
    theta[0] = x[0], theta[1] = x[1], omega[0] = x[2], omega[1] = x[3];
}

void plant_initialized(double *r, const int *i) {
    (void)r;
    (void)i;
}
