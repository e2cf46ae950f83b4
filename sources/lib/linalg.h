/* Small dense linear algebra for the estimator (row-major, sizes up to LINALG_MAX), no allocation.
 * The kernels are C99 inline definitions (linalg.c holds the one external definition of each), so a call with
 * constant sizes, as the estimator's are, compiles to unrolled code for those sizes. */
#ifndef LIB_LINALG_H
#define LIB_LINALG_H

#include <math.h>
#include <stdbool.h>
#include <string.h>

#include "fmi/fmu_defs.h"

#define LINALG_MAX 8

/* c(n,p) = a(n,m) b(m,p) */
inline void mat_mul(int n, int m, int p, const double *a, const double *b, double *c)
{
    for (int i = 0; i < n; i++)
        for (int j = 0; j < p; j++) {
            double s = 0.0;
            for (int k = 0; k < m; k++) s += a[i * m + k] * b[k * p + j];
            c[i * p + j] = s;
        }
}

/* c = a b^T for a product known to be symmetric (n-by-n; a and b n-by-m): the upper triangle, mirrored. */
inline void mat_mul_bt_symmetric(int n, int m, const double *a, const double *b, double *c)
{
    for (int i = 0; i < n; i++)
        for (int j = i; j < n; j++) {
            double s = 0.0;
            for (int k = 0; k < m; k++) s += a[i * m + k] * b[j * m + k];
            c[i * n + j] = c[j * n + i] = s;
        }
}

/* Cholesky factor l (lower, row-major) of a symmetric positive definite a; log det a in logdet unless NULL;
 * false if a is not positive definite. */
inline bool mat_cholesky(int n, const double *a, double *l, double *logdet)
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
inline void mat_forward_solve(int n, int k, const double *l, const double *b, double *x)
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
inline void mat_cholesky_solve(int n, int k, const double *l, const double *b, double *x)
{
    mat_forward_solve(n, k, l, b, x);
    for (int i = n - 1; i >= 0; i--) {
        double *xi = x + i * k, inverse = 1.0 / l[i * n + i];
        for (int j = i + 1; j < n; j++)
            for (int c = 0; c < k; c++) xi[c] -= l[j * n + i] * x[j * k + c];
        for (int c = 0; c < k; c++) xi[c] *= inverse;
    }
}

/* e = expm(dt F) for a second-order system in first-order form, F = [[0, I], [a, b]] (2m-by-2m, the state
 * (q, q'), a = d q''/dq, b = d q''/dq'), from its lower block row lower = [a b] (m-by-2m): the Taylor series to
 * the lowest degree K whose remainder bound nu^(K+1) / (K+1)! / (1 - nu / (K+2)) is below tol, nu the 1-norm
 * of dt F scaled by 2^-s to at most 1/2, summed by Horner with each product by dt F taken from its blocks
 * (2m^3 multiplications, not 8m^3), then squared s times. With f (2m, else NULL) also v = phi1(dt F) dt f =
 * sum_k dt^k F^(k-1) f / k!, the last column of expm(dt [[F, f], [0, 0]]): the step of the linear system
 * x' = F x + f from x = 0 over dt, at one term more (its series has one power of F fewer) and 2m^2 more
 * multiplications a term. False if F or f is not finite. */
inline bool mat_expm_second_order(int m, const double *lower, const double *f, double dt, double tol, double *e,
                                  double *v)
{
    const int n = 2 * m, nn = n * n;
    if (n > LINALG_MAX) return false;
    double norm = 0.0; /* 1-norm of dt F: column j sums |lower[., j]|, plus the identity's 1 for j >= m */
    for (int j = 0; j < n; j++) {
        double s = j >= m ? 1.0 : 0.0;
        for (int i = 0; i < m; i++) s += fabs(lower[i * n + j]);
        norm = fmax(norm, s * fabs(dt));
    }
    if (!isfinite(norm)) return false;
    if (f)
        for (int i = 0; i < n; i++)
            if (!isfinite(f[i])) return false;
    const int squarings = norm > 0.5 ? (int)ceil(log2(norm / 0.5)) : 0;
    const double h = ldexp(dt, -squarings), nu = ldexp(norm, -squarings);
    int degree = 1;
    for (double remainder = nu * nu / 2.0; degree < 30 && remainder / (1.0 - nu / (degree + 2)) > tol; degree++)
        remainder *= nu / (degree + 2);
    if (f) degree++;
    /* E = I + h F / K, then E = I + h F E / k for k = K-1 .. 1; with f, V = h f / K, then V = h (F V + f) / k */
    double E[LINALG_MAX * LINALG_MAX], T[LINALG_MAX * LINALG_MAX], V[LINALG_MAX], W[LINALG_MAX];
    memset(E, 0, sizeof(double) * nn);
    for (int i = 0; i < m; i++) {
        E[i * n + m + i] = h / degree;
        for (int j = 0; j < n; j++) E[(m + i) * n + j] = h / degree * lower[i * n + j];
    }
    for (int i = 0; i < n; i++) E[i * n + i] += 1.0;
    if (f)
        for (int i = 0; i < n; i++) V[i] = h / degree * f[i];
    for (int k = degree - 1; k >= 1; k--) {
        const double c = h / k;
        for (int i = 0; i < m; i++)
            for (int j = 0; j < n; j++) {
                double s = 0.0;
                for (int l = 0; l < n; l++) s += lower[i * n + l] * E[l * n + j];
                T[i * n + j] = c * E[(m + i) * n + j];
                T[(m + i) * n + j] = c * s;
            }
        for (int i = 0; i < n; i++) T[i * n + i] += 1.0;
        if (f) {
            for (int i = 0; i < m; i++) {
                double s = 0.0;
                for (int l = 0; l < n; l++) s += lower[i * n + l] * V[l];
                W[i] = c * (V[m + i] + f[i]);
                W[m + i] = c * (s + f[m + i]);
            }
            memcpy(V, W, sizeof(double) * n);
        }
        memcpy(E, T, sizeof(double) * nn);
    }
    for (int s = 0; s < squarings; s++) { /* [[E, V], [0, 1]]^2 = [[E E, E V + V], [0, 1]] */
        if (f) {
            mat_mul(n, n, 1, E, V, W);
            for (int i = 0; i < n; i++) V[i] += W[i];
        }
        mat_mul(n, n, n, E, E, T);
        memcpy(E, T, sizeof(double) * nn);
    }
    memcpy(e, E, sizeof(double) * nn);
    if (f) memcpy(v, V, sizeof(double) * n);
    return true;
}


#endif
