/* Quadrotor2D plant: dobcbf.models.Quadrotor2D with its true disturbance (thrust loss, quadratic
 * drag, wind), switchable. */
#ifndef DOBCBF_CONFIG_H
#define DOBCBF_CONFIG_H

#include <math.h>

#include "plant_model.h"

#define MODEL_IDENTIFIER "Quadrotor2D"
#define MODEL_DESCRIPTION                                                                          \
    "Planar quadrotor plant (state p_x, p_z, theta, v_x, v_z, omega; inputs rotor thrusts) with "  \
    "a switchable true disturbance: rotor thrust loss, quadratic drag and wind."
#define DEFAULT_STOP_TIME 4.0
#define DEFAULT_STEP_SIZE 0.01
#define OUTPUTS_DEPEND_ON_INPUTS 0
#define N_STATES 6

/* The variable table MODEL_VARIABLES, generated from dobcbf/fmu_variables.csv. */
#include "variables.h"

#endif
