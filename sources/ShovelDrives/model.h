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

/* An axis's parameters, gathered from the Variables at initialization (all of them fixed from then on). */
typedef struct {
    int motors;
    double resistance, inductance, torque_constant, field, knee, rated_field, current_limit, voltage_limit, max_speed;
    double kp, ki;
} Axis;

typedef struct {
    AxisState axis[N_AXES];
    Axis parameters[N_AXES];
    double flux[N_AXES]; /* [N m/A] each axis's flux constant at its (fixed) field current */
    Rng rng;
} ModelState;

#endif
