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
 * The filters are computed LANES at a time, every per-filter quantity an array over them (lib/lanes.h), so the
 * compiler vectorises across the hypotheses; a numerical failure is NaN in its lane, tested at the filter's end.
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
       STATUS_EDGE = 6, STATUS_GAP = 7, STATUS_ONE_BRIDGE = 8, STATUS_DISAGREES = 9 };
/* pass_flags: what happened in a loaded swing; PASS_UNTRUSTED ones keep the pass out of the truck total. */
enum { PASS_HELD = 1, PASS_BRAKE = 2, PASS_INVALID = 4, PASS_NUMERIC = 8, PASS_FALLBACK = 16, PASS_EDGE = 32,
       PASS_PARTIAL = 64, PASS_ALERT = 128, PASS_GAP = 256, PASS_ONE_BRIDGE = 512, PASS_DISAGREES = 1024,
       PASS_UNCHECKED = 2048 };
/* PASS_PARTIAL: the input changed mid-swing and the bank restarted: a narrow sigma over the swing's rest, which
 * can be far off (tens of tonnes with a bouncing rope late in the swing), must not be trusted as the pass's. */
/* PASS_ALERT: the protection level exceeds the alert limit: the estimate may be as far off as a truck cannot take. */
/* PASS_GAP: a load-pin fault inside the swing was bridged: its samples were skipped, the estimate is the rest's. */
/* PASS_ONE_BRIDGE: the load pin gave the tension from one bridge (the other's loop out): noisier (one_bridge_noise),
 * its bias (the bridge's zero, the direction the kinematics give) in the sigma. */
/* PASS_DISAGREES: on one bridge the pin's tension left the hoist drive's (drive_check_limit): the pin may have turned
 * in its bore, which one bridge cannot tell. PASS_UNCHECKED: on one bridge before the drive check had a reference. */
#define PASS_UNTRUSTED (PASS_BRAKE | PASS_EDGE | PASS_PARTIAL | PASS_ALERT | PASS_DISAGREES | PASS_UNCHECKED)
enum { BANK_PASS = 0, BANK_TARE = 1 };
enum { TARE_OFF = 0, TARE_OWN = 1, TARE_FROM_INPUT = 2 };
enum { TARE_NONE = 0, TARE_CONVERGING = 1, TARE_CONVERGED = 2, TARE_DRIFTED = 3 };
/* tare_reject_reason (interface description) */
enum { TARE_REJECT_EDGE = 1, TARE_REJECT_BRAKE = 2, TARE_REJECT_PARTIAL = 3, TARE_REJECT_NO_SAMPLE = 4,
       TARE_REJECT_PIN_OUT = 5 };
static const int STATUS_FLAG[] = {0,         PASS_HELD, PASS_BRAKE, PASS_INVALID,   PASS_NUMERIC,
                                  PASS_FALLBACK, PASS_EDGE, PASS_GAP, PASS_ONE_BRIDGE, PASS_DISAGREES};
/* The LoadPinProcessor's filtered_status values that carry a tension: ok, and one bridge (noisier). */
enum { LOADPIN_OK = 0, LOADPIN_ONE_BRIDGE = 6 };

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
    double tension_noise;       /* its standard deviation relative to its value */
    int method;
} Inputs;

/* A drive's friction [N m] at speed, its smoothed Coulomb part coulomb tanh(speed / smoothing) from t, that tanh
 * (libm's tanh does not vectorise: the lanes take it in a loop of their own), and its slope d friction / d speed. */
static double friction_at(double speed, double t, double coulomb, double viscous) { return coulomb * t + viscous * speed; }

static double friction(double speed, double coulomb, double viscous, double smoothing)
{
    return friction_at(speed, tanh(speed / smoothing), coulomb, viscous);
}

static double friction_slope(double t, double coulomb, double viscous, double smoothing)
{
    return coulomb * (1.0 - t * t) / smoothing + viscous;
}

/* The hoist friction learned against the load pin (friction_learning): blocks of FRICTION_BLOCK samples with the
 * drum turning faster than FRICTION_MIN_SPEED friction_speeds, from FRICTION_MIN_BLOCKS blocks on. */
#define FRICTION_BLOCK 200
#define FRICTION_MIN_SPEED 4.0
#define FRICTION_MIN_BLOCKS 3

static bool friction_learned(const Instance *inst)
{
    return inst->d.v.friction_learning && inst->d.s.friction_blocks >= FRICTION_MIN_BLOCKS;
}

/* The model's hoist friction times this: the learned scale, else 1. */
static double hoist_friction_scale(const Instance *inst)
{
    return friction_learned(inst) ? inst->d.s.friction_scale : 1.0;
}

/* The drive check (check_pin_against_drive): a reference of DRIVE_CHECK_MIN_BLOCKS blocks with both bridges. */
#define DRIVE_CHECK_MIN_BLOCKS 5
#define DRIVE_CHECK_BLOCK 100 /* samples of loaded hoisting: 1 s */
#define EMPTY_TENSION_TIME 10.0 /* [s] memory of the empty dipper's tension */

static bool drive_check_ready(const Instance *inst)
{
    return inst->d.s.check_blocks >= DRIVE_CHECK_MIN_BLOCKS && inst->d.s.check_one_blocks > 0;
}

/* The latest (up to DRIVE_CHECK_RECENT) one-bridge blocks' mean relative difference of pin and drive, less the
 * reference's: recent blocks only, so that a pin turning long after the switch is not diluted by the blocks before. */
static double drive_disagreement(const Instance *inst)
{
    const ModelState *s = &inst->d.s;
    int n = (int)fmin((double)s->check_one_blocks, DRIVE_CHECK_RECENT);
    if (n == 0) return 0.0;
    double sum = 0.0;
    for (int k = 0; k < n; k++) sum += s->check_recent[k];
    return sum / n - s->check_mean;
}

/* Its standard deviation: the reference blocks' spread, for one block (the blocks of a swing are not independent:
 * their mean is held to a single block's spread), and the reference mean's. */
static double drive_disagreement_sigma(const Instance *inst)
{
    const ModelState *s = &inst->d.s;
    if (s->check_blocks < 2) return INFINITY;
    double n = (double)s->check_blocks;
    return sqrt(s->check_m2 / (n - 1.0) * (1.0 + 1.0 / n));
}

/* Relative standard deviation of the hoist friction in use: the learned blocks' spread (what a new swing's friction
 * may be off by: sd sqrt(1 + 1/n)), else friction_uncertainty. */
static double hoist_friction_sigma(const Instance *inst)
{
    const ModelState *s = &inst->d.s;
    if (!friction_learned(inst)) return inst->d.v.friction_uncertainty;
    double n = (double)s->friction_blocks;
    return sqrt(s->friction_scale_m2 / (n - 1.0) * (1.0 + 1.0 / n));
}

/* The running bank's mean square relative bounce, (bounce rms / mean tension)^2 over its samples (output ringing). */
static double mean_ringing(const ModelState *s)
{
    return s->bounce_ratio_count > 0 ? s->bounce_ratio_sum / (double)s->bounce_ratio_count : 0.0;
}

/* A filter-state-sized block of lanes: NX rows. */
typedef Lanes LaneState[NX];

