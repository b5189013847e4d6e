/* FMI 2.0 Model Exchange and Co-Simulation interface of the ContinuumRobot plant.
 *
 * Only the FMI 2.0 API lives here: its types, the importer's callbacks (all memory comes from
 * them), the varargs logger and the function names. The instance's behaviour is instance.c,
 * shared with the FMI 3.0 interface; the physics is robot.c.
 */
#include <string.h>

#include "fmi2Functions.h"
#include "instance.h"

typedef struct {
    Core core; /* first: a Core* is an Instance* */
    char *name;
    fmi2CallbackFunctions cb;
} Instance;

static void deliver(Core *c, Status status, const char *category, const char *message) {
    Instance *in = (Instance *)c;
    /* The message goes through "%s": a logger may treat it as a printf format. */
    if (in->cb.logger)
        in->cb.logger(in->cb.componentEnvironment, in->name, (fmi2Status)status, category, "%s", message);
}

#define ENTER(c, allowed, fn)                                                   \
    Instance *in = (Instance *)(c);                                             \
    if (!in) return fmi2Error;                                                  \
    if (core_enter(&in->core, (allowed), (fn)) != ST_OK) return fmi2Error
#define ME_ONLY(in, fn) \
    if (!(in)->core.model_exchange) return (fmi2Status)core_fail(&(in)->core, "%s: this instance is not ModelExchange", (fn))
#define CS_ONLY(in, fn) \
    if ((in)->core.model_exchange) return (fmi2Status)core_fail(&(in)->core, "%s: this instance is not CoSimulation", (fn))
#define RET(expr) return (fmi2Status)(expr)

/* ---- common functions ------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    ENTER(c, MODES_ALL, "fmi2SetDebugLogging");
    RET(core_set_debug_logging(&in->core, loggingOn, nCategories, categories, "fmi2SetDebugLogging"));
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    /* A stack instance, to report what is wrong before anything is allocated. */
    Instance tmp;
    memset(&tmp, 0, sizeof tmp);
    tmp.cb = *functions;
    tmp.name = (char *)(instanceName ? instanceName : "");
    core_init(&tmp.core, fmuType == fmi2ModelExchange, loggingOn ? CATS_STATUS : 0, deliver);
    if (!instanceName || !*instanceName) {
        core_fail(&tmp.core, "fmi2Instantiate: instanceName is empty");
        return NULL;
    }
    if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
        core_fail(&tmp.core, "fmi2Instantiate: fmuType = %d is neither ModelExchange nor CoSimulation", (int)fmuType);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, CRT_GUID) != 0) {
        core_fail(&tmp.core, "fmi2Instantiate: fmuGUID = \"%s\" does not match this binary's \"%s\"",
                  fmuGUID ? fmuGUID : "(null)", CRT_GUID);
        return NULL;
    }
    Instance *in = (Instance *)functions->allocateMemory(1, sizeof(Instance));
    size_t len = strlen(instanceName) + 1;
    char *name = in ? (char *)functions->allocateMemory(len, 1) : NULL;
    if (!name) {
        if (in) functions->freeMemory(in);
        core_fail(&tmp.core, "fmi2Instantiate: out of memory");
        return NULL;
    }
    memcpy(name, instanceName, len);
    *in = tmp;
    in->name = name;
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
    RET(core_start(&in->core, startTime, stopTimeDefined, stopTime, "fmi2SetupExperiment"));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ENTER(c, MODE_INSTANTIATED, "fmi2EnterInitializationMode");
    in->core.s.mode = MODE_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ENTER(c, MODE_INIT, "fmi2ExitInitializationMode");
    RET(core_exit_initialization(&in->core, "fmi2ExitInitializationMode"));
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ENTER(c, MODES_AFTER_INIT, "fmi2Terminate");
    in->core.s.mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ENTER(c, MODES_ALL, "fmi2Reset");
    core_reset(&in->core);
    return fmi2OK;
}

