/* The FMI calls without their version: instantiation and its checks, debug logging, the mode
 * transitions, value arrays by value reference, the FMU state objects and their serialization
 * (the Reference-FMUs' layering: one shared layer holds the logic, fmi2_wrapper.c and
 * fmi3_wrapper.c only translate their version's signatures, C types and status codes).
 *
 * Every function takes the instance as the importer passed it: NULL is an error (nothing is
 * logged, there is no logger to log to). Every status is a STATUS_* value, numerically the
 * fmi2Status / fmi3Status the wrapper returns. A message that names the FMI call gets the name
 * from the wrapper (`call`), spelled as its version spells it ("getFMUstate", "getFMUState").
 */
#ifndef DOBCBF_FMU_COMMON_H
#define DOBCBF_FMU_COMMON_H

#include <stddef.h>

#include "model.h"

/* What an importer asks for when it instantiates; checked in this order. */
typedef struct {
    const char *instance_name; /* NULL: "" */
    FmuLogger logger;          /* logger.callback may be NULL (FMI 3 allows no logger) */
    int co_simulation;         /* the importer asked for co-simulation, the only kind provided */
    const char *token_name;    /* "GUID" (FMI 2) or "instantiationToken" (FMI 3) */
    const char *token;         /* the importer's token (NULL: none) */
    const char *lacking;       /* "<feature>" the importer requires and this FMU has not, or NULL:
                                  logged as "<Model> has no <feature>" */
    int logging_on;
} FmuRequest;

/* A new instance in MODE_INSTANTIATED, or NULL with the reason logged. */
ModelInstance *fmu_instantiate(const FmuRequest *request);
void fmu_free_instance(ModelInstance *inst);
/* No categories: all of them; an unknown name is an error. */
int fmu_set_debug_logging(ModelInstance *inst, int logging_on, size_t n_categories,
                          const char *const categories[]);

/* FMI 2's setupExperiment: the start time, before initialization. */
int fmu_setup_experiment(ModelInstance *inst, double start_time);
/* start_time: FMI 3 passes it here, FMI 2 (NULL) in fmu_setup_experiment. */
int fmu_enter_initialization(ModelInstance *inst, const double *start_time);
int fmu_exit_initialization(ModelInstance *inst);
/* One communication step; *last_successful_time (if not NULL) gets the time reached. */
int fmu_do_step(ModelInstance *inst, double current_time, double h, double *last_successful_time);
int fmu_current_time(ModelInstance *inst, double *time);
int fmu_terminate(ModelInstance *inst);
int fmu_reset(ModelInstance *inst);

/* The variables one get/set call reaches (FMI 2's Integer calls reach enumerations too, FMI 3
 * has Int64 for them). */
typedef enum {
    ACCESS_REAL,
    ACCESS_INTEGER,
    ACCESS_INTEGER_OR_ENUM,
    ACCESS_ENUM,
    ACCESS_BOOLEAN
} FmuAccess;
/* values[i] of the wrapper's C type, to and from the double every variable is stored as. */
typedef void (*FmuStore)(void *values, size_t i, double value);
typedef double (*FmuLoad)(const void *values, size_t i);

/* n_values != n_vr is an error (every variable is a scalar; FMI 2 passes n_vr). A get stops at
 * the first error; a set tries every value. The worst status is returned. */
int fmu_get_values(ModelInstance *inst, const unsigned vr[], size_t n_vr, size_t n_values,
                   FmuAccess access, void *values, FmuStore store);
int fmu_set_values(ModelInstance *inst, const unsigned vr[], size_t n_vr, size_t n_values,
                   FmuAccess access, const void *values, FmuLoad load);
/* A get/set of a type this FMU has no variables of (String, Float32, ...): only the empty call
 * succeeds. */
int fmu_no_variables(ModelInstance *inst, const char *call, const char *type_name,
                     const unsigned vr[], size_t n_vr);

/* FMU state objects (the importer's fmi2FMUstate / fmi3FMUState). */
int fmu_get_state(ModelInstance *inst, const char *call, void **state);
int fmu_set_state(ModelInstance *inst, const char *call, const void *state);
int fmu_free_state(ModelInstance *inst, void **state);
int fmu_serialized_state_size(ModelInstance *inst, size_t *size);
int fmu_serialize_state(ModelInstance *inst, const char *call, const void *state,
                        unsigned char *out, size_t size);
int fmu_deserialize_state(ModelInstance *inst, const char *call, const unsigned char *in,
                          size_t size, void **state);

/* A call this FMU does not provide: logged as "<what> is not supported by <Model>". */
int fmu_unsupported(ModelInstance *inst, const char *what);
/* Co-simulation only: no event indicators, no continuous states. */
int fmu_count_none(ModelInstance *inst, size_t *count);
/* FMI 2's status queries: doStep never runs asynchronously, so nothing is pending (discard). */
int fmu_no_pending_status(ModelInstance *inst, const char *call);

#endif
