/* ShovelPlantRigid: internal state (plain data, part of every FMU state snapshot). */
#ifndef MODEL_H
#define MODEL_H

#include <stdbool.h>

#include "lib/shovel_model.h"

typedef struct {
    ShovelParams p;   /* the generated model's parameters, from the FMU's */
    double q[3];      /* theta1 [rad], theta2 [rad], d3 [m] */
    double qd[3];     /* their rates */
    double rope_reference; /* variable rope length l at hoist_motor_angle = 0 [m] */
    bool locked;      /* the brake holds the drum */
    bool slack;       /* the rope is slack: the drum turns on its own */
    double drum_angle; /* hoist motor angle [rad] while slack (else k (l_ref - l(q))) */
    double drum_speed; /* hoist motor speed [rad/s] while slack */
} ModelState;

#endif
