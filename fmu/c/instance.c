/* The plant instance behind both FMI versions; see instance.h and docs/fmu.md. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "instance.h"
#include "robot.h"

#if defined(__clang__)
#pragma clang fp contract(off)
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=off")
#endif

#define STATE_MAGIC 0x43525442u /* "CRTB" */

static const char *const CATEGORY_NAMES[] = {"logStatusError", "logStatusDiscard", "logCalls"};
#define N_CATEGORIES 3
static const unsigned STATE_VR[4] = {VR_theta1, VR_theta2, VR_omega1, VR_omega2};

/* ---- logging and the mode machine ------------------------------------------------------- */

static void vlog(Core *c, Status status, unsigned category, const char *fmt, va_list ap) {
    if (!(c->log_mask & category) || !c->logger) return;
    char buf[512];
    vsnprintf(buf, sizeof buf, fmt, ap);
    int k = 0;
    while ((1u << k) != category) k++;
    c->logger(c, status, CATEGORY_NAMES[k], buf);
}

void core_log(Core *c, Status status, unsigned category, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vlog(c, status, category, fmt, ap);
    va_end(ap);
}

Status core_fail(Core *c, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vlog(c, ST_ERROR, CAT_ERROR, fmt, ap);
    va_end(ap);
    return ST_ERROR;
}

Status core_enter(Core *c, int allowed, const char *fn) {
    if (c->s.mode & allowed) {
        /* tested here, not in core_log: a varargs call on every FMI call costs a tenth of an RK4 step */
        if (c->log_mask & CAT_CALLS) core_log(c, ST_OK, CAT_CALLS, "%s", fn);
        return ST_OK;
    }
    static const char *const names[] = {"instantiated", "initialization", "event", "continuous-time",
                                        "step-complete", "step-failed", "terminated"};
    int k = 0;
    while ((1 << k) != c->s.mode) k++;
    return core_fail(c, "%s: not allowed in %s mode", fn, names[k]);
}

Status core_set_debug_logging(Core *c, int on, size_t n, const char *const categories[], const char *fn) {
    if (n == 0) {
        c->log_mask = on ? CATS_ALL : 0;
        return ST_OK;
    }
    for (size_t j = 0; j < n; j++) {
        int k = 0;
        while (k < N_CATEGORIES && (!categories[j] || strcmp(categories[j], CATEGORY_NAMES[k]) != 0)) k++;
        if (k == N_CATEGORIES)
            return core_fail(c, "%s: unknown log category \"%s\"", fn, categories[j] ? categories[j] : "(null)");
        if (on) c->log_mask |= 1u << k; else c->log_mask &= ~(1u << k);
    }
    return ST_OK;
}

/* ---- model glue ------------------------------------------------------------------------- */

static RobotParams params_of(const Core *c) {
    const double *r = c->s.r;
    RobotParams p = {r[VR_l1], r[VR_l2], r[VR_m1], r[VR_m2], r[VR_E], r[VR_I], r[VR_J1], r[VR_J2],
                     r[VR_g], r[VR_b1], r[VR_b2], c->s.i[VR_mounting - CRT_INTEGER_VR0]};
    return p;
}

static void forces_of(const Core *c, double F[2]) {
    F[0] = c->s.r[VR_tau1] + c->s.r[VR_d1];
    F[1] = c->s.r[VR_tau2] + c->s.r[VR_d2];
}

static void invalidate(Core *c) { c->s.derivatives_valid = c->s.outputs_valid = 0; }

void core_reset(Core *c) {
    memcpy(c->s.r, CRT_REAL_START, sizeof c->s.r);
    memcpy(c->s.i, CRT_INTEGER_START, sizeof c->s.i);
    c->s.last_successful_time = c->s.r[VR_time];
    c->s.mode = MODE_INSTANTIATED;
    invalidate(c);
}

void core_init(Core *c, int model_exchange, unsigned log_mask, CoreLogger logger) {
    c->model_exchange = model_exchange;
    c->log_mask = log_mask;
    c->logger = logger;
    core_reset(c);
}

/* Derivatives and outputs are computed on demand, once per change of state or input, and
 * apart: a ModelExchange integrator asks only for derivatives, in the hot loop. */
