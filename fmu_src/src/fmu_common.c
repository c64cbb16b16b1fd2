/* The FMI calls without their version (fmu_common.h): what both wrappers do, once. */
#include "fmu_common.h"

#include <stdlib.h>
#include <string.h>

#define ALL_CATEGORIES ((1u << NUMBER_OF_LOG_CATEGORIES) - 1u)

ModelInstance *fmu_instantiate(const FmuRequest *request) {
    const char *name = request->instance_name != NULL ? request->instance_name : "";
    ModelInstance *inst;
    if (!request->co_simulation) {
        logger_error(&request->logger, name, "%s supports co-simulation only", MODEL_IDENTIFIER);
        return NULL;
    }
    if (request->token == NULL || strcmp(request->token, INSTANTIATION_TOKEN) != 0) {
        logger_error(&request->logger, name, "%s %s does not match this binary (%s)",
                     request->token_name, request->token != NULL ? request->token : "(null)",
                     INSTANTIATION_TOKEN);
        return NULL;
    }
    if (request->lacking != NULL) {
        logger_error(&request->logger, name, "%s has no %s", MODEL_IDENTIFIER, request->lacking);
        return NULL;
    }
    inst = (ModelInstance *)calloc(1, sizeof(ModelInstance));
    if (inst == NULL) {
        logger_error(&request->logger, name, "%s: out of memory for a new instance",
                     MODEL_IDENTIFIER);
        return NULL;
    }
    strncpy(inst->instance_name, name, sizeof(inst->instance_name) - 1);
    inst->logger = request->logger;
    inst->logging_on = request->logging_on ? 1 : 0;
    inst->log_mask = ALL_CATEGORIES;
    model_reset(inst);
    return inst;
}

void fmu_free_instance(ModelInstance *inst) {
    free(inst);
}

int fmu_set_debug_logging(ModelInstance *inst, int logging_on, size_t n_categories,
                          const char *const categories[]) {
    size_t i;
    int k;
    if (inst == NULL) {
        return STATUS_ERROR;
    }
    inst->logging_on = logging_on ? 1 : 0;
    if (n_categories == 0) {
        inst->log_mask = ALL_CATEGORIES;
        return STATUS_OK;
    }
    inst->log_mask = 0;
    for (i = 0; i < n_categories; i++) {
        int found = 0;
        for (k = 0; k < NUMBER_OF_LOG_CATEGORIES; k++) {
            if (categories[i] != NULL && strcmp(categories[i], dobcbf_log_category_names[k]) == 0) {
                inst->log_mask |= 1u << (unsigned)k;
                found = 1;
            }
        }
        if (!found) {
            model_log(inst, STATUS_ERROR, LOG_ERROR, "setDebugLogging: unknown log category '%s'",
                      categories[i] != NULL ? categories[i] : "(null)");
            return STATUS_ERROR;
        }
    }
    return STATUS_OK;
}

/* ---- modes ---- */

int fmu_setup_experiment(ModelInstance *inst, double start_time) {
    if (inst == NULL) {
        return STATUS_ERROR;
    }
    if (inst->state.mode != MODE_INSTANTIATED) {
        model_log(inst, STATUS_ERROR, LOG_ERROR, "setupExperiment must come before initialization");
        return STATUS_ERROR;
    }
    inst->state.time = start_time;
    return STATUS_OK;
}

int fmu_enter_initialization(ModelInstance *inst, const double *start_time) {
    int rc;
    if (inst == NULL) {
        return STATUS_ERROR;
    }
    rc = model_enter_initialization(inst);
    if (rc == STATUS_OK && start_time != NULL) {
        inst->state.time = *start_time;
    }
    return rc;
}

int fmu_exit_initialization(ModelInstance *inst) {
    return inst == NULL ? STATUS_ERROR : model_exit_initialization(inst);
}

