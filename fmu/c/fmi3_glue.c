/* FMI 3.0 Model Exchange and Co-Simulation interface of the ContinuumRobot plant.
 *
 * Only the FMI 3.0 API: types, the logMessage callback, instantiation and the function names,
 * over the same instance (instance.c) and physics (robot.c) as the FMI 2.0 interface. FMI 3.0
 * has no memory callbacks, so memory comes from calloc/free. Clocks, configuration mode,
 * event mode in Co-Simulation and scheduled execution are not supported: those calls return
 * fmi3Error with a message. Every fmi3 function is exported.
 */
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "instance.h"

typedef struct {
    Core core; /* first: a Core* is an Instance* */
    char *name;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} Instance;

static void deliver(Core *c, Status status, const char *category, const char *message) {
    Instance *in = (Instance *)c;
    if (in->log) in->log(in->env, (fmi3Status)status, category, message);
}

#define ENTER(c, allowed, fn)                                                   \
    Instance *in = (Instance *)(c);                                             \
    if (!in) return fmi3Error;                                                  \
    if (core_enter(&in->core, (allowed), (fn)) != ST_OK) return fmi3Error
#define ME_ONLY(in, fn) \
    if (!(in)->core.model_exchange) return (fmi3Status)core_fail(&(in)->core, "%s: this instance is not ModelExchange", (fn))
#define CS_ONLY(in, fn) \
    if ((in)->core.model_exchange) return (fmi3Status)core_fail(&(in)->core, "%s: this instance is not CoSimulation", (fn))
#define RET(expr) return (fmi3Status)(expr)
#define UNSUPPORTED(in, fn, why) RET(core_fail(&(in)->core, "%s: not supported (%s)", (fn), (why)))

/* ---- life cycle ------------------------------------------------------------------------- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    ENTER(instance, MODES_ALL, "fmi3SetDebugLogging");
    RET(core_set_debug_logging(&in->core, loggingOn, nCategories, categories, "fmi3SetDebugLogging"));
}

static Instance *instantiate(fmi3String instanceName, fmi3String instantiationToken, fmi3Boolean loggingOn,
                             fmi3InstanceEnvironment env, fmi3LogMessageCallback log, int model_exchange,
                             const char *fn) {
    Instance tmp;
    memset(&tmp, 0, sizeof tmp);
    tmp.env = env;
    tmp.log = log;
    core_init(&tmp.core, model_exchange, loggingOn ? CATS_STATUS : 0, deliver);
    if (!instanceName || !*instanceName) {
        core_fail(&tmp.core, "%s: instanceName is empty", fn);
        return NULL;
    }
    if (!instantiationToken || strcmp(instantiationToken, CRT_GUID) != 0) {
        core_fail(&tmp.core, "%s: instantiationToken = \"%s\" does not match this binary's \"%s\"", fn,
                  instantiationToken ? instantiationToken : "(null)", CRT_GUID);
        return NULL;
    }
    Instance *in = (Instance *)calloc(1, sizeof(Instance));
    char *name = in ? (char *)malloc(strlen(instanceName) + 1) : NULL;
    if (!name) {
        free(in);
        core_fail(&tmp.core, "%s: out of memory", fn);
        return NULL;
    }
    strcpy(name, instanceName);
    *in = tmp;
    in->name = name;
    return in;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)resourcePath;
    (void)visible;
    return instantiate(instanceName, instantiationToken, loggingOn, instanceEnvironment, logMessage, 1,
                       "fmi3InstantiateModelExchange");
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath; (void)visible; (void)earlyReturnAllowed; (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    Instance *in = instantiate(instanceName, instantiationToken, loggingOn, instanceEnvironment, logMessage, 0,
                               "fmi3InstantiateCoSimulation");
    if (in && eventModeUsed) { /* hasEventMode="false": the model has no events to handle */
        core_fail(&in->core, "fmi3InstantiateCoSimulation: eventModeUsed = true, but this FMU has no event mode");
        free(in->name);
        free(in);
        return NULL;
    }
    return in;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)clockUpdate;
    (void)lockPreemption; (void)unlockPreemption;
    if (logMessage && loggingOn)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: not supported (the FMU offers ModelExchange and CoSimulation)");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    Instance *in = (Instance *)instance;
    if (!in) return;
    free(in->name);
    free(in);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    ENTER(instance, MODE_INSTANTIATED, "fmi3EnterInitializationMode");
    if (core_start(&in->core, startTime, stopTimeDefined, stopTime, "fmi3EnterInitializationMode") != ST_OK)
        return fmi3Error;
    in->core.s.mode = MODE_INIT;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ENTER(instance, MODE_INIT, "fmi3ExitInitializationMode");
    RET(core_exit_initialization(&in->core, "fmi3ExitInitializationMode"));
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    ENTER(instance, MODE_EVENT | MODE_CONTINUOUS, "fmi3EnterEventMode");
    ME_ONLY(in, "fmi3EnterEventMode");
    in->core.s.mode = MODE_EVENT;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    ENTER(instance, MODES_AFTER_INIT, "fmi3Terminate");
    in->core.s.mode = MODE_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    ENTER(instance, MODES_ALL, "fmi3Reset");
    core_reset(&in->core);
    return fmi3OK;
}

