/* The speed of light of a closed-loop step: crtube's plant physics (fmu/c/robot.c), its C control
 * law and reference (controller/c) and the classic RK4 in ONE translation unit, so the compiler
 * inlines across all of them, with nothing else in the loop: no FMI call, no metrics, no record,
 * no monitor kept, no disturbance, no check of the clock. The sources are included, not copied.
 * benchmarks/step_cost.py compiles this with -O2 (the FMU's own build: -O3, file by file) and calls
 * it through ctypes; the fast path runs the same law and plant and ends in the same state.
 */
#include "robot.c"
#include "ctl_law.c"
#include "ctl_reference.c"

#if defined(__GNUC__)
#define EXPORT __attribute__((visibility("default")))
#else
#define EXPORT
#endif

/* n_steps + 1 control steps at t_k = k h of the law cp with the nominal model mp and the
 * reference (kind, p), each but the last followed by substeps RK4 steps of the plant under the
 * held torque (as crtube_all_c_loop). Returns the number of plant steps taken. */
EXPORT long crtube_speed_of_light(const double *cp, const double *mp, const double *plant, int kind,
                                  const double *p, double h, double u_max, long n_steps, int substeps, double *x,
                                  double *mem, double *u) {
    RobotParams model = ctl_model(mp), true_plant = ctl_model(plant);
    double mon[N_MONITOR], yr[2], dyr[2], ddyr[2];
    double dt = h / substeps;
    for (long k = 0; k <= n_steps; k++) {
        double t = k * h;
        ctl_reference(kind, p, NULL, t, yr, dyr, ddyr);
        ctl_step(cp, &model, h, u_max, t, x, x + 2, yr, dyr, ddyr, mem, mon, u);
        if (k == n_steps) break;
        if (robot_rk4(&true_plant, x, u, NULL, dt, substeps) < substeps) return k;
    }
    return n_steps;
}
