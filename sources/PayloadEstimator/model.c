/* PayloadEstimator: a bank of continuous-discrete EKFs, one per payload hypothesis (docs/theory.md section 4).
 *
 * Measurements: q = (theta1, theta2, d3) from the resolvers through the kinematics (theta2 from the
 * rope length), q' from the measured motor speeds. Inputs: swing and crowd torque from the measured
 * armature currents and the saturating torque constant; the hoist either through the drive table
 * Th(i_a, i_f) with the drum's inertia and friction (motor current, Method III) or as the measured rope
 * tension acting directly on the links (Method II). Method III adds the rope tension as a measurement
 * of k (T_h - f_h - J_h theta_h'').
 *
 * Per filter and sample: x- by Ralston's third-order Runge-Kutta method over the sample where filters share a
 * covariance; a filter with its own is linearised where its covariance is, x- = x + phi1(F dt) dt f(x) (and Method
 * III's predicted tension T(x) + dT/dx (x- - x)), one model evaluation a sample instead of three or four;
 * x+ = x- + W^T L^-1 r. Per
 * covariance (each filter its own, or one per group of hypotheses: covariance_groups): P- = Phi P Phi^T + Qd with
 * Phi = expm(F dt) (Taylor to a 1e-12 bound, from F's block structure), F = df/dx exact from the generated
 * partial derivatives at the group's reference filter, Qd the exact white-noise-acceleration covariance (plus
 * the input noise mapped to accelerations), one for every filter, at the measured state; the update
 * P = P- - W^T W, W = L^-1 H P-, S = L L^T.
 * Probabilities in the log domain: log mu_j += log p(r_j), normalised, floored, renormalised.
 * The estimate: sum M_j mu_j (payload_mean), refined by the vertex of the parabola through the
 * accumulated log-likelihoods around their maximum (payload), whose curvature gives payload_sigma.
 * The bank runs during the detected loaded swing and is reset at its start.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi/fmu_glue.h"
#include "lib/drive_model.h"
#include "lib/linalg.h"

enum { METHOD_MOTOR_CURRENT = 1, METHOD_II = 2, METHOD_III = 3 };
enum { STATUS_OK = 0, STATUS_HELD = 1, STATUS_BRAKE = 2, STATUS_INVALID = 3, STATUS_NUMERIC = 4, STATUS_FALLBACK = 5,
       STATUS_EDGE = 6 };
/* pass_flags: what happened in a loaded swing; PASS_UNTRUSTED ones keep the pass out of the truck total. */
enum { PASS_HELD = 1, PASS_BRAKE = 2, PASS_INVALID = 4, PASS_NUMERIC = 8, PASS_FALLBACK = 16, PASS_EDGE = 32 };
#define PASS_UNTRUSTED (PASS_BRAKE | PASS_EDGE)
enum { BANK_PASS = 0, BANK_TARE = 1 };
enum { TARE_OFF = 0, TARE_OWN = 1, TARE_FROM_INPUT = 2 };
enum { TARE_NONE = 0, TARE_CONVERGING = 1, TARE_CONVERGED = 2, TARE_DRIFTED = 3 };
static const int STATUS_FLAG[] = {0, PASS_HELD, PASS_BRAKE, PASS_INVALID, PASS_NUMERIC, PASS_FALLBACK, PASS_EDGE};

/* The sample's status, remembered in the running swing's flags. */
static void set_status(Instance *inst, int status)
{
    inst->d.v.status = status;
    inst->d.s.swing_flags |= STATUS_FLAG[status];
}

typedef struct {
    double swing, crowd, hoist; /* motor torques [N m] (hoist: both motors) */
    double swing_gain, crowd_gain, hoist_gain; /* d torque / d armature current [N m/A] */
    double tension;             /* measured rope tension [N] */
    int method;
} Inputs;

static double friction(double speed, double coulomb, double viscous, double smoothing)
{
    return coulomb * tanh(speed / smoothing) + viscous * speed;
}

/* d friction / d speed */
static double friction_slope(double speed, double coulomb, double viscous, double smoothing)
{
    double t = tanh(speed / smoothing);
    return coulomb * (1.0 - t * t) / smoothing + viscous;
}

