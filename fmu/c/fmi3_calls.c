/* FMI 3.0 calls behind FMI 2.0-shaped functions, so that the one compiled co-simulation loop
 * (controller/engine.py), whose function table has FMI 2.0's prototypes, steps an FMI 3.0 FMU
 * too. The loop's instance handle is then a Fmi3Calls: the FMU's instance and the addresses of
 * its functions, which crtube fills from the FMU's binary (controller/plant.py). */
#include <stddef.h>

#include "fmi3FunctionTypes.h"

#if defined(_WIN32)
#define EXPORT __declspec(dllexport)
#else
#define EXPORT __attribute__((visibility("default")))
#endif

typedef struct {
    fmi3Instance instance;
    fmi3SetFloat64TYPE *set_float64;
    fmi3GetFloat64TYPE *get_float64;
    fmi3SetContinuousStatesTYPE *set_states;
    fmi3GetContinuousStateDerivativesTYPE *get_derivatives;
    fmi3DoStepTYPE *do_step;
    fmi3SetTimeTYPE *set_time;
    fmi3CompletedIntegratorStepTYPE *completed_integrator_step;
} Fmi3Calls;

/* What a function the FMU lacks answers: the loop never makes such a call on a binary that lacks
 * it (a Co-Simulation-only FMU has no Model Exchange calls). */
#define MISSING fmi3Error

EXPORT int crt3_set_real(void *c, const unsigned *vr, size_t n, const double *values) {
    Fmi3Calls *f = c;
    return f->set_float64 ? (int)f->set_float64(f->instance, vr, n, values, n) : MISSING;
}

EXPORT int crt3_get_real(void *c, const unsigned *vr, size_t n, double *values) {
    Fmi3Calls *f = c;
    return f->get_float64 ? (int)f->get_float64(f->instance, vr, n, values, n) : MISSING;
}

EXPORT int crt3_set_states(void *c, const double *x, size_t n) {
    Fmi3Calls *f = c;
    return f->set_states ? (int)f->set_states(f->instance, x, n) : MISSING;
}

EXPORT int crt3_get_derivatives(void *c, double *dx, size_t n) {
    Fmi3Calls *f = c;
    return f->get_derivatives ? (int)f->get_derivatives(f->instance, dx, n) : MISSING;
}

/* An FMU that asks to terminate answers Error: the loop has no other way to stop on its word. */
EXPORT int crt3_do_step(void *c, double t, double h, int no_prior) {
    Fmi3Calls *f = c;
    if (!f->do_step) return MISSING;
    fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
    fmi3Float64 last = t;
    fmi3Status st = f->do_step(f->instance, t, h, no_prior ? fmi3True : fmi3False, &event, &terminate, &early, &last);
    return st == fmi3OK && terminate ? fmi3Error : (int)st;
}

EXPORT int crt3_set_time(void *c, double t) {
    Fmi3Calls *f = c;
    return f->set_time ? (int)f->set_time(f->instance, t) : MISSING;
}

/* FMI 2.0's form: the two results as ints (fmi2Boolean), which fmi3Boolean (a bool) is not. */
EXPORT int crt3_completed_integrator_step(void *c, int no_prior, int *enter_event_mode, int *terminate) {
    Fmi3Calls *f = c;
    if (!f->completed_integrator_step) return MISSING;
    fmi3Boolean event = fmi3False, stop = fmi3False;
    fmi3Status st = f->completed_integrator_step(f->instance, no_prior ? fmi3True : fmi3False, &event, &stop);
    *enter_event_mode = event ? 1 : 0;
    *terminate = stop ? 1 : 0;
    return (int)st;
}