static Status update_derivatives(Core *c, const char *fn) {
    if (c->s.derivatives_valid) return ST_OK;
    RobotParams p = params_of(c);
    double *r = c->s.r, F[2], acc[2];
    const double th[2] = {r[VR_theta1], r[VR_theta2]}, om[2] = {r[VR_omega1], r[VR_omega2]};
    forces_of(c, F);
    if (robot_acceleration(&p, th, om, F, acc) != 0 || !isfinite(acc[0]) || !isfinite(acc[1]))
        return core_fail(c, "%s: accelerations not finite at theta1 = %.16g, theta2 = %.16g, omega1 = %.16g, "
                            "omega2 = %.16g", fn, th[0], th[1], om[0], om[1]);
    r[VR_der_theta1] = om[0];
    r[VR_der_theta2] = om[1];
    r[VR_der_omega1] = acc[0];
    r[VR_der_omega2] = acc[1];
    c->s.derivatives_valid = 1;
    return ST_OK;
}

static void update_outputs(Core *c) {
    if (c->s.outputs_valid) return;
    RobotParams p = params_of(c);
    double *r = c->s.r;
    const double th[2] = {r[VR_theta1], r[VR_theta2]}, om[2] = {r[VR_omega1], r[VR_omega2]};
    robot_tip(&p, th, &r[VR_x_tip], &r[VR_z_tip]);
    r[VR_E_kin] = robot_kinetic_energy(&p, th, om);
    r[VR_E_pot] = robot_potential_energy(&p, th);
    c->s.outputs_valid = 1;
}

/* The bounds of variables.py, generated into CRT_BOUNDS; values are already known to be finite. */
static Status check_parameters(Core *c, const char *fn) {
    for (size_t k = 0; k < CRT_N_BOUNDED; k++) {
        const CrtBound *b = &CRT_BOUNDS[k];
        int integer = b->vr >= CRT_INTEGER_VR0;
        double x = integer ? c->s.i[b->vr - CRT_INTEGER_VR0] : c->s.r[b->vr];
        if ((b->min_exclusive ? x > b->min : x >= b->min) && (b->max_exclusive ? x < b->max : x <= b->max))
            continue;
        if (integer)
            return core_fail(c, "%s: %s = %d %s", fn, CRT_INTEGER_NAME[b->vr - CRT_INTEGER_VR0],
                             c->s.i[b->vr - CRT_INTEGER_VR0], b->problem);
        return core_fail(c, "%s: %s = %.16g %s", fn, CRT_REAL_NAME[b->vr], x, b->problem);
    }
    return ST_OK;
}

/* Which modes may set a variable of each kind (FMI 2.0 sections 3.2.3, 4.2.4; FMI 3.0 alike). */
static int settable_modes(const Core *c, int kind) {
    switch (kind) {
    case KIND_PARAMETER:
    case KIND_STATE: return MODE_INSTANTIATED | MODE_INIT;
    case KIND_TUNABLE: return MODE_INSTANTIATED | MODE_INIT | (c->model_exchange ? MODE_EVENT : MODE_STEP_COMPLETE);
    case KIND_INPUT: return MODE_INSTANTIATED | MODE_INIT | MODE_EVENT | MODE_CONTINUOUS | MODE_STEP_COMPLETE;
    default: return 0;
    }
}

/* ---- life cycle ------------------------------------------------------------------------- */

Status core_start(Core *c, double start, int stop_defined, double stop, const char *fn) {
    if (!isfinite(start)) return core_fail(c, "%s: startTime = %g is not finite", fn, start);
    if (stop_defined && !(stop >= start))
        return core_fail(c, "%s: stopTime = %.16g is before startTime = %.16g", fn, stop, start);
    c->s.r[VR_time] = start;
    c->s.last_successful_time = start;
    return ST_OK;
}

Status core_exit_initialization(Core *c, const char *fn) {
    /* On failure the instance stays in initialization mode, so the parameter can be corrected. */
    if (check_parameters(c, fn) != ST_OK) return ST_ERROR;
    invalidate(c);
    if (update_derivatives(c, fn) != ST_OK) return ST_ERROR;
    c->s.mode = c->model_exchange ? MODE_EVENT : MODE_STEP_COMPLETE;
    return ST_OK;
}

/* ---- values ----------------------------------------------------------------------------- */

static Status check_vr(Core *c, unsigned vr, unsigned first, unsigned n, const char *fn) {
    if (vr >= first && vr < first + n) return ST_OK;
    return core_fail(c, "%s: value reference %u is not a variable of this type", fn, vr);
}