static double dot3(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

/* xdot = f(x, u) for payload M, from the generated terms A q'' + h = tau; *tension: the model's rope tension
 * (Method III's measurement). With jacobian (NX x NX, row-major) also F = df/dx, exact from the generated
 * partial derivatives (the chain rule through A^-1: d q''/dx = A^-1 (d tau/dx - dh/dx - dA/dx q'')), and
 * with dtension (NX) dT/dx. */
static bool dynamics(const Instance *inst, const double x[NX], const Inputs *u, double payload, double xdot[NX],
                     double *tension, double *jacobian, double *dtension)
{
    const Variables *v = &inst->d.v;
    const ModelState *s = &inst->d.s;
    const double *q = x, *qd = x + 3;
    const bool partials = jacobian || dtension;
    double t[SHOVEL_PARTIALS];
    if (partials) shovel_dynamics_partials(&s->p, q, qd, payload, t);
    else shovel_dynamics_terms(&s->p, q, qd, payload, t);
    const double *grad = t + SHOVEL_TERM_GRAD, *h = t + SHOVEL_TERM_H;
    const double *dgrad = t + SHOVEL_TERM_DGRAD_DQ; /* dgrad[3 i + k] = d grad_i / d q_k */
    const double curvature = t[SHOVEL_TERM_CURVATURE];
    const double k = v->hoist_ratio, jh = v->hoist_inertia, sr = v->swing_ratio, cr = v->crowd_ratio;
    const bool rope_force = u->method == METHOD_II; /* else the hoist drive through the drum's inertia */
    double A[9], rhs[3];
    memcpy(A, t + SHOVEL_TERM_A, sizeof A);
    rhs[0] = sr * (u->swing - friction(sr * qd[0], v->swing_coulomb, v->swing_viscous, v->friction_speed)) - h[0];
    rhs[1] = -h[1];
    rhs[2] = cr * (u->crowd - friction(cr * qd[2], v->crowd_coulomb, v->crowd_viscous, v->friction_speed)) - h[2];
    const double drum_speed = -k * dot3(grad, qd);
    double fh = 0.0;
    if (rope_force) {
        for (int i = 0; i < 3; i++) rhs[i] -= u->tension * grad[i];
    } else {
        fh = friction(drum_speed, v->hoist_coulomb, v->hoist_viscous, v->friction_speed);
        for (int i = 0; i < 3; i++) {
            for (int j = 0; j < 3; j++) A[3 * i + j] += jh * k * k * grad[i] * grad[j];
            rhs[i] += -k * grad[i] * (u->hoist - fh) - jh * k * k * grad[i] * curvature;
        }
    }
    double chol[9], qdd[3]; /* A is symmetric positive definite: Cholesky */
    if (!mat_cholesky(3, A, chol, NULL)) return false;
    mat_cholesky_solve(3, 1, chol, rhs, qdd);
    if (!(isfinite(qdd[0]) && isfinite(qdd[1]) && isfinite(qdd[2]))) return false;
    for (int i = 0; i < 3; i++) {
        xdot[i] = qd[i];
        xdot[3 + i] = qdd[i];
    }
    if (tension) *tension = k * (u->hoist - fh + jh * k * (dot3(grad, qdd) + curvature));
    if (!partials) return true;
    /* B[i][c] = d rhs_i / d x_c - sum_j dA_ij / dx_c qdd_j; then d qdd / dx = A^-1 B. */
    double B[3 * NX], dfh[NX] = {0};
    const double fh_slope = rope_force ? 0.0 : friction_slope(drum_speed, v->hoist_coulomb, v->hoist_viscous,
                                                              v->friction_speed);
    for (int c = 0; c < 3; c++) {
        const double *dA = t + SHOVEL_TERM_DA_DQ + 9 * c;
        const double dgrad_c[3] = {dgrad[c], dgrad[3 + c], dgrad[6 + c]}; /* d grad / d q_c */
        dfh[c] = fh_slope * -k * dot3(dgrad_c, qd);
        dfh[3 + c] = fh_slope * -k * grad[c];
        for (int i = 0; i < 3; i++) {
            double dq = -t[SHOVEL_TERM_DH_DQ + 3 * i + c], dqd = -t[SHOVEL_TERM_DH_DQD + 3 * i + c];
            if (rope_force) {
                dq -= u->tension * dgrad_c[i];
            } else {
                dq += -k * dgrad_c[i] * (u->hoist - fh) + k * grad[i] * dfh[c] -
                      jh * k * k * (dgrad_c[i] * curvature + grad[i] * t[SHOVEL_TERM_DCURVATURE_DQ + c]);
                dqd += k * grad[i] * dfh[3 + c] - jh * k * k * grad[i] * t[SHOVEL_TERM_DCURVATURE_DQD + c];
            }
            double dA_qdd = dot3(dA + 3 * i, qdd);
            if (!rope_force) /* d (jh k^2 grad grad^T) / d q_c */
                dA_qdd += jh * k * k * (dgrad_c[i] * dot3(grad, qdd) + grad[i] * dot3(dgrad_c, qdd));
            B[i * NX + c] = dq - dA_qdd;
            B[i * NX + 3 + c] = dqd;
        }
    }
    B[0 * NX + 3] -= sr * sr * friction_slope(sr * qd[0], v->swing_coulomb, v->swing_viscous, v->friction_speed);
    B[2 * NX + 5] -= cr * cr * friction_slope(cr * qd[2], v->crowd_coulomb, v->crowd_viscous, v->friction_speed);
    double dqdd[3 * NX];
    mat_cholesky_solve(3, NX, chol, B, dqdd);
    if (jacobian) {
        memset(jacobian, 0, sizeof(double) * NX * NX);
        for (int i = 0; i < 3; i++) {
            jacobian[i * NX + 3 + i] = 1.0;
            memcpy(jacobian + (3 + i) * NX, dqdd + i * NX, sizeof(double) * NX);
        }
    }
    if (dtension)
        for (int c = 0; c < NX; c++) {
            double dgrad_qdd = c < 3 ? dgrad[c] * qdd[0] + dgrad[3 + c] * qdd[1] + dgrad[6 + c] * qdd[2] : 0.0;
            double dcurvature = t[c < 3 ? SHOVEL_TERM_DCURVATURE_DQ + c : SHOVEL_TERM_DCURVATURE_DQD + c - 3];
            double grad_dqdd = grad[0] * dqdd[c] + grad[1] * dqdd[NX + c] + grad[2] * dqdd[2 * NX + c];
            dtension[c] = k * (-dfh[c] + jh * k * (dgrad_qdd + grad_dqdd + dcurvature));
        }
    return true;
}

/* x(t + dt) by Ralston's third-order Runge-Kutta method from x, whose derivative k1 the caller has: three model
 * evaluations, not RK4's four, and over the operating range as close to the exact flow as RK4 (at most 6 % of the
 * process noise's standard deviation a sample, like RK4; docs/estimator.md, tests/test_estimator.py). */
static bool rk3(const Instance *inst, const double x[NX], const double k1[NX], const Inputs *u, double payload,
                double dt, double out[NX])
{
    double k2[NX], k3[NX], y[NX];
    for (int i = 0; i < NX; i++) y[i] = x[i] + 0.5 * dt * k1[i];
    if (!dynamics(inst, y, u, payload, k2, NULL, NULL, NULL)) return false;
    for (int i = 0; i < NX; i++) y[i] = x[i] + 0.75 * dt * k2[i];
    if (!dynamics(inst, y, u, payload, k3, NULL, NULL, NULL)) return false;
    for (int i = 0; i < NX; i++) out[i] = x[i] + dt / 9.0 * (2.0 * k1[i] + 3.0 * k2[i] + 4.0 * k3[i]);
    return true;
}

/* Bounce frequency [rad/s] of the suspended mass (what the mean tension holds) on the rope's spring EA / L. */
static double bounce_frequency(const Instance *inst, double rope_length)
{
    const ModelState *s = &inst->d.s;
    double suspended = fmax(s->tension_mean, 1e4) / s->p.gravity;
    return sqrt(inst->d.v.rope_stiffness / (fmax(rope_length, 1.0) * suspended));
}

/* The rope tension's running mean (the static stretch) and its bounce: a band-pass (peak gain 1, quality
 * BOUNCE_Q) at the bounce frequency of the latest sample's rope length, so the load pin's broadband noise
 * and the slow dynamic load of the swing stay out, and the running variance of its output. */
#define BOUNCE_Q 2.0
static void track_tension(Instance *inst, double tension, double dt)
{
    const Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    if (!s->tension_started) {
        s->tension_mean = tension;
        memset(s->bounce_in, 0, sizeof s->bounce_in);
        memset(s->bounce_out, 0, sizeof s->bounce_out);
        s->tension_var = 0.0;
        s->tension_started = true;
    }
    s->tension_mean += (1.0 - exp(-dt / v->bounce_time)) * (tension - s->tension_mean);
    double w0 = fmin(bounce_frequency(inst, s->rope_length) * dt, 0.5 * M_PI), alpha = sin(w0) / (2.0 * BOUNCE_Q);
    double x = tension - s->tension_mean;
    double y = (alpha * x - alpha * s->bounce_in[1] + 2.0 * cos(w0) * s->bounce_out[0] -
                (1.0 - alpha) * s->bounce_out[1]) / (1.0 + alpha);
    s->bounce_in[1] = s->bounce_in[0];
    s->bounce_in[0] = x;
    s->bounce_out[1] = s->bounce_out[0];
    s->bounce_out[0] = y;
    s->tension_var += (1.0 - exp(-dt / (2.0 * v->bounce_time))) * (y * y - s->tension_var);
}

/* Variance of the rope tension's bounce [N^2]: the band's variance less what the load pin's white noise
 * (tension_noise) leaves in it, the band-pass's noise gain alpha / (1 + alpha) of the noise's variance. */
static double bounce_variance(const Instance *inst)
{
    const Variables *v = &inst->d.v;
    const ModelState *s = &inst->d.s;
    if (!v->bounce_allowance) return 0.0;
    double w0 = fmin(bounce_frequency(inst, s->rope_length) * v->sample_period, 0.5 * M_PI);
    double alpha = sin(w0) / (2.0 * BOUNCE_Q), noise = v->tension_noise * s->tension_mean;
    return fmax(0.0, s->tension_var - noise * noise * alpha / (1.0 + alpha));
}

/* Measurement vector z and its noise variances from the resolvers and speeds; false if inconsistent.
 * The hoist resolver and motor speed measure the drum: the rope's length is that plus its stretch, whose
 * static part (T L / EA at the tension's running mean) can be corrected and whose dynamic part (the
 * bounce) is the same unknown for every hypothesis: measurement noise of its rms (docs/estimator.md). */
static bool measure(Instance *inst, double z[7], double r_diag[7])
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    const double to_rad = 2.0 * M_PI / v->resolver_counts_per_rev, k = v->hoist_ratio;
    double theta1 = v->swing_resolver * to_rad / v->swing_ratio, d3 = v->crowd_resolver * to_rad / v->crowd_ratio;
    double target = s->rope_reference - v->hoist_resolver * to_rad / k;
    double compliance = 1.0 / v->rope_stiffness; /* [1/N] */
    double static_stretch = v->stretch_correction ? (s->tension_mean - v->resolver_reference_tension) * compliance : 0.0;
    double q[3] = {theta1, s->theta2_guess, d3}, zero[3] = {0, 0, 0}, rope[8];
    bool converged = false;
    for (int it = 0; it < 30 && !converged; it++) {
        shovel_rope(&s->p, q, zero, rope);
        /* The geometric rope length grows by the stretch beyond the resolver's reference. */
        double residual = rope[SHOVEL_ROPE_LENGTH] -
                          (target + static_stretch * (v->cabin_leg_length + rope[SHOVEL_ROPE_LENGTH]));
        if (!(fabs(rope[SHOVEL_ROPE_GRAD_THETA2]) > 1e-9)) return false;
        q[1] -= residual / rope[SHOVEL_ROPE_GRAD_THETA2];
        converged = fabs(residual) < 1e-10;
    }
    if (!converged || !isfinite(q[1])) return false;
    s->theta2_guess = q[1];
    shovel_rope(&s->p, q, zero, rope);
    v->rope_angle_kinematic = rope[SHOVEL_ROPE_ALPHA];
    v->kinematic_valid = true;
    double g2 = rope[SHOVEL_ROPE_GRAD_THETA2], g3 = rope[SHOVEL_ROPE_GRAD_D3];
    double w1 = v->swing_speed / v->swing_ratio, v3 = v->crowd_speed / v->crowd_ratio;
    double w2 = (-v->hoist_speed / k - g3 * v3) / g2;
    /* The bounce: the stretch's rms and its rate's at the bounce frequency sqrt(EA / (L m)), m the
     * suspended mass that the mean tension holds. */
    double length = v->cabin_leg_length + rope[SHOVEL_ROPE_LENGTH];
    double bounce = sqrt(bounce_variance(inst)) * length * compliance; /* [m] */
    v->rope_bounce = bounce;
    double bounce_rate = bounce * bounce_frequency(inst, length); /* [m/s] */
    s->rope_length = length;
    const double values[6] = {q[0], q[1], q[2], w1, w2, v3};
    memcpy(z, values, sizeof values);
    /* Resolver quantisation (uniform over one count) plus angle_noise, at the motor shafts. */
    double an = to_rad * to_rad / 12.0 + v->angle_noise * v->angle_noise, sn = v->speed_noise * v->speed_noise;
    r_diag[0] = an / (v->swing_ratio * v->swing_ratio);
    r_diag[1] = an / (k * k * g2 * g2) + bounce * bounce / (g2 * g2);
    r_diag[2] = an / (v->crowd_ratio * v->crowd_ratio);
    r_diag[3] = sn / (v->swing_ratio * v->swing_ratio);
    r_diag[4] = sn / (k * k * g2 * g2) + bounce_rate * bounce_rate / (g2 * g2) + g3 * g3 * sn / (v->crowd_ratio * v->crowd_ratio * g2 * g2);
    r_diag[5] = sn / (v->crowd_ratio * v->crowd_ratio);
    return true; /* z[6], the rope tension, is set once the input method is chosen */
}

