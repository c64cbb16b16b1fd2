/* DobCbfQuadrotor2D: planar quadrotor model and its keep-in disc (dobcbf.barriers.KeepInDisc). */
#include "filter_fmu.h"

#include <math.h>

#define V(vr) (inst->state.v[(vr)])

void filter_model_dynamics(const ModelInstance *inst, Dyn *dyn) {
    dyn_quadrotor(dyn, V(VR_MASS), V(VR_INERTIA), V(VR_ARM), V(VR_GRAVITY));
}

int filter_model_barriers(ModelInstance *inst, FilterConfig *cfg) {
    Barrier *bar = &cfg->barriers[0];
    bar->kind = BARRIER_KEEP_IN_DISC;
    bar->center[0] = V(VR_CENTER_X);
    bar->center[1] = V(VR_CENTER_Z);
    bar->radius = V(VR_RADIUS);
    bar->look_ahead = 0.0;
    bar->gain1 = V(VR_CBF_GAMMA);
    bar->gain_last = V(VR_CBF_GAMMA);
    bar->power_last = 1.0; /* linear: paper_barriers' quadrotor class-K */
    cfg->n_barriers = 1;
    return STATUS_OK;
}

int filter_model_robust(const ModelInstance *inst, RobustParams *p) {
    p->facets = (int)V(VR_R_FACETS);
    p->alpha_rot = V(VR_R_ALPHA);
    p->tilt_max = V(VR_R_TILT);
    p->a_brake = V(VR_R_BRAKE);
    p->tau = V(VR_R_TAU);
    p->brake_thrusts[0] = V(VR_R_BT1);
    p->brake_thrusts[1] = V(VR_R_BT2);
    p->drag_speed_margin = V(VR_R_DSM);
    p->rot_thrust_factor = V(VR_R_RTF);
    p->bisection_steps = (int)V(VR_R_BIS);
    p->refine_rounds = (int)V(VR_R_REFINE);
    p->integration_margin = V(VR_R_IMARGIN);
    p->loss_intervals = (int)V(VR_R_LINT);
    p->thrust_loss_max = V(VR_R_LOSS);
    p->drag_max = V(VR_R_DRAG);
    p->wind_max[0] = V(VR_R_WX);
    p->wind_max[1] = V(VR_R_WZ);
    p->mass = V(VR_MASS);
    p->gravity = V(VR_GRAVITY);
    p->k_rot = (V(VR_ARM) / sqrt(2.0)) / V(VR_INERTIA);
    p->dt = V(VR_T);
    p->safe_radius = V(VR_RADIUS);
    p->center[0] = V(VR_CENTER_X);
    p->center[1] = V(VR_CENTER_Z);
    return 1;
}

int filter_model_loop(ModelInstance *inst, RobustLoop *loop) {
    int j;
    loop->latency = V(VR_LATENCY);
    loop->latency_min = V(VR_LATENCY_MIN);
    for (j = 0; j < 6; j++) {
        loop->state_error[j] = V(VR_SE + j);
    }
    loop->monitor_steps = (int)V(VR_R_MONITOR);
    loop->recovery = V(VR_R_RECOVERY) != 0.0;
    if (loop->latency > 2.0 * V(VR_T) * (1 + 1e-12)) {
        model_log(inst, STATUS_ERROR, LOG_ERROR,
                  "latency = %g s must be at most 2 dob.T = %g s (two commands in the pipeline)",
                  loop->latency, 2.0 * V(VR_T));
        return STATUS_ERROR;
    }
    if (loop->latency_min > loop->latency) {
        model_log(inst, STATUS_ERROR, LOG_ERROR, "latency_min = %g s must not exceed latency = %g s",
                  loop->latency_min, loop->latency);
        return STATUS_ERROR;
    }
    return STATUS_OK;
}

void filter_model_monitor_outputs(ModelInstance *inst, const RobustStepInfo *info) {
    V(VR_IN_CLASS) = info->in_class ? 1.0 : 0.0;
    V(VR_OUT_OF_CLASS) = info->out_of_class ? 1.0 : 0.0;
}
