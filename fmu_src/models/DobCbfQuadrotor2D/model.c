/* DobCbfQuadrotor2D: planar quadrotor model and its keep-in disc (dobcbf.barriers.KeepInDisc). */
#include "filter_fmu.h"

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
    cfg->n_barriers = 1;
    return STATUS_OK;
}