/* The bank's covariances (docs/estimator.md): the hypotheses in covariance_groups contiguous groups, each with one
 * covariance P and one gain. Group g holds filters group_start(g) .. group_start(g + 1) - 1. covariance_groups 0:
 * by the bank's input method, one for Method II (as accurate as every filter its own: the payload shows in the
 * innovations), every filter its own where the drive torque is the input (one covariance biased those). */
static int groups(const Instance *inst)
{
    const ModelState *s = &inst->d.s;
    int count = inst->d.v.covariance_groups > 0 ? inst->d.v.covariance_groups : (s->bank_method == METHOD_II ? 1 : s->n);
    return count < s->n ? count : s->n;
}

static int group_start(const Instance *inst, int g) { return g * inst->d.s.n / groups(inst); }

/* A bank's covariance at its start (and a failed group's): four times the measurement's. */
static void reset_covariance(double P[NX * NX], const double r_diag[7])
{
    memset(P, 0, sizeof(double) * NX * NX);
    for (int i = 0; i < NX; i++) P[i * NX + i] = 4.0 * r_diag[i];
}

static void reset_bank(Instance *inst, const double z[7], const double r_diag[7], int mode)
{
    ModelState *s = &inst->d.s;
    s->bank_mode = mode;
    memcpy(s->bank_hypothesis, mode == BANK_TARE ? s->tare_hypothesis : s->hypothesis, sizeof s->bank_hypothesis);
    for (int j = 0; j < s->n; j++) {
        Filter *f = &s->filter[j];
        memset(f, 0, sizeof *f);
        memcpy(f->x, z, sizeof f->x);
        f->log_mu = -log((double)s->n);
    }
    for (int g = 0; g < groups(inst); g++) {
        reset_covariance(s->group_P[g], r_diag);
        s->group_reference[g] = (group_start(inst, g) + group_start(inst, g + 1)) / 2; /* its middle */
    }
    s->bank_running = true;
    s->at_edge = false;
    s->nis_sum = 0.0;
    s->nis_count = 0;
}

