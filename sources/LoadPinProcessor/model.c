/* LoadPinProcessor: from the profibus voltages Vm_x, Vm_y to rope tension and rope angle.
 *
 * Stage I    loop current i = Vm / R, classified by NAMUR NE 43; bridge output
 *            V = (i - i_min) / (i_max - i_min) * span_voltage / excitation  [V/V].
 * Stage II   solve Phi(P, beta) = V on the bilinear calibration table, seeded by the
 *            least-squares gains (P0 = |(Kx Vx, Ky Vy)|, beta0 = atan2(Ky Vy, Kx Vx)).
 * Stage III  alpha = 2 (beta - phi), phi = psi1 - psi2; wrap = pi - alpha; Tp = P / (2 cos(alpha/2)).
 * Filter     Kaiser-window FIR, one sample per sample_period: on Tp and alpha (filter_position 1, the
 *            report), or on the two bridge outputs before stages II and III (filter_position 2).
 *
 * The solvers work in scaled units: p = P / P_max and the residual in mV/V, so the Jacobian
 * entries are of order one and the report's singularity test |det J| < 1e-8 is meaningful.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmi/fmu_glue.h"
#include "model/calibration.h"

enum { STATUS_OK = 0, STATUS_OUT_OF_RANGE = 1, STATUS_LOOP_FAULT = 2, STATUS_NOT_CONVERGED = 3, STATUS_INVALID = 4 };
enum { LOOP_OK = 0, LOOP_BELOW = 1, LOOP_ABOVE = 2, LOOP_FAIL_LOW = 3, LOOP_FAIL_HIGH = 4, LOOP_NAN = 5 };
enum { SOLVER_ALGORITHM_1 = 1, SOLVER_PROJECTED_NEWTON = 2 };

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
    double p_scale;    /* [N]: P = p * p_scale */
    double lo[2], hi[2]; /* grid box in (p, beta) */
    double target[2];  /* measured bridge outputs [mV/V] */
} Problem;

/* Residual r = Phi(x) - V [mV/V] at x = (p, beta); optional Jacobian dr/dx. */
static void residual(const Problem *pb, const double x[2], double r[2], double jac[2][2])
{
    double value[2], grad[2][2];
    grid2_eval(pb->table, x[0] * pb->p_scale, x[1], value, jac ? grad : NULL);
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

/* Stages II and III: bridge outputs [V/V] to P, beta, Tp, alpha; returns the status. */
static int solve_force(Instance *inst, const double bridge[2], double result[4], int *iterations)
{
    const Variables *v = &inst->d.v;
    const ModelState *s = &inst->d.s;
    const Grid2 *g = &s->table;
    double px0 = s->gain[0] * bridge[0], py0 = s->gain[1] * bridge[1];
    double p0 = hypot(px0, py0), beta0 = atan2(py0, px0);
    if (p0 < v->min_pin_force || p0 > 1.2 * v->max_pin_force) return STATUS_OUT_OF_RANGE;
    Problem pb = {g, g->x[g->nx - 1], {g->x[0] / g->x[g->nx - 1], g->y[0]}, {1.0, g->y[g->ny - 1]},
                  {bridge[0] * RESIDUAL_SCALE, bridge[1] * RESIDUAL_SCALE}};
    /* The seed, pushed inside the grid by 2 % of its extent. */
    double x[2] = {p0 / pb.p_scale, beta0};
    for (int k = 0; k < 2; k++) {
        double margin = 0.02 * (pb.hi[k] - pb.lo[k]);
        x[k] = fmin(pb.hi[k] - margin, fmax(pb.lo[k] + margin, x[k]));
    }
    double tol = v->tolerance * RESIDUAL_SCALE;
    int status = v->solver == SOLVER_ALGORITHM_1 ? solve_algorithm_1(&pb, x, tol, v->max_iterations, iterations)
                                                 : solve_projected_newton(&pb, x, tol, v->max_iterations, iterations);
    double phi = v->psi1 - v->psi2;
    double p = x[0] * pb.p_scale, beta = x[1];
    double alpha = 2.0 * (beta - phi);
    double half_cos = cos(0.5 * alpha);
    if (status == STATUS_OK && !(half_cos > 0.05)) status = STATUS_OUT_OF_RANGE; /* alpha near 180 deg */
    if (status == STATUS_OK) {
        result[0] = p;
        result[1] = beta;
        result[2] = p / (2.0 * half_cos);
        result[3] = alpha;
    }
    return status;
}

/* One sample: stage I to III, then the filters. */
static void process_sample(Instance *inst)
{
    Variables *v = &inst->d.v;
    ModelState *s = &inst->d.s;
    double vm[2] = {v->Vm_x, v->Vm_y};
    int loop[2], status = STATUS_OK;
    double bridge[2];
    for (int k = 0; k < 2; k++) {
        double current = vm[k] / v->input_resistance;
        loop[k] = classify_current(current);
        bridge[k] = (current - v->current_min) / (v->current_max - v->current_min) * v->span_voltage / v->excitation;
        int channel_status = STATUS_OK;
        if (loop[k] == LOOP_NAN) channel_status = STATUS_INVALID;
        else if (loop[k] == LOOP_FAIL_LOW || loop[k] == LOOP_FAIL_HIGH) channel_status = STATUS_LOOP_FAULT;
        else if (loop[k] != LOOP_OK) channel_status = STATUS_OUT_OF_RANGE;
        /* Priority: invalid input, then loop fault, then out of range. */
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

    int iterations = 0;
    double result[4] = {0};
    if (status == STATUS_OK) status = solve_force(inst, bridge, result, &iterations);
    v->iterations = iterations;
    v->status = status;
    if (status == STATUS_OK) {
        memcpy(s->good, result, sizeof result);
        s->have_good = true;
    }
    /* On a fault every force output holds the last good value (zero before the first one). */
    v->pin_force = s->good[0];
    v->load_angle = s->good[1];
    v->rope_tension = s->good[2];
    v->rope_angle = s->good[3];
    v->wrap_angle = s->have_good ? M_PI - s->good[3] : 0.0;
    if (v->filter_position == 1) {
        v->rope_tension_filtered = fir_filter(&s->fir_tension, s->good[2]);
        v->rope_angle_filtered = fir_filter(&s->fir_angle, s->good[3]);
    } else {
        /* The last good bridge outputs are filtered, then solved again. */
        double filtered[2] = {fir_filter(&s->fir_bridge[0], s->good_bridge[0]),
                              fir_filter(&s->fir_bridge[1], s->good_bridge[1])};
        double again[4];
        int unused;
        if (solve_force(inst, filtered, again, &unused) == STATUS_OK) {
            s->good_filtered[0] = again[2];
            s->good_filtered[1] = again[3];
        }
        v->rope_tension_filtered = s->good_filtered[0];
        v->rope_angle_filtered = s->good_filtered[1];
    }
}

void model_reset(Instance *inst)
{
    memset(&inst->d.s, 0, sizeof inst->d.s);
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
    s->start_time = inst->d.time;
    s->next_sample = 1;
    process_sample(inst); /* the sample at the start time */
    return FMU_OK;
}

FmuStatus model_step(Instance *inst, double t, double h)
{
    ModelState *s = &inst->d.s;
    double ts = inst->d.v.sample_period;
    /* Every sample instant start_time + k ts in (t, t + h]; the inputs are held over the step. */
    while (s->start_time + (double)s->next_sample * ts <= t + h + 1e-9 * ts) {
        process_sample(inst);
        s->next_sample++;
    }
    return FMU_OK;
}
