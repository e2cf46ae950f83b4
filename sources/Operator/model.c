/* Operator: the cycle table played as a state machine with feedback.
 *
 * Dig: the hoist and crowd joysticks drive the handle angle and crowd extension to the carry pose
 * (proportional on the seen error, limited); the dipper fills linearly over dig_s; dig resistance on.
 * Loaded swing: bang-bang swing torque towards the truck angle. The operator accelerates at full
 * torque (coasting at top speed) until the stopping distance at 80 % of the estimated deceleration
 * reaches the remaining angle, then brakes at full reverse torque whenever the deceleration needed to
 * stop on target exceeds 80 % of the estimate (coasting otherwise); the estimate is refined from the
 * measured speed while braking. If it stops outside swing_tolerance it corrects at 30 % torque;
 * outside the swings it counter-steers any drift of the house.
 * With brake_in_swing the hoist brake is set through the swing. Dump: door open, the material leaves
 * linearly over dump_s. Return: swing back to the bank (0) while lowering to the bank pose.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmi/fmu_glue.h"
#include "lib/csv_table.h"

#define CYCLE_HEADER "pass,payload_kg,dig_s,dig_resistance_N,swing_deg,brake_in_swing,dump_s,new_truck"
#define STOPPED_SPEED 0.003 /* [rad/s] swing speed the operator takes for standing still */
#define BRAKE_MARGIN 0.8 /* brake when stopping needs 80 % of the estimated deceleration */
#define BRAKE_RELEASE 0.6 /* once braking, go on until stopping needs less than 60 % (against chatter) */
#define TOP_SPEED_BAND 0.01 /* [rad/s] */
#define HOLD_SPEED 0.02    /* [rad/s] swing speed at which the counter-steering reaches full torque */
#define POSE_ANGLE_TOLERANCE 0.03 /* [rad] */
#define POSE_CROWD_TOLERANCE 0.15 /* [m] */

static double clamp(double x, double limit) { return x > limit ? limit : (x < -limit ? -limit : x); }
static double seen(double x) { return isfinite(x) ? x : 0.0; }

static bool load_cycle(Instance *inst, const char *path, double payload_limit)
{
    ModelState *s = &inst->d.s;
    CsvTable csv;
    char error[512];
    if (!csv_read(path, CYCLE_HEADER, &csv, error, sizeof error)) {
        fmu_error(inst, "cycle table %s", error);
        return false;
    }
    if (csv.n_rows < 1 || csv.n_rows > MAX_PASSES) {
        fmu_error(inst, "cycle table %s: %d passes, need 1..%d.", path, csv.n_rows, MAX_PASSES);
        return false;
    }
    for (int r = 0; r < csv.n_rows; r++) {
        const double *c = csv.value[r];
        bool finite = true;
        for (int k = 0; k < csv.n_cols; k++) finite = finite && isfinite(c[k]);
        /* written so that NaN fails every comparison */
        if (!finite || !(c[1] >= 0.0 && c[1] <= payload_limit) || !(c[2] > 0.0) || !(c[3] >= 0.0) || !(c[6] > 0.0) ||
            !(fabs(c[4]) <= 360.0)) {
            fmu_error(inst, "cycle table %s:%d: need finite values, 0 <= payload_kg <= %g (payload_limit), dig_s > 0, "
                            "dig_resistance_N >= 0, dump_s > 0 and |swing_deg| <= 360.", path, csv.line[r],
                      payload_limit);
            return false;
        }
        s->pass[r] = (Pass){c[1], c[2], c[3], c[4] * M_PI / 180.0, c[6], c[5] != 0.0, c[7] != 0.0};
    }
    s->n_passes = csv.n_rows;
    return true;
}

