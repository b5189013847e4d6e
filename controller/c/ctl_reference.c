/* Reference trajectories; see ctl_reference.h. Each branch is its namesake in
 * controller/references.py's evaluate, with the same operations in the same order. */
#include <math.h>

#include "crtube_law_layout.h"
#include "ctl_reference.h"

#include "fp_contract.h"

static void sine(const double *p, double t, double yr[2], double dyr[2], double ddyr[2]) {
    double s = sin(p[3] * t), c = cos(p[3] * t);
    for (int i = 0; i < 2; i++) {
        yr[i] = p[i] + p[2] * s;
        dyr[i] = p[2] * p[3] * c;
        ddyr[i] = -p[2] * p[3] * p[3] * s;
    }
}

/* Slopes p[3 + n + j] on the segments between the n corners p[3 + j]; right-continuous
 * derivatives, the impulse in y_r'' at a corner ignored. */
static void step_ramp(const double *p, double t, double yr[2], double dyr[2], double ddyr[2]) {
    int n = (int)p[2];
    for (int i = 0; i < 2; i++) {
        double y = p[i], prev = 0.0;
        int seg = 0;
        for (int j = 0; j < n; j++)
            if (t >= p[3 + j]) {
                y += p[3 + n + j] * (p[3 + j] - prev);
                prev = p[3 + j];
                seg = j + 1;
            }
        double slope = p[3 + n + seg];
        yr[i] = y + slope * (t - prev);
        dyr[i] = slope;
        ddyr[i] = 0.0;
    }
}

static void multisine(const double *p, double t, double yr[2], double dyr[2], double ddyr[2]) {
    int n = (int)p[2];
    for (int i = 0; i < 2; i++) yr[i] = p[i], dyr[i] = 0.0, ddyr[i] = 0.0;
    for (int j = 0; j < n; j++) {
        double a = p[3 + 3 * j], w = p[4 + 3 * j], ph = p[5 + 3 * j];
        double s = sin(w * t + ph), c = cos(w * t + ph);
        for (int i = 0; i < 2; i++) {
            yr[i] += a * s;
            dyr[i] += a * w * c;
            ddyr[i] -= a * w * w * s;
        }
    }
}

static void min_jerk(const double *p, double t, double yr[2], double dyr[2], double ddyr[2]) {
    double T = p[5];
    double tau = fmin(fmax((t - p[4]) / T, 0.0), 1.0);
    double shape = tau * (tau * tau) * (10.0 - 15.0 * tau + 6.0 * tau * tau);
    double dshape = 30.0 * tau * tau * ((1.0 - tau) * (1.0 - tau)) / T;
    double ddshape = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (T * T);
    for (int i = 0; i < 2; i++) {
        double d = p[2 + i] - p[i];
        yr[i] = p[i] + d * shape;
        dyr[i] = d * dshape;
        ddyr[i] = d * ddshape;
    }
}

/* Held at its ends outside [t0, t_end] = [p[0], p[1]]. */
static void table(const double *p, const CtlTable *tab, double t, double yr[2], double dyr[2], double ddyr[2]) {
    double tc = fmin(fmax(t, p[0]), p[1]);
    /* the last break <= tc (numpy's searchsorted(side="right") - 1), kept inside the pieces */
    size_t lo = 0, hi = tab->n_breaks;
    while (lo < hi) {
        size_t mid = lo + (hi - lo) / 2;
        if (tab->breaks[mid] <= tc) lo = mid + 1; else hi = mid;
    }
    size_t j = lo == 0 ? 0 : lo - 1;
    if (j > tab->n_breaks - 2) j = tab->n_breaks - 2;
    double x = tc - tab->breaks[j];
    double inside = p[0] <= t && t <= p[1] ? 1.0 : 0.0;
    for (int i = 0; i < 2; i++) {
        const double *c = tab->coeffs + j * 8 + i;
        double c0 = c[0], c1 = c[2], c2 = c[4], c3 = c[6];
        yr[i] = ((c0 * x + c1) * x + c2) * x + c3;
        dyr[i] = inside * ((3.0 * c0 * x + 2.0 * c1) * x + c2);
        ddyr[i] = inside * (6.0 * c0 * x + 2.0 * c1);
    }
}

void ctl_reference(int kind, const double *p, const CtlTable *tab, double t, double yr[2], double dyr[2],
                   double ddyr[2]) {
    switch (kind) {
    case REF_SINE: sine(p, t, yr, dyr, ddyr); break;
    case REF_STEP_RAMP: step_ramp(p, t, yr, dyr, ddyr); break;
    case REF_MULTISINE: multisine(p, t, yr, dyr, ddyr); break;
    case REF_MIN_JERK: min_jerk(p, t, yr, dyr, ddyr); break;
    default: table(p, tab, t, yr, dyr, ddyr);
    }
}