/* ---- values ----------------------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    ENTER(c, MODES_READABLE, "fmi2GetReal");
    RET(core_get_reals(&in->core, vr, nvr, value, "fmi2GetReal"));
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    ENTER(c, MODES_READABLE, "fmi2GetInteger");
    RET(core_get_integers(&in->core, vr, nvr, value, "fmi2GetInteger"));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    ENTER(c, MODES_ALL, "fmi2SetReal");
    RET(core_set_reals(&in->core, vr, nvr, value, "fmi2SetReal"));
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    ENTER(c, MODES_ALL, "fmi2SetInteger");
    RET(core_set_integers(&in->core, vr, nvr, value, "fmi2SetInteger"));
}

#define NO_VARIABLES(name, value_type)                                                            \
    fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, value_type value[]) { \
        (void)vr; (void)value;                                                                    \
        ENTER(c, MODES_ALL, #name);                                                               \
        RET(core_none_of_type(&in->core, nvr, #name));                                            \
    }
NO_VARIABLES(fmi2GetBoolean, fmi2Boolean)
NO_VARIABLES(fmi2GetString, fmi2String)
NO_VARIABLES(fmi2SetBoolean, const fmi2Boolean)
NO_VARIABLES(fmi2SetString, const fmi2String)

/* ---- FMU state -------------------------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ENTER(c, MODES_ALL, "fmi2GetFMUstate");
    if (!FMUstate) RET(core_fail(&in->core, "fmi2GetFMUstate: FMUstate is NULL"));
    Snapshot *s = (Snapshot *)*FMUstate;
    if (!s && !(s = (Snapshot *)in->cb.allocateMemory(1, sizeof(Snapshot))))
        RET(core_fail(&in->core, "fmi2GetFMUstate: out of memory"));
    core_save(&in->core, s);
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    ENTER(c, MODES_ALL, "fmi2SetFMUstate");
    RET(core_restore(&in->core, (const Snapshot *)FMUstate, "fmi2SetFMUstate"));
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
    if (!FMUstate) RET(core_fail(&in->core, "fmi2SerializeFMUstate: FMUstate is NULL"));
    if (size < sizeof(Snapshot))
        RET(core_fail(&in->core, "fmi2SerializeFMUstate: size = %zu is smaller than %zu", size, sizeof(Snapshot)));
    memcpy(serializedState, FMUstate, sizeof(Snapshot));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    ENTER(c, MODES_ALL, "fmi2DeSerializeFMUstate");
    if (core_check_serialized(&in->core, serializedState, size, "fmi2DeSerializeFMUstate") != ST_OK) return fmi2Error;
    Snapshot *dst = (Snapshot *)*FMUstate;
    if (!dst && !(dst = (Snapshot *)in->cb.allocateMemory(1, sizeof(Snapshot))))
        RET(core_fail(&in->core, "fmi2DeSerializeFMUstate: out of memory"));
    memcpy(dst, serializedState, sizeof(Snapshot));
    *FMUstate = dst;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    ENTER(c, MODES_ALL, "fmi2GetDirectionalDerivative");
    RET(core_fail(&in->core, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative=false)"));
}

/* ---- Model Exchange --------------------------------------------------------------------- */

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    ENTER(c, MODE_EVENT | MODE_CONTINUOUS, "fmi2EnterEventMode");
    ME_ONLY(in, "fmi2EnterEventMode");
    in->core.s.mode = MODE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    ENTER(c, MODE_EVENT, "fmi2NewDiscreteStates");
    ME_ONLY(in, "fmi2NewDiscreteStates");
    memset(info, 0, sizeof *info); /* no discrete states, no time events */
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    ENTER(c, MODE_EVENT, "fmi2EnterContinuousTimeMode");
    ME_ONLY(in, "fmi2EnterContinuousTimeMode");
    in->core.s.mode = MODE_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(c, MODE_CONTINUOUS, "fmi2CompletedIntegratorStep");
    ME_ONLY(in, "fmi2CompletedIntegratorStep");
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    in->core.s.last_successful_time = in->core.s.r[VR_time];
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    ENTER(c, MODE_EVENT | MODE_CONTINUOUS, "fmi2SetTime");
    ME_ONLY(in, "fmi2SetTime");
    RET(core_set_time(&in->core, time, "fmi2SetTime"));
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    ENTER(c, MODE_CONTINUOUS, "fmi2SetContinuousStates");
    ME_ONLY(in, "fmi2SetContinuousStates");
    RET(core_set_states(&in->core, x, nx, "fmi2SetContinuousStates"));
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    ENTER(c, MODES_READABLE, "fmi2GetContinuousStates");
    ME_ONLY(in, "fmi2GetContinuousStates");
    RET(core_get_states(&in->core, x, nx, "fmi2GetContinuousStates"));
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    ENTER(c, MODES_READABLE, "fmi2GetDerivatives");
    ME_ONLY(in, "fmi2GetDerivatives");
    RET(core_get_derivatives(&in->core, dx, nx, "fmi2GetDerivatives"));
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators;
    ENTER(c, MODES_READABLE, "fmi2GetEventIndicators");
    ME_ONLY(in, "fmi2GetEventIndicators");
    RET(ni == 0 ? ST_OK : core_fail(&in->core, "fmi2GetEventIndicators: ni = %zu, this model has none", ni));
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    ENTER(c, MODES_ALL, "fmi2GetNominalsOfContinuousStates");
    ME_ONLY(in, "fmi2GetNominalsOfContinuousStates");
    RET(core_get_nominals(&in->core, x_nominal, nx, "fmi2GetNominalsOfContinuousStates"));
}

/* ---- Co-Simulation ---------------------------------------------------------------------- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    ENTER(c, MODES_ALL, "fmi2SetRealInputDerivatives");
    RET(core_fail(&in->core, "fmi2SetRealInputDerivatives: inputs are held constant over a step "
                             "(canInterpolateInputs=false)"));
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    ENTER(c, MODES_ALL, "fmi2GetRealOutputDerivatives");
    RET(core_fail(&in->core, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder=0)"));
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(c, MODE_STEP_COMPLETE, "fmi2DoStep");
    CS_ONLY(in, "fmi2DoStep");
    RET(core_do_step(&in->core, currentCommunicationPoint, communicationStepSize, NULL, "fmi2DoStep"));
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    ENTER(c, MODES_ALL, "fmi2CancelStep");
    RET(core_fail(&in->core, "fmi2CancelStep: steps are synchronous (canRunAsynchronuously=false)"));
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    ENTER(c, MODES_ALL, "fmi2GetStatus");
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    ENTER(c, MODES_ALL, "fmi2GetRealStatus");
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = in->core.s.last_successful_time;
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
