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
    for (int col = 0; col < k; col++) {
        double y[LINALG_MAX];
        for (int i = 0; i < n; i++) {
            double s = b[perm[i] * k + col];
            for (int j = 0; j < i; j++) s -= lu[i * n + j] * y[j];
            y[i] = s;
        }
        for (int i = n - 1; i >= 0; i--) {
            double s = y[i];
            for (int j = i + 1; j < n; j++) s -= lu[i * n + j] * x[j * k + col];
            x[i * k + col] = s / lu[i * n + i];
        }
    }
}

/* Both in one: false if a is singular. */
FMU_INTERNAL bool mat_solve(int n, int k, const double *a, const double *b, double *x, double *logdet);
/* e = exp(a) for an n-by-n a (Higham 2005, as scipy.linalg.expm): the Pade approximant of the lowest degree
 * 3, 5, 7, 9 whose backward error bound holds at a's 1-norm, else degree 13 with scaling and squaring. */
FMU_INTERNAL bool mat_expm(int n, const double *a, double *e);

#endif
