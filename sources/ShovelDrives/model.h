/* ShovelDrives: internal state (plain data, part of every FMU state snapshot). */
#ifndef MODEL_H
#define MODEL_H

#include "lib/rng.h"

enum { AXIS_SWING = 0, AXIS_CROWD = 1, AXIS_HOIST = 2, N_AXES = 3 };

typedef struct {
    double current;    /* armature current per motor [A] */
    double voltage;    /* armature voltage per motor [V] */
    double current_integral; /* current PI integrator [V] */
    double speed_integral;   /* speed PI integrator [A] */
} AxisState;

typedef struct {
    AxisState axis[N_AXES];
    Rng rng;
} ModelState;

#endif
