/* Small dense linear algebra for the estimator (row-major, sizes up to LINALG_MAX), no allocation.
 * The kernels are C99 inline definitions (linalg.c holds the one external definition of each), so a call with
 * constant sizes, as the estimator's are, compiles to unrolled code for those sizes. */
#ifndef LIB_LINALG_H
#define LIB_LINALG_H

#include <float.h>
#include <math.h>
#include <stdbool.h>
#include <string.h>

#include "fmi/fmu_defs.h"
#include "lib/lanes.h"

#define LINALG_MAX 8

/* Cholesky factor l (lower, row-major) of a symmetric positive definite a; log det a in logdet unless NULL;
 * false if a is not positive definite. */
FMU_INTERNAL inline bool mat_cholesky(int n, const double *a, double *l, double *logdet)
{
    double ld = 0.0, product = 1.0; /* log det = log of the pivots' product: one log, not n */
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < i; j++) {
            double s = a[i * n + j];
            for (int c = 0; c < j; c++) s -= l[i * n + c] * l[j * n + c];
            l[i * n + j] = s / l[j * n + j];
            l[j * n + i] = 0.0;
        }
        double s = a[i * n + i];
        for (int c = 0; c < i; c++) s -= l[i * n + c] * l[i * n + c];
        if (!(s > 0.0)) return false;
        l[i * n + i] = sqrt(s);
        product *= s;
        if (product < 1e-200 || product > 1e200) { /* kept in range */
            ld += log(product);
            product = 1.0;
        }
    }
    if (logdet) *logdet = ld + log(product);
    return true;
}

/* Solve l x = b for k right-hand sides (b and x n-by-k), l lower triangular (mat_cholesky's factor). */
FMU_INTERNAL inline void mat_forward_solve(int n, int k, const double *l, const double *b, double *x)
{
    for (int i = 0; i < n; i++) {
        double *xi = x + i * k, inverse = 1.0 / l[i * n + i];
        memcpy(xi, b + i * k, sizeof(double) * k);
        for (int j = 0; j < i; j++)
            for (int c = 0; c < k; c++) xi[c] -= l[i * n + j] * x[j * k + c];
        for (int c = 0; c < k; c++) xi[c] *= inverse;
    }
}

/* Solve a x = b for k right-hand sides (b and x n-by-k) from mat_cholesky's factor. */
FMU_INTERNAL inline void mat_cholesky_solve(int n, int k, const double *l, const double *b, double *x)
{
    mat_forward_solve(n, k, l, b, x);
    for (int i = n - 1; i >= 0; i--) {
        double *xi = x + i * k, inverse = 1.0 / l[i * n + i];
        for (int j = i + 1; j < n; j++)
            for (int c = 0; c < k; c++) xi[c] -= l[j * n + i] * x[j * k + c];
        for (int c = 0; c < k; c++) xi[c] *= inverse;
    }
}

/* The same kernels lane by lane (lib/lanes.h): every array [element][lane], each lane an independent problem with
 * the scalar kernel's operations in its order; the innermost loops run over the lanes and vectorise. (No const on
 * the Lanes arguments: C99 does not convert a pointer to an array to one to const elements implicitly.) */
#define EACH_LANE for (int lane = 0; lane < LANES; lane++)

/* c(n,p) = a(n,m) b(m,p) */
FMU_INTERNAL inline void lanes_mat_mul(int n, int m, int p, Lanes *a, Lanes *b, Lanes *restrict c)
{
    for (int i = 0; i < n; i++)
        for (int j = 0; j < p; j++) {
            double s[LANES] = {0};
            for (int k = 0; k < m; k++) EACH_LANE s[lane] += a[i * m + k][lane] * b[k * p + j][lane];
            EACH_LANE c[i * p + j][lane] = s[lane];
        }
}

/* c = a b^T for a product known to be symmetric (n-by-n; a and b n-by-m): the upper triangle, mirrored. */
FMU_INTERNAL inline void lanes_mat_mul_bt_symmetric(int n, int m, Lanes *restrict a, Lanes *restrict b, Lanes *restrict c)
{
    for (int i = 0; i < n; i++)
        for (int j = i; j < n; j++) {
            double s[LANES] = {0};
            for (int k = 0; k < m; k++) EACH_LANE s[lane] += a[i * m + k][lane] * b[j * m + k][lane];
            EACH_LANE c[i * n + j][lane] = c[j * n + i][lane] = s[lane];
        }
}

