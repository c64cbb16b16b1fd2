/* Unicycle plant: dobcbf.models.Unicycle with its true disturbance (loss of traction), switchable. */
#ifndef DOBCBF_CONFIG_H
#define DOBCBF_CONFIG_H

#include <math.h>

#include "plant_model.h"

#define MODEL_IDENTIFIER "Unicycle"
#define INSTANTIATION_TOKEN "{9d41c2b0-7e3f-4a8b-a1c5-d0bcbf000001}"
#define MODEL_DESCRIPTION                                                                          \
    "Unicycle plant (state p_x, p_y, theta; inputs speed v and turn rate omega) with a "          \
    "switchable true disturbance: loss of traction d_m = -slip cos(theta) on the speed."
#define DEFAULT_STOP_TIME 12.0
#define DEFAULT_STEP_SIZE 0.2
#define OUTPUTS_DEPEND_ON_INPUTS 0
#define N_STATES 3

#define INF HUGE_VAL
/* id, name, type, causality, variability, start, min, max, unit, description */
#define MODEL_VARIABLES(X)                                                                         \
    X(VR_TIME, "time", T_REAL, C_INDEPENDENT, V_CONTINUOUS, 0, -INF, INF, "s", "Simulation time") \
    X(VR_U, "u[1]", T_REAL, C_INPUT, V_CONTINUOUS, 0, -INF, INF, "m/s", "Speed v")                \
    X(VR_U2, "u[2]", T_REAL, C_INPUT, V_CONTINUOUS, 0, -INF, INF, "rad/s", "Turn rate omega")     \
    X(VR_X, "x.p_x", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m", "Position x")              \
    X(VR_X_PY, "x.p_y", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m", "Position y")           \
    X(VR_X_TH, "x.theta", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "rad", "Heading")          \
    X(VR_X0, "x0.p_x", T_REAL, C_PARAMETER, V_FIXED, -2.5, -1e6, 1e6, "m", "Initial position x")   \
    X(VR_X0_PY, "x0.p_y", T_REAL, C_PARAMETER, V_FIXED, -2.5, -1e6, 1e6, "m",                      \
      "Initial position y")                                                                        \
    X(VR_X0_TH, "x0.theta", T_REAL, C_PARAMETER, V_FIXED, 0, -1e6, 1e6, "rad", "Initial heading")  \
    X(VR_DISTURBANCE, "disturbance", T_BOOLEAN, C_PARAMETER, V_TUNABLE, 1, 0, 1, "",               \
      "Apply the true disturbance (false: the nominal model)")                                     \
    X(VR_SLIP, "slip", T_REAL, C_PARAMETER, V_TUNABLE, 0.4, 0, 1e6, "m/s",                         \
      "Loss of traction: d_m = -slip cos(theta) added to the speed")                              \
    X(VR_SUBSTEPS, "substeps", T_INTEGER, C_PARAMETER, V_FIXED, 4, 1, 10000, "",                   \
      "RK4 sub-steps per communication step")

#endif
