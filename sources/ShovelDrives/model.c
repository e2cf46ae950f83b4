/* ShovelDrives: DC drives of the three axes.
 *
 * Per axis (motors of an axis share one armature current i):
 *   L di/dt = V - R i - K(i_f) w,   K(i_f) = K tanh(i_f / knee) / tanh(i_f_rated / knee)
 *   V = PI_current(i_ref - i) + R i_ref + K w  (kp = L wc, ki = R wc), clamped to +-voltage_limit
 *   i_ref: hoist and crowd from a speed PI on the joystick reference (anti-windup), swing from the
 *   torque reference, all clamped to +-current_limit; with the hoist brake set the hoist current
 *   reference is zero and its speed integrator is reset, so the armature current falls to zero.
 *   Torque to the plant: motors * K(i_f) i for swing and crowd, motors * Th(i, i_f) for the hoist
 *   (the generated table lib/hoist_torque_table.h, bilinear; lib/drive_model.c).
 * The electrics use explicit Euler at internal_step (well below L/R and 1/wc). The measured
 * signals are sampled at each communication point with Gaussian noise; resolver counts quantise
 * the motor angle.
 */
#include <math.h>
#include <string.h>

#include "fmi/fmu_glue.h"
#include "lib/drive_model.h"

static double clamp(double x, double limit) { return x > limit ? limit : (x < -limit ? -limit : x); }

static Axis axis_parameters(const Variables *v, int a)
{
    Axis x;
    memset(&x, 0, sizeof x);
    switch (a) {
    case AXIS_SWING:
        x = (Axis){v->swing_motors, v->swing_resistance, v->swing_inductance, v->swing_torque_constant,
                   v->swing_field_current, v->swing_field_knee, v->swing_field_current, v->swing_current_limit,
                   v->swing_voltage_limit, v->swing_max_speed, 0.0, 0.0};
        break;
    case AXIS_CROWD:
        x = (Axis){v->crowd_motors, v->crowd_resistance, v->crowd_inductance, v->crowd_torque_constant,
                   v->crowd_field_current, v->crowd_field_knee, v->crowd_field_current, v->crowd_current_limit,
                   v->crowd_voltage_limit, v->crowd_max_speed, v->crowd_speed_kp, v->crowd_speed_ki};
        break;
    default:
        x = (Axis){v->hoist_motors, v->hoist_resistance, v->hoist_inductance, v->hoist_torque_constant,
                   v->hoist_field_current, v->hoist_field_knee, v->hoist_rated_field, v->hoist_current_limit,
                   v->hoist_voltage_limit, v->hoist_max_speed, v->hoist_speed_kp, v->hoist_speed_ki};
    }
    return x;
}

static double axis_flux(const Axis *x)
{
    return flux_constant(x->torque_constant, x->field, x->knee, x->rated_field);
}

static double motor_torque(const Axis *x, double flux, int a, double current)
{
    if (a == AXIS_HOIST) return x->motors * hoist_table_torque(current, x->field);
    return x->motors * flux * current;
}

static double finite_or_zero(double x) { return isfinite(x) ? x : 0.0; }

/* One internal step of one axis at motor speed w [rad/s], its flux constant k [N m/A]. */
static void axis_step(const Variables *v, const Axis *x, double k, AxisState *s, double current_ref, double w,
                      double dt)
{
    double wc = v->current_bandwidth;
    double error = current_ref - s->current;
    double voltage = x->inductance * wc * error + s->current_integral + x->resistance * current_ref + k * w;
    double limited = clamp(voltage, x->voltage_limit);
    if (limited == voltage) s->current_integral += x->resistance * wc * error * dt; /* anti-windup */
    s->voltage = limited;
    s->current += dt * (limited - x->resistance * s->current - k * w) / x->inductance;
}

static double speed_loop(const Axis *x, AxisState *s, double reference, double w, double dt)
{
    double error = clamp(reference, x->max_speed) - w;
    double unlimited = x->kp * error + s->speed_integral;
    double limited = clamp(unlimited, x->current_limit);
    if (limited == unlimited || (unlimited > 0) != (error > 0)) s->speed_integral += x->ki * error * dt;
    return limited;
}

