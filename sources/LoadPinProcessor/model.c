/* LoadPinProcessor: from the profibus voltages Vm_x, Vm_y to rope tension and rope angle.
 *
 * Stage I    loop current i = Vm / R, classified by NAMUR NE 43; bridge output
 *            V = (i - i_min) / (i_max - i_min) * span_voltage / excitation  [V/V].
 * Stage II   solve Phi(P, beta) = V on the calibration table (bilinear, or per-rotation cubic fits
 *            interpolated by cubic Lagrange polynomials), seeded by the least-squares gains
 *            (P0 = |(Kx Vx, Ky Vy)|, beta0 = atan2(Ky Vy, Kx Vx)).
 * Stage III  the pin's force turned into the boom plane by the mounting angle psi2 + mount_offset, plus
 *            the sheave's centripetal force: the rope resultant R at direction theta;
 *            alpha = 2 (theta - psi1) (or the kinematic alpha); wrap = pi - alpha; Tp = |R| / (2 cos(alpha/2)).
 * Filter     Kaiser-window FIR, one sample per sample_period: on Tp and alpha (filter_position 1, the
 *            report), or on the two bridge outputs before stages II and III (filter_position 2).
 * Self-calibration  the mounting offset (and the bridges' zero-offset angle) from the pin's angle, over
 *            blocks of averaged bridges, against the kinematic rope angle (docs/theory.md section 2: the
 *            resultant lies on the legs' bisector, at psi1 + alpha/2).
 *
 * The solvers work in scaled units: p = P / P_max and the residual in mV/V, so the Jacobian
 * entries are of order one and the report's singularity test |det J| < 1e-8 is meaningful.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmi/fmu_glue.h"
#include "model/calibration.h"

enum { STATUS_OK = 0, STATUS_OUT_OF_RANGE = 1, STATUS_LOOP_FAULT = 2, STATUS_NOT_CONVERGED = 3, STATUS_INVALID = 4,
       STATUS_SETTLING = 5 /* filtered_status only */, STATUS_ONE_BRIDGE = 6 };
enum { LOOP_OK = 0, LOOP_BELOW = 1, LOOP_ABOVE = 2, LOOP_FAIL_LOW = 3, LOOP_FAIL_HIGH = 4, LOOP_NAN = 5 };
enum { SOLVER_ALGORITHM_1 = 1, SOLVER_PROJECTED_NEWTON = 2 };
enum { TABLE_BILINEAR = 1, TABLE_CUBIC = 2 };
enum { ANGLE_PIN = 1, ANGLE_KINEMATIC = 2 };
enum { ALIGNMENT_CONVERGED = 0, ALIGNMENT_CONVERGING = 1, ALIGNMENT_NO_REFERENCE = 2, ALIGNMENT_TURNED = 3 };

#define NOISE_TIME 10.0  /* [s] memory of the measured angle noise */
#define NOISE_WARMUP 20  /* samples before the measured noise is trusted */
#define ALIGNMENT_REFERENCE_FORCE 1.0e6 /* [N]: the zero-offset angle is given at this pin force */

/* NAMUR NE 43 band edges [A]; the edges belong to the better class. */
#define NE43_FAIL_LOW 3.6e-3
#define NE43_RANGE_LOW 3.8e-3
#define NE43_RANGE_HIGH 20.5e-3
#define NE43_FAIL_HIGH 21.0e-3
#define NE43_EDGE_TOLERANCE 1e-12

#define RESIDUAL_SCALE 1e3 /* V/V -> mV/V */

/* One bridge alone: the load's projection on its axis (cos beta for x, sin beta for y) no smaller than this, or
 * the bridge says too little about the load (the tension's error grows as 1 / projection). */
#define ONE_BRIDGE_MIN_PROJECTION 0.3

static int classify_current(double current)
{
    if (!isfinite(current)) return LOOP_NAN;
    if (current < NE43_FAIL_LOW - NE43_EDGE_TOLERANCE) return LOOP_FAIL_LOW;
    if (current > NE43_FAIL_HIGH + NE43_EDGE_TOLERANCE) return LOOP_FAIL_HIGH;
    if (current < NE43_RANGE_LOW - NE43_EDGE_TOLERANCE) return LOOP_BELOW;
    if (current > NE43_RANGE_HIGH + NE43_EDGE_TOLERANCE) return LOOP_ABOVE;
    return LOOP_OK;
}

typedef struct {
    const Grid2 *table;
    bool cubic;        /* table_model 2 */
    double p_scale;    /* [N]: P = p * p_scale */
    double lo[2], hi[2]; /* grid box in (p, beta) */
    double target[2];  /* measured bridge outputs [mV/V] */
} Problem;

/* Residual r = Phi(x) - V [mV/V] at x = (p, beta); optional Jacobian dr/dx. */
static void residual(const Problem *pb, const double x[2], double r[2], double jac[2][2])
{
    double value[2], grad[2][2];
    if (pb->cubic) grid2_eval_cubic(pb->table, x[0] * pb->p_scale, x[1], value, jac ? grad : NULL);
    else grid2_eval(pb->table, x[0] * pb->p_scale, x[1], value, jac ? grad : NULL);
    for (int k = 0; k < 2; k++) {
        r[k] = value[k] * RESIDUAL_SCALE - pb->target[k];
        if (jac) {
            jac[k][0] = grad[k][0] * pb->p_scale * RESIDUAL_SCALE;
            jac[k][1] = grad[k][1] * RESIDUAL_SCALE;
        }
    }
}

