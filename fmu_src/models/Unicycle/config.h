/* Unicycle plant: dobcbf.models.Unicycle with its true disturbance (loss of traction), switchable. */
#ifndef DOBCBF_CONFIG_H
#define DOBCBF_CONFIG_H

#include <math.h>

#include "plant_model.h"

#define MODEL_IDENTIFIER "Unicycle"
#define MODEL_DESCRIPTION                                                                          \
    "Unicycle plant (state p_x, p_y, theta; inputs speed v and turn rate omega) with a "          \
    "switchable true disturbance: loss of traction d_m = -slip cos(theta) on the speed."
#define DEFAULT_STOP_TIME 12.0
#define DEFAULT_STEP_SIZE 0.2
#define OUTPUTS_DEPEND_ON_INPUTS 0
#define N_STATES 3

/* The variable table MODEL_VARIABLES, generated from dobcbf/fmu_variables.csv. */
#include "variables.h"

#endif