/* The process noise Qd over dt, one for every filter, at the measured state x: white acceleration of density
 * Qc (accel_noise_*) plus the input noise (measured currents; Method II: the measured tension) mapped to the
 * accelerations, Qc += A^-1 b b^T A^-1 var dt per input, with A at one reference mass (the bank's middle
 * hypothesis): were it each filter's own M (or state), a heavier hypothesis would expect less noise and win
 * through log det S, a bias towards heavy payloads. Qc is integrated exactly over dt (white-noise acceleration).
 * The swing and crowd torques carry their friction's uncertainty too: the model's friction at the state's
 * speed times friction_uncertainty, an error that persists (friction_time), entered with the density of a
 * first-order process of that variance and time constant at low frequency, 2 sigma^2 tau. */
static bool process_noise(const Instance *inst, const double x[NX], const Inputs *u, double dt, double Qd[NX * NX])
{
    const Variables *v = &inst->d.v;
    const ModelState *s = &inst->d.s;
    double Qc[9] = {0};
    Qc[0] = v->accel_noise_swing * v->accel_noise_swing;
    Qc[4] = v->accel_noise_handle * v->accel_noise_handle;
    Qc[8] = v->accel_noise_crowd * v->accel_noise_crowd;
    double A[9], rope[8], x3[3];
    shovel_mass_matrix(&s->p, x, s->bank_hypothesis[s->n / 2], A);
    shovel_rope(&s->p, x, x + 3, rope);
    const double *grad = rope + SHOVEL_ROPE_GRAD_THETA1, k = v->hoist_ratio;
    if (u->method != METHOD_II)
        for (int r = 0; r < 3; r++)
            for (int c = 0; c < 3; c++) A[3 * r + c] += v->hoist_inertia * k * k * grad[r] * grad[c];
    const double sigma_i = v->current_noise, *qd = x + 3;
    const double friction_var = 2.0 * v->friction_time / dt * v->friction_uncertainty * v->friction_uncertainty;
    const double swing_friction = friction(v->swing_ratio * qd[0], v->swing_coulomb, v->swing_viscous, v->friction_speed);
    const double crowd_friction = friction(v->crowd_ratio * qd[2], v->crowd_coulomb, v->crowd_viscous, v->friction_speed);
    const double gains[2] = {u->swing_gain, u->crowd_gain}, frictions[2] = {swing_friction, crowd_friction};
    double torque_sd[3]; /* the drive torque inputs' standard deviations per sample [N m] */
    for (int i = 0; i < 2; i++)
        torque_sd[i] = sqrt(gains[i] * gains[i] * sigma_i * sigma_i + friction_var * frictions[i] * frictions[i]);
    torque_sd[2] = u->hoist_gain * sigma_i; /* the hoist's friction is not inflated: see friction_uncertainty */
    double inputs[4][4] = {
        /* generalized force per unit input (3), input standard deviation */
        {v->swing_ratio, 0.0, 0.0, torque_sd[0]},
        {0.0, 0.0, v->crowd_ratio, torque_sd[1]},
        {-k * grad[0], -k * grad[1], -k * grad[2], u->method == METHOD_II ? 0.0 : torque_sd[2]},
        {-grad[0], -grad[1], -grad[2], u->method == METHOD_II ? v->tension_noise * u->tension : 0.0}};
    double chol[9];
    if (!mat_cholesky(3, A, chol, NULL)) return false;
    for (int i = 0; i < 4; i++) {
        if (inputs[i][3] == 0.0) continue;
        mat_cholesky_solve(3, 1, chol, inputs[i], x3);
        double var = inputs[i][3] * inputs[i][3] * dt; /* white per sample: density var * dt */
        for (int r = 0; r < 3; r++)
            for (int c = 0; c < 3; c++) Qc[3 * r + c] += var * x3[r] * x3[c];
    }
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) {
            double q = Qc[3 * r + c];
            Qd[r * NX + c] = q * dt * dt * dt / 3.0;
            Qd[r * NX + 3 + c] = Qd[(3 + r) * NX + c] = q * dt * dt / 2.0;
            Qd[(3 + r) * NX + 3 + c] = q * dt;
        }
    return true;
}

/* Phi's truncation error bound (relative): the Taylor degree is chosen for it (linalg.h); against scipy's
 * expm over the operating range the error is at most 4e-13 (tests/test_linalg.py). */
#define PHI_TOLERANCE 1e-12

/* A group's reference filter linearised at its state x: f(x), the model's rope tension there and its row dT/dx
 * (Method III), and, where every filter has its own covariance (``linearised``), the step of the linearised
 * dynamics over the sample, x- - x = phi1(F dt) dt f(x), and the tension predicted with it. */
typedef struct {
    bool linearised;
    double f0[NX], tension, tension_row[NX], step[NX];
} Reference;

/* F = df/dx at x and Phi = expm(F dt), F = [[0, I], [d q''/dq, d q''/dq']], Phi (and the linearised step) from its
 * lower block row; Method III's (m == 7) tension row. */
static bool transition(const Instance *inst, const double x[NX], const Inputs *u, double M, double dt, int m,
                       Reference *ref, double Phi[NX * NX])
{
    double F[NX * NX];
    return dynamics(inst, x, u, M, ref->f0, &ref->tension, F, m == 7 ? ref->tension_row : NULL) &&
           mat_expm_second_order(3, F + 3 * NX, ref->linearised ? ref->f0 : NULL, dt, PHI_TOLERANCE, Phi, ref->step);
}

/* P- = Phi P Phi^T + Qd */
static void propagate(const double Phi[NX * NX], const double P[NX * NX], const double Qd[NX * NX],
                      double P_pred[NX * NX])
{
    double T1[NX * NX];
    mat_mul(NX, NX, NX, Phi, P, T1);
    mat_mul_bt_symmetric(NX, NX, T1, Phi, P_pred); /* Phi P Phi^T is symmetric */
    for (int i = 0; i < NX * NX; i++) P_pred[i] += Qd[i];
}