int fmu_do_step(ModelInstance *inst, double current_time, double h, double *last_successful_time) {
    int rc;
    if (inst == NULL) {
        return STATUS_ERROR;
    }
    rc = model_step(inst, current_time, h);
    if (last_successful_time != NULL) {
        *last_successful_time = inst->state.time;
    }
    return rc;
}

int fmu_current_time(ModelInstance *inst, double *time) {
    if (inst == NULL || time == NULL) {
        return STATUS_ERROR;
    }
    *time = inst->state.time;
    return STATUS_OK;
}

int fmu_terminate(ModelInstance *inst) {
    if (inst == NULL) {
        return STATUS_ERROR;
    }
    inst->state.mode = MODE_TERMINATED;
    return STATUS_OK;
}

int fmu_reset(ModelInstance *inst) {
    if (inst == NULL) {
        return STATUS_ERROR;
    }
    model_reset(inst);
    model_log(inst, STATUS_OK, LOG_EVENTS, "reset");
    return STATUS_OK;
}

/* ---- values by value reference ---- */

static VarType access_type(FmuAccess access, unsigned vr) {
    switch (access) {
    case ACCESS_REAL:
        return T_REAL;
    case ACCESS_INTEGER:
        return T_INTEGER;
    case ACCESS_INTEGER_OR_ENUM:
        return vr < NUMBER_OF_VARIABLES && dobcbf_variables[vr].type == T_ENUM ? T_ENUM
                                                                              : T_INTEGER;
    case ACCESS_ENUM:
        return T_ENUM;
    default:
        return T_BOOLEAN;
    }
}

static int check_count(ModelInstance *inst, size_t n_vr, size_t n_values) {
    if (n_vr != n_values) {
        model_log(inst, STATUS_ERROR, LOG_ERROR,
                  "%lu value references but %lu values (all variables are scalars)",
                  (unsigned long)n_vr, (unsigned long)n_values);
        return STATUS_ERROR;
    }
    return STATUS_OK;
}

int fmu_get_values(ModelInstance *inst, const unsigned vr[], size_t n_vr, size_t n_values,
                   FmuAccess access, void *values, FmuStore store) {
    size_t i;
    int worst = STATUS_OK;
    if (inst == NULL || check_count(inst, n_vr, n_values) != STATUS_OK) {
        return STATUS_ERROR;
    }
    for (i = 0; i < n_vr; i++) {
        double v = 0.0;
        int rc = model_get(inst, vr[i], access_type(access, vr[i]), &v);
        worst = rc > worst ? rc : worst;
        if (rc >= STATUS_ERROR) {
            break;
        }
        store(values, i, v);
    }
    return worst;
}

int fmu_set_values(ModelInstance *inst, const unsigned vr[], size_t n_vr, size_t n_values,
                   FmuAccess access, const void *values, FmuLoad load) {
    size_t i;
    int worst = STATUS_OK;
    if (inst == NULL || check_count(inst, n_vr, n_values) != STATUS_OK) {
        return STATUS_ERROR;
    }
    for (i = 0; i < n_vr; i++) {
        int rc = model_set(inst, vr[i], access_type(access, vr[i]), load(values, i));
        worst = rc > worst ? rc : worst;
    }
    return worst;
}

int fmu_no_variables(ModelInstance *inst, const char *call, const char *type_name,
                     const unsigned vr[], size_t n_vr) {
    if (inst == NULL) {
        return STATUS_ERROR;
    }
    if (n_vr == 0) {
        return STATUS_OK;
    }
    model_log(inst, STATUS_ERROR, LOG_ERROR, "%s: %s has no %s variables (vr %u)", call,
              MODEL_IDENTIFIER, type_name, vr != NULL ? vr[0] : 0u);
    return STATUS_ERROR;
}

/* ---- FMU state ---- */

typedef struct {
    ModelState state;
} SavedState;

