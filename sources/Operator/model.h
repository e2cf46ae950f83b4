/* Operator: internal state (plain data, part of every FMU state snapshot). */
#ifndef MODEL_H
#define MODEL_H

#include <stdbool.h>

#define MAX_PASSES 64

typedef struct {
    double payload, dig_time, dig_resistance, swing_angle, dump_time;
    bool brake_in_swing, new_truck;
} Pass;

enum { PHASE_START = 0, PHASE_DIG = 1, PHASE_LOADED_SWING = 2, PHASE_DUMP = 3, PHASE_RETURN = 4, PHASE_DONE = 5 };
enum { SWING_ACCELERATE = 0, SWING_BRAKE = 1, SWING_STOPPED = 2 };

typedef struct {
    Pass pass[MAX_PASSES];
    int n_passes;
    int current;          /* index of the pass being played */
    int phase;
    double phase_time;    /* time in the phase [s] */
    double settle;        /* remaining pause [s] */
    int pending;          /* phase that starts when a pause before it ends, or -1 */
    double fill;          /* [kg] */
    int swing_mode;
    double torque_scale;  /* 1 for the swing, smaller for a correction */
    double decel[2];      /* full-torque swing deceleration estimates, loaded and empty [rad/s^2] */
    double last_speed;    /* towards the target, at the last step [rad/s] */
    bool last_braking;    /* full reverse torque at the last step */
    bool braking_before;  /* and at the step before it */
    double last_dir;      /* the side of the target at the last step (+1, -1) */
    bool last_driving;    /* full torque towards the target at the last step */
    double start_time;    /* [s] the sample instants are start_time + k sample_period */
    long next_sample;     /* k of the next sample instant */
} ModelState;

#endif