static double norm2(const double r[2]) { return hypot(r[0], r[1]); }

static bool on_boundary(const Problem *pb, const double x[2])
{
    for (int k = 0; k < 2; k++) {
        double eps = 1e-6 * (pb->hi[k] - pb->lo[k]);
        if (x[k] <= pb->lo[k] + eps || x[k] >= pb->hi[k] - eps) return true;
    }
    return false;
}

/* The report's Algorithm 1, as written: forward-difference Jacobian; a coordinate whose Newton
 * update leaves the grid is not updated and its difference step is halved. */
static int solve_algorithm_1(const Problem *pb, double x[2], double tol, int max_it, int *iterations)
{
    double delta[2] = {1e-4, 1e-4}; /* dP (scaled) and dbeta [rad] */
    double r[2];
    residual(pb, x, r, NULL);
    int it = 0;
    while (norm2(r) >= tol && it < max_it) {
        it++;
        double jac[2][2], r1[2];
        for (int c = 0; c < 2; c++) {
            double xd[2] = {x[0], x[1]};
            xd[c] += delta[c];
            residual(pb, xd, r1, NULL);
            for (int k = 0; k < 2; k++) jac[k][c] = (r1[k] - r[k]) / delta[c];
        }
        double det = jac[0][0] * jac[1][1] - jac[0][1] * jac[1][0];
        if (fabs(det) < 1e-8) {
            *iterations = it;
            return STATUS_NOT_CONVERGED;
        }
        double step[2] = {-(jac[1][1] * r[0] - jac[0][1] * r[1]) / det, -(-jac[1][0] * r[0] + jac[0][0] * r[1]) / det};
        for (int c = 0; c < 2; c++) {
            double xn = x[c] + step[c];
            if (xn < pb->lo[c] || xn > pb->hi[c]) delta[c] /= 2.0;
            else x[c] = xn;
        }
        residual(pb, x, r, NULL);
    }
    *iterations = it;
    if (norm2(r) < tol) return STATUS_OK;
    return on_boundary(pb, x) ? STATUS_OUT_OF_RANGE : STATUS_NOT_CONVERGED;
}

static void project(const Problem *pb, double x[2])
{
    for (int k = 0; k < 2; k++) x[k] = fmin(pb->hi[k], fmax(pb->lo[k], x[k]));
}

/* Improved solver: analytic Jacobian of the bilinear cell, the Newton step halved until the
 * residual decreases, every iterate projected onto the grid. */
static int solve_projected_newton(const Problem *pb, double x[2], double tol, int max_it, int *iterations)
{
    double r[2], jac[2][2];
    residual(pb, x, r, jac);
    double nr = norm2(r);
    int it = 0;
    while (nr >= tol && it < max_it) {
        it++;
        double det = jac[0][0] * jac[1][1] - jac[0][1] * jac[1][0];
        if (!(fabs(det) > 1e-12)) {
            *iterations = it;
            return STATUS_NOT_CONVERGED;
        }
        double step[2] = {-(jac[1][1] * r[0] - jac[0][1] * r[1]) / det, -(-jac[1][0] * r[0] + jac[0][0] * r[1]) / det};
        double lambda = 1.0, xt[2], rt[2], jt[2][2], nrt = INFINITY;
        for (int halving = 0; halving < 40; halving++, lambda *= 0.5) {
            xt[0] = x[0] + lambda * step[0];
            xt[1] = x[1] + lambda * step[1];
            project(pb, xt);
            residual(pb, xt, rt, jt);
            nrt = norm2(rt);
            if (nrt < nr) break;
        }
        if (!(nrt < nr)) break; /* no descent left: a minimum of |r| on the grid boundary */
        memcpy(x, xt, sizeof xt);
        memcpy(r, rt, sizeof rt);
        memcpy(jac, jt, sizeof jt);
        nr = nrt;
    }
    *iterations = it;
    if (nr < tol) return STATUS_OK;
    return on_boundary(pb, x) ? STATUS_OUT_OF_RANGE : STATUS_NOT_CONVERGED;
}

/* Stage II: bridge outputs [V/V] to the pin force P [N] and load angle beta [rad] in the pin frame. */
static int solve_pin(const Instance *inst, const double bridge[2], double *force, double *beta, int *iterations)
{
    const Variables *v = &inst->d.v;
    const ModelState *s = &inst->d.s;
    const Grid2 *g = &s->table;
    double px0 = s->gain[0] * bridge[0], py0 = s->gain[1] * bridge[1];
    double p0 = hypot(px0, py0), beta0 = atan2(py0, px0);
    *iterations = 0;
    if (p0 < v->min_pin_force || p0 > 1.2 * v->max_pin_force) return STATUS_OUT_OF_RANGE;
    Problem pb = {g, v->table_model == TABLE_CUBIC, g->x[g->nx - 1], {g->x[0] / g->x[g->nx - 1], g->y[0]},
                  {1.0, g->y[g->ny - 1]}, {bridge[0] * RESIDUAL_SCALE, bridge[1] * RESIDUAL_SCALE}};
    /* The seed, pushed inside the grid by 2 % of its extent. */
    double x[2] = {p0 / pb.p_scale, beta0};
    for (int k = 0; k < 2; k++) {
        double margin = 0.02 * (pb.hi[k] - pb.lo[k]);
        x[k] = fmin(pb.hi[k] - margin, fmax(pb.lo[k] + margin, x[k]));
    }
    double tol = v->tolerance * RESIDUAL_SCALE;
    int status = v->solver == SOLVER_ALGORITHM_1 ? solve_algorithm_1(&pb, x, tol, v->max_iterations, iterations)
                                                 : solve_projected_newton(&pb, x, tol, v->max_iterations, iterations);
    *force = x[0] * pb.p_scale;
    *beta = x[1];
    return status;
}

