#include "lib/bilinear.h"

#include <stddef.h>

/* Index of the cell [a[i], a[i+1]] holding v; the boundary cells take what lies outside. */
static int cell(const double *a, int n, double v)
{
    int lo = 0, hi = n - 2;
    if (v <= a[0]) return 0;
    if (v >= a[n - 1]) return n - 2;
    while (lo < hi) {
        int mid = (lo + hi + 1) / 2;
        if (a[mid] <= v) lo = mid;
        else hi = mid - 1;
    }
    return lo;
}

void grid2_eval(const Grid2 *g, double x, double y, double value[2], double grad[2][2])
{
    int i = cell(g->x, g->nx, x), j = cell(g->y, g->ny, y);
    double hx = g->x[i + 1] - g->x[i], hy = g->y[j + 1] - g->y[j];
    double t = (x - g->x[i]) / hx, u = (y - g->y[j]) / hy;
    for (int k = 0; k < 2; k++) {
        double f00 = g->f[k][j][i], f10 = g->f[k][j][i + 1];
        double f01 = g->f[k][j + 1][i], f11 = g->f[k][j + 1][i + 1];
        value[k] = (1 - t) * (1 - u) * f00 + t * (1 - u) * f10 + (1 - t) * u * f01 + t * u * f11;
        if (grad != NULL) {
            grad[k][0] = ((1 - u) * (f10 - f00) + u * (f11 - f01)) / hx;
            grad[k][1] = ((1 - t) * (f01 - f00) + t * (f11 - f10)) / hy;
        }
    }
}

/* Weights w[a] and their derivatives dw[a] of the cubic Lagrange polynomial through a[first..first+3] at v. */
static int lagrange4(const double *a, int n, double v, double w[4], double dw[4])
{
    int first = cell(a, n, v) - 1;
    if (first < 0) first = 0;
    if (first > n - 4) first = n - 4;
    const double *p = a + first;
    for (int k = 0; k < 4; k++) {
        double denominator = 1.0, value = 1.0, slope = 0.0;
        for (int m = 0; m < 4; m++) {
            if (m == k) continue;
            denominator *= p[k] - p[m];
            slope = slope * (v - p[m]) + value; /* d/dv of the running product */
            value *= v - p[m];
        }
        w[k] = value / denominator;
        dw[k] = slope / denominator;
    }
    return first;
}

void grid2_eval_cubic(const Grid2 *g, double x, double y, double value[2], double grad[2][2])
{
    double wx[4], dwx[4], wy[4], dwy[4];
    int i0 = lagrange4(g->x, g->nx, x, wx, dwx), j0 = lagrange4(g->y, g->ny, y, wy, dwy);
    for (int k = 0; k < 2; k++) {
        double f = 0.0, fx = 0.0, fy = 0.0;
        for (int b = 0; b < 4; b++)
            for (int a = 0; a < 4; a++) {
                double node = g->f[k][j0 + b][i0 + a];
                f += wy[b] * wx[a] * node;
                fx += wy[b] * dwx[a] * node;
                fy += dwy[b] * wx[a] * node;
            }
        value[k] = f;
        if (grad != NULL) {
            grad[k][0] = fx;
            grad[k][1] = fy;
        }
    }
}
