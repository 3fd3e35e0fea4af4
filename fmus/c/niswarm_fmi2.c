/* niswarm_fmi2.c: the FMI 2.0 Co-Simulation entry points of every niswarm FMU (hand-written).
 *
 * A thin translation of the FMI 2.0 API onto the model-independent core (niswarm_core.h):
 * the core holds the instance, the state machine, the step and the FMU state; this file
 * only adapts the callbacks (the fmi2 logger takes a printf format: '%' is escaped), the
 * types and the function names.  niswarm_fmi3.c does the same for FMI 3.0.
 */
#include <stdint.h>
#include <string.h>

#include "fmi2Functions.h"
#include "niswarm_core.h"

/* The logger's message is a printf format: escape '%' so it prints verbatim. */
static void fmi2_log(const NswHost *host, const char *name, NswStatus status,
                     const char *category, const char *message) {
    char escaped[2048];
    size_t i, j;
    fmi2CallbackLogger logger = (fmi2CallbackLogger)host->logger;
    if (logger == NULL) return;
    for (i = 0, j = 0; message[i] != '\0' && j + 2 < sizeof escaped; i++) {
        escaped[j++] = message[i];
        if (message[i] == '%') escaped[j++] = '%';
    }
    escaped[j] = '\0';
    logger(host->env, name, (fmi2Status)status, category, escaped);
}

static NswHost fmi2_host(const fmi2CallbackFunctions *functions) {
    NswHost host;
    memset(&host, 0, sizeof host);
    host.log = fmi2_log;
    host.recover_hint = "call fmi2Reset or fmi2SetFMUstate";
    host.exit_init_name = "fmi2ExitInitializationMode";
    host.real_type = "Real";
    host.time_vr = -1;
    if (functions != NULL) {
        host.env = functions->componentEnvironment;
        host.logger = (void (*)(void))functions->logger;
        host.alloc = functions->allocateMemory;
        host.release = functions->freeMemory;
    }
    return host;
}

#define INST ((NswInstance *)comp)
#define NEED_INSTANCE if (comp == NULL) return fmi2Error

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    NEED_INSTANCE;
    return (fmi2Status)nsw_set_debug_logging(INST, "fmi2SetDebugLogging", loggingOn != fmi2False,
                                             nCategories, categories);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    const NswModel *m = &nsw_model;
    NswHost host = fmi2_host(functions);
    const char *name = instanceName ? instanceName : "?";
    NswInstance *c;
    (void)fmuResourceLocation;
    (void)visible;
    if (instanceName == NULL || instanceName[0] == '\0') {
        nsw_host_error(&host, name, "fmi2Instantiate: missing instance name");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        nsw_host_error(&host, name, "fmi2Instantiate: %s supports Co-Simulation only",
                       m->model_identifier);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, m->guid) != 0) {
        nsw_host_error(&host, name, "fmi2Instantiate: GUID '%s' does not match %s's '%s'",
                       fmuGUID ? fmuGUID : "(null)", m->model_identifier, m->guid);
        return NULL;
    }
    c = nsw_instantiate(&host, instanceName, loggingOn != fmi2False);
    if (c == NULL) {
        nsw_host_error(&host, name, "fmi2Instantiate: out of memory");
        return NULL;
    }
    nsw_info(c, "fmi2Instantiate: %s instantiated", m->model_identifier);
    return c;
}

void fmi2FreeInstance(fmi2Component comp) { nsw_free_instance(INST); }

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    NEED_INSTANCE;
    return (fmi2Status)nsw_setup_experiment(INST, "fmi2SetupExperiment", startTime,
                                            stopTimeDefined != fmi2False, stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    NEED_INSTANCE;
    return (fmi2Status)nsw_enter_initialization(INST, "fmi2EnterInitializationMode");
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    NEED_INSTANCE;
    return (fmi2Status)nsw_exit_initialization(INST, "fmi2ExitInitializationMode");
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    NEED_INSTANCE;
    return (fmi2Status)nsw_terminate(INST, "fmi2Terminate");
}

fmi2Status fmi2Reset(fmi2Component comp) {
    NEED_INSTANCE;
    nsw_reset(INST);
    return fmi2OK;
}

/* --------------------------------------------------------------- get / set Real */

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    NEED_INSTANCE;
    return (fmi2Status)nsw_get_real(INST, "fmi2GetReal", vr, nvr, value);
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    NEED_INSTANCE;
    return (fmi2Status)nsw_set_real(INST, "fmi2SetReal", vr, nvr, value);
}