/* The house's swing rate squared [rad^2/s^2], from the measured swing motor speed. */
static double swing_rate_squared(const Variables *v)
{
    double rate = v->swing_motor_speed / v->swing_ratio;
    return isfinite(rate) ? rate * rate : 0.0;
}

/* The rope legs' resultant in the boom-plane frame from the pin's reading: turned by the mounting angle
 * in use, plus the sheave's centripetal force (the pin accelerates the sheave towards the swing axis,
 * so it reads m w^2 r less towards the cabin than the ropes pull; w2 = w^2 [rad^2/s^2]). Returns its
 * direction [rad]. */
static double rope_resultant(const Instance *inst, double force, double beta, double mounting, double w2,
                             double *magnitude)
{
    const Variables *v = &inst->d.v;
    double fx = force * cos(beta + mounting) + v->sheave_mass * w2 * v->sheave_swing_radius;
    double fy = force * sin(beta + mounting);
    *magnitude = hypot(fx, fy);
    return atan2(fy, fx);
}

/* How much of the zero-offset angle a reading at pin force P carries: F_ref / P (a constant zero error of
 * the bridges turns the measured angle by an amount inversely proportional to the load), P taken no
 * lower than alignment_min_force. */
static double zero_offset_weight(const Instance *inst, double force)
{
    return ALIGNMENT_REFERENCE_FORCE / fmax(force, fmax(inst->d.v.alignment_min_force, 1.0));
}

/* The angle correction at pin force P, the mounting offset plus the zero-offset term, and its variance. */
static double angle_correction(const Instance *inst, double force, double *variance)
{
    const ModelState *s = &inst->d.s;
    double k = zero_offset_weight(inst, force);
    if (variance) *variance = s->align_var[0][0] + 2.0 * k * s->align_var[0][1] + k * k * s->align_var[1][1];
    return s->offset + k * s->zero_angle;
}

/* The pin's force (P, beta) in the pin frame that a rope resultant of magnitude R along the legs' bisector
 * theta [rad, boom plane] gives (the sheave's centripetal force c = m w^2 r taken off towards the cabin). */
static void pin_force_of(const Instance *inst, double resultant, double theta, double centripetal, double *force,
                         double *beta)
{
    double fx = resultant * cos(theta) - centripetal, fy = resultant * sin(theta);
    *force = hypot(fx, fy);
    *beta = atan2(fy, fx) - (inst->d.v.psi2 + angle_correction(inst, *force, NULL));
}

/* Stage II with one bridge (the other loop out): the kinematic rope angle gives the resultant's direction, the
 * legs' bisector psi1 + alpha/2, so one bridge output tells its magnitude R. */
typedef struct {
    const Instance *inst;
    int channel;        /* 0 x, 1 y */
    double theta;       /* [rad] the resultant's direction in the boom plane */
    double centripetal; /* [N] the sheave's m w^2 r */
    double target;      /* the bridge output [mV/V] */
} OneBridge;

/* The residual Phi_channel(P(R), beta(R)) - V [mV/V] at resultant R [N], with the pin force and load angle there
 * and whether they lie on the calibrated grid. */
static double one_bridge_residual(const OneBridge *ob, double resultant, double *force, double *beta, bool *inside)
{
    const Variables *v = &ob->inst->d.v;
    const Grid2 *g = &ob->inst->d.s.table;
    double value[2];
    pin_force_of(ob->inst, resultant, ob->theta, ob->centripetal, force, beta);
    *inside = *force >= g->x[0] && *force <= g->x[g->nx - 1] && *beta >= g->y[0] && *beta <= g->y[g->ny - 1];
    if (v->table_model == TABLE_CUBIC) grid2_eval_cubic(g, *force, *beta, value, NULL);
    else grid2_eval(g, *force, *beta, value, NULL);
    return value[ob->channel] * RESIDUAL_SCALE - ob->target;
}

/* Newton's method on R from the least-squares gain's seed, the step halved until the residual falls. Out of
 * range when the solution leaves the calibrated grid or the load lies nearly across the bridge's axis. */
