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
    /* The loop as deployed (latency, state_error, class monitor) and its state: the returned
     * commands and the monitor, before / after the current communication point. */
    RobustLoop loop;
    RobustLoopState loop_committed, loop_pending;
    /* The inputs of the pending and the committed decision: the committed one's inputs, unchanged
     * after a doStep, bring no new measurement, so the outputs hold (no second decision on the
     * same measurement). */
    double pending_x[DOBCBF_MAX_STATES], pending_u_rl[DOBCBF_MAX_INPUTS];
    double decided_x[DOBCBF_MAX_STATES], decided_u_rl[DOBCBF_MAX_INPUTS];
    int computed; /* a decision has been computed since the last commit */
    int held;     /* the outputs of the current communication point are held */
    int inputs_set; /* an input was set since the last doStep (a new measurement, even if equal) */
} ModelData;

#endif
