/* FMI 2.0 co-simulation interface over the shared model layer (model.h). */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model.h"

typedef struct {
    ModelState state;
} Fmi2SavedState;

static void log_sink(ModelInstance *inst, int status, const char *category, const char *message) {
    fmi2CallbackLogger logger = (fmi2CallbackLogger)inst->log_fn;
    if (logger != NULL) {
        logger((fmi2ComponentEnvironment)inst->log_env, inst->instance_name, (fmi2Status)status,
               category, "%s", message);
    }
}

#define INST ((ModelInstance *)c)
#define CHECK_INSTANCE()            \
    do {                            \
        if (c == NULL) {            \
            return fmi2Error;       \
        }                           \
    } while (0)

const char *fmi2GetTypesPlatform(void) {
    return fmi2TypesPlatform;
}

const char *fmi2GetVersion(void) {
    return fmi2Version;
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    size_t i;
    int k;
    CHECK_INSTANCE();
    INST->logging_on = loggingOn ? 1 : 0;
    if (nCategories == 0) {
        INST->log_mask = (1u << NUMBER_OF_LOG_CATEGORIES) - 1u;
        return fmi2OK;
    }
    INST->log_mask = 0;
    for (i = 0; i < nCategories; i++) {
        int found = 0;
        for (k = 0; k < NUMBER_OF_LOG_CATEGORIES; k++) {
            if (categories[i] != NULL && strcmp(categories[i], dobcbf_log_category_names[k]) == 0) {
                INST->log_mask |= 1u << (unsigned)k;
                found = 1;
            }
        }
        if (!found) {
            model_log(INST, STATUS_ERROR, LOG_ERROR, "setDebugLogging: unknown log category '%s'",
                      categories[i] != NULL ? categories[i] : "(null)");
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    ModelInstance *inst;
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL || functions->logger == NULL) {
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                          "%s supports co-simulation only", MODEL_IDENTIFIER);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, INSTANTIATION_TOKEN) != 0) {
        functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                          "GUID %s does not match this binary (%s)",
                          fmuGUID != NULL ? fmuGUID : "(null)", INSTANTIATION_TOKEN);
        return NULL;
    }
    inst = (ModelInstance *)calloc(1, sizeof(ModelInstance));
    if (inst == NULL) {
        return NULL;
    }
    strncpy(inst->instance_name, instanceName != NULL ? instanceName : "", sizeof(inst->instance_name) - 1);
    inst->log_sink = log_sink;
    inst->log_env = functions->componentEnvironment;
    inst->log_fn = (void (*)(void))functions->logger;
    inst->logging_on = loggingOn ? 1 : 0;
    inst->log_mask = (1u << NUMBER_OF_LOG_CATEGORIES) - 1u;
    model_reset(inst);
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    CHECK_INSTANCE();
    if (INST->state.mode != MODE_INSTANTIATED) {
        model_log(INST, STATUS_ERROR, LOG_ERROR, "setupExperiment must come before initialization");
        return fmi2Error;
    }
    INST->state.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    CHECK_INSTANCE();
    return (fmi2Status)model_enter_initialization(INST);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    CHECK_INSTANCE();
    return (fmi2Status)model_exit_initialization(INST);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    CHECK_INSTANCE();
    INST->state.mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    CHECK_INSTANCE();
    model_reset(INST);
    model_log(INST, STATUS_OK, LOG_EVENTS, "reset");
    return fmi2OK;
}

static fmi2Status get_values(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                             VarType type, double *out) {
    size_t i;
    int worst = STATUS_OK;
    for (i = 0; i < nvr; i++) {
        int rc = model_get(INST, vr[i], type, &out[i]);
        if (rc > worst) {
            worst = rc;
        }
        if (rc >= STATUS_ERROR) {
            break;
        }
    }
    return (fmi2Status)worst;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    CHECK_INSTANCE();
    return get_values(c, vr, nvr, T_REAL, value);
}