static int solve_one_bridge(const Instance *inst, int channel, double bridge, double kinematic_alpha, double w2,
                            double *force, double *beta, int *iterations)
{
    const Variables *v = &inst->d.v;
    const ModelState *s = &inst->d.s;
    double p_max = s->table.x[s->table.nx - 1], tol = v->tolerance * RESIDUAL_SCALE;
    OneBridge ob = {inst, channel, v->psi1 + 0.5 * kinematic_alpha, v->sheave_mass * w2 * v->sheave_swing_radius,
                    bridge * RESIDUAL_SCALE};
    *iterations = 0;
    double nominal_beta = ob.theta - v->psi2;
    double projection = channel == 0 ? cos(nominal_beta) : sin(nominal_beta);
    double resultant = fabs(projection) > 0.0 ? s->gain[channel] * bridge / projection : NAN;
    if (!(resultant >= v->min_pin_force && resultant <= 1.2 * p_max)) return STATUS_OUT_OF_RANGE;
    bool inside;
    double r = one_bridge_residual(&ob, resultant, force, beta, &inside);
    int it = 0;
    while (fabs(r) >= tol && it < v->max_iterations) {
        it++;
        double h = 1e-6 * p_max, unused_force, unused_beta;
        bool unused_inside;
        double slope = (one_bridge_residual(&ob, resultant + h, &unused_force, &unused_beta, &unused_inside) - r) / h;
        if (!(fabs(slope) > 0.0)) break;
        double step = -r / slope, lambda = 1.0, trial = resultant, r_trial = INFINITY;
        for (int halving = 0; halving < 40; halving++, lambda *= 0.5) {
            trial = fmin(1.2 * p_max, fmax(v->min_pin_force, resultant + lambda * step));
            r_trial = one_bridge_residual(&ob, trial, &unused_force, &unused_beta, &unused_inside);
            if (fabs(r_trial) < fabs(r)) break;
        }
        if (!(fabs(r_trial) < fabs(r))) break; /* no descent left */
        resultant = trial;
        r = r_trial;
    }
    r = one_bridge_residual(&ob, resultant, force, beta, &inside); /* the force and angle at the solution */
    *iterations = it;
    projection = channel == 0 ? cos(*beta) : sin(*beta);
    if (!inside || *force < v->min_pin_force || fabs(projection) < ONE_BRIDGE_MIN_PROJECTION)
        return STATUS_OUT_OF_RANGE;
    return fabs(r) < tol ? STATUS_OK : STATUS_NOT_CONVERGED;
}

/* Stage III: result = (P, beta, Tp, alpha); alpha from the pin (mounting angle psi2 + offset) or,
 * with rope_angle_source 2 and a valid kinematic angle, the given kinematic one. */
static int force_balance(const Instance *inst, double force, double beta, double kinematic_alpha,
                         bool kinematic_ok, double result[4])
{
    const Variables *v = &inst->d.v;
    double magnitude, direction = rope_resultant(inst, force, beta, v->psi2 + angle_correction(inst, force, NULL),
                                                 swing_rate_squared(v), &magnitude);
    double alpha = v->rope_angle_source == ANGLE_KINEMATIC && kinematic_ok ? kinematic_alpha
                                                                            : 2.0 * (direction - v->psi1);
    double half_cos = cos(0.5 * alpha);
    if (!(half_cos > 0.05)) return STATUS_OUT_OF_RANGE; /* alpha near 180 deg */
    result[0] = force;
    result[1] = beta;
    result[2] = magnitude / (2.0 * half_cos);
    result[3] = alpha;
    return STATUS_OK;
}

/* The mounting offset a reading shows: the rope resultant's direction predicted by the kinematics,
 * psi1 + alpha/2, minus the direction the pin reads with the nominal mounting angle psi2. */
static double offset_sample(const Instance *inst, double force, double beta, double kinematic_alpha, double w2)
{
    double magnitude, direction = rope_resultant(inst, force, beta, inst->d.v.psi2, w2, &magnitude);
    return inst->d.v.psi1 + 0.5 * kinematic_alpha - direction;
}

/* Self-calibration: a Kalman filter on x = (mounting offset o, zero-offset angle c at F_ref), the offset a
 * random walk, c constant. Its measurement is one block of samples (alignment_block_time): the bridges
 * averaged over the block, solved once, against the block's mean kinematic angle, y = o + c F_ref / P.
 * Averaging the bridges before the non-linear solve keeps the noise's curvature bias out (it shrinks with
 * the averaged noise's variance); the block's variance is the per-sample one over the block's length, the
 * per-sample one measured online from successive differences of single-sample offsets (independent of the
 * offset and of slow trends). With loads that differ (the empty dipper and the loaded swing) the filter
 * tells the mounting, which turns every load's angle alike, from a zero error, which turns light loads
 * most. */
