/* niswarm_fmi3.c: the FMI 3.0 Co-Simulation entry points of every niswarm FMU (hand-written).
 *
 * A thin translation of the FMI 3.0 API onto the model-independent core (niswarm_core.h), the
 * same core niswarm_fmi2.c translates FMI 2.0 onto: an FMI 3.0 FMU and the FMI 2.0 FMU of the
 * same model run the same code and give bit-identical results.
 *
 * Variables: scalar Float64 with the value references of the FMI 2.0 twin (inputs, outputs,
 * parameters, integration_step), then the independent variable `time` (read-only).
 * Co-Simulation without event mode, early return or intermediate update; fmi3DoStep refuses a
 * currentCommunicationPoint that is not the instance's own time, like fmi2DoStep.  FMU state:
 * get, set, free and serialise (the same bytes as the FMI 2.0 twin's).  The Model Exchange and
 * Scheduled Execution functions exist, as the standard asks, and refuse.
 */
#include <string.h>

#include "fmi3Functions.h"
#include "niswarm_core.h"

static void fmi3_log(const NswHost *host, const char *name, NswStatus status,
                     const char *category, const char *message) {
    fmi3LogMessageCallback logger = (fmi3LogMessageCallback)host->logger;
    (void)name;
    if (logger != NULL) logger(host->env, (fmi3Status)status, category, message);
}

/* The value reference of `time`: after every other variable. */
static int time_vr(const NswModel *m) {
    return m->nu + m->ny + m->np + (m->has_integration_step ? 1 : 0);
}

static NswHost fmi3_host(fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage) {
    NswHost host;
    memset(&host, 0, sizeof host);
    host.env = env;
    host.logger = (void (*)(void))logMessage;
    host.log = fmi3_log;
    host.recover_hint = "call fmi3Reset or fmi3SetFMUState";
    host.exit_init_name = "fmi3ExitInitializationMode";
    host.real_type = "Float64";
    host.time_vr = time_vr(&nsw_model);
    return host;
}

#define INST ((NswInstance *)instance)
#define NEED_INSTANCE if (instance == NULL) return fmi3Error
#define IDENT (nsw_model_of(INST)->model_identifier)

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    NEED_INSTANCE;
    return (fmi3Status)nsw_set_debug_logging(INST, "fmi3SetDebugLogging", loggingOn ? 1 : 0,
                                             nCategories, categories);
}