/* ---- values ----------------------------------------------------------------------------- */

static fmi3Status check_counts(Instance *in, size_t nvr, size_t nValues, const char *fn) {
    if (nvr == nValues) return fmi3OK;
    RET(core_fail(&in->core, "%s: nValues = %zu, expected one value per reference (%zu)", fn, nValues, nvr));
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues) {
    ENTER(instance, MODES_READABLE, "fmi3GetFloat64");
    if (check_counts(in, nvr, nValues, "fmi3GetFloat64") != fmi3OK) return fmi3Error;
    RET(core_get_reals(&in->core, vr, nvr, values, "fmi3GetFloat64"));
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    ENTER(instance, MODES_ALL, "fmi3SetFloat64");
    if (check_counts(in, nvr, nValues, "fmi3SetFloat64") != fmi3OK) return fmi3Error;
    RET(core_set_reals(&in->core, vr, nvr, values, "fmi3SetFloat64"));
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 values[],
                        size_t nValues) {
    ENTER(instance, MODES_READABLE, "fmi3GetInt32");
    if (check_counts(in, nvr, nValues, "fmi3GetInt32") != fmi3OK) return fmi3Error;
    RET(core_get_integers(&in->core, vr, nvr, values, "fmi3GetInt32"));
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 values[],
                        size_t nValues) {
    ENTER(instance, MODES_ALL, "fmi3SetInt32");
    if (check_counts(in, nvr, nValues, "fmi3SetInt32") != fmi3OK) return fmi3Error;
    RET(core_set_integers(&in->core, vr, nvr, values, "fmi3SetInt32"));
}

