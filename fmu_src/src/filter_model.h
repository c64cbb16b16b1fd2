/* Instance data of the filter FMUs (included from their config.h). */
#ifndef DOBCBF_FILTER_MODEL_H
#define DOBCBF_FILTER_MODEL_H

#include "dobcbf_math.h"
#include "robust.h"

typedef struct {
    ObsState committed;   /* observer before the measurement of the current communication point */
    ObsState pending;     /* observer after it (committed by doStep) */
    int has_u_prev;       /* a command has been applied since initialization */
    double u_prev[DOBCBF_MAX_INPUTS]; /* the command applied over the last step (u_safe) */
    double interval;      /* length of the last step */
    int warned_interval;  /* the step-size warning has been logged */
    /* Robust configuration: the certificate, rebuilt when its parameters change. */
    int robust_ready;
    RobustParams robust_key;
    RobustCertificate robust;
} ModelData;

#endif