/* The innovation r = z - h(x-) for payload M: the state itself, and (Method III, m == 7) the rope tension
 * against the model's at x- (z[6] the measured one, held on a short dropout). */
static bool innovation(const Instance *inst, const Inputs *u, double M, const double x_pred[NX], const double z[7],
                       int m, double r[7])
{
    for (int i = 0; i < NX; i++) r[i] = z[i] - x_pred[i];
    if (m == 7) {
        double xdot[NX], tension;
        if (!dynamics(inst, x_pred, u, M, xdot, &tension, NULL, NULL)) return false;
        r[6] = z[6] - tension;
    }
    return true;
}

/* The update's gain from P- for H = [I; h] (h: Method III's tension row dT/dx, m == 7): S = H P- H^T + R = L L^T
 * (Cholesky), W = L^-1 H P-, and P = P- - W^T W (the optimal gain's covariance, symmetric and computed as
 * such). P H^T = [P | P h^T] and S are written out rather than multiplied by the identity; each size its own
 * call, so the inline kernels unroll for it. */
typedef struct {
    int m;
    double chol[49], W[7 * NX], logdet;
} Gain;

static bool make_gain(const double P_pred[NX * NX], const double h[NX], const double r_diag[7], int m, Gain *g,
                      double P[NX * NX])
{
    double Ph[NX] = {0}, HP[7 * NX], S[49]; /* H P- (m x NX) and S */
    if (m == 7)
        for (int a = 0; a < NX; a++) Ph[a] = dot3(P_pred + a * NX, h) + dot3(P_pred + a * NX + 3, h + 3);
    memcpy(HP, P_pred, sizeof(double) * NX * NX);
    if (m == 7) memcpy(HP + 6 * NX, Ph, sizeof Ph); /* h P- = (P- h^T)^T, P- symmetric */
    for (int a = 0; a < NX; a++) {
        for (int b = 0; b < NX; b++) S[a * m + b] = P_pred[a * NX + b];
        if (m == 7) S[a * m + 6] = S[6 * m + a] = Ph[a];
    }
    if (m == 7) S[48] = dot3(h, Ph) + dot3(h + 3, Ph + 3);
    for (int i = 0; i < m; i++) S[i * m + i] += r_diag[i];
    g->m = m;
    if (m == 7) {
        if (!mat_cholesky(7, S, g->chol, &g->logdet)) return false;
        mat_forward_solve(7, NX, g->chol, HP, g->W);
    } else {
        if (!mat_cholesky(6, S, g->chol, &g->logdet)) return false;
        mat_forward_solve(6, NX, g->chol, HP, g->W);
    }
    for (int a = 0; a < NX; a++)
        for (int b = a; b < NX; b++) {
            double sum = P_pred[a * NX + b];
            for (int c = 0; c < m; c++) sum -= g->W[c * NX + a] * g->W[c * NX + b];
            P[a * NX + b] = P[b * NX + a] = sum;
        }
    return true;
}

/* The state's update for innovation r: with w = L^-1 r, x = x- + W^T w (the gain P- H^T S^-1 applied to r),
 * the NIS r^T S^-1 r = |w|^2 and the log-likelihood of r. */
static bool apply_gain(const Gain *g, const double x_pred[NX], const double r[7], double x[NX], double *nis,
                       double *loglik)
{
    const int m = g->m;
    double w[7];
    if (m == 7) mat_forward_solve(7, 1, g->chol, r, w);
    else mat_forward_solve(6, 1, g->chol, r, w);
    for (int i = 0; i < NX; i++) {
        double dx = 0.0;
        for (int c = 0; c < m; c++) dx += g->W[c * NX + i] * w[c];
        x[i] = x_pred[i] + dx;
    }
    *nis = 0.0;
    for (int i = 0; i < m; i++) *nis += w[i] * w[i];
    *loglik = -0.5 * (*nis + g->logdet + m * log(2.0 * M_PI));
    return isfinite(*loglik);
}


/* Group g's gain: its P- = Phi P Phi^T + Qd with Phi = expm(F dt), F exact at the state of its reference filter
 * (the group's likeliest at the previous sample; its middle after a reset) for that filter's payload, and
 * Method III's tension row of H there too, where the partials are evaluated anyway (the dynamics move the state
 * by one sample's motion before the update, docs/estimator.md); P updated; ref: the reference's linearisation. */
static bool group_gain(Instance *inst, int g, const Inputs *u, const double r_diag[7], int m, double dt,
                       const double Qd[NX * NX], Gain *gain, Reference *ref)
{
    ModelState *s = &inst->d.s;
    const int j = s->group_reference[g];
    double Phi[NX * NX], P_pred[NX * NX];
    if (!transition(inst, s->filter[j].x, u, s->bank_hypothesis[j], dt, m, ref, Phi)) return false;
    propagate(Phi, s->group_P[g], Qd, P_pred);
    return make_gain(P_pred, ref->tension_row, r_diag, m, gain, s->group_P[g]);
}

/* Filter j with its group's gain: the prediction, the innovation, the state's update and the log-likelihood;
 * ref: its linearisation where it is its group's reference, else NULL. A filter with a covariance of its own is
 * linearised where its F is taken, as its covariance is: x- = x + phi1(F dt) dt f(x), and Method III's predicted
 * tension T(x) + dT/dx (x- - x): one model evaluation a sample where RK3 and the tension at x- take three more.
 * Against the exact flow over the operating range, 95 % of states within 0.25 % of the process noise's sigma, at
 * most 30 % where the crowd reverses within the sample (RK3: 6 %), the tension within 1.1 % of its noise's
 * (docs/estimator.md). A filter sharing its group's covariance is predicted by RK3 from x (f(x): the reference's
 * where it is one) and its tension evaluated at x-. False on a numerical failure. */
static bool filter_step(Instance *inst, int j, const Inputs *u, const double z[7], int m, double dt,
                        const Gain *gain, const Reference *ref, double *loglik)
{
    ModelState *s = &inst->d.s;
    Filter *f = &s->filter[j];
    const double M = s->bank_hypothesis[j];
    double k1[NX], x_pred[NX], r[7];
    if (ref && ref->linearised) {
        for (int i = 0; i < NX; i++) {
            x_pred[i] = f->x[i] + ref->step[i];
            r[i] = z[i] - x_pred[i];
        }
        if (m == 7) r[6] = z[6] - (ref->tension + dot3(ref->tension_row, ref->step) + dot3(ref->tension_row + 3, ref->step + 3));
        return apply_gain(gain, x_pred, r, f->x, &f->nis, loglik);
    }
    if (ref) memcpy(k1, ref->f0, sizeof k1);
    else if (!dynamics(inst, f->x, u, M, k1, NULL, NULL, NULL)) return false;
    return rk3(inst, f->x, k1, u, M, dt, x_pred) && innovation(inst, u, M, x_pred, z, m, r) &&
           apply_gain(gain, x_pred, r, f->x, &f->nis, loglik);
}