/* xdot = f(x, u), lane by lane for each lane's payload (lib/lanes.h), from the generated terms A q'' + h = tau;
 * tension (unless NULL): the model's rope tension (Method III's measurement). With lower (3 x NX, row-major) also
 * the lower block row of F = df/dx, d q''/dx, exact from the generated partial derivatives (the chain rule through
 * A^-1: d q''/dx = A^-1 (d tau/dx - dh/dx - dA/dx q'')), and with dtension (NX) dT/dx. A lane whose A is not
 * positive definite (a state the model cannot be in) gets NaN. */
LANES_DISPATCH
static void dynamics(const Instance *inst, LaneState x, const Inputs *u, double payload[LANES], LaneState xdot,
                     double tension[LANES], Lanes lower[3 * NX], LaneState dtension)
{
    const Variables *v = &inst->d.v;
    const ModelState *s = &inst->d.s;
    Lanes *q = x, *qd = x + 3;
    const bool partials = lower || dtension;
    Lanes t[SHOVEL_PARTIALS];
    if (partials) shovel_dynamics_partials_lanes(&s->p, q, qd, payload, t);
    else shovel_dynamics_terms_lanes(&s->p, q, qd, payload, t);
    Lanes *grad = t + SHOVEL_TERM_GRAD, *h = t + SHOVEL_TERM_H, *dgrad = t + SHOVEL_TERM_DGRAD_DQ;
    double *curvature = t[SHOVEL_TERM_CURVATURE]; /* dgrad[3 i + k] = d grad_i / d q_k */
    const double k = v->hoist_ratio, jh = v->hoist_inertia, sr = v->swing_ratio, cr = v->crowd_ratio;
    const double smoothing = v->friction_speed;
    const bool rope_force = u->method == METHOD_II; /* else the hoist drive through the drum's inertia */
    const double hoist_scale = hoist_friction_scale(inst);
    double swing_tanh[LANES], crowd_tanh[LANES], drum_tanh[LANES] = {0}, drum_speed[LANES], fh[LANES] = {0};
    EACH_LANE {
        swing_tanh[lane] = tanh(sr * qd[0][lane] / smoothing);
        crowd_tanh[lane] = tanh(cr * qd[2][lane] / smoothing);
    }
    Lanes A[9], rhs[3], chol[9], qdd[3];
    memcpy(A, t + SHOVEL_TERM_A, sizeof A);
    EACH_LANE {
        rhs[0][lane] = sr * (u->swing - friction_at(sr * qd[0][lane], swing_tanh[lane], v->swing_coulomb,
                                                 v->swing_viscous)) - h[0][lane];
        rhs[1][lane] = -h[1][lane];
        rhs[2][lane] = cr * (u->crowd - friction_at(cr * qd[2][lane], crowd_tanh[lane], v->crowd_coulomb,
                                                 v->crowd_viscous)) - h[2][lane];
        drum_speed[lane] = -k * (grad[0][lane] * qd[0][lane] + grad[1][lane] * qd[1][lane] +
                                 grad[2][lane] * qd[2][lane]);
    }
    if (rope_force) {
        for (int i = 0; i < 3; i++) EACH_LANE rhs[i][lane] -= u->tension * grad[i][lane];
    } else {
        EACH_LANE drum_tanh[lane] = tanh(drum_speed[lane] / smoothing);
        EACH_LANE fh[lane] = friction_at(drum_speed[lane], drum_tanh[lane], hoist_scale * v->hoist_coulomb,
                                         hoist_scale * v->hoist_viscous);
        for (int i = 0; i < 3; i++) {
            for (int j = 0; j < 3; j++) EACH_LANE A[3 * i + j][lane] += jh * k * k * grad[i][lane] * grad[j][lane];
            EACH_LANE rhs[i][lane] += -k * grad[i][lane] * (u->hoist - fh[lane]) -
                                      jh * k * k * grad[i][lane] * curvature[lane];
        }
    }
    double det[LANES]; /* A is symmetric positive definite: Cholesky */
    lanes_cholesky(3, A, chol, det);
    lanes_cholesky_solve(3, 1, chol, rhs, qdd);
    for (int i = 0; i < 3; i++)
        EACH_LANE {
            xdot[i][lane] = qd[i][lane];
            xdot[3 + i][lane] = qdd[i][lane];
        }
    double grad_qdd[LANES];
    EACH_LANE grad_qdd[lane] = grad[0][lane] * qdd[0][lane] + grad[1][lane] * qdd[1][lane] +
                               grad[2][lane] * qdd[2][lane];
    if (tension) EACH_LANE tension[lane] = k * (u->hoist - fh[lane] + jh * k * (grad_qdd[lane] + curvature[lane]));
    if (!partials) return;
    /* B[i][c] = d rhs_i / d x_c - sum_j dA_ij / dx_c qdd_j; then d qdd / dx = A^-1 B. */
    Lanes B[3 * NX], dqdd[3 * NX], dfh[NX], dgrad_qdd[NX] = {{0}}; /* dgrad_qdd[c] = (d grad / d x_c) . q'' */
    double fh_slope[LANES] = {0};
    if (!rope_force)
        EACH_LANE fh_slope[lane] = friction_slope(drum_tanh[lane], hoist_scale * v->hoist_coulomb,
                                                  hoist_scale * v->hoist_viscous, smoothing);
    for (int c = 0; c < 3; c++) {
        Lanes *dA = t + SHOVEL_TERM_DA_DQ + 9 * c;
        double dgrad_qd[LANES]; /* (d grad / d q_c) . q' */
        EACH_LANE {
            dgrad_qd[lane] = dgrad[c][lane] * qd[0][lane] + dgrad[3 + c][lane] * qd[1][lane] +
                             dgrad[6 + c][lane] * qd[2][lane];
            dgrad_qdd[c][lane] = dgrad[c][lane] * qdd[0][lane] + dgrad[3 + c][lane] * qdd[1][lane] +
                                 dgrad[6 + c][lane] * qdd[2][lane];
            dfh[c][lane] = fh_slope[lane] * -k * dgrad_qd[lane];
            dfh[3 + c][lane] = fh_slope[lane] * -k * grad[c][lane];
        }
        for (int i = 0; i < 3; i++) {
            Lanes *dgrad_ic = &dgrad[3 * i + c]; /* d grad_i / d q_c */
            EACH_LANE {
                double dq = -t[SHOVEL_TERM_DH_DQ + 3 * i + c][lane], dqd = -t[SHOVEL_TERM_DH_DQD + 3 * i + c][lane];
                double dA_qdd = dA[3 * i][lane] * qdd[0][lane] + dA[3 * i + 1][lane] * qdd[1][lane] +
                                dA[3 * i + 2][lane] * qdd[2][lane];
                if (rope_force) {
                    dq -= u->tension * (*dgrad_ic)[lane];
                } else {
                    dq += -k * (*dgrad_ic)[lane] * (u->hoist - fh[lane]) + k * grad[i][lane] * dfh[c][lane] -
                          jh * k * k * ((*dgrad_ic)[lane] * curvature[lane] +
                                        grad[i][lane] * t[SHOVEL_TERM_DCURVATURE_DQ + c][lane]);
                    dqd += k * grad[i][lane] * dfh[3 + c][lane] -
                           jh * k * k * grad[i][lane] * t[SHOVEL_TERM_DCURVATURE_DQD + c][lane];
                    /* d (jh k^2 grad grad^T) / d q_c */
                    dA_qdd += jh * k * k * ((*dgrad_ic)[lane] * grad_qdd[lane] + grad[i][lane] * dgrad_qdd[c][lane]);
                }
                B[i * NX + c][lane] = dq - dA_qdd;
                B[i * NX + 3 + c][lane] = dqd;
            }
        }
    }
    EACH_LANE {
        B[0 * NX + 3][lane] -= sr * sr * friction_slope(swing_tanh[lane], v->swing_coulomb, v->swing_viscous, smoothing);
        B[2 * NX + 5][lane] -= cr * cr * friction_slope(crowd_tanh[lane], v->crowd_coulomb, v->crowd_viscous, smoothing);
    }
    lanes_cholesky_solve(3, NX, chol, B, dqdd);
    if (lower) memcpy(lower, dqdd, sizeof dqdd);
    if (dtension)
        for (int c = 0; c < NX; c++) {
            Lanes *dcurvature = &t[c < 3 ? SHOVEL_TERM_DCURVATURE_DQ + c : SHOVEL_TERM_DCURVATURE_DQD + c - 3];
            EACH_LANE {
                double grad_dqdd = grad[0][lane] * dqdd[c][lane] + grad[1][lane] * dqdd[NX + c][lane] +
                                   grad[2][lane] * dqdd[2 * NX + c][lane];
                dtension[c][lane] =
                    k * (-dfh[c][lane] + jh * k * (dgrad_qdd[c][lane] + grad_dqdd + (*dcurvature)[lane]));
            }
        }
}