static void self_calibrate(Instance *inst, const double bridge[2], double raw_force, double raw_beta)
{
    const Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    double w2 = swing_rate_squared(v);
    double dt = v->sample_period, y_raw = offset_sample(inst, raw_force, raw_beta, v->kinematic_rope_angle, w2);
    if (s->alignment_samples > 0) {
        double difference = y_raw - s->last_raw_offset;
        double weight = fmax(1.0 / (double)s->alignment_samples, dt / NOISE_TIME);
        s->noise_var += weight * (0.5 * difference * difference - s->noise_var);
    }
    s->last_raw_offset = y_raw;
    s->alignment_samples++;
    const double values[4] = {bridge[0], bridge[1], v->kinematic_rope_angle, w2};
    for (int k = 0; k < 4; k++) s->block_sum[k] += values[k];
    s->block_count++;
    int block = (int)fmax(1.0, round(v->alignment_block_time / dt));
    if (s->block_count < block) return;
    double mean[4];
    for (int k = 0; k < 4; k++) mean[k] = s->block_sum[k] / s->block_count;
    memset(s->block_sum, 0, sizeof s->block_sum);
    s->block_count = 0;
    double force, beta;
    int unused;
    if (solve_pin(inst, mean, &force, &beta, &unused) != STATUS_OK) return;
    double y = offset_sample(inst, force, beta, mean[2], mean[3]);
    double floor = v->alignment_angle_floor, block_time = block * dt;
    double r = (s->noise_var + floor * floor) / block;
    if (s->alignment_samples < NOISE_WARMUP) r = fmax(r, pow(v->mount_offset_start_sigma, 2)); /* noise not known yet */
    s->align_var[0][0] += v->alignment_drift * v->alignment_drift * block_time / 3600.0;
    double (*P)[2] = s->align_var;
    double h[2] = {1.0, zero_offset_weight(inst, force)};
    double ph[2] = {P[0][0] * h[0] + P[0][1] * h[1], P[1][0] * h[0] + P[1][1] * h[1]};
    double innovation_var = h[0] * ph[0] + h[1] * ph[1] + r, innovation = y - (s->offset + h[1] * s->zero_angle);
    double gain[2] = {ph[0] / innovation_var, ph[1] / innovation_var};
    s->offset += gain[0] * innovation;
    s->zero_angle += gain[1] * innovation;
    for (int i = 0; i < 2; i++)
        for (int j = 0; j < 2; j++) P[i][j] -= gain[i] * ph[j];
    P[0][1] = P[1][0] = 0.5 * (P[0][1] + P[1][0]);
    /* Jump, once converged: the short mean of the innovations leaves zero by more than alignment_jump and
     * 5 sigma (before that, a large innovation is the start's uncertainty, which the filter absorbs). */
    double a = fmin(1.0, block_time / v->alignment_jump_time);
    s->short_mean = s->alignment_status == ALIGNMENT_CONVERGED ? s->short_mean + a * (innovation - s->short_mean) : 0.0;
    s->alignment_blocks++;
    double short_var = innovation_var * a / (2.0 - a), deviation = fabs(s->short_mean);
    if (s->alignment_status == ALIGNMENT_CONVERGED && deviation > v->alignment_jump && deviation > 5.0 * sqrt(short_var)) {
        s->alignment_status = ALIGNMENT_TURNED;
        s->alignment_jumps++;
        s->offset += s->short_mean;
        P[0][0] = pow(v->mount_offset_start_sigma, 2);
        P[0][1] = P[1][0] = 0.0;
    } else if (P[0][0] <= pow(v->alignment_converged, 2)) {
        s->alignment_status = ALIGNMENT_CONVERGED;
    } else if (s->alignment_status != ALIGNMENT_TURNED) {
        s->alignment_status = ALIGNMENT_CONVERGING;
    }
}

/* Stage I: the two loop currents to bridge outputs, the NE 43 check of each; a faulty loop holds its last good
 * bridge output. usable[k]: loop k is in its measuring range. Returns the sample's status (invalid input, then
 * loop fault, then out of range). */
static int read_loops(Instance *inst, double bridge[2], bool usable[2])
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    double vm[2] = {v->Vm_x, v->Vm_y};
    int loop[2], status = STATUS_OK;
    for (int k = 0; k < 2; k++) {
        double current = vm[k] / v->input_resistance;
        loop[k] = classify_current(current);
        bridge[k] = (current - v->current_min) / (v->current_max - v->current_min) * v->span_voltage / v->excitation;
        int channel_status = STATUS_OK;
        if (loop[k] == LOOP_NAN) channel_status = STATUS_INVALID;
        else if (loop[k] == LOOP_FAIL_LOW || loop[k] == LOOP_FAIL_HIGH) channel_status = STATUS_LOOP_FAULT;
        else if (loop[k] != LOOP_OK) channel_status = STATUS_OUT_OF_RANGE;
        static const int rank[] = {0, 1, 2, 0, 3};
        if (rank[channel_status] > rank[status]) status = channel_status;
        bool failed = channel_status == STATUS_INVALID || channel_status == STATUS_LOOP_FAULT;
        if (failed) bridge[k] = s->good_bridge[k];
        else s->good_bridge[k] = bridge[k];
        usable[k] = loop[k] == LOOP_OK;
        s->channel_run[k] = usable[k] ? (s->channel_run[k] < FIR_MAX_TAPS ? s->channel_run[k] + 1 : FIR_MAX_TAPS) : 0;
        /* failed, and its filter not yet flushed since (a loop out of range is a reading beyond the span, e.g. a
         * rope nearly slack: not a failure, and no reason for one bridge) */
        if (failed) s->channel_failed[k] = true;
        else if (s->channel_run[k] > (int)v->fir_order) s->channel_failed[k] = false;
    }
    v->loop_state_x = loop[0];
    v->loop_state_y = loop[1];
    v->bridge_x = bridge[0];
    v->bridge_y = bridge[1];
    return status;
}

/* The kinematic rope angle's history; *delayed: the angle as old as the FIR's delay (half its order,
 * linear phase), *delayed_ok whether there is one. Returns whether the angle now is valid. */
