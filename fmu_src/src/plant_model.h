/* Instance data of the plant FMUs (included from their config.h). */
#ifndef DOBCBF_PLANT_MODEL_H
#define DOBCBF_PLANT_MODEL_H

#include "dobcbf_math.h"

typedef struct {
    double x[DOBCBF_MAX_STATES]; /* the plant's state */
} ModelData;

#endif