Status core_get_reals(Core *c, const unsigned vr[], size_t n, double values[], const char *fn) {
    for (size_t k = 0; k < n; k++) {
        if (check_vr(c, vr[k], 0, CRT_N_REAL, fn) != ST_OK) return ST_ERROR;
        int kind = CRT_REAL_KIND[vr[k]];
        if (kind == KIND_DERIVATIVE && update_derivatives(c, fn) != ST_OK) return ST_ERROR;
        if (kind == KIND_OUTPUT) update_outputs(c);
        values[k] = c->s.r[vr[k]];
    }
    return ST_OK;
}

Status core_set_reals(Core *c, const unsigned vr[], size_t n, const double values[], const char *fn) {
    int tunable = 0;
    /* Validate the whole call first: a rejected call changes nothing. */
    for (size_t k = 0; k < n; k++) {
        if (check_vr(c, vr[k], 0, CRT_N_REAL, fn) != ST_OK) return ST_ERROR;
        const char *name = CRT_REAL_NAME[vr[k]];
        if (!(settable_modes(c, CRT_REAL_KIND[vr[k]]) & c->s.mode))
            return core_fail(c, "%s: %s cannot be set in this mode (value %.16g left unset)", fn, name, values[k]);
        if (!isfinite(values[k]))
            return core_fail(c, "%s: %s = %g is not finite; value left unchanged", fn, name, values[k]);
        tunable |= CRT_REAL_KIND[vr[k]] == KIND_TUNABLE;
    }
    double saved[CRT_N_REAL];
    memcpy(saved, c->s.r, sizeof saved);
    for (size_t k = 0; k < n; k++) c->s.r[vr[k]] = values[k];
    /* After initialization only a tunable parameter can leave the bounds: the others are fixed. */
    if (tunable && c->s.mode & (MODE_EVENT | MODE_STEP_COMPLETE) && check_parameters(c, fn) != ST_OK) {
        memcpy(c->s.r, saved, sizeof saved);
        return ST_ERROR;
    }
    invalidate(c);
    return ST_OK;
}

Status core_get_integers(Core *c, const unsigned vr[], size_t n, int values[], const char *fn) {
    for (size_t k = 0; k < n; k++) {
        if (check_vr(c, vr[k], CRT_INTEGER_VR0, CRT_N_INTEGER, fn) != ST_OK) return ST_ERROR;
        values[k] = c->s.i[vr[k] - CRT_INTEGER_VR0];
    }
    return ST_OK;
}

Status core_set_integers(Core *c, const unsigned vr[], size_t n, const int values[], const char *fn) {
    for (size_t k = 0; k < n; k++) {
        if (check_vr(c, vr[k], CRT_INTEGER_VR0, CRT_N_INTEGER, fn) != ST_OK) return ST_ERROR;
        if (!(settable_modes(c, CRT_INTEGER_KIND[vr[k] - CRT_INTEGER_VR0]) & c->s.mode))
            return core_fail(c, "%s: %s cannot be set in this mode (value %d left unset)", fn,
                             CRT_INTEGER_NAME[vr[k] - CRT_INTEGER_VR0], values[k]);
    }
    for (size_t k = 0; k < n; k++) c->s.i[vr[k] - CRT_INTEGER_VR0] = values[k];
    invalidate(c);
    return ST_OK;
}

Status core_none_of_type(Core *c, size_t n, const char *fn) {
    return n == 0 ? ST_OK : core_fail(c, "%s: this model has no variables of that type", fn);
}

/* ---- Model Exchange --------------------------------------------------------------------- */

Status core_set_time(Core *c, double t, const char *fn) {
    if (!isfinite(t)) return core_fail(c, "%s: time = %g is not finite", fn, t);
    c->s.r[VR_time] = t;
    return ST_OK;
}

Status core_set_states(Core *c, const double x[], size_t nx, const char *fn) {
    if (nx != 4) return core_fail(c, "%s: nx = %zu, expected 4", fn, nx);
    for (size_t k = 0; k < 4; k++)
        if (!isfinite(x[k]))
            return core_fail(c, "%s: %s = %g is not finite; states left unchanged", fn, CRT_REAL_NAME[STATE_VR[k]],
                             x[k]);
    for (size_t k = 0; k < 4; k++) c->s.r[STATE_VR[k]] = x[k];
    invalidate(c);
    return ST_OK;
}

