/* Variable table, state machine, checked get/set, logging and state serialization shared by
 * every model and both FMI versions. */
#include "model.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#define DOBCBF_VAR_ROW(id, name, type, caus, var, start, min, max, unit, desc) \
    {name, type, caus, var, start, min, max, unit, desc},
const VarInfo dobcbf_variables[NUMBER_OF_VARIABLES] = {MODEL_VARIABLES(DOBCBF_VAR_ROW)};
#undef DOBCBF_VAR_ROW

const char *const dobcbf_log_category_names[NUMBER_OF_LOG_CATEGORIES] = DOBCBF_LOG_CATEGORY_NAMES;

static const char *mode_name(ModelMode mode) {
    switch (mode) {
    case MODE_INSTANTIATED:
        return "instantiated";
    case MODE_INITIALIZATION:
        return "initialization mode";
    case MODE_STEP:
        return "step mode";
    case MODE_TERMINATED:
        return "terminated";
    default:
        return "error";
    }
}

static void emit(const FmuLogger *logger, const char *instance_name, int status, int category,
                 const char *fmt, va_list args) {
    char message[512];
    if (logger->sink == NULL || logger->callback == NULL) {
        return;
    }
    vsnprintf(message, sizeof(message), fmt, args);
    logger->sink(logger, instance_name, status, dobcbf_log_category_names[category], message);
}

void model_log(ModelInstance *inst, int status, int category, const char *fmt, ...) {
    va_list args;
    int enabled;
    if (inst == NULL) {
        return;
    }
    /* Errors always reach the importer; other categories only when enabled. */
    enabled = status >= STATUS_ERROR ||
              (inst->logging_on && ((inst->log_mask >> (unsigned)category) & 1u));
    if (!enabled) {
        return;
    }
    va_start(args, fmt);
    emit(&inst->logger, inst->instance_name, status, category, fmt, args);
    va_end(args);
}

void logger_error(const FmuLogger *logger, const char *instance_name, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    emit(logger, instance_name != NULL ? instance_name : "", STATUS_ERROR, LOG_ERROR, fmt, args);
    va_end(args);
}

void model_reset(ModelInstance *inst) {
    int i;
    memset(&inst->state, 0, sizeof(inst->state));
    for (i = 0; i < NUMBER_OF_VARIABLES; i++) {
        inst->state.v[i] = dobcbf_variables[i].start;
    }
    inst->state.mode = MODE_INSTANTIATED;
    model_apply_defaults(inst);
}

int model_enter_initialization(ModelInstance *inst) {
    if (inst->state.mode != MODE_INSTANTIATED) {
        model_log(inst, STATUS_ERROR, LOG_ERROR, "enterInitializationMode called in %s",
                  mode_name(inst->state.mode));
        return STATUS_ERROR;
    }
    inst->state.mode = MODE_INITIALIZATION;
    inst->state.outputs_valid = 0;
    return STATUS_OK;
}

int model_exit_initialization(ModelInstance *inst) {
    int rc;
    if (inst->state.mode != MODE_INITIALIZATION) {
        model_log(inst, STATUS_ERROR, LOG_ERROR, "exitInitializationMode called in %s",
                  mode_name(inst->state.mode));
        return STATUS_ERROR;
    }
    rc = model_initialize(inst);
    if (rc >= STATUS_ERROR) {
        return rc;
    }
    inst->state.mode = MODE_STEP;
    inst->state.outputs_valid = 0;
    model_log(inst, STATUS_OK, LOG_EVENTS, "initialized at t = %g", inst->state.time);
    return rc;
}

int model_ensure_outputs(ModelInstance *inst) {
    int rc;
    if (inst->state.outputs_valid) {
        return STATUS_OK;
    }
    rc = model_compute_outputs(inst);
    if (rc < STATUS_ERROR) {
        inst->state.outputs_valid = 1;
    }
    return rc;
}

int model_step(ModelInstance *inst, double current_time, double h) {
    int rc, rc2;
    if (inst->state.mode != MODE_STEP) {
        model_log(inst, STATUS_ERROR, LOG_ERROR,
                  "doStep called in %s (finish initialization first)",
                  mode_name(inst->state.mode));
        return STATUS_ERROR;
    }
    if (!isfinite(h) || !(h > 0.0) || !isfinite(current_time)) {
        model_log(inst, STATUS_ERROR, LOG_ERROR,
                  "doStep: communication step size must be finite and > 0 (got %g at t = %g)",
                  h, current_time);
        return STATUS_ERROR;
    }
    if (fabs(current_time - inst->state.time) > 1e-9 * (1.0 + fabs(current_time))) {
        model_log(inst, STATUS_WARNING, LOG_WARNING,
                  "doStep: currentCommunicationPoint %.17g differs from the FMU time %.17g",
                  current_time, inst->state.time);
    }
    inst->state.time = current_time;
    /* The outputs at t_k (u_safe) must reflect the inputs at t_k before the step applies them. */
    rc = model_ensure_outputs(inst);
    if (rc >= STATUS_ERROR) {
        return rc;
    }
    rc2 = model_do_step(inst, h);
    if (rc2 >= STATUS_ERROR) {
        return rc2;
    }
    inst->state.time = current_time + h;
    inst->state.outputs_valid = 0;
    return rc > rc2 ? rc : rc2;
}

static const char *type_name(VarType type) {
    switch (type) {
    case T_REAL:
        return "Real/Float64";
    case T_INTEGER:
        return "Integer/Int32";
    case T_BOOLEAN:
        return "Boolean";
    default:
        return "Enumeration";
    }
}

