/* ShovelPlantRigid: the generated planar shovel model with drives' inertia, friction and brake.
 *
 * Coordinates q = (theta1, theta2, d3). The rope is rigid: the hoist motor angle is
 * theta_h = k (l_ref - l(q)), so the drum's inertia J_h adds J_h k^2 grad l grad l^T to the mass
 * matrix and J_h k^2 grad l (q'^T H_l q') to the bias. Generalized forces:
 *   swing  N_s (T_s - f_s(w_s)),   crowd  N_c (T_c - f_c(w_c)) - dig + end stops,
 *   hoist  -k grad l (T_h - f_h(w_h) + T_brake),
 * f(w) = F_c tanh(w / w_f) + b w at each motor shaft. While the brake holds, T_brake is whatever
 * keeps the drum still (bounded by brake_torque, beyond which it slips). Rope tension from the
 * drum: Tp = k (T_h - f_h + T_brake - J_h theta_h''). RK4 with a fixed step inside doStep.
 *
 * A rope cannot push: when Tp would turn negative the rope goes slack (rope_slack). The drum then
 * turns on its own, J_h theta_h'' = T_h - f_h + T_brake, and the links move without the rope,
 * until the path l(q) takes up the rope paid out, l_ref - theta_h / k: the rope snaps taut, an
 * inelastic impact that gives the links and the drum one common rope speed.
 */
#include <math.h>
#include <string.h>

#include "fmi/fmu_glue.h"


typedef struct {
    double qdd[3];
    double tension;      /* [N] */
    double brake;        /* [N m] brake torque on the hoist motor shaft */
    double drum_speed;   /* [rad/s] */
    double drum_acceleration; /* [rad/s^2] */
    bool slipping;       /* the held drum needs more than the brake's holding torque */
} Evaluation;

static double friction(double speed, double coulomb, double viscous, double smoothing)
{
    return coulomb * tanh(speed / smoothing) + viscous * speed;
}

static bool solve3(const double A[9], const double b[3], double x[3])
{
    /* Cramer's rule on the (symmetric positive definite) 3x3 mass matrix. */
    double c00 = A[4] * A[8] - A[5] * A[7], c01 = A[5] * A[6] - A[3] * A[8], c02 = A[3] * A[7] - A[4] * A[6];
    double det = A[0] * c00 + A[1] * c01 + A[2] * c02;
    if (!(fabs(det) > 0.0)) return false;
    double inv[9] = {c00, A[2] * A[7] - A[1] * A[8], A[1] * A[5] - A[2] * A[4],
                     c01, A[0] * A[8] - A[2] * A[6], A[2] * A[3] - A[0] * A[5],
                     c02, A[1] * A[6] - A[0] * A[7], A[0] * A[4] - A[1] * A[3]};
    for (int i = 0; i < 3; i++) x[i] = (inv[3 * i] * b[0] + inv[3 * i + 1] * b[1] + inv[3 * i + 2] * b[2]) / det;
    return true;
}

static double dot3(const double a[3], const double b[3]) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

/* Accelerations at (q, qd) with the inputs held; with a slack rope the drum turns at its own
 * drum_speed. False if the mass matrix is singular. */