/* Probabilities, the weighted mean and the refined (log-likelihood vertex) estimate. */
static void estimate(Instance *inst)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    int n = s->n, best = 0;
    double mean = 0.0, spread = 0.0;
    for (int j = 0; j < n; j++) {
        double mu = exp(s->filter[j].log_mu);
        mean += s->bank_hypothesis[j] * mu;
        if (s->filter[j].loglik > s->filter[best].loglik) best = j;
    }
    for (int j = 0; j < n; j++) spread += exp(s->filter[j].log_mu) * pow(s->bank_hypothesis[j] - mean, 2);
    spread = sqrt(spread);
    double payload = s->bank_hypothesis[best], sigma = spread;
    if (best > 0 && best < n - 1) {
        double m1 = s->bank_hypothesis[best - 1], m2 = s->bank_hypothesis[best], m3 = s->bank_hypothesis[best + 1];
        double l1 = s->filter[best - 1].loglik, l2 = s->filter[best].loglik, l3 = s->filter[best + 1].loglik;
        double a = ((l3 - l2) / (m3 - m2) - (l2 - l1) / (m2 - m1)) / (m3 - m1);
        double b = (l2 - l1) / (m2 - m1) - a * (m1 + m2);
        if (a < 0.0) {
            payload = fmin(m3, fmax(m1, -b / (2.0 * a)));
            sigma = sqrt(-1.0 / (2.0 * a));
        }
    }
    double nis = 0.0;
    int likeliest = 0;
    for (int j = 0; j < n; j++) {
        v->probability[j] = exp(s->filter[j].log_mu);
        nis += v->probability[j] * s->filter[j].nis;
        if (s->filter[j].log_mu > s->filter[likeliest].log_mu) likeliest = j;
    }
    if (s->bank_mode == BANK_PASS) v->nis = nis;
    s->nis_sum += nis;
    s->nis_count++;
    memcpy(v->state, s->filter[likeliest].x, sizeof v->state);
    /* The equivalent attachment mass: gravity on the handle is affine in the payload, h2(M) = h2(0) + M dh2/dM,
     * and the rope tension holds it, so T is proportional to M + M0 with M0 = h2(0) / (dh2/dM). */
    double zero[3] = {0, 0, 0}, h0[3], h1[3], probe = 1000.0;
    shovel_bias(&s->p, s->filter[likeliest].x, zero, 0.0, h0);
    shovel_bias(&s->p, s->filter[likeliest].x, zero, probe, h1);
    s->attachment_mass = fabs(h1[1] - h0[1]) > 0.0 ? h0[1] / ((h1[1] - h0[1]) / probe) : 0.0;
    /* The statistical spread, widened when the innovations are larger than the filters expect (NIS above
     * its expectation m), and the systematic errors on the equivalent suspended mass. */
    double nis_ratio = s->nis_count > 0 ? s->nis_sum / (double)s->nis_count / (double)v->measurements : 1.0;
    double suspended = fmax(payload + s->attachment_mass, 0.0);
    double bias = v->method_used == METHOD_MOTOR_CURRENT ? 0.0 : v->rope_tension_bias_sigma;
    double systematic = hypot(bias, v->model_error) * suspended;
    double total = sqrt(sigma * sigma * fmax(1.0, nis_ratio) + systematic * systematic);
    bool edge = best == 0 || best == n - 1; /* the likelihood still rises at the range's end: beyond it */
    if (s->bank_mode == BANK_TARE) {
        s->tare_estimate = payload;
        s->tare_estimate_sigma = total;
        s->tare_edge = edge;
        return;
    }
    /* A loaded swing: less the tare (the empty attachment's difference from the model, in payload terms). */
    s->sigma_statistical = sigma;
    s->payload = payload - s->tare;
    s->sigma = sqrt(total * total + s->tare_var);
    s->mean = mean - s->tare;
    s->at_edge = edge; /* flags the pass when its final estimate is there (early samples may touch it) */
    if (edge && v->status == STATUS_OK) v->status = STATUS_EDGE;
}

static void update_bank(Instance *inst, const Inputs *u, const double z[7], const double r_diag[7], int m, double dt)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    double max_log = -INFINITY, Qd[NX * NX];
    const bool noise_ok = process_noise(inst, z, u, dt, Qd); /* at the measured state: the same for every filter */
    const bool linearised = groups(inst) == s->n; /* every filter its own covariance, its own linearisation */
    for (int g = 0; g < groups(inst); g++) {
        Gain gain;
        Reference ref = {.linearised = linearised};
        const bool gain_ok = noise_ok && group_gain(inst, g, u, r_diag, m, dt, Qd, &gain, &ref);
        if (!gain_ok) reset_covariance(s->group_P[g], r_diag);
        for (int j = group_start(inst, g); j < group_start(inst, g + 1); j++) {
            double ll;
            if (!gain_ok || !filter_step(inst, j, u, z, m, dt, &gain, j == s->group_reference[g] ? &ref : NULL, &ll)) {
                /* A failed filter restarts from the measurement, with the lowest probability. */
                memcpy(s->filter[j].x, z, sizeof s->filter[j].x);
                ll = -1e6;
                set_status(inst, STATUS_NUMERIC);
            }
            s->filter[j].loglik += ll;
            s->filter[j].log_mu += ll;
            max_log = fmax(max_log, s->filter[j].log_mu);
        }
    }
    /* Normalise in the log domain, floor, renormalise. */
    double sum = 0.0;
    for (int j = 0; j < s->n; j++) sum += exp(s->filter[j].log_mu - max_log);
    double log_floor = log(fmax(v->probability_floor, 1e-300)), total = 0.0;
    for (int j = 0; j < s->n; j++) {
        s->filter[j].log_mu = fmax(s->filter[j].log_mu - max_log - log(sum), log_floor);
        total += exp(s->filter[j].log_mu);
    }
    for (int j = 0; j < s->n; j++) s->filter[j].log_mu -= log(total);
    for (int g = 0; g < groups(inst); g++) { /* each group's likeliest: its next reference */
        int *ref = &s->group_reference[g];
        *ref = group_start(inst, g);
        for (int j = *ref + 1; j < group_start(inst, g + 1); j++)
            if (s->filter[j].log_mu > s->filter[*ref].log_mu) *ref = j;
    }
    estimate(inst);
}

