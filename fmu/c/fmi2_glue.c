/* FMI 2.0 Model Exchange and Co-Simulation interface of the ContinuumRobot plant.
 *
 * This file holds only the FMI API: instance life cycle, the mode machine, value access,
 * FMU state and logging. The physics lives in robot.c; value references, start values and
 * variable kinds come from crtube_variables.h, generated from crtube/fmu/variables.py.
 * Behaviour on bad input is tabulated in docs/fmu.md.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "crtube_variables.h"
#include "robot.h"

#if defined(__clang__)
#pragma clang fp contract(off)
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=off")
#endif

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
static const char *const CATEGORY_NAMES[] = {"logStatusError", "logStatusDiscard", "logCalls"};
#define N_CATEGORIES 3

#define STATE_MAGIC 0x43525442u /* "CRTB" */

/* Everything an FMU state snapshot must restore: plain data, no pointers. */
typedef struct {
    unsigned magic, size;
    double r[CRT_N_REAL];
    int i[CRT_N_INTEGER];
    double last_successful_time;
    int mode;
    int derivatives_valid, outputs_valid; /* cached values of der(...) and of the outputs */
} Snapshot;

typedef struct {
    Snapshot s;
    fmi2Type type;
    unsigned log_mask;
    char *name;
    fmi2CallbackFunctions cb;
} Instance;

/* ---- logging ---------------------------------------------------------------------------- */