static fmi3Instance not_this_interface(fmi3String instanceName, fmi3InstanceEnvironment env,
                                       fmi3LogMessageCallback logMessage, const char *fn) {
    NswHost host = fmi3_host(env, logMessage);
    nsw_host_error(&host, instanceName ? instanceName : "?", "%s: %s supports Co-Simulation only",
                   fn, nsw_model.model_identifier);
    return NULL;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    return not_this_interface(instanceName, instanceEnvironment, logMessage,
                              "fmi3InstantiateModelExchange");
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    return not_this_interface(instanceName, instanceEnvironment, logMessage,
                              "fmi3InstantiateScheduledExecution");
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible,
                                         fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    const NswModel *m = &nsw_model;
    NswHost host = fmi3_host(instanceEnvironment, logMessage);
    const char *name = instanceName ? instanceName : "?";
    NswInstance *c;
    (void)resourcePath; (void)visible; (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables; (void)intermediateUpdate;
    if (instanceName == NULL || instanceName[0] == '\0') {
        nsw_host_error(&host, name, "fmi3InstantiateCoSimulation: missing instance name");
        return NULL;
    }
    if (instantiationToken == NULL || strcmp(instantiationToken, m->guid) != 0) {
        nsw_host_error(&host, name,
                       "fmi3InstantiateCoSimulation: instantiationToken '%s' does not match "
                       "%s's '%s'",
                       instantiationToken ? instantiationToken : "(null)", m->model_identifier,
                       m->guid);
        return NULL;
    }
    if (eventModeUsed) {
        nsw_host_error(&host, name, "fmi3InstantiateCoSimulation: %s has no event mode "
                                    "(hasEventMode=\"false\")", m->model_identifier);
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0) {
        nsw_host_error(&host, name, "fmi3InstantiateCoSimulation: %s provides no intermediate "
                                    "update (providesIntermediateUpdate=\"false\")",
                       m->model_identifier);
        return NULL;
    }
    c = nsw_instantiate(&host, instanceName, loggingOn ? 1 : 0);
    if (c == NULL) {
        nsw_host_error(&host, name, "fmi3InstantiateCoSimulation: out of memory");
        return NULL;
    }
    nsw_info(c, "fmi3InstantiateCoSimulation: %s instantiated", m->model_identifier);
    return c;
}

void fmi3FreeInstance(fmi3Instance instance) { nsw_free_instance(INST); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    static const char fn[] = "fmi3EnterInitializationMode";
    NswStatus s;
    (void)toleranceDefined; (void)tolerance;
    NEED_INSTANCE;
    s = nsw_setup_experiment(INST, fn, startTime, stopTimeDefined ? 1 : 0, stopTime);
    if (s != NSW_OK) return (fmi3Status)s;
    return (fmi3Status)nsw_enter_initialization(INST, fn);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    NEED_INSTANCE;
    return (fmi3Status)nsw_exit_initialization(INST, "fmi3ExitInitializationMode");
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    NEED_INSTANCE;
    return (fmi3Status)nsw_refuse(INST, "fmi3EnterEventMode: %s has no event mode", IDENT);
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    NEED_INSTANCE;
    return (fmi3Status)nsw_terminate(INST, "fmi3Terminate");
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    NEED_INSTANCE;
    nsw_reset(INST);
    return fmi3OK;
}

/* ------------------------------------------------------------- Float64 variables */

/* Every variable is a scalar: nValues must equal nValueReferences. */
static NswStatus check_counts(NswInstance *c, const char *fn, size_t nvr, size_t nValues) {
    if (nvr == nValues) return NSW_OK;
    return nsw_refuse(c, "%s: %zu values for %zu value references (every variable of %s is "
                         "a scalar)", fn, nValues, nvr, nsw_model_of(c)->model_identifier);
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    NEED_INSTANCE;
    if (check_counts(INST, "fmi3GetFloat64", nValueReferences, nValues) != NSW_OK)
        return fmi3Error;
    return (fmi3Status)nsw_get_real(INST, "fmi3GetFloat64", valueReferences, nValueReferences,
                                    values);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    NEED_INSTANCE;
    if (check_counts(INST, "fmi3SetFloat64", nValueReferences, nValues) != NSW_OK)
        return fmi3Error;
    return (fmi3Status)nsw_set_real(INST, "fmi3SetFloat64", valueReferences, nValueReferences,
                                    values);
}

/* ---------------------------------------------------- the types the FMU has none of */

#define NO_VARIABLES(name, ctype, kind)                                                       \
    fmi3Status fmi3Get##name(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                             ctype values[], size_t nValues) {                                \
        (void)values; (void)nValues;                                                          \
        NEED_INSTANCE;                                                                        \
        return (fmi3Status)nsw_no_variables(INST, "fmi3Get" #name, kind, vr, nvr);            \
    }                                                                                         \
    fmi3Status fmi3Set##name(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                             const ctype values[], size_t nValues) {                          \
        (void)values; (void)nValues;                                                          \
        NEED_INSTANCE;                                                                        \
        return (fmi3Status)nsw_no_variables(INST, "fmi3Set" #name, kind, vr, nvr);            \
    }

NO_VARIABLES(Float32, fmi3Float32, "Float32")
NO_VARIABLES(Int8, fmi3Int8, "Int8")
NO_VARIABLES(UInt8, fmi3UInt8, "UInt8")
NO_VARIABLES(Int16, fmi3Int16, "Int16")
NO_VARIABLES(UInt16, fmi3UInt16, "UInt16")
NO_VARIABLES(Int32, fmi3Int32, "Int32")
NO_VARIABLES(UInt32, fmi3UInt32, "UInt32")
NO_VARIABLES(Int64, fmi3Int64, "Int64")
NO_VARIABLES(UInt64, fmi3UInt64, "UInt64")
NO_VARIABLES(Boolean, fmi3Boolean, "Boolean")
NO_VARIABLES(String, fmi3String, "String")

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)valueSizes; (void)values; (void)nValues;
    NEED_INSTANCE;
    return (fmi3Status)nsw_no_variables(INST, "fmi3GetBinary", "Binary", vr, nvr);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)valueSizes; (void)values; (void)nValues;
    NEED_INSTANCE;
    return (fmi3Status)nsw_no_variables(INST, "fmi3SetBinary", "Binary", vr, nvr);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Clock values[]) {
    (void)values;
    NEED_INSTANCE;
    return (fmi3Status)nsw_no_variables(INST, "fmi3GetClock", "Clock", vr, nvr);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Clock values[]) {
    (void)values;
    NEED_INSTANCE;
    return (fmi3Status)nsw_no_variables(INST, "fmi3SetClock", "Clock", vr, nvr);
}

/* ------------------------------------------------------------- dependencies */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference; (void)nDependencies;
    NEED_INSTANCE;
    return (fmi3Status)nsw_refuse(INST, "fmi3GetNumberOfVariableDependencies: not provided by "
                                        "%s (see <ModelStructure>)", IDENT);
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    NEED_INSTANCE;
    return (fmi3Status)nsw_refuse(INST, "fmi3GetVariableDependencies: not provided by %s (see "
                                        "<ModelStructure>)", IDENT);
}

