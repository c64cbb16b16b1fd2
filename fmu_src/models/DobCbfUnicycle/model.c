/* DobCbfUnicycle: unicycle model and one keep-out disc per obstacle
 * (dobcbf.barriers.paper_barriers / KeepOutDisc); the robust configuration's parameters
 * (dobcbf.unicycle_robust). */
#include "filter_fmu.h"

#include <string.h>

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
    return 0; /* not the quadrotor's certificate: filter_model_unicycle_robust */
}

int filter_model_loop(ModelInstance *inst, RobustLoop *loop) {
    int j;
    loop->latency = V(VR_LATENCY);
    loop->latency_min = V(VR_LATENCY_MIN);
    for (j = 0; j < 3; j++) {
        loop->state_error[j] = V(VR_SE + j);
    }
    if ((int)V(VR_CONFIG) != CONFIG_ROBUST) {
        if (robust_loop_deployed(loop)) {
            model_log(inst, STATUS_ERROR, LOG_ERROR,
                      "latency = %g s / state_error: the paper and nominal configurations of "
                      "DobCbfUnicycle have no latency-aware certificate, so they cannot honour a "
                      "latency; only 0 is accepted there (config = robust certifies a latency up "
                      "to dob.T; or use a Gauss-Seidel master: the filter after the plant, "
                      "outputs of the same step)",
                      loop->latency);
            return STATUS_ERROR;
        }
        return STATUS_OK;
    }
    if (loop->latency > V(VR_T) * (1 + 1e-12)) {
        model_log(inst, STATUS_ERROR, LOG_ERROR,
                  "latency = %g s must be at most dob.T = %g s for the unicycle (one command in "
                  "the pipeline)",
                  loop->latency, V(VR_T));
        return STATUS_ERROR;
    }
    if (loop->latency_min > loop->latency) {
        model_log(inst, STATUS_ERROR, LOG_ERROR, "latency_min = %g s must not exceed latency = %g s",
                  loop->latency_min, loop->latency);
        return STATUS_ERROR;
    }
    return STATUS_OK;
}

int filter_model_unicycle_robust(const ModelInstance *inst, UniRobustParams *p) {
    const int count = (int)V(VR_N_OBST);
    int j, k;
    memset(p, 0, sizeof(*p));
    p->dt = V(VR_T);
    p->slip_max = V(VR_R_SLIP);
    p->margin = V(VR_MARGIN);
    p->turn_rate = V(VR_R_TURN);
    p->latency = V(VR_LATENCY);
    p->latency_min = V(VR_LATENCY_MIN);
    for (j = 0; j < 3; j++) {
        p->state_error[j] = V(VR_SE + j);
    }
    p->n_obstacles = count;
    for (k = 0; k < count && k < UNI_ROBUST_MAX_OBSTACLES; k++) {
        for (j = 0; j < 3; j++) {
            p->obstacles[k][j] = V(VR_OBST + 3 * k + j);
        }
    }
    for (j = 0; j < 2; j++) {
        p->u_min[j] = V(VR_UMIN + j);
        p->u_max[j] = V(VR_UMAX + j);
    }
    p->grid = (int)V(VR_R_GRID);
    p->bisection_steps = (int)V(VR_R_BIS);
    return 1;
}

void filter_model_monitor_outputs(ModelInstance *inst, const RobustStepInfo *info) {
    (void)inst;
    (void)info; /* no class monitor for the unicycle */
}
