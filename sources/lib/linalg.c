#include "lib/linalg.h"

/* The external definitions of the header's inline kernels. */
FMU_INTERNAL extern inline void mat_mul(int n, int m, int p, const double *a, const double *b, double *c);
FMU_INTERNAL extern inline void mat_mul_bt(int n, int m, int p, const double *a, const double *b, double *c);
FMU_INTERNAL extern inline void mat_mul_bt_symmetric(int n, int m, const double *a, const double *b, double *c);
FMU_INTERNAL extern inline bool mat_lu(int n, const double *a, double *lu, int *perm, double *logdet);
FMU_INTERNAL extern inline void mat_lu_solve(int n, int k, const double *lu, const int *perm, const double *b, double *x);
FMU_INTERNAL extern inline bool mat_cholesky(int n, const double *a, double *l, double *logdet);
FMU_INTERNAL extern inline void mat_forward_solve(int n, int k, const double *l, const double *b, double *x);
FMU_INTERNAL extern inline void mat_cholesky_solve(int n, int k, const double *l, const double *b, double *x);
FMU_INTERNAL extern inline bool mat_expm(int n, const double *a, double *e);

bool mat_solve(int n, int k, const double *a, const double *b, double *x, double *logdet)
{
    double lu[LINALG_MAX * LINALG_MAX];
    int perm[LINALG_MAX];
    if (!mat_lu(n, a, lu, perm, logdet)) return false;
    mat_lu_solve(n, k, lu, perm, b, x);
    return true;
}