static bool track_kinematic_angle(Instance *inst, double *delayed, bool *delayed_ok)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    bool kinematic_ok = v->kinematic_valid && isfinite(v->kinematic_rope_angle);
    if (kinematic_ok) {
        s->kinematic_head = (s->kinematic_head + 1) % FIR_MAX_TAPS;
        s->kinematic_history[s->kinematic_head] = v->kinematic_rope_angle;
        if (s->kinematic_count < FIR_MAX_TAPS) s->kinematic_count++;
    } else {
        s->kinematic_count = 0;
    }
    int delay = (int)v->fir_order / 2;
    *delayed_ok = kinematic_ok && s->kinematic_count > delay;
    *delayed = *delayed_ok ? s->kinematic_history[(s->kinematic_head - delay + FIR_MAX_TAPS) % FIR_MAX_TAPS] : 0.0;
    return kinematic_ok;
}

/* Whether a bridge alone may give the tension: one_bridge on and a kinematic rope angle to give its direction. */
static bool one_bridge_allowed(const Variables *v, bool kinematic_ok) { return v->one_bridge && kinematic_ok; }

/* filtered_status from the sample's status and the runs of good samples behind the filter. */
static int filtered_status_of(const Instance *inst, int status)
{
    const ModelState *s = &inst->d.s;
    if (status != STATUS_OK && status != STATUS_ONE_BRIDGE) return status;
    return s->good_run <= (int)inst->d.v.fir_order ? STATUS_SETTLING : STATUS_OK;
}

/* The filtered outputs: the FIR on tension and angle (filter_position 1), or on each bridge's last good output,
 * then solved again with the kinematic angle as old as the filter's delay (2): from both bridges once both
 * filters hold their loop's live samples only, else from the one that does (one_bridge). Sets filtered_status. */
static void filter_outputs(Instance *inst, int status, double kinematic_delayed, bool delayed_ok)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    int order = (int)v->fir_order;
    if (v->filter_position == 1) {
        v->rope_tension_filtered = fir_filter(&s->fir_tension, s->good[2]);
        v->rope_angle_filtered = fir_filter(&s->fir_angle, s->good[3]);
        int filtered = filtered_status_of(inst, status);
        v->filtered_status = filtered == STATUS_OK && s->one_bridge_age <= order ? STATUS_ONE_BRIDGE : filtered;
        return;
    }
    double filtered_bridge[2] = {fir_filter(&s->fir_bridge[0], s->good_bridge[0]),
                                 fir_filter(&s->fir_bridge[1], s->good_bridge[1])};
    bool flushed[2] = {s->channel_run[0] > order, s->channel_run[1] > order};
    double filtered_force, filtered_beta, again[4];
    int unused;
    if (flushed[0] && flushed[1]) {
        if (solve_pin(inst, filtered_bridge, &filtered_force, &filtered_beta, &unused) == STATUS_OK &&
            force_balance(inst, filtered_force, filtered_beta, kinematic_delayed, delayed_ok, again) == STATUS_OK) {
            s->good_filtered[0] = again[2];
            s->good_filtered[1] = again[3];
            s->filtered_channel = -1;
        }
        v->filtered_status = filtered_status_of(inst, status);
    } else if (flushed[0] != flushed[1] && s->channel_failed[flushed[0] ? 1 : 0] && status != STATUS_OUT_OF_RANGE &&
               one_bridge_allowed(v, delayed_ok)) {
        int channel = flushed[0] ? 0 : 1; /* the other loop has failed, or is back and its filter not flushed yet */
        int solved = solve_one_bridge(inst, channel, filtered_bridge[channel], kinematic_delayed,
                                      swing_rate_squared(v), &filtered_force, &filtered_beta, &unused);
        if (solved == STATUS_OK)
            solved = force_balance(inst, filtered_force, filtered_beta, kinematic_delayed, true, again);
        if (solved == STATUS_OK) {
            s->good_filtered[0] = again[2];
            s->good_filtered[1] = again[3];
            s->filtered_channel = channel;
            s->filtered_beta = filtered_beta;
            s->filtered_bridge = filtered_bridge[channel];
        }
        v->filtered_status = solved == STATUS_OK ? STATUS_ONE_BRIDGE : solved;
    } else { /* no bridge's filter holds live samples only */
        v->filtered_status = status != STATUS_OK && status != STATUS_ONE_BRIDGE ? status : STATUS_SETTLING;
    }
    v->rope_tension_filtered = s->good_filtered[0];
    v->rope_angle_filtered = s->good_filtered[1];
}

/* The filtered tension's relative error from the angle correction's uncertainty: through the pin's angle
 * (rope_angle_source 1: tan(alpha/2) per radian), none with the kinematic angle from both bridges, and through
 * the bridge's projection with one bridge (tan beta for x, cot beta for y), with that bridge's zero error over its
 * output on top (with both, the zero errors turn the angle: the self-calibration's zero-offset angle). */
