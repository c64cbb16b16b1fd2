/* What every FMU model provides, and the model layer the FMI instance layer builds on.
 *
 * A model is a table of variables (config.h, an X-macro MODEL_VARIABLES) plus a few functions
 * (model.c). All instance data lives in one ModelInstance; there are no globals, so several
 * instances can run in one process. Every variable value is stored as a double in
 * ModelInstance.state.v, indexed by value reference, so getting and setting the FMU state is a
 * copy of one plain struct.
 *
 * Layers: models/<Model>/model.c and filter_fmu.c / plant_fmu.c (the model) -> model_common.c
 * (table, state machine, one checked variable, logging, serialization) -> fmu_common.c (the
 * FMI calls without their version: instantiation, value arrays, FMU state) -> fmi2_wrapper.c /
 * fmi3_wrapper.c (each version's signatures, C types and status codes only).
 */
#ifndef DOBCBF_MODEL_H
#define DOBCBF_MODEL_H

#include <stddef.h>

typedef enum { T_REAL, T_INTEGER, T_BOOLEAN, T_ENUM } VarType;
typedef enum { C_INDEPENDENT, C_PARAMETER, C_INPUT, C_OUTPUT } VarCausality;
typedef enum { V_CONSTANT, V_FIXED, V_TUNABLE, V_DISCRETE, V_CONTINUOUS } VarVariability;

typedef struct {
    const char *name;
    VarType type;
    VarCausality causality;
    VarVariability variability;
    double start;
    double min;
    double max;
    const char *unit; /* "" when dimensionless or mixed */
    const char *description;
} VarInfo;

#include "config.h" /* the model: MODEL_IDENTIFIER, MODEL_VARIABLES, ModelData, ... */
#ifdef INSTANTIATION_TOKEN
#error "INSTANTIATION_TOKEN comes from fmu_token.h (xmlgen hashes the table), not config.h"
#endif
#ifndef DOBCBF_XMLGEN
#include "fmu_token.h" /* INSTANTIATION_TOKEN: xmlgen derives it from this table at build time */
#endif

/* Value references: the position in MODEL_VARIABLES. */
#define DOBCBF_VR_ENUM(id, name, type, caus, var, start, min, max, unit, desc) id,
enum { MODEL_VARIABLES(DOBCBF_VR_ENUM) NUMBER_OF_VARIABLES };
#undef DOBCBF_VR_ENUM

typedef enum {
    MODE_INSTANTIATED,
    MODE_INITIALIZATION,
    MODE_STEP,
    MODE_TERMINATED,
    MODE_ERROR
} ModelMode;

/* FMI status values shared by both wrappers (numerically equal in FMI 2 and 3). */
enum { STATUS_OK = 0, STATUS_WARNING = 1, STATUS_DISCARD = 2, STATUS_ERROR = 3 };

/* Log categories declared in every modelDescription.xml (bit i = category i). */
enum { LOG_EVENTS = 0, LOG_WARNING = 1, LOG_ERROR = 2, LOG_FILTER = 3, NUMBER_OF_LOG_CATEGORIES };
#define DOBCBF_LOG_CATEGORY_NAMES \
    {"logEvents", "logStatusWarning", "logStatusError", "logFilter"}
#define DOBCBF_LOG_CATEGORY_DESCRIPTIONS                                                           \
    {"Initialization, reset and state changes", "Warnings (status fmiWarning)",                    \
     "Errors such as rejected parameter values (status fmiError)",                                 \
     "Per-step filter diagnostics: interventions and relaxed (infeasible) QPs"}
extern const char *const dobcbf_log_category_names[NUMBER_OF_LOG_CATEGORIES];

/* Everything that get/set FMU state saves and restores. */
typedef struct {
    ModelMode mode;
    double time;
    double v[NUMBER_OF_VARIABLES];
    unsigned char user_set[NUMBER_OF_VARIABLES]; /* parameter set explicitly (config presets
                                                     leave those alone) */
    int outputs_valid;                           /* outputs match the current inputs */
    ModelData data;
} ModelState;

/* Where messages go: the importer's logger, called through the sink of the wrapper that set it
 * up (the FMI 2 and FMI 3 loggers have different signatures). */
typedef struct FmuLogger {
    void (*sink)(const struct FmuLogger *logger, const char *instance_name, int status,
                 const char *category, const char *message);
    void *env;              /* the importer's environment pointer */
    void (*callback)(void); /* the importer's logger (NULL: none), cast back by the sink */
} FmuLogger;

typedef struct ModelInstance {
    char instance_name[128];
    FmuLogger logger;
    int logging_on;
    unsigned log_mask; /* enabled categories */
    ModelState state;
} ModelInstance;

extern const VarInfo dobcbf_variables[NUMBER_OF_VARIABLES];

/* ---- implemented by each model (model.c) ---- */

/* Called after the table's start values are loaded: presets that depend on other parameters. */
void model_apply_defaults(ModelInstance *inst);
/* A parameter or input was set (value already range-checked and stored). Returns a status. */
int model_on_set(ModelInstance *inst, int vr);
/* Check the parameters together (e.g. lower < upper) and set up internal state for t0.
 * Called at the end of initialization. Returns a status and logs the problem. */
int model_initialize(ModelInstance *inst);
/* Bring outputs up to date with the current inputs at the current time. */
int model_compute_outputs(ModelInstance *inst);
/* Advance over [t, t + h]. */
int model_do_step(ModelInstance *inst, double h);

/* ---- shared helpers (model_common.c) ---- */

void model_log(ModelInstance *inst, int status, int category, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 4, 5)))
#endif
    ;
/* An error before an instance exists (instantiation refused): always delivered. */
void logger_error(const FmuLogger *logger, const char *instance_name, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;
void model_reset(ModelInstance *inst);
int model_enter_initialization(ModelInstance *inst);
int model_exit_initialization(ModelInstance *inst);
int model_step(ModelInstance *inst, double current_time, double h);
/* Read/write one variable through the table's type and causality rules. */
int model_get(ModelInstance *inst, unsigned vr, VarType type, double *value);
int model_set(ModelInstance *inst, unsigned vr, VarType type, double value);
int model_ensure_outputs(ModelInstance *inst);

/* Serialized state: a small header and the ModelState bytes. */
size_t model_serialized_size(void);
void model_serialize(const ModelState *state, unsigned char *out);
/* Checks the bytes are a state of this FMU (logged through inst if not), then fills *state. */
int model_deserialize(ModelInstance *inst, const unsigned char *in, size_t size, ModelState *state);

#endif