/* Bang-bang swing towards target; returns the torque reference and sets swing_mode. */
static double swing_control(Instance *inst, double target, double dt)
{
    const Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    double error = target - seen(v->swing_angle);
    double dir = error >= 0.0 ? 1.0 : -1.0;
    double speed = seen(v->swing_speed) * dir, remaining = fabs(error);
    double full = v->swing_torque_max * s->torque_scale, torque = 0.0;
    double *decel = &s->decel[s->phase == PHASE_RETURN ? 1 : 0]; /* the empty dipper swings differently */
    /* Learn the full-torque deceleration from the last interval, if it was braked throughout at full
     * torque towards the same target side: the command reaches the motors a communication step after it
     * is given (so the last two commands must both have been braking), a gentle correction's braking is
     * mostly friction, and a crossing of the target flips the sign of the speed measured towards it. */
    if (s->last_braking && s->braking_before && s->torque_scale == 1.0 && dir == s->last_dir && dt > 0.0) {
        double measured = (s->last_speed - speed) / dt;
        if (measured > 0.0 && measured < 10.0 * *decel) *decel = 0.8 * *decel + 0.2 * measured;
    }
    bool braking = false;
    if (s->swing_mode != SWING_STOPPED && speed < -STOPPED_SPEED) {
        /* moving away from the target (an overshoot): full torque against it, then a gentle correction */
        torque = dir * v->swing_torque_max;
        s->swing_mode = SWING_ACCELERATE;
        s->torque_scale = 0.3;
    } else if (s->swing_mode == SWING_ACCELERATE) {
        if (remaining <= v->swing_tolerance && fabs(speed) < STOPPED_SPEED) {
            s->swing_mode = SWING_STOPPED;
        } else if (speed > 0.0 && speed * speed / (2.0 * BRAKE_MARGIN * *decel * s->torque_scale) >= remaining) {
            s->swing_mode = SWING_BRAKE;
        } else if (speed < v->swing_top_speed - (s->last_driving ? 0.0 : TOP_SPEED_BAND)) {
            torque = dir * full; /* coast at top speed, with a band against chatter */
        }
    }
    if (s->swing_mode == SWING_BRAKE && torque == 0.0) {
        if (speed <= STOPPED_SPEED) {
            if (remaining <= v->swing_tolerance) {
                s->swing_mode = SWING_STOPPED;
            } else {
                s->swing_mode = SWING_ACCELERATE; /* stopped short: correct gently */
                s->torque_scale = 0.3;
            }
        } else if (speed * speed / (2.0 * fmax(remaining, 1e-4)) >=
                   (s->last_braking ? BRAKE_RELEASE : BRAKE_MARGIN) * *decel * s->torque_scale) {
            torque = -dir * full;
            braking = true;
        }
    }
    s->last_speed = speed;
    s->last_dir = dir;
    s->braking_before = s->last_braking;
    s->last_braking = braking;
    s->last_driving = torque * dir > 0.0;
    return torque;
}

static void start_phase(ModelState *s, int phase, double settle)
{
    s->phase = phase;
    s->phase_time = 0.0;
    s->settle = settle;
    s->pending = -1;
    s->swing_mode = SWING_ACCELERATE;
    s->torque_scale = 1.0;
    s->last_braking = false;
    s->braking_before = false;
}

/* A pause that belongs to the phase before (the truth phase changes when the motion starts). */
static void start_phase_after_pause(ModelState *s, int phase, double settle)
{
    if (settle <= 0.0) {
        start_phase(s, phase, 0.0);
        return;
    }
    s->settle = settle;
    s->pending = phase;
}

static bool pose_reached(const Variables *v, double angle, double crowd)
{
    return fabs(seen(v->handle_angle) - angle) < POSE_ANGLE_TOLERANCE &&
           fabs(seen(v->crowd_extension) - crowd) < POSE_CROWD_TOLERANCE;
}