static void log_msg(Instance *in, fmi2Status status, unsigned cat, const char *fmt, ...) {
    if (!(in->log_mask & cat) || !in->cb.logger) return;
    char buf[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    int k = 0;
    while ((1u << k) != cat) k++;
    /* The message goes through "%s": a logger may treat it as a printf format. */
    in->cb.logger(in->cb.componentEnvironment, in->name, status, CATEGORY_NAMES[k], "%s", buf);
}

#define FAIL(in, ...) (log_msg((in), fmi2Error, CAT_ERROR, __VA_ARGS__), fmi2Error)

static fmi2Status check_mode(Instance *in, int allowed, const char *fn) {
    if (in->s.mode & allowed) {
        /* tested here, not in log_msg: a varargs call on every FMI call costs a tenth of an RK4 step */
        if (in->log_mask & CAT_CALLS) log_msg(in, fmi2OK, CAT_CALLS, "%s", fn);
        return fmi2OK;
    }
    static const char *const names[] = {"instantiated", "initialization", "event", "continuous-time",
                                        "step-complete", "step-failed", "terminated"};
    int k = 0;
    while ((1 << k) != in->s.mode) k++;
    return FAIL(in, "%s: not allowed in %s mode", fn, names[k]);
}

#define ENTER(c, allowed, fn)                                            \
    Instance *in = (Instance *)(c);                                      \
    if (!in) return fmi2Error;                                           \
    if (check_mode(in, (allowed), (fn)) != fmi2OK) return fmi2Error

/* ---- model glue ------------------------------------------------------------------------- */

static RobotParams params_of(const Instance *in) {
    const double *r = in->s.r;
    RobotParams p = {r[VR_l1], r[VR_l2], r[VR_m1], r[VR_m2], r[VR_E], r[VR_I], r[VR_J1], r[VR_J2],
                     r[VR_g], r[VR_b1], r[VR_b2], in->s.i[VR_mounting - CRT_INTEGER_VR0]};
    return p;
}

static void forces_of(const Instance *in, double F[2]) {
    F[0] = in->s.r[VR_tau1] + in->s.r[VR_d1];
    F[1] = in->s.r[VR_tau2] + in->s.r[VR_d2];
}

static void invalidate(Instance *in) { in->s.derivatives_valid = in->s.outputs_valid = 0; }

static void set_defaults(Instance *in) {
    memcpy(in->s.r, CRT_REAL_START, sizeof in->s.r);
    memcpy(in->s.i, CRT_INTEGER_START, sizeof in->s.i);
    in->s.last_successful_time = in->s.r[VR_time];
    in->s.mode = MODE_INSTANTIATED;
    invalidate(in);
}

/* Derivatives and outputs are computed on demand, once per change of state or input, and
 * apart: a ModelExchange integrator asks only for derivatives, in the hot loop. */
static fmi2Status update_derivatives(Instance *in, const char *fn) {
    if (in->s.derivatives_valid) return fmi2OK;
    RobotParams p = params_of(in);
    double *r = in->s.r, F[2], acc[2];
    const double th[2] = {r[VR_theta1], r[VR_theta2]}, om[2] = {r[VR_omega1], r[VR_omega2]};
    forces_of(in, F);
    if (robot_acceleration(&p, th, om, F, acc) != 0 || !isfinite(acc[0]) || !isfinite(acc[1]))
        return FAIL(in, "%s: accelerations not finite at theta1 = %.16g, theta2 = %.16g, omega1 = %.16g, "
                        "omega2 = %.16g", fn, th[0], th[1], om[0], om[1]);
    r[VR_der_theta1] = om[0];
    r[VR_der_theta2] = om[1];
    r[VR_der_omega1] = acc[0];
    r[VR_der_omega2] = acc[1];
    in->s.derivatives_valid = 1;
    return fmi2OK;
}

static void update_outputs(Instance *in) {
    if (in->s.outputs_valid) return;
    RobotParams p = params_of(in);
    double *r = in->s.r;
    const double th[2] = {r[VR_theta1], r[VR_theta2]}, om[2] = {r[VR_omega1], r[VR_omega2]};
    robot_tip(&p, th, &r[VR_x_tip], &r[VR_z_tip]);
    r[VR_E_kin] = robot_kinetic_energy(&p, th, om);
    r[VR_E_pot] = robot_potential_energy(&p, th);
    in->s.outputs_valid = 1;
}

/* The physical checks of docs/fmu.md; values are already known to be finite. */
static fmi2Status check_parameters(Instance *in, const char *fn) {
    const double *r = in->s.r;
    static const int positive[] = {VR_l1, VR_l2, VR_m1, VR_m2, VR_max_step};
    static const int nonnegative[] = {VR_J1, VR_J2, VR_b1, VR_b2};
    for (size_t k = 0; k < sizeof positive / sizeof *positive; k++)
        if (!(r[positive[k]] > 0.0))
            return FAIL(in, "%s: %s = %.16g must be > 0", fn, CRT_REAL_NAME[positive[k]], r[positive[k]]);
    for (size_t k = 0; k < sizeof nonnegative / sizeof *nonnegative; k++)
        if (!(r[nonnegative[k]] >= 0.0))
            return FAIL(in, "%s: %s = %.16g must be >= 0", fn, CRT_REAL_NAME[nonnegative[k]],
                        r[nonnegative[k]]);
    if (!(r[VR_E] * r[VR_I] > 0.0))
        return FAIL(in, "%s: E*I = %.16g (E = %.16g, I = %.16g) must be > 0", fn, r[VR_E] * r[VR_I],
                    r[VR_E], r[VR_I]);
    int mounting = in->s.i[VR_mounting - CRT_INTEGER_VR0];
    if (mounting < 0 || mounting > 2)
        return FAIL(in, "%s: mounting = %d is unknown (0 standing, 1 hanging, 2 horizontal)", fn, mounting);
    return fmi2OK;
}

/* Which modes may set a variable of each kind (FMI 2.0, section 3.2.3 and 4.2.4). */
static int settable_modes(const Instance *in, int kind) {
    switch (kind) {
    case KIND_PARAMETER:
    case KIND_STATE: return MODE_INSTANTIATED | MODE_INIT;
    case KIND_TUNABLE: return MODE_INSTANTIATED | MODE_INIT | (in->type == fmi2ModelExchange ? MODE_EVENT : MODE_STEP_COMPLETE);
    case KIND_INPUT: return MODE_INSTANTIATED | MODE_INIT | MODE_EVENT | MODE_CONTINUOUS | MODE_STEP_COMPLETE;
    default: return 0;
    }
}

/* ---- common functions ------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    ENTER(c, MODES_ALL, "fmi2SetDebugLogging");
    if (nCategories == 0) {
        in->log_mask = loggingOn ? (CAT_ERROR | CAT_DISCARD | CAT_CALLS) : 0;
        return fmi2OK;
    }
    for (size_t n = 0; n < nCategories; n++) {
        int k = 0;
        while (k < N_CATEGORIES && (!categories[n] || strcmp(categories[n], CATEGORY_NAMES[k]) != 0)) k++;
        if (k == N_CATEGORIES)
            return FAIL(in, "fmi2SetDebugLogging: unknown log category \"%s\"", categories[n] ? categories[n] : "(null)");
        if (loggingOn) in->log_mask |= 1u << k; else in->log_mask &= ~(1u << k);
    }
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    Instance tmp = {0};
    tmp.cb = *functions;
    tmp.name = (char *)(instanceName ? instanceName : "");
    tmp.log_mask = loggingOn ? (CAT_ERROR | CAT_DISCARD) : 0;
    if (!instanceName || !*instanceName) {
        log_msg(&tmp, fmi2Error, CAT_ERROR, "fmi2Instantiate: instanceName is empty");
        return NULL;
    }
    if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
        log_msg(&tmp, fmi2Error, CAT_ERROR, "fmi2Instantiate: fmuType = %d is neither ModelExchange nor CoSimulation", (int)fmuType);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, CRT_GUID) != 0) {
        log_msg(&tmp, fmi2Error, CAT_ERROR, "fmi2Instantiate: fmuGUID = \"%s\" does not match this binary's \"%s\"",
                fmuGUID ? fmuGUID : "(null)", CRT_GUID);
        return NULL;
    }
    Instance *in = (Instance *)functions->allocateMemory(1, sizeof(Instance));
    size_t len = strlen(instanceName) + 1;
    char *name = in ? (char *)functions->allocateMemory(len, 1) : NULL;
    if (!name) {
        if (in) functions->freeMemory(in);
        log_msg(&tmp, fmi2Error, CAT_ERROR, "fmi2Instantiate: out of memory");
        return NULL;
    }
    memcpy(name, instanceName, len);
    *in = tmp;
    in->name = name;
    in->type = fmuType;
    set_defaults(in);
    return in;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *in = (Instance *)c;
    if (!in) return;
    fmi2CallbackFreeMemory release = in->cb.freeMemory;
    release(in->name);
    release(in);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    ENTER(c, MODE_INSTANTIATED, "fmi2SetupExperiment");
    if (!isfinite(startTime)) return FAIL(in, "fmi2SetupExperiment: startTime = %g is not finite", startTime);
    if (stopTimeDefined && !(stopTime >= startTime))
        return FAIL(in, "fmi2SetupExperiment: stopTime = %.16g is before startTime = %.16g", stopTime, startTime);
    in->s.r[VR_time] = startTime;
    in->s.last_successful_time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ENTER(c, MODE_INSTANTIATED, "fmi2EnterInitializationMode");
    in->s.mode = MODE_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ENTER(c, MODE_INIT, "fmi2ExitInitializationMode");
    /* On failure the instance stays in initialization mode, so the parameter can be corrected. */
    if (check_parameters(in, "fmi2ExitInitializationMode") != fmi2OK) return fmi2Error;
    invalidate(in);
    if (update_derivatives(in, "fmi2ExitInitializationMode") != fmi2OK) return fmi2Error;
    in->s.mode = in->type == fmi2ModelExchange ? MODE_EVENT : MODE_STEP_COMPLETE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ENTER(c, MODES_AFTER_INIT, "fmi2Terminate");
    in->s.mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ENTER(c, MODES_ALL, "fmi2Reset");
    set_defaults(in);
    return fmi2OK;
}