/* ------------------------------------------------------------------ FMU state */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    NEED_INSTANCE;
    return (fmi3Status)nsw_get_state(INST, "fmi3GetFMUState", FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    NEED_INSTANCE;
    return (fmi3Status)nsw_set_state(INST, "fmi3SetFMUState", FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    NEED_INSTANCE;
    return (fmi3Status)nsw_free_state(INST, "fmi3FreeFMUState", FMUState);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState,
                                      size_t *size) {
    NEED_INSTANCE;
    return (fmi3Status)nsw_serialized_size(INST, "fmi3SerializedFMUStateSize", FMUState, size);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    NEED_INSTANCE;
    return (fmi3Status)nsw_serialize(INST, "fmi3SerializeFMUState", FMUState, serializedState,
                                     size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    NEED_INSTANCE;
    return (fmi3Status)nsw_deserialize(INST, "fmi3DeserializeFMUState", serializedState, size,
                                       FMUState);
}

/* ---------------------------------------------------------------- derivatives */

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance,
                                        const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns,
                                        const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    NEED_INSTANCE;
    return (fmi3Status)nsw_refuse(INST, "fmi3GetDirectionalDerivative: not provided by %s "
                                        "(providesDirectionalDerivatives=\"false\")", IDENT);
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    NEED_INSTANCE;
    return (fmi3Status)nsw_refuse(INST, "fmi3GetAdjointDerivative: not provided by %s "
                                        "(providesAdjointDerivatives=\"false\")", IDENT);
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance,
                                    const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues) {
    (void)valueReferences; (void)orders; (void)values; (void)nValues;
    NEED_INSTANCE;
    if (nValueReferences == 0) return fmi3OK;
    return (fmi3Status)nsw_refuse(INST, "fmi3GetOutputDerivatives: not provided by %s "
                                        "(maxOutputDerivativeOrder=\"0\")", IDENT);
}

/* ------------------------------------------- modes and clocks this FMU does not have */

#define UNSUPPORTED(fn, why) \
    NEED_INSTANCE;           \
    return (fmi3Status)nsw_refuse(INST, fn ": %s " why, IDENT)

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3EnterConfigurationMode", "has no structural parameters");
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3ExitConfigurationMode", "has no structural parameters");
}
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t nvr, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)vr; (void)nvr; (void)intervals; (void)qualifiers;
    UNSUPPORTED("fmi3GetIntervalDecimal", "has no clocks");
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t nvr, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions; (void)qualifiers;
    UNSUPPORTED("fmi3GetIntervalFraction", "has no clocks");
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Float64 shifts[]) {
    (void)vr; (void)nvr; (void)shifts;
    UNSUPPORTED("fmi3GetShiftDecimal", "has no clocks");
}
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    UNSUPPORTED("fmi3GetShiftFraction", "has no clocks");
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t nvr, const fmi3Float64 intervals[]) {
    (void)vr; (void)nvr; (void)intervals;
    UNSUPPORTED("fmi3SetIntervalDecimal", "has no clocks");
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t nvr, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    UNSUPPORTED("fmi3SetIntervalFraction", "has no clocks");
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[]) {
    (void)vr; (void)nvr; (void)shifts;
    UNSUPPORTED("fmi3SetShiftDecimal", "has no clocks");
}
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    UNSUPPORTED("fmi3SetShiftFraction", "has no clocks");
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    UNSUPPORTED("fmi3EvaluateDiscreteStates", "has no event mode");
}
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate; (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged; (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined; (void)nextEventTime;
    UNSUPPORTED("fmi3UpdateDiscreteStates", "has no event mode");
}

/* Model Exchange: never instantiated as such (fmi3InstantiateModelExchange returns NULL). */
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3EnterContinuousTimeMode", "supports Co-Simulation only");
}
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    UNSUPPORTED("fmi3CompletedIntegratorStep", "supports Co-Simulation only");
}
fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    UNSUPPORTED("fmi3SetTime", "supports Co-Simulation only");
}
fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    UNSUPPORTED("fmi3SetContinuousStates", "supports Co-Simulation only");
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    (void)derivatives; (void)nContinuousStates;
    UNSUPPORTED("fmi3GetContinuousStateDerivatives", "supports Co-Simulation only");
}
fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) {
    (void)eventIndicators; (void)nEventIndicators;
    UNSUPPORTED("fmi3GetEventIndicators", "supports Co-Simulation only");
}
fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    UNSUPPORTED("fmi3GetContinuousStates", "supports Co-Simulation only");
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    (void)nominals; (void)nContinuousStates;
    UNSUPPORTED("fmi3GetNominalsOfContinuousStates", "supports Co-Simulation only");
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    (void)nEventIndicators;
    UNSUPPORTED("fmi3GetNumberOfEventIndicators", "supports Co-Simulation only");
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    (void)nContinuousStates;
    UNSUPPORTED("fmi3GetNumberOfContinuousStates", "supports Co-Simulation only");
}

/* Scheduled Execution: never instantiated as such. */
fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    UNSUPPORTED("fmi3ActivateModelPartition", "supports Co-Simulation only");
}

/* ------------------------------------------------------------- Co-Simulation */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3EnterStepMode", "has no event mode: fmi3ExitInitializationMode enters "
                                     "step mode");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    NswStatus s;
    (void)noSetFMUStatePriorToCurrentPoint;
    NEED_INSTANCE;
    s = nsw_do_step(INST, "fmi3DoStep", currentCommunicationPoint, communicationStepSize);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = nsw_time(INST);
    return (fmi3Status)s;
}
