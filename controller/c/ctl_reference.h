/* Reference trajectories y_r(t) with their first and second derivatives, as
 * controller/references.py evaluates them: a kind (REF_*) and its parameter vector, in that
 * module's layout, and for a table the spline's breaks and coefficients. */
#ifndef CRTUBE_CTL_REFERENCE_H
#define CRTUBE_CTL_REFERENCE_H

#include <stddef.h>

/* A not-a-knot cubic spline through (t, y_r1, y_r2): n_breaks breaks; coeffs[(j * 4 + k) * 2 + i]
 * multiplies (t - breaks[j])^(3 - k) for joint i on [breaks[j], breaks[j + 1]]. */
typedef struct {
    size_t n_breaks;
    const double *breaks;
    const double *coeffs;
} CtlTable;

/* y_r, y_r', y_r'' at t; table is read for REF_TABLE only. */
void ctl_reference(int kind, const double *p, const CtlTable *table, double t, double yr[2], double dyr[2],
                   double ddyr[2]);

#endif