static double tension_bias_sigma(const Instance *inst, bool kinematic_tension)
{
    const Variables *v = &inst->d.v;
    const ModelState *s = &inst->d.s;
    double correction_var;
    angle_correction(inst, s->good[0], &correction_var);
    double sd = sqrt(fmax(correction_var, 0.0));
    if (s->filtered_channel >= 0) { /* the filtered tension (or the value it holds) is one bridge's */
        double t = tan(s->filtered_beta), output = fabs(s->filtered_bridge);
        double angle = (s->filtered_channel == 0 ? fabs(t) : 1.0 / fmax(fabs(t), 1e-6)) * sd;
        double zero = v->bridge_zero_sigma * v->span_voltage / v->excitation / fmax(output, 1e-9);
        return fmin(hypot(angle, zero), 1.0);
    }
    return kinematic_tension ? 0.0 : fabs(tan(0.5 * s->good[3])) * sd;
}

/* The raw tension's noise, for the estimators (rope_tension_noise): the second difference of three good samples in a
 * row, relative to the filtered tension, has the variance 6 sigma^2 for a white noise of relative sigma per sample,
 * and next to nothing from the rope's motion (a 1.5 Hz bounce of +-30 % moves it by 0.3 % of the tension). Its mean
 * square, over all samples at first, then exponentially over noise_time, each sample clipped at NOISE_CLIP times the
 * estimate so far (a dig's jumps are not noise). The filtered tension's white equivalent is this raw sigma: the FIR
 * passes the noise's low frequencies, where a swing's information lies, whole. */
#define NOISE_MIN_SAMPLES 100 /* 1 s: before, no figure (0) */
#define NOISE_CLIP 4.0
#define NOISE_TENSION_FLOOR 1e5 /* [N] below, a slack rope: no sample */
static void track_noise(Instance *inst, bool good)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    if (!good || !(v->noise_time > 0.0)) {
        s->tension_run = 0; /* a difference across a fault is not noise */
    } else {
        s->tension_recent[2] = s->tension_recent[1];
        s->tension_recent[1] = s->tension_recent[0];
        s->tension_recent[0] = s->good[2];
        if (s->tension_run < 3) s->tension_run++;
        double reference = fabs(v->rope_tension_filtered);
        if (s->tension_run == 3 && reference > NOISE_TENSION_FLOOR) {
            double d = (s->tension_recent[0] - 2.0 * s->tension_recent[1] + s->tension_recent[2]) / reference;
            double sample = d * d / 6.0;
            if (s->tension_noise_samples >= NOISE_MIN_SAMPLES)
                sample = fmin(sample, NOISE_CLIP * NOISE_CLIP * s->tension_noise_var);
            s->tension_noise_samples++;
            double weight = fmax(1.0 / (double)s->tension_noise_samples, v->sample_period / v->noise_time);
            s->tension_noise_var += weight * (sample - s->tension_noise_var);
        }
    }
    v->rope_tension_noise = s->tension_noise_samples >= NOISE_MIN_SAMPLES ? sqrt(s->tension_noise_var) : 0.0;
}

/* One sample: stage I to III, the filters, the self-calibration. */
static void process_sample(Instance *inst)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    double bridge[2], kinematic_delayed;
    bool usable[2], delayed_ok;
    int status = read_loops(inst, bridge, usable);
    bool kinematic_ok = track_kinematic_angle(inst, &kinematic_delayed, &delayed_ok);

    int iterations = 0;
    double result[4] = {0};
    double raw_force = 0.0, raw_beta = 0.0;
    if (status == STATUS_OK) {
        status = solve_pin(inst, bridge, &raw_force, &raw_beta, &iterations);
        if (status == STATUS_OK)
            status = force_balance(inst, raw_force, raw_beta, v->kinematic_rope_angle, kinematic_ok, result);
    } else if (usable[0] != usable[1] && s->channel_failed[usable[0] ? 1 : 0] && one_bridge_allowed(v, kinematic_ok)) {
        int channel = usable[0] ? 0 : 1; /* the other loop has failed */
        status = solve_one_bridge(inst, channel, bridge[channel], v->kinematic_rope_angle, swing_rate_squared(v),
                                  &raw_force, &raw_beta, &iterations);
        if (status == STATUS_OK)
            status = force_balance(inst, raw_force, raw_beta, v->kinematic_rope_angle, true, result);
        if (status == STATUS_OK) {
            status = STATUS_ONE_BRIDGE;
            if (v->filter_position == 1) {
                s->filtered_channel = channel;
                s->filtered_beta = raw_beta;
                s->filtered_bridge = bridge[channel];
            }
        }
    }
    v->iterations = iterations;
    v->status = status;
    bool good = status == STATUS_OK || status == STATUS_ONE_BRIDGE;
    if (good) {
        memcpy(s->good, result, sizeof result);
        s->have_good = true;
    }
    s->good_run = good ? (s->good_run < FIR_MAX_TAPS ? s->good_run + 1 : FIR_MAX_TAPS) : 0;
    s->one_bridge_age = status == STATUS_ONE_BRIDGE ? 0 : (s->one_bridge_age < FIR_MAX_TAPS ? s->one_bridge_age + 1 : FIR_MAX_TAPS);
    if (v->filter_position == 1 && s->one_bridge_age > (int)v->fir_order) s->filtered_channel = -1; /* flushed */
    /* On a fault every force output holds the last good value (zero before the first one). */
    v->pin_force = s->good[0];
    v->load_angle = s->good[1];
    v->rope_tension = s->good[2];
    v->rope_angle = s->good[3];
    v->wrap_angle = s->have_good ? M_PI - s->good[3] : 0.0;
    filter_outputs(inst, status, kinematic_delayed, delayed_ok);
    track_noise(inst, good);
    if (v->self_calibration && status == STATUS_OK && kinematic_ok && raw_force >= v->alignment_min_force) {
        self_calibrate(inst, bridge, raw_force, raw_beta);
    } else { /* a block holds consecutive good samples only */
        memset(s->block_sum, 0, sizeof s->block_sum);
        s->block_count = 0;
    }
    v->mount_offset = s->offset;
    v->mount_offset_sigma = sqrt(s->align_var[0][0]);
    v->mount_angle = v->psi2 + s->offset;
    v->zero_offset_angle = s->zero_angle;
    v->alignment_status = s->alignment_status;
    v->alignment_jumps = s->alignment_jumps;
    v->alignment_samples = (int32_t)fmin((double)s->alignment_samples, 2147483647.0);
    v->rope_tension_bias_sigma = tension_bias_sigma(inst, v->rope_angle_source == ANGLE_KINEMATIC && kinematic_ok);
}

