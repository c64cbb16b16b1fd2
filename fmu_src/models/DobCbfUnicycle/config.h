/* DobCbfUnicycle: the DOB-CBF safety filter for the unicycle (one keep-out disc per obstacle,
 * look-ahead point; robust: the certificate of unicycle_robust.h). Defaults are those of
 * DobCbfFilter.for_model(Unicycle()).
 */
#ifndef DOBCBF_CONFIG_H
#define DOBCBF_CONFIG_H

#include <math.h>

#include "filter_model.h"

#define MODEL_IDENTIFIER "DobCbfUnicycle"
#define MODEL_DESCRIPTION                                                                          \
    "DOB-CBF safety filter for the unicycle: inputs the measured pose and the policy's command "   \
    "u_rl = (v, omega), outputs the minimally modified safe command u_safe (keep-out discs)."
#define DEFAULT_STOP_TIME 12.0
#define DEFAULT_STEP_SIZE 0.2
#define OUTPUTS_DEPEND_ON_INPUTS 1
/* States the disturbance enters (Unicycle.disturbance_channels) and barrier outputs h[k]. */
#define DISTURBANCE_CHANNELS {0, 1}
/* The robust configuration runs RobustUnicycleFilter (filter_fmu.c, unicycle_robust.c). */
#define DOBCBF_UNICYCLE_ROBUST 1
#define N_BARRIER_OUTPUTS 8

#define MODEL_ENUM_TYPE "FilterConfiguration"
#define MODEL_ENUM_ITEMS(X)                                                                        \
    X(1, "paper", "the paper's DOB-CBF: disturbance observer and its empirical error bound")       \
    X(2, "nominal", "the same barriers with the nominal model only (no disturbance estimate)")     \
    X(3, "robust", "a stopping backup certifies any command against the slip class, with "       \
      "latency up to dob.T (dobcbf.unicycle_robust)")
#define CONFIG_PAPER 1
#define CONFIG_NOMINAL 2
#define CONFIG_ROBUST 3

/* The variable table MODEL_VARIABLES, generated from dobcbf/fmu_variables.csv. */
#include "variables.h"

#endif