/* Cholesky factor l (lower, row-major) of a symmetric a and det a (the pivots' product) in det; where a lane's a
 * is not positive definite its pivot is NaN, and so is everything computed from its factor: the callers test the
 * results' finiteness, not each kernel's. */
FMU_INTERNAL inline void lanes_cholesky(int n, Lanes *restrict a, Lanes *restrict l, double *restrict det)
{
    EACH_LANE det[lane] = 1.0;
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < i; j++) {
            double s[LANES];
            EACH_LANE s[lane] = a[i * n + j][lane];
            for (int c = 0; c < j; c++) EACH_LANE s[lane] -= l[i * n + c][lane] * l[j * n + c][lane];
            EACH_LANE {
                l[i * n + j][lane] = s[lane] / l[j * n + j][lane];
                l[j * n + i][lane] = 0.0;
            }
        }
        double s[LANES];
        EACH_LANE s[lane] = a[i * n + i][lane];
        for (int c = 0; c < i; c++) EACH_LANE s[lane] -= l[i * n + c][lane] * l[i * n + c][lane];
        EACH_LANE {
            const double pivot = s[lane] > 0.0 ? s[lane] : NAN;
            l[i * n + i][lane] = sqrt(pivot);
            det[lane] *= pivot;
        }
    }
}

/* log det a from lanes_cholesky's factor and det: one log a lane, the pivots' logs where det is out of range. */
FMU_INTERNAL inline void lanes_log_det(int n, Lanes *restrict l, const double *restrict det, double *restrict logdet)
{
    EACH_LANE {
        if (det[lane] > 1e-300 && det[lane] < 1e300) {
            logdet[lane] = log(det[lane]);
        } else {
            logdet[lane] = 0.0;
            for (int i = 0; i < n; i++) logdet[lane] += 2.0 * log(l[i * n + i][lane]);
        }
    }
}

/* Solve l x = b for k right-hand sides (b and x n-by-k), l lower triangular (lanes_cholesky's factor). */
FMU_INTERNAL inline void lanes_forward_solve(int n, int k, Lanes *restrict l, Lanes *restrict b, Lanes *restrict x)
{
    for (int i = 0; i < n; i++) {
        double inverse[LANES];
        EACH_LANE inverse[lane] = 1.0 / l[i * n + i][lane];
        for (int c = 0; c < k; c++) {
            double s[LANES];
            EACH_LANE s[lane] = b[i * k + c][lane];
            for (int j = 0; j < i; j++) EACH_LANE s[lane] -= l[i * n + j][lane] * x[j * k + c][lane];
            EACH_LANE x[i * k + c][lane] = s[lane] * inverse[lane];
        }
    }
}

/* Solve a x = b for k right-hand sides (b and x n-by-k) from lanes_cholesky's factor. */
FMU_INTERNAL inline void lanes_cholesky_solve(int n, int k, Lanes *restrict l, Lanes *restrict b, Lanes *restrict x)
{
    lanes_forward_solve(n, k, l, b, x);
    for (int i = n - 1; i >= 0; i--) {
        double inverse[LANES];
        EACH_LANE inverse[lane] = 1.0 / l[i * n + i][lane];
        for (int c = 0; c < k; c++) {
            double s[LANES];
            EACH_LANE s[lane] = x[i * k + c][lane];
            for (int j = i + 1; j < n; j++) EACH_LANE s[lane] -= l[j * n + i][lane] * x[j * k + c][lane];
            EACH_LANE x[i * k + c][lane] = s[lane] * inverse[lane];
        }
    }
}

/* e = expm(dt F) for a second-order system in first-order form, F = [[0, I], [a, b]] (2m-by-2m, the state
 * (q, q'), a = d q''/dq, b = d q''/dq'), from its lower block row lower = [a b] (m-by-2m): the Taylor series to
 * the lowest degree K whose remainder bound nu^(K+1) / (K+1)! / (1 - nu / (K+2)) is below tol, nu the 1-norm
 * of dt F scaled by 2^-s to at most 1/2, summed by Horner with each product by dt F taken from its blocks
 * (2m^3 multiplications, not 8m^3), then squared s times. With f (2m, else NULL) also v = phi1(dt F) dt f =
 * sum_k dt^k F^(k-1) f / k!, the last column of expm(dt [[F, f], [0, 0]]): the step of the linear system
 * x' = F x + f from x = 0 over dt, at one term more (its series has one power of F fewer) and 2m^2 more
 * multiplications a term. The lanes share K and s, from the largest finite 1-norm among them (a lane's error
 * bound holds at a larger norm: its series is only summed further); a lane whose F or f is not finite gets
 * non-finite results. False if m is too large. */
