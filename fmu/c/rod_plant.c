/* The discretised-rod plant's physics (rod.c) behind the shared instance (plant_physics.h).
 * N = ROD_SEGMENTS is fixed at build time, in the generated header. */
#include "crtube_variables.h"
#include "plant_physics.h"
#include "rod.h"

#include "fp_contract.h"

#define N_JOINTS (2 * ROD_SEGMENTS)

/* The build sizes the instance's scratch memory (CRT_WORK_SIZE) for rod.c's needs. */
typedef char work_size_is_rods[CRT_WORK_SIZE >= ROD_WORK_SIZE(ROD_SEGMENTS) ? 1 : -1];

static RodParams params_of(const double *r, const int *i) {
    RodParams p = {ROD_SEGMENTS, r[VR_l1], r[VR_l2], r[VR_m1], r[VR_m2], r[VR_rho_l], r[VR_E], r[VR_I],
                   r[VR_J1], r[VR_J2], r[VR_g], r[VR_b1], r[VR_b2], r[VR_B_bt], i[VR_mounting - CRT_INTEGER_VR0]};
    return p;
}

int plant_derivatives(const double *r, const int *i, const double x[], const double F[2], const double tip[2],
                      double dx[], double *work) {
    RodParams p = params_of(r, i);
    for (int k = 0; k < N_JOINTS; k++) dx[k] = x[N_JOINTS + k];
    return rod_acceleration(&p, x, x + N_JOINTS, F, tip, dx + N_JOINTS, work);
}

void plant_outputs(double *r, const int *i, const double x[], double *work) {
    (void)work;
    RodParams p = params_of(r, i);
    double th[2], om[2];
    rod_sections(&p, x, x + N_JOINTS, th, om);
    r[VR_theta1] = th[0];
    r[VR_theta2] = th[1];
    r[VR_omega1] = om[0];
    r[VR_omega2] = om[1];
    rod_tip(&p, x, &r[VR_x_tip], &r[VR_z_tip]);
    r[VR_E_kin] = rod_kinetic_energy(&p, x, x + N_JOINTS);
    r[VR_E_pot] = rod_potential_energy(&p, x);
}

int plant_steps(const double *r, const int *i, double x[], const double F[2], const double tip[2], double dt, int n,
                double *work) {
    RodParams p = params_of(r, i);
    return rod_ros2(&p, x, F, tip, dt, n, work);
}

void plant_sections(const double *r, const int *i, const double x[], double theta[2], double omega[2]) {
    RodParams p = params_of(r, i);
    rod_sections(&p, x, x + N_JOINTS, theta, omega);
}

void plant_initialized(double *r, const int *i) {
    (void)i;
    /* theta_i_start bends section i evenly (constant curvature) on top of the joints' start values. */
    const double per_joint[2] = {r[VR_theta1_start] / ROD_SEGMENTS, r[VR_theta2_start] / ROD_SEGMENTS};
    for (int k = 0; k < N_JOINTS; k++) r[CRT_STATE_VR[k]] += per_joint[k >= ROD_SEGMENTS];
}