Status core_get_states(Core *c, double x[], size_t nx, const char *fn) {
    if (nx != 4) return core_fail(c, "%s: nx = %zu, expected 4", fn, nx);
    for (size_t k = 0; k < 4; k++) x[k] = c->s.r[STATE_VR[k]];
    return ST_OK;
}

Status core_get_derivatives(Core *c, double dx[], size_t nx, const char *fn) {
    if (nx != 4) return core_fail(c, "%s: nx = %zu, expected 4", fn, nx);
    if (update_derivatives(c, fn) != ST_OK) return ST_ERROR;
    dx[0] = c->s.r[VR_der_theta1];
    dx[1] = c->s.r[VR_der_theta2];
    dx[2] = c->s.r[VR_der_omega1];
    dx[3] = c->s.r[VR_der_omega2];
    return ST_OK;
}

Status core_get_nominals(Core *c, double x[], size_t nx, const char *fn) {
    if (nx != 4) return core_fail(c, "%s: nx = %zu, expected 4", fn, nx);
    for (size_t k = 0; k < 4; k++) x[k] = CRT_STATE_NOMINAL[k];
    return ST_OK;
}

/* ---- Co-Simulation ---------------------------------------------------------------------- */

Status core_do_step(Core *c, double t0, double h, double *last_successful_time, const char *fn) {
    double t = c->s.r[VR_time];
    if (!(h > 0.0) || !isfinite(h)) return core_fail(c, "%s: communicationStepSize = %g must be finite and > 0", fn, h);
    if (!(fabs(t0 - t) <= 1e-12 * fmax(1.0, fabs(t))))
        return core_fail(c, "%s: currentCommunicationPoint = %.16g but the FMU is at time %.16g", fn, t0, t);
    /* ceil with a relative slack so that h = 3*max_step, rounded up by one ulp, takes 3 steps. */
    double ratio = h / c->s.r[VR_max_step];
    if (!(ratio <= 1e9)) return core_fail(c, "%s: communicationStepSize/max_step = %g sub-steps is too many", fn, ratio);
    int n = (int)ceil(ratio * (1.0 - 1e-12));
    if (n < 1) n = 1;
    double dt = h / n, x[4], F[2];
    for (int k = 0; k < 4; k++) x[k] = c->s.r[STATE_VR[k]];
    forces_of(c, F);
    RobotParams p = params_of(c);
    int done = robot_rk4(&p, x, F, dt, n);
    for (int k = 0; k < 4; k++) c->s.r[STATE_VR[k]] = x[k];
    invalidate(c);
    if (done < n) {
        c->s.r[VR_time] = t0 + done * dt;
        c->s.last_successful_time = c->s.r[VR_time];
        c->s.mode = MODE_STEP_FAILED;
        if (last_successful_time) *last_successful_time = c->s.last_successful_time;
        core_log(c, ST_DISCARD, CAT_DISCARD,
                 "%s: state not finite after sub-step %d of %d; kept the last finite state at t = %.16g "
                 "(theta1 = %.16g, theta2 = %.16g, omega1 = %.16g, omega2 = %.16g)",
                 fn, done + 1, n, c->s.r[VR_time], x[0], x[1], x[2], x[3]);
        return ST_DISCARD;
    }
    c->s.r[VR_time] = t0 + h;
    c->s.last_successful_time = c->s.r[VR_time];
    if (last_successful_time) *last_successful_time = c->s.last_successful_time;
    return ST_OK;
}

/* ---- FMU state -------------------------------------------------------------------------- */

void core_save(const Core *c, Snapshot *s) {
    *s = c->s;
    s->magic = STATE_MAGIC;
    s->size = sizeof(Snapshot);
}

Status core_restore(Core *c, const Snapshot *s, const char *fn) {
    if (!s || s->magic != STATE_MAGIC || s->size != sizeof(Snapshot))
        return core_fail(c, "%s: not a state of this FMU", fn);
    c->s = *s;
    return ST_OK;
}

Status core_check_serialized(Core *c, const void *bytes, size_t size, const char *fn) {
    Snapshot s;
    if (size != sizeof(Snapshot)) return core_fail(c, "%s: size = %zu, expected %zu", fn, size, sizeof(Snapshot));
    memcpy(&s, bytes, sizeof s);
    if (s.magic != STATE_MAGIC || s.size != sizeof(Snapshot))
        return core_fail(c, "%s: not a serialized state of this FMU", fn);
    return ST_OK;
}