static void update_outputs(Instance *inst)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    double *torque[N_AXES] = {&v->swing_torque, &v->crowd_torque, &v->hoist_torque};
    double *current[N_AXES] = {&v->swing_current, &v->crowd_current, &v->hoist_current};
    double *current_m[N_AXES] = {&v->swing_current_measured, &v->crowd_current_measured, &v->hoist_current_measured};
    double *voltage_m[N_AXES] = {&v->swing_voltage_measured, &v->crowd_voltage_measured, &v->hoist_voltage_measured};
    double *field_m[N_AXES] = {&v->swing_field_measured, &v->crowd_field_measured, &v->hoist_field_measured};
    double *speed_m[N_AXES] = {&v->swing_speed_measured, &v->crowd_speed_measured, &v->hoist_speed_measured};
    int32_t *resolver[N_AXES] = {&v->swing_resolver, &v->crowd_resolver, &v->hoist_resolver};
    double speed[N_AXES] = {v->swing_motor_speed, v->crowd_motor_speed, v->hoist_motor_speed};
    double angle[N_AXES] = {v->swing_motor_angle, v->crowd_motor_angle, v->hoist_motor_angle};
    for (int a = 0; a < N_AXES; a++) {
        const Axis *x = &s->parameters[a];
        *torque[a] = motor_torque(x, s->flux[a], a, s->axis[a].current);
        *current[a] = s->axis[a].current;
        *current_m[a] = s->axis[a].current + v->current_noise * rng_normal(&s->rng);
        *voltage_m[a] = s->axis[a].voltage + v->voltage_noise * rng_normal(&s->rng);
        *field_m[a] = x->field + v->current_noise * rng_normal(&s->rng);
        *speed_m[a] = finite_or_zero(speed[a]) + v->speed_noise * rng_normal(&s->rng);
        double counts = floor(finite_or_zero(angle[a]) / (2.0 * M_PI) * v->resolver_counts_per_rev);
        *resolver[a] = (int32_t)fmod(counts, 2147483648.0);
    }
}

FmuStatus model_initialize(Instance *inst)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    for (int a = 0; a < N_AXES; a++) {
        Axis x = axis_parameters(v, a);
        s->parameters[a] = x;
        s->flux[a] = axis_flux(&x); /* the field is a parameter: its flux constant once, not at every step */
        if (!(x.resistance > 0.0) || !(x.inductance > 0.0) || !(x.torque_constant > 0.0)) {
            fmu_error(inst, "ShovelDrives: axis %d needs positive resistance, inductance and torque constant.", a);
            return FMU_ERROR;
        }
        if (!(v->internal_step < x.inductance / x.resistance / 5.0)) {
            fmu_error(inst, "ShovelDrives: internal_step %g s is too long for the electrics of axis %d (L/R = %g s).",
                      v->internal_step, a, x.inductance / x.resistance);
            return FMU_ERROR;
        }
    }
    rng_seed(&s->rng, (uint64_t)v->seed);
    update_outputs(inst);
    return FMU_OK;
}

/* Electrics steps one doStep may take (about 1 s of work here): a longer step is an error, not a hang. */
#define MAX_STEPS_PER_DOSTEP 4e6

FmuStatus model_step(Instance *inst, double t, double h)
{
    (void)t;
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    int n;
    if (!fmu_substeps(inst, h, v->internal_step, MAX_STEPS_PER_DOSTEP, &n)) return FMU_ERROR;
    double dt = h / n;
    double speed[N_AXES] = {finite_or_zero(v->swing_motor_speed), finite_or_zero(v->crowd_motor_speed),
                            finite_or_zero(v->hoist_motor_speed)};
    const Axis *x = s->parameters;
    const double *flux = s->flux;
    double swing_ref = clamp(finite_or_zero(v->swing_torque_ref) / (x[AXIS_SWING].motors * flux[AXIS_SWING]),
                             x[AXIS_SWING].current_limit);
    if (v->hoist_brake) s->axis[AXIS_HOIST].speed_integral = 0.0;
    for (int k = 0; k < n; k++) {
        double refs[N_AXES];
        refs[AXIS_SWING] = swing_ref;
        refs[AXIS_CROWD] = speed_loop(&x[AXIS_CROWD], &s->axis[AXIS_CROWD], finite_or_zero(v->crowd_speed_ref),
                                      speed[AXIS_CROWD], dt);
        refs[AXIS_HOIST] = v->hoist_brake ? 0.0
                                          : speed_loop(&x[AXIS_HOIST], &s->axis[AXIS_HOIST],
                                                       finite_or_zero(v->hoist_speed_ref), speed[AXIS_HOIST], dt);
        for (int a = 0; a < N_AXES; a++) axis_step(v, &x[a], flux[a], &s->axis[a], refs[a], speed[a], dt);
    }
    update_outputs(inst);
    return FMU_OK;
}
