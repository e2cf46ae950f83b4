#include "lib/linalg.h"

#include <math.h>
#include <string.h>

void mat_mul(int n, int m, int p, const double *a, const double *b, double *c)
{
    for (int i = 0; i < n; i++)
        for (int j = 0; j < p; j++) {
            double s = 0.0;
            for (int k = 0; k < m; k++) s += a[i * m + k] * b[k * p + j];
            c[i * p + j] = s;
        }
}

void mat_mul_bt(int n, int m, int p, const double *a, const double *b, double *c)
{
    for (int i = 0; i < n; i++)
        for (int j = 0; j < p; j++) {
            double s = 0.0;
            for (int k = 0; k < m; k++) s += a[i * m + k] * b[j * m + k];
            c[i * p + j] = s;
        }
}

bool mat_solve(int n, int k, const double *a, const double *b, double *x, double *logdet)
{
    double lu[LINALG_MAX * LINALG_MAX];
    int perm[LINALG_MAX];
    if (n > LINALG_MAX || k > LINALG_MAX) return false;
    memcpy(lu, a, sizeof(double) * n * n);
    double ld = 0.0;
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
        ld += log(fabs(lu[c * n + c]));
        for (int r = c + 1; r < n; r++) {
            double f = lu[r * n + c] / lu[c * n + c];
            lu[r * n + c] = f;
            for (int j = c + 1; j < n; j++) lu[r * n + j] -= f * lu[c * n + j];
        }
    }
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
    if (logdet) *logdet = ld;
    return true;
}

bool mat_expm(int n, const double *a, double *e)
{
    static const double b[14] = {64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                                 1187353796428800.0,  129060195264000.0,   10559470521600.0,
                                 670442572800.0,      33522128640.0,       1323241920.0,
                                 40840800.0,          960960.0,            16380.0,
                                 182.0,               1.0};
    if (n > LINALG_MAX) return false;
    double norm = 0.0; /* 1-norm */
    for (int j = 0; j < n; j++) {
        double s = 0.0;
        for (int i = 0; i < n; i++) s += fabs(a[i * n + j]);
        norm = fmax(norm, s);
    }
    if (!isfinite(norm)) return false;
    const double theta13 = 5.371920351148152;
    int squarings = norm > theta13 ? (int)ceil(log2(norm / theta13)) : 0;
    double scale = ldexp(1.0, -squarings);
    /* zero-initialised: GCC cannot see that only the n x n corner is read */
    double A[LINALG_MAX * LINALG_MAX] = {0}, A2[LINALG_MAX * LINALG_MAX] = {0}, A4[LINALG_MAX * LINALG_MAX] = {0},
           A6[LINALG_MAX * LINALG_MAX] = {0}, U[LINALG_MAX * LINALG_MAX] = {0}, V[LINALG_MAX * LINALG_MAX] = {0},
           T[LINALG_MAX * LINALG_MAX] = {0}, P[LINALG_MAX * LINALG_MAX] = {0}, Q[LINALG_MAX * LINALG_MAX] = {0};
    int nn = n * n;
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
    for (int i = 0; i < nn; i++) {
        P[i] = V[i] + U[i];
        Q[i] = V[i] - U[i];
    }
    if (!mat_solve(n, n, Q, P, e, NULL)) return false; /* e = (V - U)^-1 (V + U) */
    for (int s = 0; s < squarings; s++) {
        mat_mul(n, n, n, e, e, T);
        memcpy(e, T, sizeof(double) * nn);
    }
    return true;
}