static bool evaluate(const Instance *inst, const double q[3], const double qd[3], double drum_speed, bool slack,
                     bool locked, Evaluation *e)
{
    const Variables *v = &inst->d.v;
    const ShovelParams *p = &inst->d.s.p;
    double payload = fmax(0.0, isfinite(v->payload_mass) ? v->payload_mass : 0.0);
    double terms[SHOVEL_TERMS], A[9]; /* A, h and the rope's grad and curvature in one generated evaluation */
    shovel_dynamics_terms(p, q, qd, payload, terms);
    memcpy(A, terms + SHOVEL_TERM_A, sizeof A);
    const double *h = terms + SHOVEL_TERM_H, *grad = terms + SHOVEL_TERM_GRAD;
    const double curvature = terms[SHOVEL_TERM_CURVATURE];
    const double k = v->hoist_ratio, jh = v->hoist_inertia;
    if (!slack)
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) A[3 * i + j] += jh * k * k * grad[i] * grad[j];

    double w_s = v->swing_ratio * qd[0], w_c = v->crowd_ratio * qd[2];
    double w_h = slack ? drum_speed : -k * dot3(grad, qd);
    e->drum_speed = w_h;
    double ts = isfinite(v->swing_torque) ? v->swing_torque : 0.0;
    double tc = isfinite(v->crowd_torque) ? v->crowd_torque : 0.0;
    double th = isfinite(v->hoist_torque) ? v->hoist_torque : 0.0;
    double fh = locked ? 0.0 : friction(w_h, v->hoist_coulomb, v->hoist_viscous, v->friction_speed);
    double rhs[3];
    rhs[0] = v->swing_ratio * (ts - friction(w_s, v->swing_coulomb, v->swing_viscous, v->friction_speed)) - h[0];
    rhs[1] = -h[1];
    rhs[2] = v->crowd_ratio * (tc - friction(w_c, v->crowd_coulomb, v->crowd_viscous, v->friction_speed)) - h[2];
    /* Dig resistance at the bail pin, opposing crowd and handle motion. */
    double dig = isfinite(v->dig_resistance) ? fmax(0.0, v->dig_resistance) : 0.0;
    if (dig > 0.0) { /* not digging, most of the time: its two tanh calls are a tenth of an evaluation */
        rhs[1] -= dig * q[2] * tanh(q[2] * qd[1] / v->dig_speed);
        rhs[2] -= dig * tanh(qd[2] / v->dig_speed);
    }
    /* Crowd end stops. */
    if (q[2] < v->crowd_min) rhs[2] += v->stop_stiffness * (v->crowd_min - q[2]) - v->stop_damping * fmin(qd[2], 0.0);
    if (q[2] > v->crowd_max) rhs[2] -= v->stop_stiffness * (q[2] - v->crowd_max) + v->stop_damping * fmax(qd[2], 0.0);
    e->slipping = false;
    if (slack) { /* the links without the rope; the drum on its own */
        double drive = th - fh, brake = 0.0;
        if (v->hoist_brake) {
            brake = locked ? -drive : -v->brake_torque * tanh(w_h / v->friction_speed);
            if (locked && fabs(brake) > v->brake_torque) {
                brake = copysign(v->brake_torque, brake);
                e->slipping = true;
            }
        }
        if (!solve3(A, rhs, e->qdd)) return false;
        e->brake = brake;
        e->drum_acceleration = (drive + brake) / jh;
        e->tension = 0.0;
        return true;
    }
    for (int i = 0; i < 3; i++) rhs[i] += -k * grad[i] * (th - fh) - jh * k * k * grad[i] * curvature;

    double brake = 0.0;
    if (v->hoist_brake) {
        if (locked) {
            /* The torque that keeps theta_h'' = -k (grad . qdd + curvature) = 0. */
            double a0[3], a1[3], unit[3] = {-k * grad[0], -k * grad[1], -k * grad[2]};
            if (!solve3(A, rhs, a0) || !solve3(A, unit, a1)) return false;
            brake = -(dot3(grad, a0) + curvature) / dot3(grad, a1);
            if (fabs(brake) > v->brake_torque) { /* the load overcomes the brake: it slips (see do_step) */
                brake = copysign(v->brake_torque, brake);
                e->slipping = true;
            }
        } else {
            brake = -v->brake_torque * tanh(w_h / v->friction_speed);
        }
        for (int i = 0; i < 3; i++) rhs[i] += -k * grad[i] * brake;
    }
    if (!solve3(A, rhs, e->qdd)) return false;
    e->drum_acceleration = -k * (dot3(grad, e->qdd) + curvature);
    e->brake = brake;
    e->tension = k * (th - fh + brake - jh * e->drum_acceleration);
    return true;
}

static void update_outputs(Instance *inst, const Evaluation *e)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    const double *q = s->q, *qd = s->qd;
    double points[6], rope[8];
    shovel_points(&s->p, q, points);
    shovel_rope(&s->p, q, qd, rope);
    v->theta1 = q[0];
    v->theta2 = q[1];
    v->d3 = q[2];
    v->theta1_dot = qd[0];
    v->theta2_dot = qd[1];
    v->d3_dot = qd[2];
    v->swing_motor_angle = v->swing_ratio * q[0];
    v->crowd_motor_angle = v->crowd_ratio * q[2];
    v->hoist_motor_angle = s->slack ? s->drum_angle : v->hoist_ratio * (s->rope_reference - rope[SHOVEL_ROPE_LENGTH]);
    v->swing_motor_speed = v->swing_ratio * qd[0];
    v->crowd_motor_speed = v->crowd_ratio * qd[2];
    v->hoist_motor_speed = e->drum_speed;
    v->dipper_x = points[SHOVEL_POINT_DIPPER_X];
    v->dipper_z = points[SHOVEL_POINT_DIPPER_Z];
    v->rope_tension = e->tension;
    v->rope_angle = rope[SHOVEL_ROPE_ALPHA];
    /* The pin also carries the sheave, which turns with the house: it pulls the sheave towards the swing
     * axis (m w^2 r), so it reads that much less towards the cabin (as the Exudyn plant's joint does). */
    v->pin_force_x = e->tension * rope[SHOVEL_ROPE_PIN_X] - v->sheave_mass * qd[0] * qd[0] * v->sheave_x;
    v->pin_force_y = e->tension * rope[SHOVEL_ROPE_PIN_Y];
    v->payload_true = isfinite(v->payload_mass) ? fmax(0.0, v->payload_mass) : 0.0;
    v->brake_holding = s->locked;
    v->rope_slack = s->slack;
}

