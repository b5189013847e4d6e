/* The plant instance, independent of the FMI version: values, mode machine, parameter and
 * input checks, derivatives, outputs, the co-simulation step and FMU-state snapshots.
 *
 * fmi2_glue.c and fmi3_glue.c adapt it to their API (types, callbacks, function names); the
 * behaviour on bad input that docs/fmu.md tabulates lives here, once. Status values equal both
 * fmi2Status and fmi3Status (OK 0, Warning 1, Discard 2, Error 3).
 */
#ifndef CRTUBE_INSTANCE_H
#define CRTUBE_INSTANCE_H

#include <stddef.h>

#include "crtube_variables.h"

typedef enum { ST_OK = 0, ST_WARNING = 1, ST_DISCARD = 2, ST_ERROR = 3 } Status;

typedef enum {
    MODE_INSTANTIATED = 1 << 0,
    MODE_INIT = 1 << 1,
    MODE_EVENT = 1 << 2,
    MODE_CONTINUOUS = 1 << 3,
    MODE_STEP_COMPLETE = 1 << 4,
    MODE_STEP_FAILED = 1 << 5,
    MODE_TERMINATED = 1 << 6,
} Mode;

#define MODES_ALL 0x7f
#define MODES_AFTER_INIT (MODE_EVENT | MODE_CONTINUOUS | MODE_STEP_COMPLETE | MODE_STEP_FAILED | MODE_TERMINATED)
#define MODES_READABLE (MODE_INIT | MODES_AFTER_INIT)

/* Log categories, in the order of <LogCategories> in modelDescription.xml. */
enum { CAT_ERROR = 1 << 0, CAT_DISCARD = 1 << 1, CAT_CALLS = 1 << 2 };
#define CATS_STATUS (CAT_ERROR | CAT_DISCARD)
#define CATS_ALL (CAT_ERROR | CAT_DISCARD | CAT_CALLS)

/* Everything an FMU state snapshot restores: plain data, no pointers. */
typedef struct {
    unsigned magic, size;
    double r[CRT_N_REAL];
    int i[CRT_N_INTEGER];
    double last_successful_time;
    int mode;
    int derivatives_valid, outputs_valid; /* cached der(...) and outputs are current */
} Snapshot;

typedef struct Core Core;

/* The adapter's way of delivering one formatted message to the importer. */
typedef void (*CoreLogger)(Core *c, Status status, const char *category, const char *message);

struct Core {
    Snapshot s;
    int model_exchange;
    unsigned log_mask;
    CoreLogger logger;
};

void core_init(Core *c, int model_exchange, unsigned log_mask, CoreLogger logger);
void core_reset(Core *c);

void core_log(Core *c, Status status, unsigned category, const char *fmt, ...);
Status core_fail(Core *c, const char *fmt, ...); /* logs in logStatusError, returns ST_ERROR */
Status core_enter(Core *c, int allowed_modes, const char *fn);
Status core_set_debug_logging(Core *c, int on, size_t n, const char *const categories[], const char *fn);

Status core_start(Core *c, double start_time, int stop_defined, double stop_time, const char *fn);
Status core_exit_initialization(Core *c, const char *fn); /* to event mode (ME) or step mode (CS) */

Status core_get_reals(Core *c, const unsigned vr[], size_t n, double values[], const char *fn);
Status core_set_reals(Core *c, const unsigned vr[], size_t n, const double values[], const char *fn);
Status core_get_integers(Core *c, const unsigned vr[], size_t n, int values[], const char *fn);
Status core_set_integers(Core *c, const unsigned vr[], size_t n, const int values[], const char *fn);
Status core_none_of_type(Core *c, size_t n, const char *fn);

Status core_set_time(Core *c, double t, const char *fn);
Status core_set_states(Core *c, const double x[], size_t nx, const char *fn);
Status core_get_states(Core *c, double x[], size_t nx, const char *fn);
Status core_get_derivatives(Core *c, double dx[], size_t nx, const char *fn);
Status core_get_nominals(Core *c, double x[], size_t nx, const char *fn);

/* fmi*DoStep: n = ceil(h/max_step) RK4 sub-steps with inputs held; ST_DISCARD keeps the last
 * finite state at *last_successful_time. */
Status core_do_step(Core *c, double t, double h, double *last_successful_time, const char *fn);

void core_save(const Core *c, Snapshot *s);
Status core_restore(Core *c, const Snapshot *s, const char *fn);
Status core_check_serialized(Core *c, const void *bytes, size_t size, const char *fn);

#endif
