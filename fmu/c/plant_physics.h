/* What a plant's physics gives the shared plant instance (plant_instance.c), which does the rest
 * the same way for every plant: values, bounds, the mode machine's calls, FMU states, the
 * co-simulation step and its behaviour on bad input. Implemented per plant, apart from its pure
 * physics: robot_plant.c (robot.c), rod_plant.c (rod.c).
 *
 * r: the real values by value reference (crtube_variables.h's VR_ names), i: the integers by
 * value reference less CRT_INTEGER_VR0; x: the CRT_N_STATES continuous states in
 * CRT_STATE_VR order; work: CRT_WORK_SIZE doubles of scratch memory.
 */
#ifndef CRTUBE_PLANT_PHYSICS_H
#define CRTUBE_PLANT_PHYSICS_H

/* dx/dt at x under the joint torques F = tau + d and the tip force tip = (F_tip_x, F_tip_z);
 * returns 0, or -1 where the physics has no finite answer. */
int plant_derivatives(const double *r, const int *i, const double x[], const double F[2], const double tip[2],
                      double dx[], double *work);

/* The outputs (the tip, the energies, and what else the plant reports) into r. */
void plant_outputs(double *r, const int *i, const double x[], double *work);

/* n steps of dt of the plant's co-simulation integrator (robot.c: classic RK4, rod.c: ROS2)
 * from x with F and tip held; returns the steps whose result is finite, x holding the last
 * finite state. */
int plant_steps(const double *r, const int *i, double x[], const double F[2], const double tip[2], double dt, int n,
                double *work);

/* The sections' bending angles and rates at x, for messages. */
void plant_sections(const double *r, const int *i, const double x[], double theta[2], double omega[2]);

/* Once the parameters are checked, as initialization ends: what the plant derives from them. */
void plant_initialized(double *r, const int *i);

#endif
