/* DobCbfUnicycle: unicycle model and one keep-out disc per obstacle
 * (dobcbf.barriers.paper_barriers / KeepOutDisc). */
#include "filter_fmu.h"

#define V(vr) (inst->state.v[(vr)])

void filter_model_dynamics(const ModelInstance *inst, Dyn *dyn) {
    (void)inst;
    dyn_unicycle(dyn);
}

int filter_model_barriers(ModelInstance *inst, FilterConfig *cfg) {
    const int count = (int)V(VR_N_OBST);
    int k;
    if (count < 1 || count > N_BARRIER_OUTPUTS) {
        model_log(inst, STATUS_ERROR, LOG_ERROR, "obstacles.count = %d must be in [1, %d]", count,
                  N_BARRIER_OUTPUTS);
        return STATUS_ERROR;
    }
    for (k = 0; k < count; k++) {
        Barrier *bar = &cfg->barriers[k];
        bar->kind = BARRIER_KEEP_OUT_DISC;
        bar->center[0] = V(VR_OBST + 3 * k);
        bar->center[1] = V(VR_OBST + 3 * k + 1);
        bar->radius = V(VR_MARGIN) * V(VR_OBST + 3 * k + 2);
        bar->look_ahead = V(VR_LOOK_AHEAD);
        bar->gain1 = 0.0;
        bar->gain_last = V(VR_CBF_GAMMA);
        bar->power_last = V(VR_CBF_POWER);
    }
    cfg->n_barriers = count;
    return STATUS_OK;
}

int filter_model_robust(const ModelInstance *inst, RobustParams *params) {
    (void)inst;
    (void)params;
    return 0; /* no robust configuration for the unicycle */
}

int filter_model_loop(ModelInstance *inst, RobustLoop *loop) {
    loop->latency = V(VR_LATENCY);
    if (loop->latency != 0.0) {
        model_log(inst, STATUS_ERROR, LOG_ERROR,
                  "latency = %g s: DobCbfUnicycle has no latency-aware certificate, so it cannot "
                  "honour a latency; only 0 is accepted (use a Gauss-Seidel master: the filter "
                  "after the plant, outputs of the same step)",
                  loop->latency);
        return STATUS_ERROR;
    }
    return STATUS_OK;
}

void filter_model_monitor_outputs(ModelInstance *inst, const RobustStepInfo *info) {
    (void)inst;
    (void)info; /* no class monitor for the unicycle */
}
