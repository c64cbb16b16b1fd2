/* DobCbfQuadrotor2D: the safety filter for the planar quadrotor. Configurations as
 * DobCbfFilter.for_model(Quadrotor2D(), config=...): "robust" (default: the braking certificate
 * of dobcbf.robust), "paper" (DOB + keep-in disc HOCBF of relative degree 2, QP), "nominal". */
#ifndef DOBCBF_CONFIG_H
#define DOBCBF_CONFIG_H

#include <math.h>

#include "dobcbf_math.h"

#define MODEL_IDENTIFIER "DobCbfQuadrotor2D"
#define MODEL_DESCRIPTION                                                                          \
    "DOB-CBF safety filter for the planar quadrotor: inputs the measured state and the policy's "  \
    "rotor thrusts u_rl, outputs the minimally modified safe thrusts u_safe (keep-in disc)."
#define DEFAULT_STOP_TIME 4.0
#define DEFAULT_STEP_SIZE 0.01
#define OUTPUTS_DEPEND_ON_INPUTS 1
/* States the disturbance enters (Quadrotor2D.disturbance_channels) and barrier outputs h[k]. */
#define DISTURBANCE_CHANNELS {3, 4, 5}
#define N_BARRIER_OUTPUTS 2

#define MODEL_ENUM_TYPE "FilterConfiguration"
#define MODEL_ENUM_ITEMS(X)                                                                        \
    X(1, "paper", "the paper's DOB-CBF: disturbance observer and its empirical error bound")       \
    X(2, "nominal", "the same barrier with the nominal model only (no disturbance estimate)")     \
    X(3, "robust", "braking certificate checked one step ahead for a disturbance class "           \
                   "(dobcbf.robust); h[2] = rho - W(x)")
#define CONFIG_PAPER 1
#define CONFIG_NOMINAL 2
#define CONFIG_ROBUST 3

/* The variable table MODEL_VARIABLES, generated from dobcbf/fmu_variables.csv. */
#include "variables.h"

#include "filter_model.h"

#endif
