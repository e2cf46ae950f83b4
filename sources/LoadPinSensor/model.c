/* LoadPinSensor: the synthetic "true pin" and its wiring.
 *
 * Pin frame: the boom-plane frame (x towards the cabin, y down) turned by mount_angle, so a
 * force at angle theta in the boom plane has load angle beta = theta - mount_angle and
 * pin-frame components Px = P cos(beta), Py = P sin(beta).
 *
 * True pin, with u = Px / F_ref and w = Py / F_ref:
 *   Vx = Sx (u + a_x u|u| + b_x u^3 + c_x w + d_x u w)      [V/V]
 *   Vy = Sy (w + a_y w|w| + b_y w^3 + c_y u + d_y u w)
 * Curvature (a, b), cross-sensitivity (c) and coupling (d) make the surfaces V(P, beta) curved,
 * so no constant gain maps a bridge voltage to a force component.
 *
 * Then noise, zero drift and amplifier saturation on each bridge, the conditioner
 * (0..span_voltage of bridge voltage to current_min..current_max, saturating at the NE 43 edges,
 * with a constant offset error per channel), broken wires, and the 250 Ohm input: Vm = i R.
 */
#include <math.h>
#include <string.h>

#include "fmi/fmu_glue.h"

#define FORCE_LIMIT_FACTOR 100.0

static double clamp(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

static void true_pin(const Variables *v, double px, double py, double bridge[2])
{
    double u = px / v->reference_force, w = py / v->reference_force;
    bridge[0] = v->sensitivity_x * (u + v->quadratic_x * u * fabs(u) + v->cubic_x * u * u * u + v->cross_x * w +
                                    v->coupling_x * u * w);
    bridge[1] = v->sensitivity_y * (w + v->quadratic_y * w * fabs(w) + v->cubic_y * w * w * w + v->cross_y * u +
                                    v->coupling_y * u * w);
}

/* Advance the channel noise by h [s]: exact discretisation of an Ornstein-Uhlenbeck process,
 * so the noise variance is 1 whatever the step. */
static void advance_noise(ModelState *s, const Variables *v, double h)
{
    double a = exp(-2.0 * M_PI * v->noise_bandwidth * h);
    double gain = sqrt(1.0 - a * a);
    double g1 = rng_normal(&s->rng), g2 = rng_normal(&s->rng);
    double rho = v->noise_correlation;
    s->noise[0] = a * s->noise[0] + gain * g1;
    s->noise[1] = a * s->noise[1] + gain * (rho * g1 + sqrt(1.0 - rho * rho) * g2);
}

static void update_outputs(Instance *inst, double t)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    double fx = v->force_x, fy = v->force_y;
    if (!isfinite(fx) || !isfinite(fy)) {
        /* A plant that emits NaN has failed; the pin then reads like a dead bridge (live zero). */
        fx = 0.0;
        fy = 0.0;
    }
    double force = hypot(fx, fy);
    double turned = v->mount_turn_time >= 0.0 && t >= v->mount_turn_time ? v->mount_turn : 0.0;
    double beta = atan2(fy, fx) - (v->mount_angle + turned);
    /* Far beyond the reference force the bridges are saturated anyway; limiting the force here keeps the
     * polynomial finite (at 1e300 N its terms overflow to inf - inf = NaN). */
    force = fmin(force, FORCE_LIMIT_FACTOR * v->reference_force);
    v->pin_force_true = force;
    v->load_angle_true = force > 0.0 ? beta : 0.0;

    double clean[2];
    true_pin(v, force * cos(beta), force * sin(beta), clean);
    double drift[2] = {v->offset_drift_x * t, v->offset_drift_y * t};
    double break_time[2] = {v->wire_break_time_x, v->wire_break_time_y};
    double break_duration[2] = {v->wire_break_duration_x, v->wire_break_duration_y};
    double out_bridge[2], out_current[2];
    for (int k = 0; k < 2; k++) {
        double bridge = clean[k] * (1.0 + v->noise_rms * s->noise[k]) + drift[k];
        bridge = clamp(bridge, -v->bridge_limit, v->bridge_limit);
        double vb = bridge * v->excitation; /* bridge voltage [V] */
        double current = v->current_min + (v->current_max - v->current_min) * vb / v->span_voltage;
        current = clamp(current + s->current_offset[k], v->current_low_limit, v->current_high_limit);
        bool broken = break_time[k] >= 0.0 && t >= break_time[k] &&
                      (break_duration[k] <= 0.0 || t < break_time[k] + break_duration[k]);
        if (broken) current = 0.0;
        out_bridge[k] = bridge;
        out_current[k] = current;
    }
    v->bridge_x = out_bridge[0];
    v->bridge_y = out_bridge[1];
    v->current_x = out_current[0];
    v->current_y = out_current[1];
    v->Vm_x = out_current[0] * v->input_resistance;
    v->Vm_y = out_current[1] * v->input_resistance;
}

FmuStatus model_initialize(Instance *inst)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    if (!(v->current_max > v->current_min) || !(v->current_high_limit > v->current_low_limit)) {
        fmu_error(inst, "LoadPinSensor: need current_max > current_min and current_high_limit > current_low_limit.");
        return FMU_ERROR;
    }
    rng_seed(&s->rng, (uint64_t)v->seed);
    double span = v->current_max - v->current_min;
    for (int k = 0; k < 2; k++) s->current_offset[k] = v->conditioner_accuracy * span * (2.0 * rng_uniform(&s->rng) - 1.0);
    /* Start the noise from its stationary distribution. */
    double g1 = rng_normal(&s->rng), g2 = rng_normal(&s->rng);
    double rho = v->noise_correlation;
    s->noise[0] = g1;
    s->noise[1] = rho * g1 + sqrt(1.0 - rho * rho) * g2;
    update_outputs(inst, inst->d.time);
    return FMU_OK;
}

FmuStatus model_step(Instance *inst, double t, double h)
{
    advance_noise(&inst->d.s, &inst->d.v, h);
    update_outputs(inst, t + h);
    return FMU_OK;
}
