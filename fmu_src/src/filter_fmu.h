/* The filter FMUs' shared implementation (filter_fmu.c) and the hooks each filter model
 * provides (models/DobCbf* /model.c). */
#ifndef DOBCBF_FILTER_FMU_H
#define DOBCBF_FILTER_FMU_H

#include "dobcbf_math.h"
#include "model.h"
#include "robust.h"

/* Nominal model used by the filter, from the instance's parameters. */
void filter_model_dynamics(const ModelInstance *inst, Dyn *dyn);
/* Barriers from the instance's parameters into cfg->barriers / n_barriers. Returns a status and
 * logs the parameter at fault. */
int filter_model_barriers(ModelInstance *inst, FilterConfig *cfg);
/* Parameters of the robust configuration (quadrotor only); returns 0 if the model has none. */
int filter_model_robust(const ModelInstance *inst, RobustParams *params);
/* The deployed loop's parameters (latency, latency_min, state_error, monitor) into loop, from
 * robust_loop_defaults. Returns a status and logs the parameter at fault (a model without a
 * latency-aware certificate rejects a non-zero latency). */
int filter_model_loop(ModelInstance *inst, RobustLoop *loop);
/* The class monitor's outputs (models with a robust configuration). */
void filter_model_monitor_outputs(ModelInstance *inst, const RobustStepInfo *info);

#if defined(DOBCBF_UNICYCLE_ROBUST)
#include "unicycle_robust.h"
/* The unicycle's robust configuration (RobustUnicycleFilter) from the instance's parameters;
 * checked by uni_robust_setup. Returns 1. */
int filter_model_unicycle_robust(const ModelInstance *inst, UniRobustParams *params);
#endif

#endif