FmuStatus model_initialize(Instance *inst)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    if (!(v->current_max > v->current_min)) {
        fmu_error(inst, "LoadPinProcessor: current_max must exceed current_min.");
        return FMU_ERROR;
    }
    char path[2 * FMU_STRING_MAX];
    if (!fmu_resource_file(inst, v->calibration_file, "calibration_file", "loadpin_calibration.csv", path, sizeof path) ||
        !calibration_load(inst, path, &s->table))
        return FMU_ERROR;
    const Grid2 *g = &s->table;
    /* Least-squares gains over the grid: Px = Kx Vx, Py = Ky Vy. */
    double sxx[2] = {0, 0}, sxy[2] = {0, 0};
    for (int j = 0; j < g->ny; j++)
        for (int i = 0; i < g->nx; i++) {
            double force[2] = {g->x[i] * cos(g->y[j]), g->x[i] * sin(g->y[j])};
            for (int k = 0; k < 2; k++) {
                sxx[k] += g->f[k][j][i] * g->f[k][j][i];
                sxy[k] += g->f[k][j][i] * force[k];
            }
        }
    if (!(sxx[0] > 0.0 && sxx[1] > 0.0)) {
        fmu_error(inst, "%s: every bridge reading is zero; no gain can be fitted.", path);
        return FMU_ERROR;
    }
    s->gain[0] = sxy[0] / sxx[0];
    s->gain[1] = sxy[1] / sxx[1];
    v->gain_x = s->gain[0];
    v->gain_y = s->gain[1];
    v->calibration_fit_residual = 0.0;
    if (v->table_model == TABLE_CUBIC) {
        if (g->nx < 4 || g->ny < 4) {
            fmu_error(inst, "%s: table_model 2 needs at least 4 loads and 4 rotations, found %d and %d.", path, g->nx,
                      g->ny);
            return FMU_ERROR;
        }
        v->calibration_fit_residual = calibration_fit_cubic(&s->table);
    }
    v->max_pin_force = g->x[g->nx - 1];
    v->grid_loads = g->nx;
    v->grid_angles = g->ny;
    if (!fir_design(&s->fir_tension, v->fir_order, v->fir_cutoff, v->sample_period, v->fir_kaiser_beta)) {
        fmu_error(inst, "LoadPinProcessor: no FIR of order %d with cut-off %g Hz at sample period %g s and Kaiser "
                        "beta %g (order 0..%d, 0 < cut-off < half the sample rate).",
                  (int)v->fir_order, v->fir_cutoff, v->sample_period, v->fir_kaiser_beta, FIR_MAX_TAPS - 1);
        return FMU_ERROR;
    }
    s->fir_angle = s->fir_tension;
    s->fir_bridge[0] = s->fir_bridge[1] = s->fir_tension;
    fmu_event(inst, "calibration table %s: %d loads x %d angles, Kx = %g N, Ky = %g N per V/V.", path, g->nx, g->ny,
              s->gain[0], s->gain[1]);
    s->offset = v->mount_offset_start;
    s->align_var[0][0] = v->mount_offset_start_sigma * v->mount_offset_start_sigma;
    s->align_var[1][1] = v->zero_offset_sigma * v->zero_offset_sigma;
    s->alignment_status = ALIGNMENT_NO_REFERENCE;
    s->filtered_channel = -1;
    s->one_bridge_age = FIR_MAX_TAPS;
    s->start_time = inst->d.time;
    s->next_sample = 1;
    process_sample(inst); /* the sample at the start time */
    return FMU_OK;
}

/* Samples one doStep may take (about 1 s of work here): a longer step is an error, not a hang. */
#define MAX_SAMPLES_PER_DOSTEP 1e6

FmuStatus model_step(Instance *inst, double t, double h)
{
    ModelState *s = &inst->d.s;
    double ts = inst->d.v.sample_period;
    /* Every sample instant start_time + k ts in (t, t + h]; the inputs are held over the step. */
    if (!fmu_samples_bounded(inst, s->start_time, s->next_sample, ts, t + h, MAX_SAMPLES_PER_DOSTEP))
        return FMU_ERROR;
    while (s->start_time + (double)s->next_sample * ts <= t + h + 1e-9 * ts) {
        process_sample(inst);
        s->next_sample++;
    }
    return FMU_OK;
}
