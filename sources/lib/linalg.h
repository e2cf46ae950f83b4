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

/* c = a b^T, b(p,m) */
inline void mat_mul_bt(int n, int m, int p, const double *a, const double *b, double *c)
{
    for (int i = 0; i < n; i++)
        for (int j = 0; j < p; j++) {
            double s = 0.0;
            for (int k = 0; k < m; k++) s += a[i * m + k] * b[j * m + k];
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

/* LU factors of a with partial pivoting (lu n-by-n, perm n); log|det a| in logdet unless NULL. */
inline bool mat_lu(int n, const double *a, double *lu, int *perm, double *logdet)
{
    if (n > LINALG_MAX) return false;
    memcpy(lu, a, sizeof(double) * n * n);
    for (int i = 0; i < n; i++) perm[i] = i;
    for (int c = 0; c < n; c++) {
        int pivot = c;
        for (int r = c + 1; r < n; r++)
            if (fabs(lu[r * n + c]) > fabs(lu[pivot * n + c])) pivot = r;
        if (!(fabs(lu[pivot * n + c]) > 0.0)) return false;
        if (pivot != c) {
            for (int j = 0; j < n; j++) {
                double t = lu[c * n + j];
                lu[c * n + j] = lu[pivot * n + j];
                lu[pivot * n + j] = t;
            }
            int t = perm[c];
            perm[c] = perm[pivot];
            perm[pivot] = t;
        }
        for (int r = c + 1; r < n; r++) {
            double f = lu[r * n + c] / lu[c * n + c];
            lu[r * n + c] = f;
            for (int j = c + 1; j < n; j++) lu[r * n + j] -= f * lu[c * n + j];
        }
    }
    if (logdet) {
        *logdet = 0.0;
        for (int c = 0; c < n; c++) *logdet += log(fabs(lu[c * n + c]));
    }
    return true;
}

/* Solve a x = b for k right-hand sides (b and x n-by-k) from mat_lu's factors. */
inline void mat_lu_solve(int n, int k, const double *lu, const int *perm, const double *b, double *x)
{
    /* row by row, every right-hand side at once: the inner loops run along contiguous rows */
    for (int i = 0; i < n; i++) {
        double *xi = x + i * k;
        memcpy(xi, b + perm[i] * k, sizeof(double) * k);
        for (int j = 0; j < i; j++)
            for (int c = 0; c < k; c++) xi[c] -= lu[i * n + j] * x[j * k + c];
    }
    for (int i = n - 1; i >= 0; i--) {
        double *xi = x + i * k, inverse = 1.0 / lu[i * n + i];
        for (int j = i + 1; j < n; j++)
            for (int c = 0; c < k; c++) xi[c] -= lu[i * n + j] * x[j * k + c];
        for (int c = 0; c < k; c++) xi[c] *= inverse;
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

/* Both in one: false if a is singular. */
FMU_INTERNAL bool mat_solve(int n, int k, const double *a, const double *b, double *x, double *logdet);
/* e = exp(a) for an n-by-n a (Higham 2005, as scipy.linalg.expm): the Pade approximant of the lowest degree
 * 3, 5, 7, 9 whose backward error bound holds at a's 1-norm, else degree 13 with scaling and squaring. */
inline bool mat_expm(int n, const double *a, double *e)
{
    /* Pade coefficients b_0..b_m, and the 1-norm up to which degree m is accurate to the unit roundoff */
    static const double pade3[] = {120.0, 60.0, 12.0, 1.0};
    static const double pade5[] = {30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0};
    static const double pade7[] = {17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0};
    static const double pade9[] = {17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0,
                                   2162160.0, 110880.0, 3960.0, 90.0, 1.0};
    static const double pade13[] = {64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                                    1187353796428800.0,  129060195264000.0,   10559470521600.0,
                                    670442572800.0,      33522128640.0,       1323241920.0,
                                    40840800.0,          960960.0,            16380.0,
                                    182.0,               1.0};
    static const double *const low_b[] = {pade3, pade5, pade7, pade9};
    static const int low_degree[] = {3, 5, 7, 9};
    static const double low_theta[] = {1.495585217958292e-2, 2.539398330063230e-1, 9.504178996162932e-1,
                                       2.097847961257068e0};
    const double theta13 = 5.371920351148152;
    if (n > LINALG_MAX) return false;
    double norm = 0.0; /* 1-norm */
    for (int j = 0; j < n; j++) {
        double s = 0.0;
        for (int i = 0; i < n; i++) s += fabs(a[i * n + j]);
        norm = fmax(norm, s);
    }
    if (!isfinite(norm)) return false;
    int nn = n * n;
    double A[LINALG_MAX * LINALG_MAX], pw[4][LINALG_MAX * LINALG_MAX], U[LINALG_MAX * LINALG_MAX],
           V[LINALG_MAX * LINALG_MAX], T[LINALG_MAX * LINALG_MAX], P[LINALG_MAX * LINALG_MAX], Q[LINALG_MAX * LINALG_MAX];
    double *A2 = pw[0], *A4 = pw[1], *A6 = pw[2];
    int squarings = 0;
    int low = -1;
    for (int d = 0; d < 4 && low < 0; d++)
        if (norm <= low_theta[d]) low = d;
    if (low >= 0) {
        /* U = A sum_odd b_k A^(k-1), V = sum_even b_k A^k over the powers A^2, A^4, ... the degree needs */
        const double *b = low_b[low];
        int half = low_degree[low] / 2; /* the powers A^2 .. A^(2 half) */
        memcpy(A, a, sizeof(double) * nn);
        mat_mul(n, n, n, A, A, pw[0]);
        for (int k = 1; k < half; k++) mat_mul(n, n, n, pw[k - 1], pw[0], pw[k]);
        for (int i = 0; i < nn; i++) {
            T[i] = 0.0;
            V[i] = 0.0;
            for (int k = 1; k <= half; k++) {
                T[i] += b[2 * k + 1] * pw[k - 1][i];
                V[i] += b[2 * k] * pw[k - 1][i];
            }
        }
        for (int i = 0; i < n; i++) {
            T[i * n + i] += b[1];
            V[i * n + i] += b[0];
        }
        mat_mul(n, n, n, A, T, U);
    } else {
        const double *b = pade13;
        squarings = norm > theta13 ? (int)ceil(log2(norm / theta13)) : 0;
        double scale = ldexp(1.0, -squarings);
        for (int i = 0; i < nn; i++) A[i] = a[i] * scale;
        mat_mul(n, n, n, A, A, A2);
        mat_mul(n, n, n, A2, A2, A4);
        mat_mul(n, n, n, A4, A2, A6);
        /* U = A [A6 (b13 A6 + b11 A4 + b9 A2) + b7 A6 + b5 A4 + b3 A2 + b1 I] */
        for (int i = 0; i < nn; i++) T[i] = b[13] * A6[i] + b[11] * A4[i] + b[9] * A2[i];
        mat_mul(n, n, n, A6, T, U);
        for (int i = 0; i < nn; i++) U[i] += b[7] * A6[i] + b[5] * A4[i] + b[3] * A2[i];
        for (int i = 0; i < n; i++) U[i * n + i] += b[1];
        mat_mul(n, n, n, A, U, T);
        memcpy(U, T, sizeof(double) * nn);
        /* V = A6 (b12 A6 + b10 A4 + b8 A2) + b6 A6 + b4 A4 + b2 A2 + b0 I */
        for (int i = 0; i < nn; i++) T[i] = b[12] * A6[i] + b[10] * A4[i] + b[8] * A2[i];
        mat_mul(n, n, n, A6, T, V);
        for (int i = 0; i < nn; i++) V[i] += b[6] * A6[i] + b[4] * A4[i] + b[2] * A2[i];
        for (int i = 0; i < n; i++) V[i * n + i] += b[0];
    }
    for (int i = 0; i < nn; i++) {
        P[i] = V[i] + U[i];
        Q[i] = V[i] - U[i];
    }
    double lu[LINALG_MAX * LINALG_MAX];
    int perm[LINALG_MAX];
    if (!mat_lu(n, Q, lu, perm, NULL)) return false;
    mat_lu_solve(n, n, lu, perm, P, e); /* e = (V - U)^-1 (V + U) */
    for (int s = 0; s < squarings; s++) {
        mat_mul(n, n, n, e, e, T);
        memcpy(e, T, sizeof(double) * nn);
    }
    return true;
}


#endif