FmuStatus model_initialize(Instance *inst)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    s->p = SHOVEL_PARAMS_FROM(v);
    if (!(v->crowd_max > v->crowd_min) || !(v->sheave_radius > 0.0)) {
        fmu_error(inst, "ShovelPlantRigid: need crowd_max > crowd_min and a positive sheave_radius.");
        return FMU_ERROR;
    }
    double reference[3], zero[3] = {0.0, 0.0, 0.0}, rope[8];
    shovel_reference_configuration(&s->p, reference);
    shovel_rope(&s->p, reference, zero, rope);
    s->rope_reference = rope[SHOVEL_ROPE_LENGTH];
    s->q[0] = v->theta1_start;
    s->q[1] = v->theta2_start;
    s->q[2] = v->d3_start;
    memset(s->qd, 0, sizeof s->qd);
    double bail[6];
    shovel_points(&s->p, s->q, bail);
    double dx = bail[SHOVEL_POINT_BAIL_X] - v->sheave_x, dz = bail[SHOVEL_POINT_BAIL_Z] - v->sheave_z;
    if (hypot(dx, dz) <= v->sheave_radius * 1.01) {
        fmu_error(inst, "ShovelPlantRigid: the start configuration puts the bail pin inside the sheave.");
        return FMU_ERROR;
    }
    s->locked = v->hoist_brake;
    Evaluation e;
    s->slack = false;
    if (!evaluate(inst, s->q, s->qd, 0.0, false, s->locked, &e)) {
        fmu_error(inst, "ShovelPlantRigid: singular mass matrix at the start configuration.");
        return FMU_ERROR;
    }
    update_outputs(inst, &e);
    return FMU_OK;
}

static double payload_of(const Variables *v) { return fmax(0.0, isfinite(v->payload_mass) ? v->payload_mass : 0.0); }

/* The rope would push at (q, q'): from here the drum turns on its own, from the angle and speed it had. */
static void go_slack(ModelState *s, const Variables *v, const double q[3], const double qd[3])
{
    double rope[8];
    shovel_rope(&s->p, q, qd, rope);
    s->slack = true;
    s->drum_angle = v->hoist_ratio * (s->rope_reference - rope[SHOVEL_ROPE_LENGTH]);
    s->drum_speed = -v->hoist_ratio * (rope[1] * qd[0] + rope[2] * qd[1] + rope[3] * qd[2]);
}

/* The path has taken up the rope paid out: an inelastic impact (mass-weighted projection) gives the
 * links and the drum one rope speed; a drum the brake holds keeps still and only the links change. */
static void snap_taut(ModelState *s, const Variables *v)
{
    double rope[8], A[9], x[3];
    shovel_rope(&s->p, s->q, s->qd, rope);
    const double grad[3] = {rope[1], rope[2], rope[3]}, k = v->hoist_ratio;
    shovel_mass_matrix(&s->p, s->q, payload_of(v), A);
    if (solve3(A, grad, x)) {
        double drum = s->locked ? 0.0 : 1.0 / (k * k * v->hoist_inertia); /* the drum's share of the impulse */
        double lambda = (dot3(grad, s->qd) + s->drum_speed / k) / (dot3(grad, x) + drum);
        for (int i = 0; i < 3; i++) s->qd[i] -= lambda * x[i];
    }
    s->slack = false;
}

/* One RK4 step of dt on (q, q', theta_h, theta_h') (the drum's own two only while the rope is slack; the rope
 * goes slack where it would push). *speed_before and *slipping: the drum's speed and the brake's slip at the
 * step's start. False on a singular mass matrix. */
