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
       STATUS_SETTLING = 5 /* filtered_status only */ };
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

/* One sample: stage I to III, the filters, the self-calibration. */
/* Stage I: the two loop currents to bridge outputs, the NE 43 check of each; a faulty loop holds the last
 * good bridge outputs. Returns the sample's status (invalid input, then loop fault, then out of range). */
static int read_loops(Instance *inst, double bridge[2])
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
    }
    v->loop_state_x = loop[0];
    v->loop_state_y = loop[1];
    if (status == STATUS_INVALID || status == STATUS_LOOP_FAULT) {
        bridge[0] = s->good_bridge[0];
        bridge[1] = s->good_bridge[1];
    } else {
        s->good_bridge[0] = bridge[0];
        s->good_bridge[1] = bridge[1];
    }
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

/* The filtered outputs: the FIR on tension and angle (filter_position 1), or on the last good bridge
 * outputs, then solved again with the kinematic angle as old as the filter's delay (2). */
static void filter_outputs(Instance *inst, double kinematic_delayed, bool delayed_ok)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    if (v->filter_position == 1) {
        v->rope_tension_filtered = fir_filter(&s->fir_tension, s->good[2]);
        v->rope_angle_filtered = fir_filter(&s->fir_angle, s->good[3]);
        return;
    }
    double filtered_bridge[2] = {fir_filter(&s->fir_bridge[0], s->good_bridge[0]),
                                 fir_filter(&s->fir_bridge[1], s->good_bridge[1])};
    double filtered_force, filtered_beta, again[4];
    int unused;
    if (solve_pin(inst, filtered_bridge, &filtered_force, &filtered_beta, &unused) == STATUS_OK &&
        force_balance(inst, filtered_force, filtered_beta, kinematic_delayed, delayed_ok, again) == STATUS_OK) {
        s->good_filtered[0] = again[2];
        s->good_filtered[1] = again[3];
    }
    v->rope_tension_filtered = s->good_filtered[0];
    v->rope_angle_filtered = s->good_filtered[1];
}

static void process_sample(Instance *inst)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    double bridge[2], kinematic_delayed;
    bool delayed_ok;
    int status = read_loops(inst, bridge);
    bool kinematic_ok = track_kinematic_angle(inst, &kinematic_delayed, &delayed_ok);

    int iterations = 0;
    double result[4] = {0};
    double raw_force = 0.0, raw_beta = 0.0;
    if (status == STATUS_OK) {
        status = solve_pin(inst, bridge, &raw_force, &raw_beta, &iterations);
        if (status == STATUS_OK)
            status = force_balance(inst, raw_force, raw_beta, v->kinematic_rope_angle, kinematic_ok, result);
    }
    v->iterations = iterations;
    v->status = status;
    if (status == STATUS_OK) {
        memcpy(s->good, result, sizeof result);
        s->have_good = true;
    }
    s->good_run = status == STATUS_OK ? (s->good_run < FIR_MAX_TAPS ? s->good_run + 1 : FIR_MAX_TAPS) : 0;
    v->filtered_status = status != STATUS_OK ? status : (s->good_run <= (int)v->fir_order ? STATUS_SETTLING : STATUS_OK);
    /* On a fault every force output holds the last good value (zero before the first one). */
    v->pin_force = s->good[0];
    v->load_angle = s->good[1];
    v->rope_tension = s->good[2];
    v->rope_angle = s->good[3];
    v->wrap_angle = s->have_good ? M_PI - s->good[3] : 0.0;
    filter_outputs(inst, kinematic_delayed, delayed_ok);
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
    double correction_var;
    angle_correction(inst, s->good[0], &correction_var);
    v->alignment_status = s->alignment_status;
    v->alignment_jumps = s->alignment_jumps;
    v->alignment_samples = (int32_t)fmin((double)s->alignment_samples, 2147483647.0);
    bool kinematic_tension = v->rope_angle_source == ANGLE_KINEMATIC && kinematic_ok;
    v->rope_tension_bias_sigma = kinematic_tension ? 0.0 : fabs(tan(0.5 * s->good[3])) * sqrt(fmax(correction_var, 0.0));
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