/* Swing phases from the measured swing speed and rope tension. */
static void detect(Instance *inst, double swing_speed, double tension, double dt, bool *swing_started, bool *swing_ended,
                   bool *return_started, bool *return_ended)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    double speed = fabs(swing_speed);
    *swing_started = *swing_ended = *return_started = *return_ended = false;
    s->stop_timer = speed < v->swing_stop_speed ? s->stop_timer + dt : 0.0;
    s->moved = fmax(s->moved, speed);
    switch (s->phase) {
    case DETECT_WAITING:
        if (speed > v->swing_start_speed) {
            s->phase = DETECT_LOADED_SWING;
            s->moved = speed;
            *swing_started = true;
        }
        break;
    case DETECT_LOADED_SWING:
        if (s->stop_timer >= v->swing_stop_time && s->moved > v->swing_start_speed) {
            s->phase = DETECT_AT_TRUCK;
            s->tension_at_stop = tension;
            *swing_ended = true;
        }
        break;
    case DETECT_AT_TRUCK: /* the dump, or (an empty dipper has nothing to dump) the swing back */
        if (tension < v->dump_fraction * s->tension_at_stop || speed > v->swing_start_speed) {
            s->phase = DETECT_RETURNING;
            s->moved = 0.0;
        }
        break;
    default: /* returning: the dipper is empty */
        if (!s->return_moving && speed > v->swing_start_speed) {
            s->return_moving = true;
            *return_started = true;
        }
        if (s->stop_timer >= v->swing_stop_time && s->moved > v->swing_start_speed) {
            s->phase = DETECT_WAITING;
            *return_ended = s->return_moving;
            s->return_moving = false;
        }
    }
}

/* The tare: a Kalman filter on the empty attachment's difference from the model, in payload terms, from
 * the empty return swings' estimates (a random walk of tare_drift per swing: wear, carry-back). */
static void update_tare(Instance *inst)
{
    const Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    if (s->tare_edge || (s->swing_flags & PASS_UNTRUSTED)) return; /* not a usable empty swing */
    double r = s->tare_estimate_sigma * s->tare_estimate_sigma;
    s->tare_var += v->tare_drift * v->tare_drift;
    double gain = s->tare_var / (s->tare_var + r);
    s->tare += gain * (s->tare_estimate - s->tare);
    s->tare_var *= 1.0 - gain;
    s->tare_count++;
    if (fabs(s->tare - v->tare_start) > v->tare_drift_limit) s->tare_status = TARE_DRIFTED;
    else s->tare_status = sqrt(s->tare_var) <= v->tare_converged ? TARE_CONVERGED : TARE_CONVERGING;
}

static void write_outputs(Instance *inst)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    v->payload = s->payload;
    v->payload_sigma = s->sigma;
    v->payload_sigma_statistical = s->sigma_statistical;
    v->attachment_mass = s->attachment_mass;
    v->pass_flags = s->pass_flags;
    v->pass_trusted = s->pass_trusted;
    v->pass_method = s->pass_method;
    v->truck_untrusted_passes = s->truck_untrusted;
    v->tare = s->tare;
    v->tare_sigma = sqrt(s->tare_var);
    v->tare_count = s->tare_count;
    v->tare_status = s->tare_status;
    v->payload_mean = s->mean;
    v->pass_payload = s->pass_payload;
    v->pass_payload_sigma = s->pass_sigma;
    v->pass_count = s->pass_count;
    v->truck_payload = s->truck_payload;
    v->truck_remaining = v->truck_target - s->truck_payload;
    double remaining = fmax(0.0, v->truck_remaining);
    v->last_pass_advice = remaining <= v->dipper_capacity ? remaining : v->dipper_capacity;
    v->phase_detected = s->phase;
}

/* The drives' torques and their gains per ampere (for the input noise) from the measured currents, the
 * field currents low-passed (field_filter_time). */
static Inputs drive_inputs(Instance *inst, double dt)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    const double fields[3] = {v->swing_field, v->crowd_field, v->hoist_field};
    double a = v->field_filter_time > 0.0 ? 1.0 - exp(-dt / v->field_filter_time) : 1.0;
    for (int i = 0; i < 3; i++) s->field[i] = s->field_started ? s->field[i] + a * (fields[i] - s->field[i]) : fields[i];
    s->field_started = true;
    Inputs u;
    u.swing_gain = v->swing_motors * flux_constant(v->swing_torque_constant, s->field[0], v->swing_field_knee,
                                                   v->swing_rated_field);
    u.crowd_gain = v->crowd_motors * flux_constant(v->crowd_torque_constant, s->field[1], v->crowd_field_knee,
                                                   v->crowd_rated_field);
    u.swing = u.swing_gain * v->swing_current;
    u.crowd = u.crowd_gain * v->crowd_current;
    u.hoist = v->hoist_motors * hoist_table_torque(v->hoist_current, s->field[2]);
    u.hoist_gain = v->hoist_motors * (hoist_table_torque(v->hoist_current + 1.0, s->field[2]) -
                                      hoist_table_torque(v->hoist_current - 1.0, s->field[2])) / 2.0;
    u.tension = v->rope_tension;
    u.method = v->method;
    return u;
}

/* The load pin's state: a short dropout holds its last good tension, a longer one falls back to motor
 * current; the brake flags the methods whose input is the drive torque. Returns the tension the phase
 * detection and the bounce see. */
static double choose_input(Instance *inst, Inputs *u, double dt)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    bool loadpin_ok = v->loadpin_status == 0 && isfinite(v->rope_tension) && v->rope_tension > 0.0;
    if (loadpin_ok) {
        s->loadpin_bad_time = 0.0;
        s->held_tension = v->rope_tension;
    } else {
        s->loadpin_bad_time += dt;
    }
    if (u->method != METHOD_MOTOR_CURRENT && !loadpin_ok) {
        if (s->loadpin_bad_time <= v->loadpin_grace && s->held_tension > 0.0) {
            u->tension = s->held_tension; /* a short dropout: the last good value */
            set_status(inst, STATUS_HELD);
        } else {
            u->method = METHOD_MOTOR_CURRENT;
            set_status(inst, STATUS_FALLBACK);
        }
    }
    if (u->method != METHOD_II && v->hoist_brake) set_status(inst, STATUS_BRAKE); /* the drive torque is not the rope's */
    v->method_used = u->method;
    v->measurements = u->method == METHOD_III ? 7 : 6;
    return loadpin_ok ? v->rope_tension
                      : (s->loadpin_bad_time <= v->loadpin_grace ? s->held_tension : v->hoist_ratio * u->hoist);
}

