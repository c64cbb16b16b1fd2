/* FMI 3.0 co-simulation interface over the shared model layer (model.h). */
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "model.h"

typedef struct {
    ModelState state;
} Fmi3SavedState;

static void log_sink(ModelInstance *inst, int status, const char *category, const char *message) {
    fmi3LogMessageCallback logger = (fmi3LogMessageCallback)inst->log_fn;
    if (logger != NULL) {
        logger((fmi3InstanceEnvironment)inst->log_env, (fmi3Status)status, category, message);
    }
}

#define INST ((ModelInstance *)instance)
#define CHECK_INSTANCE()            \
    do {                            \
        if (instance == NULL) {     \
            return fmi3Error;       \
        }                           \
    } while (0)

static fmi3Status unsupported(fmi3Instance instance, const char *what) {
    CHECK_INSTANCE();
    model_log(INST, STATUS_ERROR, LOG_ERROR, "%s is not supported by %s", what, MODEL_IDENTIFIER);
    return fmi3Error;
}

const char *fmi3GetVersion(void) {
    return fmi3Version;
}

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    size_t i;
    int k;
    CHECK_INSTANCE();
    INST->logging_on = loggingOn ? 1 : 0;
    if (nCategories == 0) {
        INST->log_mask = (1u << NUMBER_OF_LOG_CATEGORIES) - 1u;
        return fmi3OK;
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
            return fmi3Error;
        }
    }
    return fmi3OK;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    if (logMessage != NULL) {
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   MODEL_IDENTIFIER " supports co-simulation only");
    }
    return NULL;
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
    ModelInstance *inst;
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    if (instantiationToken == NULL || strcmp(instantiationToken, INSTANTIATION_TOKEN) != 0) {
        if (logMessage != NULL) {
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "instantiationToken does not match this binary (" INSTANTIATION_TOKEN ")");
        }
        return NULL;
    }
    if (eventModeUsed || nRequiredIntermediateVariables > 0) {
        if (logMessage != NULL) {
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       MODEL_IDENTIFIER " has no event mode and no intermediate variables");
        }
        return NULL;
    }
    inst = (ModelInstance *)calloc(1, sizeof(ModelInstance));
    if (inst == NULL) {
        return NULL;
    }
    strncpy(inst->instance_name, instanceName != NULL ? instanceName : "",
            sizeof(inst->instance_name) - 1);
    inst->log_sink = log_sink;
    inst->log_env = instanceEnvironment;
    inst->log_fn = (void (*)(void))logMessage;
    inst->logging_on = loggingOn ? 1 : 0;
    inst->log_mask = (1u << NUMBER_OF_LOG_CATEGORIES) - 1u;
    model_reset(inst);
    return inst;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    if (logMessage != NULL) {
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   MODEL_IDENTIFIER " supports co-simulation only");
    }
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    free(instance);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    CHECK_INSTANCE();
    if (INST->state.mode == MODE_INSTANTIATED) {
        INST->state.time = startTime;
    }
    return (fmi3Status)model_enter_initialization(INST);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    CHECK_INSTANCE();
    return (fmi3Status)model_exit_initialization(INST);
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    return unsupported(instance, "event mode");
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    CHECK_INSTANCE();
    INST->state.mode = MODE_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    CHECK_INSTANCE();
    model_reset(INST);
    model_log(INST, STATUS_OK, LOG_EVENTS, "reset");
    return fmi3OK;
}

