/* Small dense linear algebra for the estimator (row-major, sizes up to LINALG_MAX), no allocation. */
#ifndef LIB_LINALG_H
#define LIB_LINALG_H

#include <stdbool.h>

#include "fmi/fmu_defs.h"

#define LINALG_MAX 8

FMU_INTERNAL void mat_mul(int n, int m, int p, const double *a, const double *b, double *c); /* c(n,p) = a(n,m) b(m,p) */
FMU_INTERNAL void mat_mul_bt(int n, int m, int p, const double *a, const double *b, double *c); /* c = a b^T, b(p,m) */
/* Solve a x = b for k right-hand sides (b and x n-by-k) by LU with partial pivoting; log|det a| in logdet. */
FMU_INTERNAL bool mat_solve(int n, int k, const double *a, const double *b, double *x, double *logdet);
/* e = exp(a dt) for an n-by-n a: scaling and squaring with a degree-13 Pade approximant (Higham 2005). */
FMU_INTERNAL bool mat_expm(int n, const double *a, double *e);

#endif