/* A loaded swing's end: its estimate latched as the pass, summed into the truck if trusted. */
static void latch_pass(Instance *inst)
{
    ModelState *s = &inst->d.s;
    s->bank_running = false;
    s->pass_payload = s->payload;
    s->pass_sigma = s->sigma;
    s->pass_count++;
    if (s->at_edge) s->swing_flags |= PASS_EDGE;
    s->pass_flags = s->swing_flags;
    s->pass_method = s->bank_method;
    s->pass_trusted = (s->swing_flags & PASS_UNTRUSTED) == 0;
    if (s->pass_trusted) s->truck_payload += s->payload;
    else s->truck_untrusted++;
}

static void process_sample(Instance *inst, double dt)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    v->status = STATUS_OK;
    v->kinematic_valid = false;
    if (v->truck_change && !s->last_truck_change) {
        s->truck_payload = 0.0;
        s->pass_count = 0;
        s->truck_untrusted = 0;
    }
    s->last_truck_change = v->truck_change;
    const double inputs[] = {v->swing_speed, v->crowd_speed, v->hoist_speed, v->swing_current, v->crowd_current,
                             v->hoist_current, v->swing_field, v->crowd_field, v->hoist_field};
    for (size_t i = 0; i < sizeof inputs / sizeof inputs[0]; i++)
        if (!isfinite(inputs[i])) {
            set_status(inst, STATUS_INVALID);
            write_outputs(inst);
            return;
        }
    Inputs u = drive_inputs(inst, dt);
    double tension = choose_input(inst, &u, dt);
    int m = v->measurements;
    double z[7], r_diag[7];
    track_tension(inst, tension, dt);
    if (!measure(inst, z, r_diag)) {
        set_status(inst, STATUS_INVALID);
        write_outputs(inst);
        return;
    }
    z[6] = u.tension;
    /* Method III: the rigid model's tension has no bounce either. */
    r_diag[6] = pow(v->tension_noise * fmax(fabs(u.tension), 1e5), 2) + bounce_variance(inst);
    bool started, ended, return_started, return_ended;
    detect(inst, z[3], tension, dt, &started, &ended, &return_started, &return_ended);
    if (v->tare_mode == TARE_FROM_INPUT && isfinite(v->tare_input) && isfinite(v->tare_input_sigma)) {
        s->tare = v->tare_input;
        s->tare_var = v->tare_input_sigma * v->tare_input_sigma;
    }
    if (started || (return_started && v->tare_mode == TARE_OWN)) {
        s->swing_flags = 0; /* from this measurement: the next sample predicts and updates */
        s->bank_method = u.method;
        reset_bank(inst, z, r_diag, started ? BANK_PASS : BANK_TARE);
    } else if (s->bank_running && u.method != s->bank_method) {
        /* The input changed (the load pin failed for good): likelihoods under another input model do not
         * compare, so the bank restarts on the new one; the pass's estimate comes from the rest of the swing. */
        s->bank_method = u.method;
        reset_bank(inst, z, r_diag, s->bank_mode);
    } else if (s->bank_running) {
        update_bank(inst, &u, z, r_diag, m, dt);
    }
    if (return_ended && s->bank_running && s->bank_mode == BANK_TARE) {
        s->bank_running = false;
        update_tare(inst);
    }
    if (ended && s->bank_mode == BANK_PASS) latch_pass(inst);
    write_outputs(inst);
}

static bool parse_hypotheses(Instance *inst)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    if (!v->hypotheses[0]) {
        s->n = v->n_filters;
        if (!(v->payload_max > v->payload_min)) {
            fmu_error(inst, "PayloadEstimator: payload_max must exceed payload_min.");
            return false;
        }
        for (int j = 0; j < s->n; j++)
            s->hypothesis[j] = v->payload_min + (v->payload_max - v->payload_min) * j / (s->n - 1);
        return true;
    }
    const char *p = v->hypotheses;
    s->n = 0;
    while (*p) {
        char *end;
        double value = strtod(p, &end);
        if (end == p || !isfinite(value) || value < 0.0 || s->n >= MAX_FILTERS ||
            (s->n > 0 && value <= s->hypothesis[s->n - 1])) {
            fmu_error(inst, "PayloadEstimator: hypotheses must be up to %d increasing non-negative numbers [kg], "
                            "comma separated: %.60s", MAX_FILTERS, v->hypotheses);
            return false;
        }
        s->hypothesis[s->n++] = value;
        p = end;
        while (*p == ' ' || *p == ',') p++;
    }
    if (s->n < 2) {
        fmu_error(inst, "PayloadEstimator: give at least 2 hypotheses.");
        return false;
    }
    return true;
}

FmuStatus model_initialize(Instance *inst)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    if (!parse_hypotheses(inst)) return FMU_ERROR;
    ShovelParams *p = &s->p;
    *p = SHOVEL_PARAMS_FROM(v);
    double reference[3], zero[3] = {0, 0, 0}, rope[8];
    shovel_reference_configuration(p, reference);
    shovel_rope(p, reference, zero, rope);
    s->rope_reference = rope[SHOVEL_ROPE_LENGTH];
    for (int j = 0; j < MAX_FILTERS; j++) {
        v->hypothesis[j] = j < s->n ? s->hypothesis[j] : 0.0;
        v->probability[j] = j < s->n ? 1.0 / s->n : 0.0;
    }
    for (int j = 0; j < s->n; j++) s->tare_hypothesis[j] = v->tare_range * (2.0 * j / (s->n - 1) - 1.0);
    s->tare = v->tare_mode == TARE_OFF ? 0.0 : v->tare_start;
    s->tare_var = v->tare_mode == TARE_OFF ? 0.0 : v->tare_start_sigma * v->tare_start_sigma;
    s->tare_status = TARE_NONE;
    s->start_time = inst->d.time;
    s->next_sample = 1;
    s->phase = DETECT_WAITING;
    v->method_used = v->method;
    v->measurements = v->method == METHOD_III ? 7 : 6;
    write_outputs(inst);
    return FMU_OK;
}

FmuStatus model_step(Instance *inst, double t, double h)
{
    ModelState *s = &inst->d.s;
    double ts = inst->d.v.sample_period;
    while (s->start_time + (double)s->next_sample * ts <= t + h + 1e-9 * ts) {
        process_sample(inst, ts);
        s->next_sample++;
    }
    return FMU_OK;
}