static int check_access(ModelInstance *inst, unsigned vr, VarType type, const char *what) {
    if (vr >= NUMBER_OF_VARIABLES) {
        model_log(inst, STATUS_ERROR, LOG_ERROR, "%s: unknown value reference %u", what, vr);
        return STATUS_ERROR;
    }
    if (dobcbf_variables[vr].type != type) {
        model_log(inst, STATUS_ERROR, LOG_ERROR, "%s: variable %s is %s, not %s", what,
                  dobcbf_variables[vr].name, type_name(dobcbf_variables[vr].type),
                  type_name(type));
        return STATUS_ERROR;
    }
    if (inst->state.mode == MODE_ERROR) {
        model_log(inst, STATUS_ERROR, LOG_ERROR, "%s: instance is in error state", what);
        return STATUS_ERROR;
    }
    return STATUS_OK;
}

int model_get(ModelInstance *inst, unsigned vr, VarType type, double *value) {
    const VarInfo *info;
    int rc = check_access(inst, vr, type, "get");
    if (rc != STATUS_OK) {
        return rc;
    }
    info = &dobcbf_variables[vr];
    if (info->causality == C_INDEPENDENT) {
        *value = inst->state.time;
        return STATUS_OK;
    }
    if (info->causality == C_OUTPUT &&
        (inst->state.mode == MODE_INITIALIZATION || inst->state.mode == MODE_STEP)) {
        rc = model_ensure_outputs(inst);
        if (rc >= STATUS_ERROR) {
            return rc;
        }
    }
    *value = inst->state.v[vr];
    return rc;
}

int model_set(ModelInstance *inst, unsigned vr, VarType type, double value) {
    const VarInfo *info;
    double old;
    int rc = check_access(inst, vr, type, "set");
    ModelMode mode = inst->state.mode;
    if (rc != STATUS_OK) {
        return rc;
    }
    info = &dobcbf_variables[vr];
    if (info->causality == C_OUTPUT || info->causality == C_INDEPENDENT ||
        info->variability == V_CONSTANT) {
        model_log(inst, STATUS_ERROR, LOG_ERROR, "set: %s is not settable (%s)", info->name,
                  info->causality == C_OUTPUT ? "an output" : "not an input or parameter");
        return STATUS_ERROR;
    }
    if (mode == MODE_TERMINATED) {
        model_log(inst, STATUS_ERROR, LOG_ERROR, "set %s: instance is terminated", info->name);
        return STATUS_ERROR;
    }
    if (info->causality == C_PARAMETER && info->variability == V_FIXED && mode == MODE_STEP) {
        model_log(inst, STATUS_ERROR, LOG_ERROR,
                  "set %s: fixed parameter cannot change after initialization", info->name);
        return STATUS_ERROR;
    }
    if (!isfinite(value)) {
        model_log(inst, STATUS_ERROR, LOG_ERROR,
                  "set %s: value %g is not finite; the previous value %g is kept", info->name,
                  value, inst->state.v[vr]);
        return STATUS_ERROR;
    }
    if (value < info->min || value > info->max) {
        model_log(inst, STATUS_ERROR, LOG_ERROR,
                  "set %s: value %.17g outside its range [%g, %g]; the previous value %g is kept",
                  info->name, value, info->min, info->max, inst->state.v[vr]);
        return STATUS_ERROR;
    }
    old = inst->state.v[vr];
    inst->state.v[vr] = value;
    rc = model_on_set(inst, (int)vr);
    if (rc >= STATUS_ERROR) {
        inst->state.v[vr] = old;
        return rc;
    }
    if (info->causality == C_PARAMETER) {
        inst->state.user_set[vr] = 1;
    }
    inst->state.outputs_valid = 0;
    return rc;
}

/* Serialized layout: magic, total size, token, then the ModelState bytes. */
#define SERIAL_MAGIC 0x44434246u /* "DCBF" */
typedef struct {
    unsigned magic;
    unsigned size;
    char token[64];
} SerialHeader;

size_t model_serialized_size(void) {
    return sizeof(SerialHeader) + sizeof(ModelState);
}

void model_serialize(const ModelState *state, unsigned char *out) {
    SerialHeader header;
    memset(&header, 0, sizeof(header));
    header.magic = SERIAL_MAGIC;
    header.size = (unsigned)model_serialized_size();
    strncpy(header.token, INSTANTIATION_TOKEN, sizeof(header.token) - 1);
    memcpy(out, &header, sizeof(header));
    memcpy(out + sizeof(header), state, sizeof(ModelState));
}

int model_deserialize(ModelInstance *inst, const unsigned char *in, size_t size,
                      ModelState *state) {
    SerialHeader header;
    if (in == NULL || size != model_serialized_size()) {
        model_log(inst, STATUS_ERROR, LOG_ERROR,
                  "deserialize: expected %lu bytes of state, got %lu",
                  (unsigned long)model_serialized_size(), (unsigned long)size);
        return STATUS_ERROR;
    }
    memcpy(&header, in, sizeof(header));
    header.token[sizeof(header.token) - 1] = '\0';
    if (header.magic != SERIAL_MAGIC || header.size != size ||
        strcmp(header.token, INSTANTIATION_TOKEN) != 0) {
        model_log(inst, STATUS_ERROR, LOG_ERROR,
                  "deserialize: the bytes are not a state of this FMU (%s)", MODEL_IDENTIFIER);
        return STATUS_ERROR;
    }
    memcpy(state, in + sizeof(header), sizeof(ModelState));
    return STATUS_OK;
}