static fmi3Status check_count(fmi3Instance instance, size_t nvr, size_t nValues) {
    if (nvr != nValues) {
        model_log(INST, STATUS_ERROR, LOG_ERROR,
                  "%lu value references but %lu values (all variables are scalars)",
                  (unsigned long)nvr, (unsigned long)nValues);
        return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nValues) {
    size_t i;
    int worst = STATUS_OK;
    CHECK_INSTANCE();
    if (check_count(instance, nvr, nValues) != fmi3OK) {
        return fmi3Error;
    }
    for (i = 0; i < nvr; i++) {
        int rc = model_get(INST, vr[i], T_REAL, &values[i]);
        worst = rc > worst ? rc : worst;
        if (rc >= STATUS_ERROR) {
            break;
        }
    }
    return (fmi3Status)worst;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    size_t i;
    int worst = STATUS_OK;
    CHECK_INSTANCE();
    if (check_count(instance, nvr, nValues) != fmi3OK) {
        return fmi3Error;
    }
    for (i = 0; i < nvr; i++) {
        int rc = model_set(INST, vr[i], T_REAL, values[i]);
        worst = rc > worst ? rc : worst;
    }
    return (fmi3Status)worst;
}

/* Integer-valued getters/setters: Int32 variables, Int64 for enumerations, and Boolean. */
#define DEFINE_INT_ACCESS(GetName, SetName, CType, VType)                                          \
    fmi3Status GetName(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,           \
                       CType values[], size_t nValues) {                                           \
        size_t i;                                                                                  \
        int worst = STATUS_OK;                                                                     \
        CHECK_INSTANCE();                                                                          \
        if (check_count(instance, nvr, nValues) != fmi3OK) {                                       \
            return fmi3Error;                                                                      \
        }                                                                                          \
        for (i = 0; i < nvr; i++) {                                                                \
            double v = 0.0;                                                                        \
            int rc = model_get(INST, vr[i], VType, &v);                                            \
            worst = rc > worst ? rc : worst;                                                       \
            if (rc >= STATUS_ERROR) {                                                              \
                break;                                                                             \
            }                                                                                      \
            values[i] = (CType)v;                                                                  \
        }                                                                                          \
        return (fmi3Status)worst;                                                                  \
    }                                                                                              \
    fmi3Status SetName(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,           \
                       const CType values[], size_t nValues) {                                     \
        size_t i;                                                                                  \
        int worst = STATUS_OK;                                                                     \
        CHECK_INSTANCE();                                                                          \
        if (check_count(instance, nvr, nValues) != fmi3OK) {                                       \
            return fmi3Error;                                                                      \
        }                                                                                          \
        for (i = 0; i < nvr; i++) {                                                                \
            int rc = model_set(INST, vr[i], VType, (double)values[i]);                             \
            worst = rc > worst ? rc : worst;                                                       \
        }                                                                                          \
        return (fmi3Status)worst;                                                                  \
    }

DEFINE_INT_ACCESS(fmi3GetInt32, fmi3SetInt32, fmi3Int32, T_INTEGER)
DEFINE_INT_ACCESS(fmi3GetInt64, fmi3SetInt64, fmi3Int64, T_ENUM)
DEFINE_INT_ACCESS(fmi3GetBoolean, fmi3SetBoolean, fmi3Boolean, T_BOOLEAN)

/* Types this FMU has no variables of: any non-empty request is an error. */
#define DEFINE_NO_ACCESS(GetName, SetName, CType)                                                  \
    fmi3Status GetName(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,           \
                       CType values[], size_t nValues) {                                           \
        (void)vr;                                                                                  \
        (void)values;                                                                              \
        (void)nValues;                                                                             \
        return nvr == 0 ? fmi3OK : unsupported(instance, #GetName " (no such variables)");        \
    }                                                                                              \
    fmi3Status SetName(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,           \
                       const CType values[], size_t nValues) {                                     \
        (void)vr;                                                                                  \
        (void)values;                                                                              \
        (void)nValues;                                                                             \
        return nvr == 0 ? fmi3OK : unsupported(instance, #SetName " (no such variables)");        \
    }

DEFINE_NO_ACCESS(fmi3GetFloat32, fmi3SetFloat32, fmi3Float32)
DEFINE_NO_ACCESS(fmi3GetInt8, fmi3SetInt8, fmi3Int8)
DEFINE_NO_ACCESS(fmi3GetUInt8, fmi3SetUInt8, fmi3UInt8)
DEFINE_NO_ACCESS(fmi3GetInt16, fmi3SetInt16, fmi3Int16)
DEFINE_NO_ACCESS(fmi3GetUInt16, fmi3SetUInt16, fmi3UInt16)
DEFINE_NO_ACCESS(fmi3GetUInt32, fmi3SetUInt32, fmi3UInt32)
DEFINE_NO_ACCESS(fmi3GetUInt64, fmi3SetUInt64, fmi3UInt64)
DEFINE_NO_ACCESS(fmi3GetString, fmi3SetString, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)vr;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return nvr == 0 ? fmi3OK : unsupported(instance, "getBinary (no such variables)");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)vr;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return nvr == 0 ? fmi3OK : unsupported(instance, "setBinary (no such variables)");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Clock values[]) {
    (void)vr;
    (void)values;
    return nvr == 0 ? fmi3OK : unsupported(instance, "getClock (no clocks)");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Clock values[]) {
    (void)vr;
    (void)values;
    return nvr == 0 ? fmi3OK : unsupported(instance, "setClock (no clocks)");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference;
    (void)nDependencies;
    return unsupported(instance, "getNumberOfVariableDependencies (see ModelStructure)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    return unsupported(instance, "getVariableDependencies (see ModelStructure)");
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    Fmi3SavedState *saved;
    CHECK_INSTANCE();
    if (FMUState == NULL) {
        return fmi3Error;
    }
    saved = (Fmi3SavedState *)*FMUState;
    if (saved == NULL) {
        saved = (Fmi3SavedState *)calloc(1, sizeof(Fmi3SavedState));
        if (saved == NULL) {
            model_log(INST, STATUS_ERROR, LOG_ERROR, "getFMUState: out of memory");
            return fmi3Error;
        }
    }
    saved->state = INST->state;
    *FMUState = saved;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    CHECK_INSTANCE();
    if (FMUState == NULL) {
        model_log(INST, STATUS_ERROR, LOG_ERROR, "setFMUState: state is NULL");
        return fmi3Error;
    }
    INST->state = ((Fmi3SavedState *)FMUState)->state;
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    CHECK_INSTANCE();
    if (FMUState != NULL) {
        free(*FMUState);
        *FMUState = NULL;
    }
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    (void)FMUState;
    CHECK_INSTANCE();
    *size = model_serialized_size();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    ModelInstance tmp;
    CHECK_INSTANCE();
    if (FMUState == NULL || size < model_serialized_size()) {
        model_log(INST, STATUS_ERROR, LOG_ERROR, "serializeFMUState: need %lu bytes, got %lu",
                  (unsigned long)model_serialized_size(), (unsigned long)size);
        return fmi3Error;
    }
    tmp.state = ((Fmi3SavedState *)FMUState)->state;
    model_serialize(&tmp, (unsigned char *)serializedState);
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    ModelInstance tmp;
    Fmi3SavedState *saved;
    CHECK_INSTANCE();
    memcpy(&tmp, INST, sizeof(tmp));
    if (model_deserialize(&tmp, (const unsigned char *)serializedState, size) != STATUS_OK) {
        return fmi3Error;
    }
    saved = (Fmi3SavedState *)calloc(1, sizeof(Fmi3SavedState));
    if (saved == NULL) {
        return fmi3Error;
    }
    saved->state = tmp.state;
    *FMUState = saved;
    return fmi3OK;
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    return unsupported(instance, "getDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    return unsupported(instance, "getAdjointDerivative");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return unsupported(instance, "configuration mode (no structural parameters)");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return unsupported(instance, "configuration mode (no structural parameters)");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)vr;
    (void)nvr;
    (void)intervals;
    (void)qualifiers;
    return unsupported(instance, "clocks");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t nvr, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)vr;
    (void)nvr;
    (void)counters;
    (void)resolutions;
    (void)qualifiers;
    return unsupported(instance, "clocks");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Float64 shifts[]) {
    (void)vr;
    (void)nvr;
    (void)shifts;
    return unsupported(instance, "clocks");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr;
    (void)nvr;
    (void)counters;
    (void)resolutions;
    return unsupported(instance, "clocks");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[]) {
    (void)vr;
    (void)nvr;
    (void)intervals;
    return unsupported(instance, "clocks");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t nvr, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)vr;
    (void)nvr;
    (void)counters;
    (void)resolutions;
    return unsupported(instance, "clocks");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[]) {
    (void)vr;
    (void)nvr;
    (void)shifts;
    return unsupported(instance, "clocks");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr;
    (void)nvr;
    (void)counters;
    (void)resolutions;
    return unsupported(instance, "clocks");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    return unsupported(instance, "evaluateDiscreteStates (no event mode)");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate;
    (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined;
    (void)nextEventTime;
    return unsupported(instance, "updateDiscreteStates (no event mode)");
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    return unsupported(instance, "model exchange");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    return unsupported(instance, "model exchange");
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    return unsupported(instance, "model exchange");
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates;
    (void)nContinuousStates;
    return unsupported(instance, "model exchange");
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    (void)derivatives;
    (void)nContinuousStates;
    return unsupported(instance, "model exchange");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) {
    (void)eventIndicators;
    (void)nEventIndicators;
    return unsupported(instance, "model exchange");
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates;
    (void)nContinuousStates;
    return unsupported(instance, "model exchange");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    (void)nominals;
    (void)nContinuousStates;
    return unsupported(instance, "model exchange");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    CHECK_INSTANCE();
    *nEventIndicators = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    CHECK_INSTANCE();
    *nContinuousStates = 0;
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    return unsupported(instance, "enterStepMode (no event mode: step mode follows initialization)");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[],
                                    size_t nvr, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    (void)vr;
    (void)nvr;
    (void)orders;
    (void)values;
    (void)nValues;
    return unsupported(instance, "output derivatives");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    int rc;
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE();
    rc = model_step(INST, currentCommunicationPoint, communicationStepSize);
    if (eventHandlingNeeded != NULL) {
        *eventHandlingNeeded = fmi3False;
    }
    if (terminateSimulation != NULL) {
        *terminateSimulation = fmi3False;
    }
    if (earlyReturn != NULL) {
        *earlyReturn = fmi3False;
    }
    if (lastSuccessfulTime != NULL) {
        *lastSuccessfulTime = INST->state.time;
    }
    return (fmi3Status)rc;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference;
    (void)activationTime;
    return unsupported(instance, "scheduled execution");
}