static fmi2Status get_ints(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, int value[],
                           int boolean) {
    size_t i;
    int worst = STATUS_OK;
    for (i = 0; i < nvr; i++) {
        double v = 0.0;
        VarType type = T_INTEGER;
        int rc;
        if (boolean) {
            type = T_BOOLEAN;
        } else if (vr[i] < NUMBER_OF_VARIABLES && dobcbf_variables[vr[i]].type == T_ENUM) {
            type = T_ENUM; /* FMI 2 reads enumerations with fmi2GetInteger */
        }
        rc = model_get(INST, vr[i], type, &v);
        if (rc > worst) {
            worst = rc;
        }
        if (rc >= STATUS_ERROR) {
            break;
        }
        value[i] = (int)v;
    }
    return (fmi2Status)worst;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    CHECK_INSTANCE();
    return get_ints(c, vr, nvr, value, 0);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    CHECK_INSTANCE();
    return get_ints(c, vr, nvr, value, 1);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    (void)value;
    CHECK_INSTANCE();
    if (nvr > 0) {
        model_log(INST, STATUS_ERROR, LOG_ERROR, "getString: %s has no String variables (vr %u)",
                  MODEL_IDENTIFIER, vr[0]);
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    size_t i;
    int worst = STATUS_OK;
    CHECK_INSTANCE();
    for (i = 0; i < nvr; i++) {
        int rc = model_set(INST, vr[i], T_REAL, value[i]);
        if (rc > worst) {
            worst = rc;
        }
    }
    return (fmi2Status)worst;
}

static fmi2Status set_ints(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                           const int value[], int boolean) {
    size_t i;
    int worst = STATUS_OK;
    for (i = 0; i < nvr; i++) {
        VarType type = T_INTEGER;
        int rc;
        if (boolean) {
            type = T_BOOLEAN;
        } else if (vr[i] < NUMBER_OF_VARIABLES && dobcbf_variables[vr[i]].type == T_ENUM) {
            type = T_ENUM;
        }
        rc = model_set(INST, vr[i], type, boolean ? (value[i] ? 1.0 : 0.0) : (double)value[i]);
        if (rc > worst) {
            worst = rc;
        }
    }
    return (fmi2Status)worst;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    CHECK_INSTANCE();
    return set_ints(c, vr, nvr, value, 0);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    CHECK_INSTANCE();
    return set_ints(c, vr, nvr, value, 1);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    (void)value;
    CHECK_INSTANCE();
    if (nvr > 0) {
        model_log(INST, STATUS_ERROR, LOG_ERROR, "setString: %s has no String variables (vr %u)",
                  MODEL_IDENTIFIER, vr[0]);
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Fmi2SavedState *saved;
    CHECK_INSTANCE();
    if (FMUstate == NULL) {
        return fmi2Error;
    }
    saved = (Fmi2SavedState *)*FMUstate;
    if (saved == NULL) {
        saved = (Fmi2SavedState *)calloc(1, sizeof(Fmi2SavedState));
        if (saved == NULL) {
            model_log(INST, STATUS_ERROR, LOG_ERROR, "getFMUstate: out of memory");
            return fmi2Error;
        }
    }
    saved->state = INST->state;
    *FMUstate = saved;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    CHECK_INSTANCE();
    if (FMUstate == NULL) {
        model_log(INST, STATUS_ERROR, LOG_ERROR, "setFMUstate: state is NULL");
        return fmi2Error;
    }
    INST->state = ((Fmi2SavedState *)FMUstate)->state;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK_INSTANCE();
    if (FMUstate != NULL) {
        free(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)FMUstate;
    CHECK_INSTANCE();
    *size = model_serialized_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size) {
    ModelInstance tmp;
    CHECK_INSTANCE();
    if (FMUstate == NULL || size < model_serialized_size()) {
        model_log(INST, STATUS_ERROR, LOG_ERROR, "serializeFMUstate: need %lu bytes, got %lu",
                  (unsigned long)model_serialized_size(), (unsigned long)size);
        return fmi2Error;
    }
    tmp.state = ((Fmi2SavedState *)FMUstate)->state;
    model_serialize(&tmp, (unsigned char *)serializedState);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    ModelInstance tmp;
    Fmi2SavedState *saved;
    CHECK_INSTANCE();
    memcpy(&tmp, INST, sizeof(tmp));
    if (model_deserialize(&tmp, (const unsigned char *)serializedState, size) != STATUS_OK) {
        return fmi2Error;
    }
    saved = (Fmi2SavedState *)calloc(1, sizeof(Fmi2SavedState));
    if (saved == NULL) {
        return fmi2Error;
    }
    saved->state = tmp.state;
    *FMUstate = saved;
    return fmi2OK;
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
    CHECK_INSTANCE();
    model_log(INST, STATUS_ERROR, LOG_ERROR, "getDirectionalDerivative is not provided");
    return fmi2Error;
}

/* ---- Model exchange (not provided: co-simulation only) ---- */

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    (void)c;
    return fmi2Error;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    (void)c;
    (void)eventInfo;
    return fmi2Error;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    (void)c;
    return fmi2Error;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)c;
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    return fmi2Error;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    (void)c;
    (void)time;
    return fmi2Error;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    (void)c;
    (void)x;
    (void)nx;
    return fmi2Error;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    (void)c;
    (void)derivatives;
    (void)nx;
    return fmi2Error;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)c;
    (void)eventIndicators;
    (void)ni;
    return fmi2Error;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)c;
    (void)x;
    (void)nx;
    return fmi2Error;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    (void)c;
    (void)x_nominal;
    (void)nx;
    return fmi2Error;
}

/* ---- Co-simulation ---- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    CHECK_INSTANCE();
    model_log(INST, STATUS_ERROR, LOG_ERROR, "input derivatives are not supported");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    CHECK_INSTANCE();
    model_log(INST, STATUS_ERROR, LOG_ERROR, "output derivatives are not supported");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE();
    return (fmi2Status)model_step(INST, currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    CHECK_INSTANCE();
    model_log(INST, STATUS_ERROR, LOG_ERROR, "cancelStep: doStep never runs asynchronously");
    return fmi2Error;
}

static fmi2Status no_status(fmi2Component c, const char *what) {
    CHECK_INSTANCE();
    model_log(INST, STATUS_DISCARD, LOG_WARNING, "%s: doStep is synchronous, no status pending",
              what);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    (void)value;
    return no_status(c, "getStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    CHECK_INSTANCE();
    if (s == fmi2LastSuccessfulTime) {
        *value = INST->state.time;
        return fmi2OK;
    }
    return no_status(c, "getRealStatus");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s;
    (void)value;
    return no_status(c, "getIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    CHECK_INSTANCE();
    if (s == fmi2Terminated) {
        *value = fmi2False;
        return fmi2OK;
    }
    return no_status(c, "getBooleanStatus");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s;
    (void)value;
    return no_status(c, "getStringStatus");
}
