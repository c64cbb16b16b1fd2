/* model_* functions shared by the plant FMUs: the state starts at x0 and follows
 * dobcbf.models.simulate_step (RK4 in sub-steps, input held over the step). */
#include "plant_fmu.h"

#include <math.h>
#include <string.h>

#define V(vr) (inst->state.v[(vr)])

void model_apply_defaults(ModelInstance *inst) {
    (void)inst;
}

int model_on_set(ModelInstance *inst, int vr) {
    (void)inst;
    (void)vr;
    return STATUS_OK;
}

int model_initialize(ModelInstance *inst) {
    int i;
    for (i = 0; i < N_STATES; i++) {
        inst->state.data.x[i] = V(VR_X0 + i);
    }
    return STATUS_OK;
}

int model_compute_outputs(ModelInstance *inst) {
    int i;
    for (i = 0; i < N_STATES; i++) {
        /* Before initialization ends the state is x0. */
        V(VR_X + i) = inst->state.mode == MODE_INITIALIZATION ? V(VR_X0 + i) : inst->state.data.x[i];
    }
    return STATUS_OK;
}

int model_do_step(ModelInstance *inst, double h) {
    Dyn dyn;
    double u[DOBCBF_MAX_INPUTS], x[DOBCBF_MAX_STATES];
    int i;
    plant_model_dynamics(inst, &dyn);
    for (i = 0; i < dyn.m; i++) {
        u[i] = V(VR_U + i);
    }
    memcpy(x, inst->state.data.x, sizeof(x));
    dyn_simulate_step(&dyn, x, u, h, (int)V(VR_SUBSTEPS));
    for (i = 0; i < dyn.n; i++) {
        if (!isfinite(x[i])) {
            model_log(inst, STATUS_ERROR, LOG_ERROR,
                      "t = %g: the state diverged (x[%d] not finite); state kept at t", inst->state.time,
                      i + 1);
            return STATUS_ERROR;
        }
    }
    memcpy(inst->state.data.x, x, sizeof(x));
    return STATUS_OK;
}