/* Types this model has no variables of: nothing to get or set. */
#define NO_VARIABLES(name, value_type)                                                                  \
    fmi3Status name(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, value_type values[], \
                    size_t nValues) {                                                                   \
        (void)vr; (void)values; (void)nValues;                                                          \
        ENTER(instance, MODES_ALL, #name);                                                              \
        RET(core_none_of_type(&in->core, nvr, #name));                                                  \
    }
NO_VARIABLES(fmi3GetFloat32, fmi3Float32)
NO_VARIABLES(fmi3GetInt8, fmi3Int8)
NO_VARIABLES(fmi3GetUInt8, fmi3UInt8)
NO_VARIABLES(fmi3GetInt16, fmi3Int16)
NO_VARIABLES(fmi3GetUInt16, fmi3UInt16)
NO_VARIABLES(fmi3GetUInt32, fmi3UInt32)
NO_VARIABLES(fmi3GetInt64, fmi3Int64)
NO_VARIABLES(fmi3GetUInt64, fmi3UInt64)
NO_VARIABLES(fmi3GetBoolean, fmi3Boolean)
NO_VARIABLES(fmi3GetString, fmi3String)
NO_VARIABLES(fmi3SetFloat32, const fmi3Float32)
NO_VARIABLES(fmi3SetInt8, const fmi3Int8)
NO_VARIABLES(fmi3SetUInt8, const fmi3UInt8)
NO_VARIABLES(fmi3SetInt16, const fmi3Int16)
NO_VARIABLES(fmi3SetUInt16, const fmi3UInt16)
NO_VARIABLES(fmi3SetUInt32, const fmi3UInt32)
NO_VARIABLES(fmi3SetInt64, const fmi3Int64)
NO_VARIABLES(fmi3SetUInt64, const fmi3UInt64)
NO_VARIABLES(fmi3SetBoolean, const fmi3Boolean)
NO_VARIABLES(fmi3SetString, const fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues) {
    (void)vr; (void)valueSizes; (void)values; (void)nValues;
    ENTER(instance, MODES_ALL, "fmi3GetBinary");
    RET(core_none_of_type(&in->core, nvr, "fmi3GetBinary"));
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)vr; (void)valueSizes; (void)values; (void)nValues;
    ENTER(instance, MODES_ALL, "fmi3SetBinary");
    RET(core_none_of_type(&in->core, nvr, "fmi3SetBinary"));
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    (void)vr; (void)values;
    ENTER(instance, MODES_ALL, "fmi3GetClock");
    RET(core_none_of_type(&in->core, nvr, "fmi3GetClock"));
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    (void)vr; (void)values;
    ENTER(instance, MODES_ALL, "fmi3SetClock");
    RET(core_none_of_type(&in->core, nvr, "fmi3SetClock"));
}

/* ---- dependencies, derivatives, FMU state ---------------------------------------------- */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference vr, size_t *n) {
    (void)vr; (void)n;
    ENTER(instance, MODES_ALL, "fmi3GetNumberOfVariableDependencies");
    UNSUPPORTED(in, "fmi3GetNumberOfVariableDependencies", "providesPerElementDependencies=false");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents; (void)elementIndicesOfIndependents;
    (void)dependencyKinds; (void)nDependencies;
    ENTER(instance, MODES_ALL, "fmi3GetVariableDependencies");
    UNSUPPORTED(in, "fmi3GetVariableDependencies", "providesPerElementDependencies=false");
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ENTER(instance, MODES_ALL, "fmi3GetFMUState");
    if (!FMUState) RET(core_fail(&in->core, "fmi3GetFMUState: FMUState is NULL"));
    Snapshot *s = (Snapshot *)*FMUState;
    if (!s && !(s = (Snapshot *)malloc(sizeof(Snapshot)))) RET(core_fail(&in->core, "fmi3GetFMUState: out of memory"));
    core_save(&in->core, s);
    *FMUState = s;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    ENTER(instance, MODES_ALL, "fmi3SetFMUState");
    RET(core_restore(&in->core, (const Snapshot *)FMUState, "fmi3SetFMUState"));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ENTER(instance, MODES_ALL, "fmi3FreeFMUState");
    if (FMUState && *FMUState) {
        free(*FMUState);
        *FMUState = NULL;
    }
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    (void)FMUState;
    ENTER(instance, MODES_ALL, "fmi3SerializedFMUStateSize");
    *size = sizeof(Snapshot);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    ENTER(instance, MODES_ALL, "fmi3SerializeFMUState");
    if (!FMUState) RET(core_fail(&in->core, "fmi3SerializeFMUState: FMUState is NULL"));
    if (size < sizeof(Snapshot))
        RET(core_fail(&in->core, "fmi3SerializeFMUState: size = %zu is smaller than %zu", size, sizeof(Snapshot)));
    memcpy(serializedState, FMUState, sizeof(Snapshot));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    ENTER(instance, MODES_ALL, "fmi3DeserializeFMUState");
    if (core_check_serialized(&in->core, serializedState, size, "fmi3DeserializeFMUState") != ST_OK) return fmi3Error;
    Snapshot *dst = (Snapshot *)*FMUState;
    if (!dst && !(dst = (Snapshot *)malloc(sizeof(Snapshot))))
        RET(core_fail(&in->core, "fmi3DeserializeFMUState: out of memory"));
    memcpy(dst, serializedState, sizeof(Snapshot));
    *FMUState = dst;
    return fmi3OK;
}

#define DERIVATIVE_FUNCTION(name)                                                                          \
    fmi3Status name(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,          \
                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, \
                    fmi3Float64 sensitivity[], size_t nSensitivity) {                                      \
        (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;             \
        (void)sensitivity; (void)nSensitivity;                                                             \
        ENTER(instance, MODES_ALL, #name);                                                                 \
        UNSUPPORTED(in, #name, "providesDirectionalDerivatives=false, providesAdjointDerivatives=false");  \
    }
DERIVATIVE_FUNCTION(fmi3GetDirectionalDerivative)
DERIVATIVE_FUNCTION(fmi3GetAdjointDerivative)

/* ---- clocks and configuration: this model has neither ----------------------------------- */

#define IGNORE(x) (void)(x)

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    ENTER(instance, MODES_ALL, "fmi3EnterConfigurationMode");
    UNSUPPORTED(in, "fmi3EnterConfigurationMode", "no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    ENTER(instance, MODES_ALL, "fmi3ExitConfigurationMode");
    UNSUPPORTED(in, "fmi3ExitConfigurationMode", "no structural parameters");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    IGNORE(vr); IGNORE(nvr); IGNORE(intervals); IGNORE(qualifiers);
    ENTER(instance, MODES_ALL, "fmi3GetIntervalDecimal");
    UNSUPPORTED(in, "fmi3GetIntervalDecimal", "the model has no clocks");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    IGNORE(vr); IGNORE(nvr); IGNORE(counters); IGNORE(resolutions); IGNORE(qualifiers);
    ENTER(instance, MODES_ALL, "fmi3GetIntervalFraction");
    UNSUPPORTED(in, "fmi3GetIntervalFraction", "the model has no clocks");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Float64 shifts[]) {
    IGNORE(vr); IGNORE(nvr); IGNORE(shifts);
    ENTER(instance, MODES_ALL, "fmi3GetShiftDecimal");
    UNSUPPORTED(in, "fmi3GetShiftDecimal", "the model has no clocks");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    IGNORE(vr); IGNORE(nvr); IGNORE(counters); IGNORE(resolutions);
    ENTER(instance, MODES_ALL, "fmi3GetShiftFraction");
    UNSUPPORTED(in, "fmi3GetShiftFraction", "the model has no clocks");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[]) {
    IGNORE(vr); IGNORE(nvr); IGNORE(intervals);
    ENTER(instance, MODES_ALL, "fmi3SetIntervalDecimal");
    UNSUPPORTED(in, "fmi3SetIntervalDecimal", "the model has no clocks");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    IGNORE(vr); IGNORE(nvr); IGNORE(counters); IGNORE(resolutions);
    ENTER(instance, MODES_ALL, "fmi3SetIntervalFraction");
    UNSUPPORTED(in, "fmi3SetIntervalFraction", "the model has no clocks");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[]) {
    IGNORE(vr); IGNORE(nvr); IGNORE(shifts);
    ENTER(instance, MODES_ALL, "fmi3SetShiftDecimal");
    UNSUPPORTED(in, "fmi3SetShiftDecimal", "the model has no clocks");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    IGNORE(vr); IGNORE(nvr); IGNORE(counters); IGNORE(resolutions);
    ENTER(instance, MODES_ALL, "fmi3SetShiftFraction");
    UNSUPPORTED(in, "fmi3SetShiftFraction", "the model has no clocks");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    IGNORE(clockReference); IGNORE(activationTime);
    ENTER(instance, MODES_ALL, "fmi3ActivateModelPartition");
    UNSUPPORTED(in, "fmi3ActivateModelPartition", "no scheduled execution");
}

/* ---- event handling (Model Exchange: there are no events) ------------------------------- */

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    ENTER(instance, MODE_EVENT | MODE_CONTINUOUS | MODE_STEP_COMPLETE, "fmi3EvaluateDiscreteStates");
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    ENTER(instance, MODE_EVENT, "fmi3UpdateDiscreteStates");
    *discreteStatesNeedUpdate = *terminateSimulation = *nominalsOfContinuousStatesChanged = fmi3False;
    *valuesOfContinuousStatesChanged = *nextEventTimeDefined = fmi3False;
    *nextEventTime = 0.0;
    return fmi3OK;
}

/* ---- Model Exchange --------------------------------------------------------------------- */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    ENTER(instance, MODE_EVENT, "fmi3EnterContinuousTimeMode");
    ME_ONLY(in, "fmi3EnterContinuousTimeMode");
    in->core.s.mode = MODE_CONTINUOUS;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(instance, MODE_CONTINUOUS, "fmi3CompletedIntegratorStep");
    ME_ONLY(in, "fmi3CompletedIntegratorStep");
    *enterEventMode = *terminateSimulation = fmi3False;
    in->core.s.last_successful_time = in->core.s.r[VR_time];
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    ENTER(instance, MODE_EVENT | MODE_CONTINUOUS, "fmi3SetTime");
    ME_ONLY(in, "fmi3SetTime");
    RET(core_set_time(&in->core, time, "fmi3SetTime"));
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t nx) {
    ENTER(instance, MODE_CONTINUOUS, "fmi3SetContinuousStates");
    ME_ONLY(in, "fmi3SetContinuousStates");
    RET(core_set_states(&in->core, x, nx, "fmi3SetContinuousStates"));
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 dx[], size_t nx) {
    ENTER(instance, MODES_READABLE, "fmi3GetContinuousStateDerivatives");
    ME_ONLY(in, "fmi3GetContinuousStateDerivatives");
    RET(core_get_derivatives(&in->core, dx, nx, "fmi3GetContinuousStateDerivatives"));
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t ni) {
    (void)eventIndicators;
    ENTER(instance, MODES_READABLE, "fmi3GetEventIndicators");
    ME_ONLY(in, "fmi3GetEventIndicators");
    RET(ni == 0 ? ST_OK : core_fail(&in->core, "fmi3GetEventIndicators: ni = %zu, this model has none", ni));
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t nx) {
    ENTER(instance, MODES_READABLE, "fmi3GetContinuousStates");
    ME_ONLY(in, "fmi3GetContinuousStates");
    RET(core_get_states(&in->core, x, nx, "fmi3GetContinuousStates"));
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t nx) {
    ENTER(instance, MODES_ALL, "fmi3GetNominalsOfContinuousStates");
    ME_ONLY(in, "fmi3GetNominalsOfContinuousStates");
    RET(core_get_nominals(&in->core, x, nx, "fmi3GetNominalsOfContinuousStates"));
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *n) {
    ENTER(instance, MODES_ALL, "fmi3GetNumberOfEventIndicators");
    *n = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *n) {
    ENTER(instance, MODES_ALL, "fmi3GetNumberOfContinuousStates");
    *n = 4;
    return fmi3OK;
}

/* ---- Co-Simulation ---------------------------------------------------------------------- */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    ENTER(instance, MODES_ALL, "fmi3EnterStepMode");
    UNSUPPORTED(in, "fmi3EnterStepMode", "hasEventMode=false: the instance is in step mode after initialization");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)vr; (void)nvr; (void)orders; (void)values; (void)nValues;
    ENTER(instance, MODES_ALL, "fmi3GetOutputDerivatives");
    UNSUPPORTED(in, "fmi3GetOutputDerivatives", "maxOutputDerivativeOrder=0");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(instance, MODE_STEP_COMPLETE, "fmi3DoStep");
    CS_ONLY(in, "fmi3DoStep");
    *eventHandlingNeeded = *terminateSimulation = *earlyReturn = fmi3False;
    RET(core_do_step(&in->core, currentCommunicationPoint, communicationStepSize, lastSuccessfulTime, "fmi3DoStep"));
}