FMU_INTERNAL inline bool lanes_expm_second_order(int m, Lanes *restrict lower, Lanes *restrict f, double dt, double tol,
                                    Lanes *restrict e, Lanes *restrict v)
{
    const int n = 2 * m, nn = n * n;
    if (n > LINALG_MAX) return false;
    double norms[LANES] = {0}; /* 1-norm of dt F: column j sums |lower[., j]|, plus the identity's 1 for j >= m */
    for (int j = 0; j < n; j++) {
        double s[LANES];
        EACH_LANE s[lane] = j >= m ? 1.0 : 0.0;
        for (int i = 0; i < m; i++) EACH_LANE s[lane] += fabs(lower[i * n + j][lane]);
        EACH_LANE norms[lane] = s[lane] * fabs(dt) > norms[lane] ? s[lane] * fabs(dt) : norms[lane];
    }
    double norm = 0.0;
    EACH_LANE if (norms[lane] <= DBL_MAX && norms[lane] > norm) norm = norms[lane];
    const int squarings = norm > 0.5 ? (int)ceil(log2(norm / 0.5)) : 0;
    const double h = ldexp(dt, -squarings), nu = ldexp(norm, -squarings);
    int degree = 1;
    for (double remainder = nu * nu / 2.0; degree < 30 && remainder / (1.0 - nu / (degree + 2)) > tol; degree++)
        remainder *= nu / (degree + 2);
    if (f) degree++;
    /* E = I + h F / K, then E = I + h F E / k for k = K-1 .. 1; with f, V = h f / K, then V = h (F V + f) / k */
    Lanes E[LINALG_MAX * LINALG_MAX], T[LINALG_MAX * LINALG_MAX], V[LINALG_MAX], W[LINALG_MAX];
    memset(E, 0, sizeof(Lanes) * nn);
    for (int i = 0; i < m; i++) {
        EACH_LANE E[i * n + m + i][lane] = h / degree;
        for (int j = 0; j < n; j++) EACH_LANE E[(m + i) * n + j][lane] = h / degree * lower[i * n + j][lane];
    }
    for (int i = 0; i < n; i++) EACH_LANE E[i * n + i][lane] += 1.0;
    if (f)
        for (int i = 0; i < n; i++) EACH_LANE V[i][lane] = h / degree * f[i][lane];
    for (int k = degree - 1; k >= 1; k--) {
        const double c = h / k;
        for (int i = 0; i < m; i++)
            for (int j = 0; j < n; j++) {
                double s[LANES] = {0};
                for (int l = 0; l < n; l++) EACH_LANE s[lane] += lower[i * n + l][lane] * E[l * n + j][lane];
                EACH_LANE {
                    T[i * n + j][lane] = c * E[(m + i) * n + j][lane];
                    T[(m + i) * n + j][lane] = c * s[lane];
                }
            }
        for (int i = 0; i < n; i++) EACH_LANE T[i * n + i][lane] += 1.0;
        if (f) {
            for (int i = 0; i < m; i++) {
                double s[LANES] = {0};
                for (int l = 0; l < n; l++) EACH_LANE s[lane] += lower[i * n + l][lane] * V[l][lane];
                EACH_LANE {
                    W[i][lane] = c * (V[m + i][lane] + f[i][lane]);
                    W[m + i][lane] = c * (s[lane] + f[m + i][lane]);
                }
            }
            memcpy(V, W, sizeof(Lanes) * n);
        }
        memcpy(E, T, sizeof(Lanes) * nn);
    }
    for (int s = 0; s < squarings; s++) { /* [[E, V], [0, 1]]^2 = [[E E, E V + V], [0, 1]] */
        if (f) {
            lanes_mat_mul(n, n, 1, E, V, W);
            for (int i = 0; i < n; i++) EACH_LANE V[i][lane] += W[i][lane];
        }
        lanes_mat_mul(n, n, n, E, E, T);
        memcpy(E, T, sizeof(Lanes) * nn);
    }
    memcpy(e, E, sizeof(Lanes) * nn);
    if (f) memcpy(v, V, sizeof(Lanes) * n);
    return true;
}


#endif
