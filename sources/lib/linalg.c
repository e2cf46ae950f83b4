#include "lib/linalg.h"

/* The external definitions of the header's inline kernels. */
FMU_INTERNAL extern inline void mat_mul(int n, int m, int p, const double *a, const double *b, double *c);
FMU_INTERNAL extern inline void mat_mul_bt_symmetric(int n, int m, const double *a, const double *b, double *c);
FMU_INTERNAL extern inline bool mat_cholesky(int n, const double *a, double *l, double *logdet);
FMU_INTERNAL extern inline void mat_forward_solve(int n, int k, const double *l, const double *b, double *x);
FMU_INTERNAL extern inline void mat_cholesky_solve(int n, int k, const double *l, const double *b, double *x);
FMU_INTERNAL extern inline bool mat_expm_second_order(int m, const double *lower, const double *f, double dt, double tol,
                                                     double *e, double *v);
