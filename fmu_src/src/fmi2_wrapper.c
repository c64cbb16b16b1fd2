/* FMI 2.0 co-simulation interface: FMI 2 signatures, types and status codes over the shared
 * layer (fmu_common.h), which holds the logic. */
#include "fmi2Functions.h"
#include "fmu_common.h"

#define INST ((ModelInstance *)c)
#define STATUS(rc) ((fmi2Status)(rc))

static void sink(const FmuLogger *logger, const char *instance_name, int status,
                 const char *category, const char *message) {
    ((fmi2CallbackLogger)logger->callback)((fmi2ComponentEnvironment)logger->env, instance_name,
                                           (fmi2Status)status, category, "%s", message);
}

/* Values of the FMI 2 C types. */
static void store_real(void *values, size_t i, double v) {
    ((fmi2Real *)values)[i] = v;
}
static void store_int(void *values, size_t i, double v) {
    ((fmi2Integer *)values)[i] = (fmi2Integer)v; /* fmi2Boolean is an int too */
}
static double load_real(const void *values, size_t i) {
    return ((const fmi2Real *)values)[i];
}
static double load_int(const void *values, size_t i) {
    return (double)((const fmi2Integer *)values)[i];
}
static double load_bool(const void *values, size_t i) {
    return ((const fmi2Boolean *)values)[i] ? 1.0 : 0.0; /* any non-zero int is true */
}

const char *fmi2GetTypesPlatform(void) {
    return fmi2TypesPlatform;
}

const char *fmi2GetVersion(void) {
    return fmi2Version;
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    return STATUS(fmu_set_debug_logging(INST, loggingOn, nCategories, categories));
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    FmuRequest request;
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL || functions->logger == NULL) {
        return NULL; /* FMI 2 requires a logger; there is none to report to */
    }
    request.instance_name = instanceName;
    request.logger.sink = sink;
    request.logger.env = functions->componentEnvironment;
    request.logger.callback = (void (*)(void))functions->logger;
    request.co_simulation = fmuType == fmi2CoSimulation;
    request.token_name = "GUID";
    request.token = fmuGUID;
    request.lacking = NULL;
    request.logging_on = loggingOn;
    return fmu_instantiate(&request);
}

void fmi2FreeInstance(fmi2Component c) {
    fmu_free_instance(INST);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    return STATUS(fmu_setup_experiment(INST, startTime));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return STATUS(fmu_enter_initialization(INST, NULL));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return STATUS(fmu_exit_initialization(INST));
}

fmi2Status fmi2Terminate(fmi2Component c) {
    return STATUS(fmu_terminate(INST));
}

fmi2Status fmi2Reset(fmi2Component c) {
    return STATUS(fmu_reset(INST));
}

/* ---- values: fmi2Get/SetInteger also reach the enumeration variables ---- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    return STATUS(fmu_get_values(INST, vr, nvr, nvr, ACCESS_REAL, value, store_real));
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    return STATUS(fmu_get_values(INST, vr, nvr, nvr, ACCESS_INTEGER_OR_ENUM, value, store_int));
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    return STATUS(fmu_get_values(INST, vr, nvr, nvr, ACCESS_BOOLEAN, value, store_int));
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    (void)value;
    return STATUS(fmu_no_variables(INST, "getString", "String", vr, nvr));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    return STATUS(fmu_set_values(INST, vr, nvr, nvr, ACCESS_REAL, value, load_real));
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    return STATUS(fmu_set_values(INST, vr, nvr, nvr, ACCESS_INTEGER_OR_ENUM, value, load_int));
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    return STATUS(fmu_set_values(INST, vr, nvr, nvr, ACCESS_BOOLEAN, value, load_bool));
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    (void)value;
    return STATUS(fmu_no_variables(INST, "setString", "String", vr, nvr));
}

/* ---- FMU state ---- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    return STATUS(fmu_get_state(INST, "getFMUstate", FMUstate));
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    return STATUS(fmu_set_state(INST, "setFMUstate", FMUstate));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    return STATUS(fmu_free_state(INST, FMUstate));
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)FMUstate; /* every state has the same size */
    return STATUS(fmu_serialized_state_size(INST, size));
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size) {
    return STATUS(fmu_serialize_state(INST, "serializeFMUstate", FMUstate,
                                      (unsigned char *)serializedState, size));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    return STATUS(fmu_deserialize_state(INST, "deSerializeFMUstate",
                                        (const unsigned char *)serializedState, size, FMUstate));
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    return STATUS(fmu_unsupported(INST, "getDirectionalDerivative"));
}

/* ---- Model exchange (not provided: co-simulation only) ---- */

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    return STATUS(fmu_unsupported(INST, "model exchange (enterEventMode)"));
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    (void)eventInfo;
    return STATUS(fmu_unsupported(INST, "model exchange (newDiscreteStates)"));
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    return STATUS(fmu_unsupported(INST, "model exchange (enterContinuousTimeMode)"));
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    return STATUS(fmu_unsupported(INST, "model exchange (completedIntegratorStep)"));
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    (void)time;
    return STATUS(fmu_unsupported(INST, "model exchange (setTime)"));
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    (void)x;
    (void)nx;
    return STATUS(fmu_unsupported(INST, "model exchange (setContinuousStates)"));
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    (void)derivatives;
    (void)nx;
    return STATUS(fmu_unsupported(INST, "model exchange (getDerivatives)"));
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators;
    (void)ni;
    return STATUS(fmu_unsupported(INST, "model exchange (getEventIndicators)"));
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)x;
    (void)nx;
    return STATUS(fmu_unsupported(INST, "model exchange (getContinuousStates)"));
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    (void)x_nominal;
    (void)nx;
    return STATUS(fmu_unsupported(INST, "model exchange (getNominalsOfContinuousStates)"));
}

/* ---- Co-simulation ---- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return STATUS(fmu_unsupported(INST, "setRealInputDerivatives (input derivatives)"));
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return STATUS(fmu_unsupported(INST, "getRealOutputDerivatives (output derivatives)"));
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    return STATUS(fmu_do_step(INST, currentCommunicationPoint, communicationStepSize, NULL));
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return STATUS(fmu_unsupported(INST, "cancelStep (doStep never runs asynchronously)"));
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    (void)value;
    return STATUS(fmu_no_pending_status(INST, "getStatus"));
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    if (s == fmi2LastSuccessfulTime) {
        return STATUS(fmu_current_time(INST, value));
    }
    return STATUS(fmu_no_pending_status(INST, "getRealStatus"));
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s;
    (void)value;
    return STATUS(fmu_no_pending_status(INST, "getIntegerStatus"));
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    if (c != NULL && s == fmi2Terminated && value != NULL) {
        *value = fmi2False; /* the FMU never asks the master to stop */
        return fmi2OK;
    }
    return STATUS(fmu_no_pending_status(INST, "getBooleanStatus"));
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s;
    (void)value;
    return STATUS(fmu_no_pending_status(INST, "getStringStatus"));
}
