#include "lib/linalg.h"

/* The external definitions of the header's inline kernels. */
FMU_INTERNAL extern inline bool mat_cholesky(int n, const double *a, double *l, double *logdet);
FMU_INTERNAL extern inline void mat_forward_solve(int n, int k, const double *l, const double *b, double *x);
FMU_INTERNAL extern inline void mat_cholesky_solve(int n, int k, const double *l, const double *b, double *x);
FMU_INTERNAL extern inline void lanes_mat_mul(int n, int m, int p, Lanes *a, Lanes *b, Lanes *restrict c);
FMU_INTERNAL extern inline void lanes_mat_mul_bt_symmetric(int n, int m, Lanes *restrict a, Lanes *restrict b,
                                                           Lanes *restrict c);
FMU_INTERNAL extern inline void lanes_cholesky(int n, Lanes *restrict a, Lanes *restrict l, double *restrict det);
FMU_INTERNAL extern inline void lanes_log_det(int n, Lanes *restrict l, const double *restrict det,
                                              double *restrict logdet);
FMU_INTERNAL extern inline void lanes_forward_solve(int n, int k, Lanes *restrict l, Lanes *restrict b,
                                                    Lanes *restrict x);
FMU_INTERNAL extern inline void lanes_cholesky_solve(int n, int k, Lanes *restrict l, Lanes *restrict b,
                                                     Lanes *restrict x);
FMU_INTERNAL extern inline bool lanes_expm_second_order(int m, Lanes *restrict lower, Lanes *restrict f, double dt,
                                                       double tol, Lanes *restrict e, Lanes *restrict v);
