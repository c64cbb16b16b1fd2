/* The plant FMUs' shared implementation (plant_fmu.c) and the hook each plant provides. */
#ifndef DOBCBF_PLANT_FMU_H
#define DOBCBF_PLANT_FMU_H

#include "dobcbf_math.h"
#include "model.h"

/* The plant's dynamics, true disturbance included (switched by the `disturbance` parameter). */
void plant_model_dynamics(const ModelInstance *inst, Dyn *dyn);

#endif
