/* Interpolation of two surfaces on one non-uniform rectangular grid, with the analytic gradient:
 * bilinear on the cell (the report's), or the tensor product of cubic Lagrange polynomials through
 * the 4 x 4 nearest grid points (exact for surfaces cubic in each coordinate). Outside the grid the
 * boundary cell (bilinear) or the boundary polynomial (cubic) is extended. */
#ifndef LIB_BILINEAR_H
#define LIB_BILINEAR_H

#include "fmi/fmu_defs.h"

#define GRID_MAX_X 64
#define GRID_MAX_Y 32

typedef struct {
    int nx, ny;
    double x[GRID_MAX_X];                         /* strictly increasing */
    double y[GRID_MAX_Y];                         /* strictly increasing */
    double f[2][GRID_MAX_Y][GRID_MAX_X];          /* two surfaces, f[k][j][i] at (x[i], y[j]) */
} Grid2;

/* value[k] = f_k(x, y); gradient (optional): grad[k][0] = df_k/dx, grad[k][1] = df_k/dy. */
FMU_INTERNAL void grid2_eval(const Grid2 *g, double x, double y, double value[2], double grad[2][2]);
/* The same with the cubic tensor-product Lagrange interpolation (needs 4 points in each direction). */
FMU_INTERNAL void grid2_eval_cubic(const Grid2 *g, double x, double y, double value[2], double grad[2][2]);

#endif
