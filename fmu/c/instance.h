/* What a model offers the FMI glue (fmi2_glue.c, fmi3_glue.c) beside its FmuModel; the plants
 * implement it in plant_instance.c, the controller in controller/c/ctl_instance.c. The behaviour on
 * bad input that docs/fmu.md tabulates lives there, once for both FMI versions. A model without
 * Model Exchange (FmuModel.interfaces) still defines its functions: the call table of
 * fmu_core.c refuses them before they are reached.
 *
 * Each function takes the instance's FmuCore, whose mode fmu_enter has checked against the
 * call, and the API function's name for messages.
 */
#ifndef CRTUBE_INSTANCE_H
#define CRTUBE_INSTANCE_H

#include <stddef.h>

#include "fmu_core.h"

extern const FmuModel MODEL;

Status model_start(FmuCore *c, double start_time, int stop_defined, double stop_time, const char *fn);
/* The parameter checks before leaving initialization mode; the caller changes the mode. */
Status model_exit_initialization(FmuCore *c, const char *fn);

Status model_get_reals(FmuCore *c, const unsigned vr[], size_t n, double values[], const char *fn);
Status model_set_reals(FmuCore *c, const unsigned vr[], size_t n, const double values[], const char *fn);
Status model_get_integers(FmuCore *c, const unsigned vr[], size_t n, int values[], const char *fn);
Status model_set_integers(FmuCore *c, const unsigned vr[], size_t n, const int values[], const char *fn);
/* values: n Booleans of size bytes each (fmu_boolean_at, fmu_boolean_put). */
Status model_get_booleans(FmuCore *c, const unsigned vr[], size_t n, void *values, size_t size, const char *fn);
Status model_set_booleans(FmuCore *c, const unsigned vr[], size_t n, const void *values, size_t size,
                          const char *fn);

double model_time(const FmuCore *c);
Status model_set_time(FmuCore *c, double t, const char *fn);
Status model_set_states(FmuCore *c, const double x[], size_t nx, const char *fn);
Status model_get_states(FmuCore *c, double x[], size_t nx, const char *fn);
Status model_get_derivatives(FmuCore *c, double dx[], size_t nx, const char *fn);
Status model_get_nominals(FmuCore *c, double x[], size_t nx, const char *fn);

/* fmi*DoStep from the FMU's time t over h; sets c->last_successful_time, and on ST_DISCARD
 * the mode to step-failed. */
Status model_do_step(FmuCore *c, double t, double h, const char *fn);

#endif