static bool rk4_step(Instance *inst, double dt, double *speed_before, bool *slipping)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    Evaluation e;
    double x0[8], k[4][8];
    memcpy(x0, s->q, sizeof s->q);
    memcpy(x0 + 3, s->qd, sizeof s->qd);
    x0[6] = s->drum_angle;
    x0[7] = s->drum_speed;
    for (int stage = 0; stage < 4; stage++) {
        static const double c[4] = {0.0, 0.5, 0.5, 1.0};
        double x[8];
        for (int i = 0; i < 8; i++) x[i] = x0[i] + (stage ? c[stage] * dt * k[stage - 1][i] : 0.0);
        if (!evaluate(inst, x, x + 3, x[7], s->slack, s->locked, &e)) return false;
        if (stage == 0 && !s->slack && e.tension < 0.0) { /* a rope cannot push */
            go_slack(s, v, x, x + 3);
            x0[6] = x[6] = s->drum_angle;
            x0[7] = x[7] = s->drum_speed;
            if (!evaluate(inst, x, x + 3, x[7], true, s->locked, &e)) return false;
        }
        if (stage == 0) {
            *speed_before = e.drum_speed;
            *slipping = e.slipping;
        }
        for (int i = 0; i < 3; i++) {
            k[stage][i] = x[3 + i];
            k[stage][3 + i] = e.qdd[i];
        }
        k[stage][6] = s->slack ? x[7] : 0.0;
        k[stage][7] = s->slack ? e.drum_acceleration : 0.0;
    }
    double x1[8];
    for (int i = 0; i < 8; i++) x1[i] = x0[i] + dt / 6.0 * (k[0][i] + 2 * k[1][i] + 2 * k[2][i] + k[3][i]);
    memcpy(s->q, x1, sizeof s->q);
    memcpy(s->qd, x1 + 3, sizeof s->qd);
    s->drum_angle = x1[6];
    s->drum_speed = x1[7];
    return true;
}

/* The brake after a step: a held drum whose load needs more than the holding torque slips (from here the
 * brake acts as sliding friction, brake_holding false) until the drum stops again, within brake_lock_speed
 * or through zero, with a load it can hold; then it locks and the drum's residual speed is taken out of the
 * links (a mass-weighted projection). */
static void update_brake(Instance *inst, const double rope[8], double speed_before, bool slipping)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    if (s->locked && slipping) {
        s->locked = false;
        return;
    }
    if (!v->hoist_brake || s->locked) return;
    double speed_after = s->slack ? s->drum_speed
                                  : -v->hoist_ratio * (rope[1] * s->qd[0] + rope[2] * s->qd[1] + rope[3] * s->qd[2]);
    Evaluation held;
    bool can_hold = evaluate(inst, s->q, s->qd, 0.0, s->slack, true, &held) && !held.slipping;
    if (!(can_hold && (fabs(speed_after) < v->brake_lock_speed || speed_after * speed_before < 0.0))) return;
    if (s->slack) {
        s->drum_speed = 0.0; /* the drum stops; the links go on without the rope */
    } else {
        double A[9], x[3];
        const double grad[3] = {rope[1], rope[2], rope[3]};
        shovel_mass_matrix(&s->p, s->q, payload_of(v), A);
        if (solve3(A, grad, x)) {
            double lambda = dot3(grad, s->qd) / dot3(grad, x);
            for (int i = 0; i < 3; i++) s->qd[i] -= lambda * x[i];
        }
    }
    s->locked = true;
}

/* RK4 steps one doStep may take (about 1 s of work here): a longer step is an error, not a hang. */
#define MAX_STEPS_PER_DOSTEP 1e6

FmuStatus model_step(Instance *inst, double t, double h)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    int n;
    if (!fmu_substeps(inst, h, v->internal_step, MAX_STEPS_PER_DOSTEP, &n)) return FMU_ERROR;
    double dt = h / n;
    if (!v->hoist_brake) s->locked = false;
    for (int step = 0; step < n; step++) {
        double speed_before = 0.0;
        bool slipping = false;
        if (!rk4_step(inst, dt, &speed_before, &slipping)) {
            fmu_error(inst, "ShovelPlantRigid: singular mass matrix at t = %g s.", t);
            return FMU_ERROR;
        }
        if (!(isfinite(s->q[0]) && isfinite(s->q[1]) && isfinite(s->q[2]) && isfinite(s->drum_angle))) {
            fmu_error(inst, "ShovelPlantRigid: the state diverged at t = %g s.", t);
            return FMU_ERROR;
        }
        double rope[8] = {0}; /* where the slack rope's length or the unlocked brake's drum speed is needed */
        if (s->slack || (v->hoist_brake && !s->locked)) shovel_rope(&s->p, s->q, s->qd, rope);
        if (s->slack && rope[SHOVEL_ROPE_LENGTH] >= s->rope_reference - s->drum_angle / v->hoist_ratio) snap_taut(s, v);
        update_brake(inst, rope, speed_before, slipping);
    }
    Evaluation e;
    if (!evaluate(inst, s->q, s->qd, s->drum_speed, s->slack, s->locked, &e)) {
        fmu_error(inst, "ShovelPlantRigid: singular mass matrix at t = %g s.", t + h);
        return FMU_ERROR;
    }
    update_outputs(inst, &e);
    return FMU_OK;
}
