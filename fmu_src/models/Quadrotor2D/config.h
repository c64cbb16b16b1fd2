/* Quadrotor2D plant: dobcbf.models.Quadrotor2D with its true disturbance (thrust loss, quadratic
 * drag, wind), switchable. */
#ifndef DOBCBF_CONFIG_H
#define DOBCBF_CONFIG_H

#include <math.h>

#include "plant_model.h"

#define MODEL_IDENTIFIER "Quadrotor2D"
#define INSTANTIATION_TOKEN "{3b2a9e57-1c44-4f0e-8d6a-d0bcbf000002}"
#define MODEL_DESCRIPTION                                                                          \
    "Planar quadrotor plant (state p_x, p_z, theta, v_x, v_z, omega; inputs rotor thrusts) with "  \
    "a switchable true disturbance: rotor thrust loss, quadratic drag and wind."
#define DEFAULT_STOP_TIME 4.0
#define DEFAULT_STEP_SIZE 0.01
#define OUTPUTS_DEPEND_ON_INPUTS 0
#define N_STATES 6

#define INF HUGE_VAL
/* id, name, type, causality, variability, start, min, max, unit, description */
#define MODEL_VARIABLES(X)                                                                         \
    X(VR_TIME, "time", T_REAL, C_INDEPENDENT, V_CONTINUOUS, 0, -INF, INF, "s", "Simulation time") \
    X(VR_U, "u[1]", T_REAL, C_INPUT, V_CONTINUOUS, 0.132435, -INF, INF, "N", "Thrust of rotor 1") \
    X(VR_U2, "u[2]", T_REAL, C_INPUT, V_CONTINUOUS, 0.132435, -INF, INF, "N",                      \
      "Thrust of rotor 2")                                                                         \
    X(VR_X, "x.p_x", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m", "Position x")              \
    X(VR_X_PZ, "x.p_z", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m", "Height z")             \
    X(VR_X_TH, "x.theta", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "rad", "Pitch angle")      \
    X(VR_X_VX, "x.v_x", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m/s", "Velocity x")         \
    X(VR_X_VZ, "x.v_z", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "m/s", "Velocity z")         \
    X(VR_X_OM, "x.omega", T_REAL, C_OUTPUT, V_CONTINUOUS, 0, -INF, INF, "rad/s", "Pitch rate")     \
    X(VR_X0, "x0.p_x", T_REAL, C_PARAMETER, V_FIXED, 0, -1e6, 1e6, "m", "Initial position x")      \
    X(VR_X0_PZ, "x0.p_z", T_REAL, C_PARAMETER, V_FIXED, 0.1, -1e6, 1e6, "m", "Initial height z")   \
    X(VR_X0_TH, "x0.theta", T_REAL, C_PARAMETER, V_FIXED, 0, -1e6, 1e6, "rad", "Initial pitch")    \
    X(VR_X0_VX, "x0.v_x", T_REAL, C_PARAMETER, V_FIXED, 0, -1e6, 1e6, "m/s",                       \
      "Initial velocity x")                                                                        \
    X(VR_X0_VZ, "x0.v_z", T_REAL, C_PARAMETER, V_FIXED, 0, -1e6, 1e6, "m/s",                       \
      "Initial velocity z")                                                                        \
    X(VR_X0_OM, "x0.omega", T_REAL, C_PARAMETER, V_FIXED, 0, -1e6, 1e6, "rad/s",                   \
      "Initial pitch rate")                                                                        \
    X(VR_DISTURBANCE, "disturbance", T_BOOLEAN, C_PARAMETER, V_TUNABLE, 1, 0, 1, "",               \
      "Apply the true disturbance (false: the nominal model)")                                     \
    X(VR_THRUST_LOSS, "thrust_loss", T_REAL, C_PARAMETER, V_TUNABLE, 0.15, 0, 0.999999, "",        \
      "Rotor thrust loss: d_ui = -thrust_loss u_i")                                               \
    X(VR_DRAG, "drag", T_REAL, C_PARAMETER, V_TUNABLE, 0.2, 0, 1e6, "",                            \
      "Quadratic drag coefficient per unit mass [1/m]: -drag v |v|")                              \
    X(VR_WIND_X, "wind_x", T_REAL, C_PARAMETER, V_TUNABLE, 0.5, -1e6, 1e6, "m/s2",                 \
      "Wind acceleration along x")                                                                 \
    X(VR_WIND_Z, "wind_z", T_REAL, C_PARAMETER, V_TUNABLE, 0.0, -1e6, 1e6, "m/s2",                 \
      "Wind acceleration along z")                                                                 \
    X(VR_MASS, "mass", T_REAL, C_PARAMETER, V_FIXED, 0.027, 1e-9, 1e6, "kg", "Mass")               \
    X(VR_INERTIA, "inertia", T_REAL, C_PARAMETER, V_FIXED, 1.4e-5, 1e-12, 1e6, "kg.m2",            \
      "Pitch inertia I_yy")                                                                        \
    X(VR_ARM, "arm_length", T_REAL, C_PARAMETER, V_FIXED, 0.046, 1e-9, 1e6, "m",                   \
      "Arm length L (moment arm L / sqrt(2))")                                                     \
    X(VR_GRAVITY, "gravity", T_REAL, C_PARAMETER, V_FIXED, 9.81, 1e-9, 1e6, "m/s2", "Gravity")     \
    X(VR_SUBSTEPS, "substeps", T_INTEGER, C_PARAMETER, V_FIXED, 4, 1, 10000, "",                   \
      "RK4 sub-steps per communication step")

#endif
