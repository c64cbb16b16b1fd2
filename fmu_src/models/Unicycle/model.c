/* Unicycle plant: kinematics and loss of traction from the parameters. */
#include "plant_fmu.h"

#define V(vr) (inst->state.v[(vr)])

void plant_model_dynamics(const ModelInstance *inst, Dyn *dyn) {
    dyn_unicycle(dyn);
    dyn->disturbance = V(VR_DISTURBANCE) != 0.0;
    dyn->slip = V(VR_SLIP);
}
