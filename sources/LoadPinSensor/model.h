/* LoadPinSensor: internal state (plain data, part of every FMU state snapshot). */
#ifndef MODEL_H
#define MODEL_H

#include "lib/rng.h"

typedef struct {
    Rng rng;
    double noise[2];          /* unit-variance band-limited noise of the x and y channel */
    double current_offset[2]; /* conditioner offset error [A], drawn once from the seed */
} ModelState;

#endif