/* ---- values ----------------------------------------------------------------------------- */

static fmi2Status check_vr(Instance *in, fmi2ValueReference vr, fmi2ValueReference first, unsigned n,
                           const char *fn) {
    if (vr >= first && vr < first + n) return fmi2OK;
    return FAIL(in, "%s: value reference %u is not a variable of this type", fn, (unsigned)vr);
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    ENTER(c, MODES_READABLE, "fmi2GetReal");
    for (size_t k = 0; k < nvr; k++) {
        if (check_vr(in, vr[k], 0, CRT_N_REAL, "fmi2GetReal") != fmi2OK) return fmi2Error;
        int kind = CRT_REAL_KIND[vr[k]];
        if (kind == KIND_DERIVATIVE && update_derivatives(in, "fmi2GetReal") != fmi2OK) return fmi2Error;
        if (kind == KIND_OUTPUT) update_outputs(in);
        value[k] = in->s.r[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    ENTER(c, MODES_READABLE, "fmi2GetInteger");
    for (size_t k = 0; k < nvr; k++) {
        if (check_vr(in, vr[k], CRT_INTEGER_VR0, CRT_N_INTEGER, "fmi2GetInteger") != fmi2OK) return fmi2Error;
        value[k] = in->s.i[vr[k] - CRT_INTEGER_VR0];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    ENTER(c, MODES_ALL, "fmi2SetReal");
    /* Validate the whole call first: a rejected call changes nothing. */
    for (size_t k = 0; k < nvr; k++) {
        if (check_vr(in, vr[k], 0, CRT_N_REAL, "fmi2SetReal") != fmi2OK) return fmi2Error;
        const char *name = CRT_REAL_NAME[vr[k]];
        if (!(settable_modes(in, CRT_REAL_KIND[vr[k]]) & in->s.mode))
            return FAIL(in, "fmi2SetReal: %s cannot be set in this mode (value %.16g left unset)", name, value[k]);
        if (!isfinite(value[k]))
            return FAIL(in, "fmi2SetReal: %s = %g is not finite; value left unchanged", name, value[k]);
    }
    double saved[CRT_N_REAL];
    memcpy(saved, in->s.r, sizeof saved);
    for (size_t k = 0; k < nvr; k++) in->s.r[vr[k]] = value[k];
    if (in->s.mode & (MODE_EVENT | MODE_STEP_COMPLETE) && check_parameters(in, "fmi2SetReal") != fmi2OK) {
        memcpy(in->s.r, saved, sizeof saved); /* a tunable parameter set to a non-physical value */
        return fmi2Error;
    }
    invalidate(in);
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    ENTER(c, MODES_ALL, "fmi2SetInteger");
    for (size_t k = 0; k < nvr; k++) {
        if (check_vr(in, vr[k], CRT_INTEGER_VR0, CRT_N_INTEGER, "fmi2SetInteger") != fmi2OK) return fmi2Error;
        if (!(settable_modes(in, CRT_INTEGER_KIND[vr[k] - CRT_INTEGER_VR0]) & in->s.mode))
            return FAIL(in, "fmi2SetInteger: %s cannot be set in this mode (value %d left unset)",
                        CRT_INTEGER_NAME[vr[k] - CRT_INTEGER_VR0], value[k]);
    }
    for (size_t k = 0; k < nvr; k++) in->s.i[vr[k] - CRT_INTEGER_VR0] = value[k];
    invalidate(in);
    return fmi2OK;
}

static fmi2Status no_variables_of_type(fmi2Component c, size_t nvr, const char *fn) {
    ENTER(c, MODES_ALL, fn);
    return nvr == 0 ? fmi2OK : FAIL(in, "%s: this model has no variables of that type", fn);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    (void)vr; (void)value;
    return no_variables_of_type(c, nvr, "fmi2GetBoolean");
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)vr; (void)value;
    return no_variables_of_type(c, nvr, "fmi2GetString");
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    (void)vr; (void)value;
    return no_variables_of_type(c, nvr, "fmi2SetBoolean");
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    (void)vr; (void)value;
    return no_variables_of_type(c, nvr, "fmi2SetString");
}

/* ---- FMU state -------------------------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ENTER(c, MODES_ALL, "fmi2GetFMUstate");
    if (!FMUstate) return FAIL(in, "fmi2GetFMUstate: FMUstate is NULL");
    Snapshot *s = (Snapshot *)*FMUstate;
    if (!s && !(s = (Snapshot *)in->cb.allocateMemory(1, sizeof(Snapshot))))
        return FAIL(in, "fmi2GetFMUstate: out of memory");
    *s = in->s;
    s->magic = STATE_MAGIC;
    s->size = sizeof(Snapshot);
    *FMUstate = s;
    return fmi2OK;
}

static fmi2Status restore(Instance *in, const Snapshot *s, const char *fn) {
    if (!s || s->magic != STATE_MAGIC || s->size != sizeof(Snapshot))
        return FAIL(in, "%s: not a state of this FMU", fn);
    in->s = *s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    ENTER(c, MODES_ALL, "fmi2SetFMUstate");
    return restore(in, (const Snapshot *)FMUstate, "fmi2SetFMUstate");
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ENTER(c, MODES_ALL, "fmi2FreeFMUstate");
    if (FMUstate && *FMUstate) {
        in->cb.freeMemory(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)FMUstate;
    ENTER(c, MODES_ALL, "fmi2SerializedFMUstateSize");
    *size = sizeof(Snapshot);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    ENTER(c, MODES_ALL, "fmi2SerializeFMUstate");
    if (!FMUstate) return FAIL(in, "fmi2SerializeFMUstate: FMUstate is NULL");
    if (size < sizeof(Snapshot))
        return FAIL(in, "fmi2SerializeFMUstate: size = %zu is smaller than %zu", size, sizeof(Snapshot));
    memcpy(serializedState, FMUstate, sizeof(Snapshot));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    ENTER(c, MODES_ALL, "fmi2DeSerializeFMUstate");
    Snapshot s;
    if (size != sizeof(Snapshot))
        return FAIL(in, "fmi2DeSerializeFMUstate: size = %zu, expected %zu", size, sizeof(Snapshot));
    memcpy(&s, serializedState, sizeof s);
    if (s.magic != STATE_MAGIC || s.size != sizeof(Snapshot))
        return FAIL(in, "fmi2DeSerializeFMUstate: not a serialized state of this FMU");
    Snapshot *dst = (Snapshot *)*FMUstate;
    if (!dst && !(dst = (Snapshot *)in->cb.allocateMemory(1, sizeof(Snapshot))))
        return FAIL(in, "fmi2DeSerializeFMUstate: out of memory");
    *dst = s;
    *FMUstate = dst;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    ENTER(c, MODES_ALL, "fmi2GetDirectionalDerivative");
    return FAIL(in, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative=false)");
}

/* ---- Model Exchange --------------------------------------------------------------------- */

#define ME_ONLY(in, fn) \
    if ((in)->type != fmi2ModelExchange) return FAIL((in), "%s: this instance is not ModelExchange", (fn))
#define CS_ONLY(in, fn) \
    if ((in)->type != fmi2CoSimulation) return FAIL((in), "%s: this instance is not CoSimulation", (fn))

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    ENTER(c, MODE_EVENT | MODE_CONTINUOUS, "fmi2EnterEventMode");
    ME_ONLY(in, "fmi2EnterEventMode");
    in->s.mode = MODE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    ENTER(c, MODE_EVENT, "fmi2NewDiscreteStates");
    ME_ONLY(in, "fmi2NewDiscreteStates");
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    ENTER(c, MODE_EVENT, "fmi2EnterContinuousTimeMode");
    ME_ONLY(in, "fmi2EnterContinuousTimeMode");
    in->s.mode = MODE_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(c, MODE_CONTINUOUS, "fmi2CompletedIntegratorStep");
    ME_ONLY(in, "fmi2CompletedIntegratorStep");
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    in->s.last_successful_time = in->s.r[VR_time];
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    ENTER(c, MODE_EVENT | MODE_CONTINUOUS, "fmi2SetTime");
    ME_ONLY(in, "fmi2SetTime");
    if (!isfinite(time)) return FAIL(in, "fmi2SetTime: time = %g is not finite", time);
    in->s.r[VR_time] = time;
    return fmi2OK;
}

static const fmi2ValueReference STATE_VR[4] = {VR_theta1, VR_theta2, VR_omega1, VR_omega2};

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    ENTER(c, MODE_CONTINUOUS, "fmi2SetContinuousStates");
    ME_ONLY(in, "fmi2SetContinuousStates");
    if (nx != 4) return FAIL(in, "fmi2SetContinuousStates: nx = %zu, expected 4", nx);
    for (size_t k = 0; k < 4; k++)
        if (!isfinite(x[k]))
            return FAIL(in, "fmi2SetContinuousStates: %s = %g is not finite; states left unchanged",
                        CRT_REAL_NAME[STATE_VR[k]], x[k]);
    for (size_t k = 0; k < 4; k++) in->s.r[STATE_VR[k]] = x[k];
    invalidate(in);
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    ENTER(c, MODES_READABLE, "fmi2GetContinuousStates");
    ME_ONLY(in, "fmi2GetContinuousStates");
    if (nx != 4) return FAIL(in, "fmi2GetContinuousStates: nx = %zu, expected 4", nx);
    for (size_t k = 0; k < 4; k++) x[k] = in->s.r[STATE_VR[k]];
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    ENTER(c, MODES_READABLE, "fmi2GetDerivatives");
    ME_ONLY(in, "fmi2GetDerivatives");
    if (nx != 4) return FAIL(in, "fmi2GetDerivatives: nx = %zu, expected 4", nx);
    if (update_derivatives(in, "fmi2GetDerivatives") != fmi2OK) return fmi2Error;
    dx[0] = in->s.r[VR_der_theta1];
    dx[1] = in->s.r[VR_der_theta2];
    dx[2] = in->s.r[VR_der_omega1];
    dx[3] = in->s.r[VR_der_omega2];
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators;
    ENTER(c, MODES_READABLE, "fmi2GetEventIndicators");
    ME_ONLY(in, "fmi2GetEventIndicators");
    return ni == 0 ? fmi2OK : FAIL(in, "fmi2GetEventIndicators: ni = %zu, this model has none", ni);
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    ENTER(c, MODES_ALL, "fmi2GetNominalsOfContinuousStates");
    ME_ONLY(in, "fmi2GetNominalsOfContinuousStates");
    if (nx != 4) return FAIL(in, "fmi2GetNominalsOfContinuousStates: nx = %zu, expected 4", nx);
    for (size_t k = 0; k < 4; k++) x_nominal[k] = CRT_STATE_NOMINAL[k];
    return fmi2OK;
}