/* x(t + dt) by Ralston's third-order Runge-Kutta method from x, lane by lane: three model evaluations, not RK4's
 * four, and over the operating range as close to the exact flow as RK4 (at most 6 % of the process noise's standard
 * deviation a sample, like RK4; docs/estimator.md, tests/test_estimator.py). */
LANES_DISPATCH
static void rk3(const Instance *inst, LaneState x, const Inputs *u, double payload[LANES], double dt, LaneState out)
{
    LaneState k1, k2, k3, y;
    dynamics(inst, x, u, payload, k1, NULL, NULL, NULL);
    for (int i = 0; i < NX; i++) EACH_LANE y[i][lane] = x[i][lane] + 0.5 * dt * k1[i][lane];
    dynamics(inst, y, u, payload, k2, NULL, NULL, NULL);
    for (int i = 0; i < NX; i++) EACH_LANE y[i][lane] = x[i][lane] + 0.75 * dt * k2[i][lane];
    dynamics(inst, y, u, payload, k3, NULL, NULL, NULL);
    for (int i = 0; i < NX; i++)
        EACH_LANE out[i][lane] = x[i][lane] + dt / 9.0 * (2.0 * k1[i][lane] + 3.0 * k2[i][lane] + 4.0 * k3[i][lane]);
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
#define BOUNCE_TENSION_FLOOR 1e5 /* [N], a fifth of an empty dipper's rope tension */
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

/* How much the filters overstate the load pin's information at this sample: the filtered tension's white
 * equivalent as the processor measures it (rope_tension_noise) over the noise the filters take its samples as
 * independent with (tension_noise, times one_bridge_noise on one bridge), at least 1 (a quieter pin than assumed
 * is not taken for a better one); 1 where the processor gives none. The filters keep their noise (their estimate as
 * tuned); the statistical width is scaled by the swing's mean of this. */
static double pin_noise_ratio(const Variables *v, double filters_noise)
{
    bool measured = isfinite(v->rope_tension_noise) && v->rope_tension_noise > 0.0 && filters_noise > 0.0;
    return measured ? fmax(1.0, v->rope_tension_noise / filters_noise) : 1.0;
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

/* A bank's covariance at its start (and a failed group's): four times the measurement's; group g's. */
static void reset_covariance(Bank *bank, int g, const double r_diag[7])
{
    for (int i = 0; i < NX * NX; i++) bank->P[i][g] = i % (NX + 1) == 0 ? 4.0 * r_diag[i / (NX + 1)] : 0.0;
}

static void reset_bank(Instance *inst, const double z[7], const double r_diag[7], int mode)
{
    ModelState *s = &inst->d.s;
    Bank *bank = &s->bank;
    s->bank_mode = mode;
    memcpy(s->bank_hypothesis, mode == BANK_TARE ? s->tare_hypothesis : s->hypothesis, sizeof s->bank_hypothesis);
    memset(bank, 0, sizeof *bank);
    for (int j = 0; j < s->n; j++) {
        for (int i = 0; i < NX; i++) bank->x[i][j] = z[i];
        bank->log_mu[j] = -log((double)s->n);
    }
    for (int g = 0; g < groups(inst); g++) {
        reset_covariance(bank, g, r_diag);
        s->group_reference[g] = (group_start(inst, g) + group_start(inst, g + 1)) / 2; /* its middle */
    }
    s->bank_running = true;
    s->at_edge = false;
    s->nis_sum = 0.0;
    s->nis_count = 0;
    s->in_gap = s->resume = false;
    s->hoist_friction_sum = s->hoist_torque_sum = 0.0;
    s->bounce_ratio_sum = 0.0;
    s->bounce_ratio_count = 0;
    s->bank_samples = s->pin_out_samples = 0;
    s->bias_sum = 0.0;
    s->bias_count = 0;
    s->noise_ratio_sum = 0.0;
    s->noise_ratio_count = 0;
}

/* After a bridged load-pin fault: every filter restarts from this measurement, as at the swing's start, but the
 * likelihoods gathered before the fault are kept (the skipped samples add nothing to them). */
static void resume_bank(Instance *inst, const double z[7], const double r_diag[7])
{
    ModelState *s = &inst->d.s;
    Bank *bank = &s->bank;
    for (int j = 0; j < s->n; j++)
        for (int i = 0; i < NX; i++) bank->x[i][j] = z[i];
    for (int g = 0; g < groups(inst); g++) reset_covariance(bank, g, r_diag);
    s->resume = false;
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
        {-grad[0], -grad[1], -grad[2], u->method == METHOD_II ? u->tension_noise * u->tension : 0.0}};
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

/* A block of up to LANES filters (or of groups' reference filters): which filter each lane holds, the last one
 * repeated into the lanes beyond count (computed, never stored), so every lane holds a state the model is at. */
typedef struct {
    int count, filter[LANES];
} Block;

static void gather_state(const Bank *bank, const Block *b, LaneState x)
{
    for (int i = 0; i < NX; i++) EACH_LANE x[i][lane] = bank->x[i][b->filter[lane]];
}

static void gather_payload(const ModelState *s, const Block *b, double payload[LANES])
{
    EACH_LANE payload[lane] = s->bank_hypothesis[b->filter[lane]];
}

/* The gains of a block of covariance groups, lane by lane: S = H P- H^T + R = L L^T (Cholesky) for H = [I; h] (h:
 * Method III's tension row dT/dx, m == 7), W = L^-1 H P-; logdet = log det S. */
typedef struct {
    int m;
    Lanes chol[49], W[7 * NX];
    double logdet[LANES];
} Gains;

/* Each lane's group's reference filter linearised at its state x: f(x), the model's rope tension there and its row
 * dT/dx (Method III), and, where every filter has its own covariance (``linearised``), the step of the linearised
 * dynamics over the sample, x- - x = phi1(F dt) dt f(x). */
typedef struct {
    bool linearised;
    LaneState f0, tension_row, step;
    double tension[LANES];
} References;

/* The gain from P- (P_pred) and the updated covariance P = P- - W^T W (the optimal gain's, symmetric and computed as
 * such). P- H^T = [P- | P- h^T] and S are written out rather than multiplied by the identity; each size its own
 * call, so the inline kernels unroll for it. */
LANES_DISPATCH
static void make_gain(Lanes P_pred[NX * NX], LaneState h, const double r_diag[7], int m, Gains *g,
                      Lanes P[NX * NX])
{
    Lanes HP[7 * NX], S[49]; /* H P- (m x NX) and S */
    double det[LANES];
    memcpy(HP, P_pred, sizeof(Lanes) * NX * NX);
    for (int a = 0; a < NX; a++)
        for (int b = 0; b < NX; b++) EACH_LANE S[a * m + b][lane] = P_pred[a * NX + b][lane];
    if (m == 7) {
        Lanes *Ph = HP + 6 * NX; /* h P- = (P- h^T)^T, P- symmetric */
        for (int a = 0; a < NX; a++) {
            EACH_LANE {
                const double *row[NX];
                (void)row;
                Ph[a][lane] = P_pred[a * NX][lane] * h[0][lane] + P_pred[a * NX + 1][lane] * h[1][lane] +
                              P_pred[a * NX + 2][lane] * h[2][lane] +
                              (P_pred[a * NX + 3][lane] * h[3][lane] + P_pred[a * NX + 4][lane] * h[4][lane] +
                               P_pred[a * NX + 5][lane] * h[5][lane]);
                S[a * m + 6][lane] = S[6 * m + a][lane] = Ph[a][lane];
            }
        }
        EACH_LANE S[48][lane] = h[0][lane] * Ph[0][lane] + h[1][lane] * Ph[1][lane] + h[2][lane] * Ph[2][lane] +
                                (h[3][lane] * Ph[3][lane] + h[4][lane] * Ph[4][lane] + h[5][lane] * Ph[5][lane]);
    }
    for (int i = 0; i < m; i++) EACH_LANE S[i * m + i][lane] += r_diag[i];
    g->m = m;
    if (m == 7) {
        lanes_cholesky(7, S, g->chol, det);
        lanes_log_det(7, g->chol, det, g->logdet);
        lanes_forward_solve(7, NX, g->chol, HP, g->W);
    } else {
        lanes_cholesky(6, S, g->chol, det);
        lanes_log_det(6, g->chol, det, g->logdet);
        lanes_forward_solve(6, NX, g->chol, HP, g->W);
    }
    for (int a = 0; a < NX; a++)
        for (int b = a; b < NX; b++) {
            double sum[LANES];
            EACH_LANE sum[lane] = P_pred[a * NX + b][lane];
            for (int c = 0; c < m; c++) EACH_LANE sum[lane] -= g->W[c * NX + a][lane] * g->W[c * NX + b][lane];
            EACH_LANE P[a * NX + b][lane] = P[b * NX + a][lane] = sum[lane];
        }
}

/* The groups g0 .. g0 + count - 1 (at most LANES): each one's gain from its P- = Phi P Phi^T + Qd with
 * Phi = expm(F dt), F exact at the state of its reference filter (the group's likeliest at the previous sample; its
 * middle after a reset) for that filter's payload, and Method III's tension row of H there too, where the partials
 * are evaluated anyway (the dynamics move the state by one sample's motion before the update, docs/estimator.md);
 * each P updated, or reset where its gain is not finite (ok[lane] false then). */
LANES_DISPATCH
static void group_gains(Instance *inst, int g0, int count, const Inputs *u, const double r_diag[7], int m, double dt,
                        const double Qd[NX * NX], Gains *gain, References *ref, bool ok[LANES])
{
    ModelState *s = &inst->d.s;
    Bank *bank = &s->bank;
    Block b = {.count = count};
    int group[LANES];
    EACH_LANE {
        group[lane] = g0 + (lane < count ? lane : count - 1);
        b.filter[lane] = s->group_reference[group[lane]];
    }
    LaneState x;
    Lanes lower[3 * NX], Phi[NX * NX], P[NX * NX], T[NX * NX], P_pred[NX * NX];
    double payload[LANES];
    gather_state(bank, &b, x);
    gather_payload(s, &b, payload);
    dynamics(inst, x, u, payload, ref->f0, ref->tension, lower, m == 7 ? ref->tension_row : NULL);
    if (!lanes_expm_second_order(3, lower, ref->linearised ? ref->f0 : NULL, dt, PHI_TOLERANCE, Phi, ref->step))
        for (int i = 0; i < NX * NX; i++) EACH_LANE Phi[i][lane] = NAN; /* (not for these sizes) a failed gain */
    for (int i = 0; i < NX * NX; i++) EACH_LANE P[i][lane] = bank->P[i][group[lane]];
    lanes_mat_mul(NX, NX, NX, Phi, P, T);
    lanes_mat_mul_bt_symmetric(NX, NX, T, Phi, P_pred); /* Phi P Phi^T is symmetric */
    for (int i = 0; i < NX * NX; i++) EACH_LANE P_pred[i][lane] += Qd[i];
    make_gain(P_pred, ref->tension_row, r_diag, m, gain, P);
    for (int lane = 0; lane < count; lane++) {
        ok[lane] = isfinite(gain->logdet[lane]);
        for (int i = 0; i < NX * NX; i++) ok[lane] = ok[lane] && isfinite(P[i][lane]);
        if (ok[lane])
            for (int i = 0; i < NX * NX; i++) bank->P[i][group[lane]] = P[i][lane];
        else
            reset_covariance(bank, group[lane], r_diag);
    }
}

/* Each lane's update for innovation r with its gain (gain lane gain_lane[lane]): with w = L^-1 r, x = x- + W^T w (the
 * gain P- H^T S^-1 applied to r), the NIS r^T S^-1 r = |w|^2 and the log-likelihood of r. */
LANES_DISPATCH
static void apply_gain(const Gains *all, const int gain_lane[LANES], LaneState x_pred, Lanes r[7], LaneState x,
                       double nis[LANES], double loglik[LANES])
{
    Gains g; /* each lane's group's gain in its lane */
    const int m = all->m;
    for (int i = 0; i < m * m; i++) EACH_LANE g.chol[i][lane] = all->chol[i][gain_lane[lane]];
    for (int i = 0; i < m * NX; i++) EACH_LANE g.W[i][lane] = all->W[i][gain_lane[lane]];
    EACH_LANE g.logdet[lane] = all->logdet[gain_lane[lane]];
    Lanes w[7];
    if (m == 7) lanes_forward_solve(7, 1, g.chol, r, w);
    else lanes_forward_solve(6, 1, g.chol, r, w);
    for (int i = 0; i < NX; i++) {
        double dx[LANES] = {0};
        for (int c = 0; c < m; c++) EACH_LANE dx[lane] += g.W[c * NX + i][lane] * w[c][lane];
        EACH_LANE x[i][lane] = x_pred[i][lane] + dx[lane];
    }
    EACH_LANE nis[lane] = 0.0;
    for (int i = 0; i < m; i++) EACH_LANE nis[lane] += w[i][lane] * w[i][lane];
    EACH_LANE loglik[lane] = -0.5 * (nis[lane] + g.logdet[lane] + m * log(2.0 * M_PI));
}

/* The block's filters, each with its group's gain (gain lane gain_lane[lane]): the prediction, the innovation, the
 * state's update and the log-likelihood (ll, -1e6 for a failed filter, which restarts from the measurement). A
 * filter with a covariance of its own is linearised where its F is taken, as its covariance is (ref, the block's
 * lanes its own): x- = x + phi1(F dt) dt f(x), and Method III's predicted tension T(x) + dT/dx (x- - x), one model
 * evaluation a sample where RK3 and the tension at x- take three more. Against the exact flow over the operating
 * range, 95 % of states within 0.25 % of the process noise's sigma, at most 30 % where the crowd reverses within
 * the sample (RK3: 6 %), the tension within 1.1 % of its noise's (docs/estimator.md). A filter sharing its group's
 * covariance is predicted by RK3 and its tension evaluated at x-. */
LANES_DISPATCH
static void filter_steps(Instance *inst, const Block *b, const Inputs *u, const double z[7], int m, double dt,
                         const Gains *gain, const int gain_lane[LANES], const bool gain_ok[LANES],
                         const References *ref, double ll[LANES])
{
    ModelState *s = &inst->d.s;
    Bank *bank = &s->bank;
    LaneState x, x_pred, x_new;
    Lanes r[7];
    double payload[LANES], nis[LANES], loglik[LANES];
    gather_state(bank, b, x);
    if (ref) {
        for (int i = 0; i < NX; i++) EACH_LANE x_pred[i][lane] = x[i][lane] + ref->step[i][lane];
        if (m == 7)
            EACH_LANE r[6][lane] = z[6] - (ref->tension[lane] +
                                          (ref->tension_row[0][lane] * ref->step[0][lane] +
                                           ref->tension_row[1][lane] * ref->step[1][lane] +
                                           ref->tension_row[2][lane] * ref->step[2][lane]) +
                                          (ref->tension_row[3][lane] * ref->step[3][lane] +
                                           ref->tension_row[4][lane] * ref->step[4][lane] +
                                           ref->tension_row[5][lane] * ref->step[5][lane]));
    } else {
        gather_payload(s, b, payload);
        rk3(inst, x, u, payload, dt, x_pred);
        if (m == 7) {
            LaneState xdot;
            double tension[LANES];
            dynamics(inst, x_pred, u, payload, xdot, tension, NULL, NULL);
            EACH_LANE r[6][lane] = z[6] - tension[lane];
        }
    }
    for (int i = 0; i < NX; i++) EACH_LANE r[i][lane] = z[i] - x_pred[i][lane];
    apply_gain(gain, gain_lane, x_pred, r, x_new, nis, loglik);
    for (int lane = 0; lane < b->count; lane++) {
        const int j = b->filter[lane];
        bool ok = gain_ok[gain_lane[lane]] && isfinite(loglik[lane]);
        for (int i = 0; i < NX; i++) ok = ok && isfinite(x_new[i][lane]);
        for (int i = 0; i < NX; i++) bank->x[i][j] = ok ? x_new[i][lane] : z[i];
        if (ok) {
            bank->nis[j] = nis[lane];
            ll[lane] = loglik[lane];
        } else {
            ll[lane] = -1e6;
            set_status(inst, STATUS_NUMERIC);
        }
    }
}

/* Probabilities, the weighted mean and the refined (log-likelihood vertex) estimate. */
static void estimate(Instance *inst)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    const Bank *bank = &s->bank;
    int n = s->n, best = 0;
    double mean = 0.0, spread = 0.0;
    double *mu = v->probability; /* each exp once: the mean, the spread and the NIS weigh by them */
    for (int j = 0; j < n; j++) {
        mu[j] = exp(bank->log_mu[j]);
        mean += s->bank_hypothesis[j] * mu[j];
        if (bank->loglik[j] > bank->loglik[best]) best = j;
    }
    for (int j = 0; j < n; j++) spread += mu[j] * pow(s->bank_hypothesis[j] - mean, 2);
    spread = sqrt(spread);
    double payload = s->bank_hypothesis[best], sigma = spread;
    if (best > 0 && best < n - 1) {
        double m1 = s->bank_hypothesis[best - 1], m2 = s->bank_hypothesis[best], m3 = s->bank_hypothesis[best + 1];
        double l1 = bank->loglik[best - 1], l2 = bank->loglik[best], l3 = bank->loglik[best + 1];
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
        nis += mu[j] * bank->nis[j];
        if (bank->log_mu[j] > bank->log_mu[likeliest]) likeliest = j;
    }
    if (s->bank_mode == BANK_PASS) v->nis = nis;
    s->nis_sum += nis;
    s->nis_count++;
    double likeliest_x[NX];
    for (int i = 0; i < NX; i++) likeliest_x[i] = v->state[i] = bank->x[i][likeliest];
    /* The equivalent attachment mass: gravity on the handle is affine in the payload, h2(M) = h2(0) + M dh2/dM,
     * and the rope tension holds it, so T is proportional to M + M0 with M0 = h2(0) / (dh2/dM). */
    double zero[3] = {0, 0, 0}, h0[3], h1[3], probe = 1000.0;
    shovel_bias(&s->p, likeliest_x, zero, 0.0, h0);
    shovel_bias(&s->p, likeliest_x, zero, probe, h1);
    s->attachment_mass = fabs(h1[1] - h0[1]) > 0.0 ? h0[1] / ((h1[1] - h0[1]) / probe) : 0.0;
    /* The statistical spread, widened when the innovations are larger than the filters expect (NIS above
     * its expectation m), and the systematic errors on the equivalent suspended mass. */
    double nis_ratio = s->nis_count > 0 ? s->nis_sum / (double)s->nis_count / (double)v->measurements : 1.0;
    double suspended = fmax(payload + s->attachment_mass, 0.0);
    /* The load pin's bias over the swing: its mean sigma (an error common to the samples it affects). */
    double bias = s->bank_method == METHOD_MOTOR_CURRENT ? 0.0
                  : s->bias_count > 0                   ? s->bias_sum / (double)s->bias_count
                                                        : v->rope_tension_bias_sigma;
    /* The hoist drive's torque as the input: the rope tension is off by the friction's error, a share
     * friction_uncertainty of the model's friction over the swing's drive torque. */
    double friction_error = s->bank_method == METHOD_MOTOR_CURRENT && s->hoist_friction_sum > 0.0
                                ? hoist_friction_sigma(inst) * s->hoist_friction_sum /
                                      fmax(s->hoist_torque_sum, s->hoist_friction_sum) /* a torque below the
                                                                                           friction: all of it */
                                : 0.0;
    /* A rope ringing hard (lightly damped, soft) biases what the rigid model makes of the swing, to second order in
     * the bounce: bounce_error times the swing's mean square of the bounce over the mean tension. */
    double ringing = v->bounce_error * mean_ringing(s);
    /* The load pin's bias and the model's error are relative errors of the machine, common to its loaded and empty
     * swings: the tare takes the empty attachment's share of them off with it. They are counted once, in the pass's
     * sigma over its whole suspended mass, not again in the tare's (each empty swing's own errors only). */
    double common = hypot(bias, v->model_error) * suspended, own = hypot(friction_error, ringing) * suspended;
    /* the statistical width, widened by the innovations and (the load pin's input) by its noise's white equivalent */
    double noise_ratio = s->bank_method == METHOD_MOTOR_CURRENT || s->noise_ratio_count == 0
                             ? 1.0
                             : s->noise_ratio_sum / (double)s->noise_ratio_count;
    double widened = sigma * sigma * fmax(1.0, nis_ratio) * noise_ratio * noise_ratio; /* [kg^2] */
    bool edge = best == 0 || best == n - 1; /* the likelihood still rises at the range's end: beyond it */
    if (s->bank_mode == BANK_TARE) {
        s->tare_estimate = payload;
        s->tare_estimate_sigma = sqrt(widened + own * own);
        s->tare_edge = edge;
        return;
    }
    double total = sqrt(widened + common * common + own * own);
    /* A loaded swing: less the tare (the empty attachment's difference from the model, in payload terms). */
    s->sigma_statistical = sigma;
    s->payload = payload - s->tare;
    s->sigma = sqrt(total * total + s->tare_var);
    s->sigma_before_tare = total;
    s->mean = mean - s->tare;
    s->at_edge = edge; /* flags the pass when its final estimate is there (early samples may touch it) */
    if (edge && v->status == STATUS_OK) v->status = STATUS_EDGE;
}

LANES_DISPATCH
static void update_bank(Instance *inst, const Inputs *u, const double z[7], const double r_diag[7], int m, double dt)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    Bank *bank = &s->bank;
    double max_log = -INFINITY, Qd[NX * NX];
    const bool noise_ok = process_noise(inst, z, u, dt, Qd); /* at the measured state: the same for every filter */
    const int n_groups = groups(inst);
    const bool linearised = n_groups == s->n; /* every filter its own covariance, its own linearisation */
    for (int g0 = 0; g0 < n_groups; g0 += LANES) { /* LANES groups' gains at a time, then their filters */
        const int count = n_groups - g0 < LANES ? n_groups - g0 : LANES;
        Gains gain;
        References ref = {.linearised = linearised};
        bool gain_ok[LANES] = {false};
        if (noise_ok) group_gains(inst, g0, count, u, r_diag, m, dt, Qd, &gain, &ref, gain_ok);
        else
            for (int lane = 0; lane < count; lane++) reset_covariance(bank, g0 + lane, r_diag);
        const int first = group_start(inst, g0), end = group_start(inst, g0 + count);
        for (int j0 = first; j0 < end; j0 += LANES) {
            Block b = {.count = end - j0 < LANES ? end - j0 : LANES};
            int gain_lane[LANES], g = g0;
            EACH_LANE {
                b.filter[lane] = j0 + (lane < b.count ? lane : b.count - 1);
                while (group_start(inst, g + 1) <= b.filter[lane]) g++;
                gain_lane[lane] = g - g0;
            }
            double ll[LANES];
            if (noise_ok) {
                filter_steps(inst, &b, u, z, m, dt, &gain, gain_lane, gain_ok, linearised ? &ref : NULL, ll);
            } else { /* A failed filter restarts from the measurement, with the lowest probability. */
                for (int lane = 0; lane < b.count; lane++) {
                    for (int i = 0; i < NX; i++) bank->x[i][b.filter[lane]] = z[i];
                    ll[lane] = -1e6;
                }
                set_status(inst, STATUS_NUMERIC);
            }
            for (int lane = 0; lane < b.count; lane++) {
                const int j = b.filter[lane];
                bank->loglik[j] += ll[lane];
                bank->log_mu[j] += ll[lane];
                max_log = fmax(max_log, bank->log_mu[j]);
            }
        }
    }
    /* Normalise in the log domain, floor, renormalise. */
    double sum = 0.0;
    for (int j = 0; j < s->n; j++) sum += exp(bank->log_mu[j] - max_log);
    double log_floor = log(fmax(v->probability_floor, 1e-300)), total = 0.0;
    for (int j = 0; j < s->n; j++) {
        bank->log_mu[j] = fmax(bank->log_mu[j] - max_log - log(sum), log_floor);
        total += exp(bank->log_mu[j]);
    }
    for (int j = 0; j < s->n; j++) bank->log_mu[j] -= log(total);
    for (int g = 0; g < n_groups; g++) { /* each group's likeliest: its next reference */
        int *ref = &s->group_reference[g];
        *ref = group_start(inst, g);
        for (int j = *ref + 1; j < group_start(inst, g + 1); j++)
            if (bank->log_mu[j] > bank->log_mu[*ref]) *ref = j;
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
    double pin_out = s->bank_samples > 0 ? (double)s->pin_out_samples / (double)s->bank_samples : 0.0;
    int reason = s->tare_edge ? TARE_REJECT_EDGE
                 : (s->swing_flags & PASS_BRAKE)   ? TARE_REJECT_BRAKE
                 : (s->swing_flags & PASS_PARTIAL) ? TARE_REJECT_PARTIAL
                 : (s->swing_flags & PASS_UNTRUSTED) ? TARE_REJECT_EDGE
                 : pin_out > v->tare_gap_limit     ? TARE_REJECT_PIN_OUT
                                                     : 0;
    if (reason) { /* not a usable empty swing: counted, and why */
        s->tare_rejected++;
        s->tare_reject_reason = reason;
        return;
    }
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
    v->tare_rejected = s->tare_rejected;
    v->tare_reject_reason = s->tare_reject_reason;
    v->tare_status = s->tare_status;
    v->ringing = mean_ringing(s);
    v->hoist_friction_scale = hoist_friction_scale(inst);
    v->hoist_friction_scale_sigma = hoist_friction_sigma(inst);
    v->hoist_friction_blocks = (int32_t)fmin((double)s->friction_blocks, 2147483647.0);
    v->drive_disagreement = drive_disagreement(inst);
    v->drive_disagreement_sigma = fmin(drive_disagreement_sigma(inst), 1e30);
    v->pin_disagrees = s->pin_disagrees;
    v->payload_mean = s->mean;
    v->pass_payload = s->pass_payload;
    v->pass_payload_sigma = s->pass_sigma;
    v->pass_protection_level = v->protection_factor * s->pass_sigma;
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

/* While the load pin is good and the hoist brake off, the drum's equation k (tau - f - J omega') = T gives the
 * friction the drive sees, f = tau - T / k - J omega'; per block its least-squares scale to the model's
 * friction, then the blocks' mean and spread. The pin's tension comes tension_delay late (the processor's FIR):
 * the drive's torque and speed are held back as long, so the two sides of the equation are of one instant. */
/* The drive's torque and speed `back` samples before the latest (0 <= back <= FRICTION_DELAY_MAX). */
static const double *drive_sample(const ModelState *s, int back)
{
    return s->drive_history[(s->drive_head - back + FRICTION_DELAY_MAX + 1) % (FRICTION_DELAY_MAX + 1)];
}

/* The drive check: the pin's and the drive's tension over a block of loaded hoisting, k (tau - s f - J omega') with
 * the learned friction scale s, as the least-squares ratio sum(T_drive T_pin) / sum(T_pin^2). With both bridges the
 * blocks' relative differences make the reference (once the friction is learned); on one bridge (no
 * self-calibration: a pin turning in its bore goes unseen) the latest blocks' mean is held against it, and beyond
 * drive_check_limit standard deviations the pin disagrees with the drive. */
static void check_pin_against_drive(Instance *inst, bool one_bridge, double drive_tension)
{
    const Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    if (s->check_count > 0 && s->check_one_bridge != one_bridge) { /* a block holds one mode */
        s->check_pin_sum = s->check_drive_sum = 0.0;
        s->check_count = 0;
    }
    s->check_one_bridge = one_bridge;
    s->check_pin_sum += v->rope_tension * v->rope_tension;
    s->check_drive_sum += drive_tension * v->rope_tension;
    if (++s->check_count < DRIVE_CHECK_BLOCK) return;
    double difference = 1.0 - s->check_drive_sum / fmax(s->check_pin_sum, 1.0);
    s->check_pin_sum = s->check_drive_sum = 0.0;
    s->check_count = 0;
    if (!one_bridge) {
        if (v->friction_learning && !friction_learned(inst)) return; /* the friction scale still moving */
        double mean = s->check_mean;
        s->check_blocks++;
        s->check_mean += (difference - mean) / (double)s->check_blocks;
        s->check_m2 += (difference - mean) * (difference - s->check_mean);
        return;
    }
    s->check_recent[s->check_one_blocks % DRIVE_CHECK_RECENT] = difference;
    s->check_one_blocks++;
    if (drive_check_ready(inst) && fabs(drive_disagreement(inst)) > v->drive_check_limit * drive_disagreement_sigma(inst))
        s->pin_disagrees = true;
}

static void learn_hoist_friction(Instance *inst, const Inputs *u, bool loadpin_ok, bool one_bridge, double dt)
{
    const Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    if (loadpin_ok && s->phase == DETECT_RETURNING) /* the empty dipper's rope tension, over the return swings */
        s->empty_tension += (s->empty_tension > 0.0 ? fmin(1.0, dt / EMPTY_TENSION_TIME) : 1.0) *
                            (v->rope_tension - s->empty_tension);
    s->drive_head = (s->drive_head + 1) % (FRICTION_DELAY_MAX + 1);
    s->drive_history[s->drive_head][0] = u->hoist;
    s->drive_history[s->drive_head][1] = v->hoist_speed;
    if (s->drive_count <= FRICTION_DELAY_MAX) s->drive_count++;
    if (!one_bridge) { /* both bridges back: the one-bridge blocks start again at the next switch */
        s->check_one_blocks = 0;
        if (loadpin_ok) s->pin_disagrees = false;
    }
    int delay = (int)fmin(fmax(round(v->tension_delay / dt), 0.0), FRICTION_DELAY_MAX - 1);
    if (!loadpin_ok || v->hoist_brake || s->drive_count < delay + 2) return;
    const double *now = drive_sample(s, delay), *before = drive_sample(s, delay + 1);
    double torque = now[0], speed = now[1];
    if (!(fabs(speed) > FRICTION_MIN_SPEED * v->friction_speed)) return;
    double model = friction(speed, v->hoist_coulomb, v->hoist_viscous, v->friction_speed);
    double inertia = v->hoist_inertia * (speed - before[1]) / dt;
    /* loaded hoisting only: at the empty dipper's tension the drive's torque is mostly its own losses and the field's
     * dynamics (measured: the reference's spread 1.9 % per 2 s block with them, 0.7-0.8 % per 1 s block without) */
    if (s->empty_tension > 0.0 && v->rope_tension > v->drive_check_loaded * s->empty_tension)
        check_pin_against_drive(inst, one_bridge, v->hoist_ratio * (torque - inertia - hoist_friction_scale(inst) * model));
    if (!v->friction_learning || one_bridge) return; /* learned against both bridges only */
    double observed = torque - v->rope_tension / v->hoist_ratio - inertia;
    s->friction_block_mm += model * model;
    s->friction_block_mo += model * observed;
    if (++s->friction_block_count < FRICTION_BLOCK) return;
    if (s->friction_block_mm > 0.0) {
        double scale = s->friction_block_mo / s->friction_block_mm, mean = s->friction_scale;
        s->friction_blocks++;
        s->friction_scale += (scale - mean) / (double)s->friction_blocks;
        s->friction_scale_m2 += (scale - mean) * (scale - s->friction_scale);
    }
    s->friction_block_mm = s->friction_block_mo = 0.0;
    s->friction_block_count = 0;
}

/* The load pin's state: a short dropout holds its last good tension, a longer one falls back to motor
 * current; the brake flags the methods whose input is the drive torque. Returns the tension the phase
 * detection and the bounce see. */
static double choose_input(Instance *inst, Inputs *u, double dt)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    bool one_bridge = v->loadpin_status == LOADPIN_ONE_BRIDGE;
    bool loadpin_ok = (v->loadpin_status == LOADPIN_OK || one_bridge) && isfinite(v->rope_tension) && v->rope_tension > 0.0;
    u->tension_noise = v->tension_noise * (one_bridge ? v->one_bridge_noise : 1.0);
    if (loadpin_ok) {
        s->loadpin_bad_time = 0.0;
        s->held_tension = v->rope_tension;
    } else {
        s->loadpin_bad_time += dt;
    }
    learn_hoist_friction(inst, u, loadpin_ok, one_bridge, dt);
    s->pin_out = false;
    if (u->method != METHOD_MOTOR_CURRENT && !loadpin_ok) {
        if (s->loadpin_bad_time <= v->loadpin_grace && s->held_tension > 0.0) {
            u->tension = s->held_tension; /* a short dropout: the last good value */
            s->pin_out = true;
            set_status(inst, STATUS_HELD);
        } else if (s->bank_running && s->bank_method == u->method && s->loadpin_bad_time <= v->loadpin_gap) {
            s->in_gap = s->pin_out = true; /* a transient fault in a swing: skip its samples, keep the likelihoods */
            set_status(inst, STATUS_GAP);
        } else {
            u->method = METHOD_MOTOR_CURRENT;
            set_status(inst, STATUS_FALLBACK);
        }
    }
    if (loadpin_ok && one_bridge && u->method != METHOD_MOTOR_CURRENT) {
        set_status(inst, STATUS_ONE_BRIDGE);
        s->one_bridge_time += dt;
        if (s->pin_disagrees) set_status(inst, STATUS_DISAGREES);
        /* an episode no longer than a bridged fault (loadpin_gap) needs no check, as a bridged one does not */
        else if (!drive_check_ready(inst) && s->one_bridge_time > v->loadpin_gap) s->swing_flags |= PASS_UNCHECKED;
    } else if (loadpin_ok) {
        s->one_bridge_time = 0.0;
    }
    if (u->method != METHOD_II && v->hoist_brake) set_status(inst, STATUS_BRAKE); /* the drive torque is not the rope's */
    v->method_used = u->method;
    v->measurements = u->method == METHOD_III ? 7 : 6;
    return loadpin_ok ? v->rope_tension
                      : (s->loadpin_bad_time <= v->loadpin_grace ? s->held_tension : v->hoist_ratio * u->hoist);
}

/* A tare has been taken: its own from an empty swing (tare_mode 1), or the other estimator's tare has left its prior
 * (2). Without a tare (0) there is nothing to weigh a pass again with. */
static bool tared(const Instance *inst)
{
    const Variables *v = &inst->d.v;
    switch (v->tare_mode) {
    case TARE_OWN: return inst->d.s.tare_count > 0;
    case TARE_FROM_INPUT: return isfinite(v->tare_input_sigma) && v->tare_input_sigma < v->tare_start_sigma;
    default: return true;
    }
}

/* A pass's flags with the alert limit held against its protection level (flag 128 set or cleared). */
static int alert_flags(const Variables *v, int flags, double payload, double sigma)
{
    flags &= ~PASS_ALERT;
    if (v->protection_factor * sigma > v->alert_limit * fmax(fabs(payload), v->alert_floor)) flags |= PASS_ALERT;
    return flags;
}

/* A loaded swing's end: its estimate latched as the pass, summed into the truck if trusted. */
static void latch_pass(Instance *inst)
{
    ModelState *s = &inst->d.s;
    s->bank_running = false;
    s->pass_payload = s->payload;
    s->pass_sigma = s->sigma;
    s->pass_count++;
    const Variables *v = &inst->d.v;
    if (s->at_edge) s->swing_flags |= PASS_EDGE;
    s->swing_flags = alert_flags(v, s->swing_flags, s->payload, s->sigma);
    s->pass_flags = s->swing_flags;
    s->pass_method = s->bank_method;
    s->pass_trusted = (s->swing_flags & PASS_UNTRUSTED) == 0;
    if (s->pass_trusted) s->truck_payload += s->payload;
    else s->truck_untrusted++;
    if (!tared(inst) && s->untared_count < MAX_UNTARED)
        s->untared[s->untared_count++] = (UntaredPass){.pass = s->pass_count, .flags = s->pass_flags,
                                                       .trusted = s->pass_trusted, .payload = s->payload,
                                                       .sigma = s->sigma, .suspended = s->payload + s->tare,
                                                       .sigma_before_tare = s->sigma_before_tare};
}

/* The first tare: the truck's passes latched before it weighed again with it, as a pass latched now would be (its
 * estimate less the tare, the tare's sigma in its own), the alert limit held against the new protection level, and
 * the truck's total and untrusted count corrected. They are given out one a sample (revised_pass...). */
static void revise_untared(Instance *inst)
{
    const Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    for (int i = s->revised_count; i < s->untared_count; i++) {
        UntaredPass *p = &s->untared[i];
        double payload = p->suspended - s->tare, sigma = hypot(p->sigma_before_tare, sqrt(s->tare_var));
        int flags = alert_flags(v, p->flags, payload, sigma);
        bool trusted = (flags & PASS_UNTRUSTED) == 0;
        if (p->trusted) s->truck_payload -= p->payload;
        else s->truck_untrusted--;
        if (trusted) s->truck_payload += payload;
        else s->truck_untrusted++;
        p->flags = flags;
        p->trusted = trusted;
        p->payload = payload;
        p->sigma = sigma;
    }
    s->revised_count = s->untared_count;
}

/* The next revised pass not yet given out, to the revised_pass outputs (one a sample: a recorder sees each). */
static void emit_revision(Instance *inst)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    if (s->emitted_count >= s->revised_count) return;
    const UntaredPass *p = &s->untared[s->emitted_count++];
    v->revised_pass = p->pass;
    v->revised_pass_payload = p->payload;
    v->revised_pass_payload_sigma = p->sigma;
    v->revised_pass_protection_level = v->protection_factor * p->sigma;
    v->revised_pass_flags = p->flags;
    v->revised_pass_trusted = p->trusted;
    v->revisions = ++s->revisions;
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
        s->untared_count = s->revised_count = s->emitted_count = 0; /* the truck has gone: its bill is closed */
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
    r_diag[6] = pow(u.tension_noise * fmax(fabs(u.tension), 1e5), 2) + bounce_variance(inst);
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
        s->swing_flags |= PASS_PARTIAL;
        reset_bank(inst, z, r_diag, s->bank_mode);
    } else if (s->bank_running && s->in_gap) {
        s->in_gap = false;
        s->resume = true; /* the next good sample restarts the filters */
    } else if (s->bank_running && s->resume) {
        resume_bank(inst, z, r_diag); /* from this measurement: the next sample predicts and updates */
    } else if (s->bank_running) {
        if (isfinite(v->rope_tension_bias_sigma)) {
            /* on one bridge the pin is good to what the drive check can vouch for: its sigma on top (an episode no
             * longer than a bridged fault, loadpin_gap, as a bridged one: a pin turning just then is not allowed for) */
            bool checked = v->loadpin_status == LOADPIN_ONE_BRIDGE && s->one_bridge_time > v->loadpin_gap;
            double check = checked ? fmin(drive_disagreement_sigma(inst), 1.0) : 0.0;
            s->bias_sum += u.method == METHOD_MOTOR_CURRENT ? 0.0 : hypot(v->rope_tension_bias_sigma, check);
            s->bias_count++;
        }
        if (u.method != METHOD_MOTOR_CURRENT) {
            s->noise_ratio_sum += pin_noise_ratio(v, u.tension_noise);
            s->noise_ratio_count++;
        }
        update_bank(inst, &u, z, r_diag, m, dt);
        s->hoist_friction_sum += hoist_friction_scale(inst) *
                                 fabs(friction(v->hoist_speed, v->hoist_coulomb, v->hoist_viscous, v->friction_speed));
        s->hoist_torque_sum += fabs(u.hoist);
        /* (a braked hoist's drive torque, the tension of a failed pin, is about 0: the floor keeps the ratio bounded) */
        double mean_tension = fmax(s->tension_mean, BOUNCE_TENSION_FLOOR);
        s->bounce_ratio_sum += fmin(1.0, bounce_variance(inst) / (mean_tension * mean_tension));
        s->bounce_ratio_count++;
    }
    if (s->bank_running) { /* how much of the bank's swing the load pin was out (held or bridged) */
        s->bank_samples++;
        if (s->pin_out) s->pin_out_samples++;
    }
    if (return_ended && s->bank_running && s->bank_mode == BANK_TARE) {
        s->bank_running = false;
        update_tare(inst);
    } else if (return_ended && v->tare_mode == TARE_OWN) { /* an empty swing the tare's bank never saw */
        s->tare_rejected++;
        s->tare_reject_reason = TARE_REJECT_NO_SAMPLE;
    }
    if (s->revised_count < s->untared_count && tared(inst)) revise_untared(inst);
    if (ended && s->bank_mode == BANK_PASS) latch_pass(inst);
    emit_revision(inst);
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

/* Samples one doStep may take (about 1 s of work here): a longer step is an error, not a hang. */
#define MAX_SAMPLES_PER_DOSTEP 1e4

FmuStatus model_step(Instance *inst, double t, double h)
{
    ModelState *s = &inst->d.s;
    double ts = inst->d.v.sample_period;
    if (!fmu_samples_bounded(inst, s->start_time, s->next_sample, ts, t + h, MAX_SAMPLES_PER_DOSTEP))
        return FMU_ERROR;
    while (s->start_time + (double)s->next_sample * ts <= t + h + 1e-9 * ts) {
        process_sample(inst, ts);
        s->next_sample++;
    }
    return FMU_OK;
}