int fmu_get_state(ModelInstance *inst, const char *call, void **state) {
    SavedState *saved;
    if (inst == NULL) {
        return STATUS_ERROR;
    }
    if (state == NULL) {
        model_log(inst, STATUS_ERROR, LOG_ERROR, "%s: no place for the state (NULL)", call);
        return STATUS_ERROR;
    }
    saved = (SavedState *)*state;
    if (saved == NULL) {
        saved = (SavedState *)calloc(1, sizeof(SavedState));
        if (saved == NULL) {
            model_log(inst, STATUS_ERROR, LOG_ERROR, "%s: out of memory", call);
            return STATUS_ERROR;
        }
    }
    saved->state = inst->state;
    *state = saved;
    return STATUS_OK;
}

int fmu_set_state(ModelInstance *inst, const char *call, const void *state) {
    if (inst == NULL) {
        return STATUS_ERROR;
    }
    if (state == NULL) {
        model_log(inst, STATUS_ERROR, LOG_ERROR, "%s: state is NULL", call);
        return STATUS_ERROR;
    }
    inst->state = ((const SavedState *)state)->state;
    return STATUS_OK;
}

int fmu_free_state(ModelInstance *inst, void **state) {
    if (inst == NULL) {
        return STATUS_ERROR;
    }
    if (state != NULL) {
        free(*state);
        *state = NULL;
    }
    return STATUS_OK;
}

int fmu_serialized_state_size(ModelInstance *inst, size_t *size) {
    if (inst == NULL || size == NULL) {
        return STATUS_ERROR;
    }
    *size = model_serialized_size();
    return STATUS_OK;
}

int fmu_serialize_state(ModelInstance *inst, const char *call, const void *state,
                        unsigned char *out, size_t size) {
    if (inst == NULL) {
        return STATUS_ERROR;
    }
    if (state == NULL || out == NULL || size < model_serialized_size()) {
        model_log(inst, STATUS_ERROR, LOG_ERROR, "%s: need %lu bytes, got %lu%s", call,
                  (unsigned long)model_serialized_size(), (unsigned long)size,
                  state == NULL ? " (state is NULL)" : out == NULL ? " (buffer is NULL)" : "");
        return STATUS_ERROR;
    }
    model_serialize(&((const SavedState *)state)->state, out);
    return STATUS_OK;
}

int fmu_deserialize_state(ModelInstance *inst, const char *call, const unsigned char *in,
                          size_t size, void **state) {
    SavedState *saved;
    if (inst == NULL) {
        return STATUS_ERROR;
    }
    if (state == NULL) {
        model_log(inst, STATUS_ERROR, LOG_ERROR, "%s: no place for the state (NULL)", call);
        return STATUS_ERROR;
    }
    saved = (SavedState *)calloc(1, sizeof(SavedState));
    if (saved == NULL) {
        model_log(inst, STATUS_ERROR, LOG_ERROR, "%s: out of memory", call);
        return STATUS_ERROR;
    }
    if (model_deserialize(inst, in, size, &saved->state) != STATUS_OK) {
        free(saved);
        return STATUS_ERROR;
    }
    *state = saved;
    return STATUS_OK;
}

/* ---- what this FMU does not provide ---- */

int fmu_unsupported(ModelInstance *inst, const char *what) {
    if (inst == NULL) {
        return STATUS_ERROR;
    }
    model_log(inst, STATUS_ERROR, LOG_ERROR, "%s is not supported by %s", what, MODEL_IDENTIFIER);
    return STATUS_ERROR;
}

int fmu_count_none(ModelInstance *inst, size_t *count) {
    if (inst == NULL || count == NULL) {
        return STATUS_ERROR;
    }
    *count = 0;
    return STATUS_OK;
}

int fmu_no_pending_status(ModelInstance *inst, const char *call) {
    if (inst == NULL) {
        return STATUS_ERROR;
    }
    model_log(inst, STATUS_DISCARD, LOG_WARNING, "%s: doStep is synchronous, no status pending",
              call);
    return STATUS_DISCARD;
}