static void act(Instance *inst, double dt)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    const Pass *p = &s->pass[s->current];
    double angle_target = v->carry_handle_angle, crowd_target = v->carry_crowd;
    double torque = 0.0;
    bool brake = false, door = false;
    v->dig_resistance = 0.0;
    v->swing_target = s->phase == PHASE_RETURN ? 0.0 : p->swing_angle;
    if (s->settle > 0.0) {
        s->settle -= dt;
        if (s->settle <= 1e-9 && s->pending >= 0) start_phase(s, s->pending, 0.0);
    } else {
        s->phase_time += dt;
        switch (s->phase) {
        case PHASE_DIG:
            s->fill = fmin(p->payload, p->payload * s->phase_time / p->dig_time);
            v->dig_resistance = s->phase_time < p->dig_time ? p->dig_resistance : 0.0;
            if (s->phase_time >= p->dig_time && pose_reached(v, angle_target, crowd_target))
                start_phase_after_pause(s, PHASE_LOADED_SWING, v->settle_time);
            break;
        case PHASE_LOADED_SWING:
            torque = swing_control(inst, p->swing_angle, dt);
            if (s->swing_mode == SWING_STOPPED) start_phase(s, PHASE_DUMP, v->settle_time);
            break;
        case PHASE_DUMP:
            door = true;
            s->fill = fmax(0.0, p->payload * (1.0 - s->phase_time / p->dump_time));
            if (s->phase_time >= p->dump_time) start_phase(s, PHASE_RETURN, v->settle_time);
            break;
        case PHASE_RETURN:
            angle_target = v->bank_handle_angle;
            crowd_target = v->bank_crowd;
            torque = swing_control(inst, 0.0, dt);
            if (s->swing_mode == SWING_STOPPED && pose_reached(v, angle_target, crowd_target)) {
                if (s->current + 1 < s->n_passes) {
                    s->current++;
                    start_phase_after_pause(s, PHASE_DIG, v->settle_time);
                } else {
                    start_phase(s, PHASE_DONE, 0.0);
                }
            }
            break;
        default: break;
        }
    }
    if (s->phase == PHASE_RETURN) {
        angle_target = v->bank_handle_angle;
        crowd_target = v->bank_crowd;
    }
    brake = s->phase == PHASE_LOADED_SWING && p->brake_in_swing;
    bool hold_still = s->phase == PHASE_DONE || s->phase == PHASE_START;
    v->hoist_brake = brake || hold_still;
    v->hoist_speed_ref = v->hoist_brake ? 0.0 : clamp(v->hoist_gain * (angle_target - seen(v->handle_angle)), v->hoist_speed_limit);
    v->crowd_speed_ref = hold_still ? 0.0 : clamp(v->crowd_gain * (crowd_target - seen(v->crowd_extension)), v->crowd_speed_limit);
    bool swinging = s->settle <= 0.0 && (s->phase == PHASE_LOADED_SWING || s->phase == PHASE_RETURN) &&
                    s->swing_mode != SWING_STOPPED;
    if (!swinging) /* outside the swings the operator counter-steers any drift of the house */
        torque = clamp(-v->swing_torque_max * seen(v->swing_speed) / HOLD_SPEED, v->swing_torque_max);
    v->swing_torque_ref = torque;
    v->door_trip = door;
    v->fill_mass = s->fill;
    v->phase = s->phase;
    v->pass_number = s->phase == PHASE_START ? 0 : s->current + 1;
    v->truck_change = s->phase == PHASE_DIG && s->pass[s->current].new_truck;
    v->pass_payload = s->pass[s->current].payload;
}

FmuStatus model_initialize(Instance *inst)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    char path[2 * FMU_STRING_MAX];
    if (!fmu_resource_file(inst, v->cycle_file, "cycle_file", "truck-loading.csv", path, sizeof path) ||
        !load_cycle(inst, path, inst->d.v.payload_limit))
        return FMU_ERROR;
    v->passes = s->n_passes;
    s->decel[0] = s->decel[1] = v->swing_decel_guess;
    start_phase(s, PHASE_START, 0.0);
    start_phase_after_pause(s, PHASE_DIG, v->settle_time);
    act(inst, 0.0);
    s->start_time = inst->d.time;
    s->next_sample = 1;
    return FMU_OK;
}

/* Samples one doStep may take (about 1 s of work here): a longer step is an error, not a hang. */
#define MAX_SAMPLES_PER_DOSTEP 1e7

FmuStatus model_step(Instance *inst, double t, double h)
{
    ModelState *s = &inst->d.s;
    double ts = inst->d.v.sample_period;
    /* Every sample instant start_time + k ts in (t, t + h], the inputs held over the step: the same
     * samples whether the host steps at 1 ms, 10 ms or 20 ms. */
    if (!fmu_samples_bounded(inst, s->start_time, s->next_sample, ts, t + h, MAX_SAMPLES_PER_DOSTEP))
        return FMU_ERROR;
    while (s->start_time + (double)s->next_sample * ts <= t + h + 1e-9 * ts) {
        act(inst, ts);
        s->next_sample++;
    }
    return FMU_OK;
}