/* ---- Co-Simulation ---------------------------------------------------------------------- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    ENTER(c, MODES_ALL, "fmi2SetRealInputDerivatives");
    return FAIL(in, "fmi2SetRealInputDerivatives: inputs are held constant over a step (canInterpolateInputs=false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    ENTER(c, MODES_ALL, "fmi2GetRealOutputDerivatives");
    return FAIL(in, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder=0)");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(c, MODE_STEP_COMPLETE, "fmi2DoStep");
    CS_ONLY(in, "fmi2DoStep");
    double t = in->s.r[VR_time], h = communicationStepSize;
    if (!(h > 0.0) || !isfinite(h))
        return FAIL(in, "fmi2DoStep: communicationStepSize = %g must be finite and > 0", h);
    if (!(fabs(currentCommunicationPoint - t) <= 1e-12 * fmax(1.0, fabs(t))))
        return FAIL(in, "fmi2DoStep: currentCommunicationPoint = %.16g but the FMU is at time %.16g",
                    currentCommunicationPoint, t);
    /* ceil with a relative slack so that h = 3*max_step, rounded up by one ulp, takes 3 steps. */
    double ratio = h / in->s.r[VR_max_step];
    if (!(ratio <= 1e9))
        return FAIL(in, "fmi2DoStep: communicationStepSize/max_step = %g sub-steps is too many", ratio);
    int n = (int)ceil(ratio * (1.0 - 1e-12));
    if (n < 1) n = 1;
    double dt = h / n, x[4], F[2];
    for (int k = 0; k < 4; k++) x[k] = in->s.r[STATE_VR[k]];
    forces_of(in, F);
    RobotParams p = params_of(in);
    int done = robot_rk4(&p, x, F, dt, n);
    for (int k = 0; k < 4; k++) in->s.r[STATE_VR[k]] = x[k];
    invalidate(in);
    if (done < n) {
        in->s.r[VR_time] = currentCommunicationPoint + done * dt;
        in->s.last_successful_time = in->s.r[VR_time];
        in->s.mode = MODE_STEP_FAILED;
        log_msg(in, fmi2Discard, CAT_DISCARD,
                "fmi2DoStep: state not finite after sub-step %d of %d; kept the last finite state at t = %.16g "
                "(theta1 = %.16g, theta2 = %.16g, omega1 = %.16g, omega2 = %.16g)",
                done + 1, n, in->s.r[VR_time], x[0], x[1], x[2], x[3]);
        return fmi2Discard;
    }
    in->s.r[VR_time] = currentCommunicationPoint + h;
    in->s.last_successful_time = in->s.r[VR_time];
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    ENTER(c, MODES_ALL, "fmi2CancelStep");
    return FAIL(in, "fmi2CancelStep: steps are synchronous (canRunAsynchronuously=false)");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    ENTER(c, MODES_ALL, "fmi2GetStatus");
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    ENTER(c, MODES_ALL, "fmi2GetRealStatus");
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = in->s.last_successful_time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    ENTER(c, MODES_ALL, "fmi2GetIntegerStatus");
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    ENTER(c, MODES_ALL, "fmi2GetBooleanStatus");
    if (s != fmi2Terminated) return fmi2Discard;
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    ENTER(c, MODES_ALL, "fmi2GetStringStatus");
    return fmi2Discard;
}