/* ------------------------------------------------- Integer / Boolean / String */

#define NO_VARIABLES(fn, kind)                                                               \
    (void)value;                                                                             \
    NEED_INSTANCE;                                                                           \
    return (fmi2Status)nsw_no_variables(INST, fn, kind, vr, nvr)

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    NO_VARIABLES("fmi2GetInteger", "Integer");
}
fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    NO_VARIABLES("fmi2SetInteger", "Integer");
}
fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    NO_VARIABLES("fmi2GetBoolean", "Boolean");
}
fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    NO_VARIABLES("fmi2SetBoolean", "Boolean");
}
fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    NO_VARIABLES("fmi2GetString", "String");
}
fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    NO_VARIABLES("fmi2SetString", "String");
}

/* ------------------------------------------------------------------ FMU state */

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate) {
    NEED_INSTANCE;
    return (fmi2Status)nsw_get_state(INST, "fmi2GetFMUstate", FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate FMUstate) {
    NEED_INSTANCE;
    return (fmi2Status)nsw_set_state(INST, "fmi2SetFMUstate", FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *FMUstate) {
    NEED_INSTANCE;
    return (fmi2Status)nsw_free_state(INST, "fmi2FreeFMUstate", FMUstate);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate FMUstate,
                                      size_t *size) {
    NEED_INSTANCE;
    return (fmi2Status)nsw_serialized_size(INST, "fmi2SerializedFMUstateSize", FMUstate, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size) {
    NEED_INSTANCE;
    return (fmi2Status)nsw_serialize(INST, "fmi2SerializeFMUstate", FMUstate,
                                     (unsigned char *)serializedState, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate) {
    NEED_INSTANCE;
    return (fmi2Status)nsw_deserialize(INST, "fmi2DeSerializeFMUstate",
                                       (const unsigned char *)serializedState, size, FMUstate);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp,
                                        const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown;
    (void)dvUnknown;
    NEED_INSTANCE;
    return (fmi2Status)nsw_refuse(INST, "fmi2GetDirectionalDerivative: not provided by %s "
                                        "(providesDirectionalDerivative=\"false\")",
                                  nsw_model_of(INST)->model_identifier);
}

/* ------------------------------------------------------------- Co-Simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    NEED_INSTANCE;
    if (nvr == 0) return fmi2OK;
    return (fmi2Status)nsw_refuse(INST, "fmi2SetRealInputDerivatives: %s holds inputs constant "
                                        "over a step (canInterpolateInputs=\"false\")",
                                  nsw_model_of(INST)->model_identifier);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    NEED_INSTANCE;
    if (nvr == 0) return fmi2OK;
    return (fmi2Status)nsw_refuse(INST, "fmi2GetRealOutputDerivatives: not provided by %s "
                                        "(maxOutputDerivativeOrder=\"0\")",
                                  nsw_model_of(INST)->model_identifier);
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    NEED_INSTANCE;
    return (fmi2Status)nsw_do_step(INST, "fmi2DoStep", currentCommunicationPoint,
                                   communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component comp) {
    NEED_INSTANCE;
    return (fmi2Status)nsw_refuse(INST, "fmi2CancelStep: %s steps synchronously; nothing to "
                                        "cancel",
                                  nsw_model_of(INST)->model_identifier);
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    NEED_INSTANCE;
    return (fmi2Status)nsw_refuse(INST, "fmi2GetStatus: %s steps synchronously (no pending "
                                        "status)",
                                  nsw_model_of(INST)->model_identifier);
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value) {
    NEED_INSTANCE;
    if (s == fmi2LastSuccessfulTime && value != NULL) {
        *value = nsw_time(INST);
        return fmi2OK;
    }
    return (fmi2Status)nsw_refuse(INST, "fmi2GetRealStatus: only fmi2LastSuccessfulTime is "
                                        "available");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s,
                                fmi2Integer *value) {
    (void)s; (void)value;
    NEED_INSTANCE;
    return (fmi2Status)nsw_refuse(INST, "fmi2GetIntegerStatus: no integer status is defined");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s,
                                fmi2Boolean *value) {
    NEED_INSTANCE;
    if (s == fmi2Terminated && value != NULL) {
        *value = fmi2False;
        return fmi2OK;
    }
    return (fmi2Status)nsw_refuse(INST, "fmi2GetBooleanStatus: only fmi2Terminated is "
                                        "available");
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    NEED_INSTANCE;
    return (fmi2Status)nsw_refuse(INST, "fmi2GetStringStatus: no string status is defined");
}
