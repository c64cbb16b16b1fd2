/* Quadrotor2D plant: dynamics and true disturbance from the parameters. */
#include "plant_fmu.h"

#define V(vr) (inst->state.v[(vr)])

void plant_model_dynamics(const ModelInstance *inst, Dyn *dyn) {
    dyn_quadrotor(dyn, V(VR_MASS), V(VR_INERTIA), V(VR_ARM), V(VR_GRAVITY));
    dyn->disturbance = V(VR_DISTURBANCE) != 0.0;
    dyn->thrust_loss = V(VR_THRUST_LOSS);
    dyn->drag = V(VR_DRAG);
    dyn->wind[0] = V(VR_WIND_X);
    dyn->wind[1] = V(VR_WIND_Z);
}
