/* The calibration CSV (lib/csv_table): '#' comment lines, the header
 *     beta_deg,load_N,direction,Vx_mV_per_V,Vy_mV_per_V
 * then one row per rig reading (direction "up" or "down"). Readings at the same (beta, load)
 * are averaged (up and down: the hysteresis averages out); every (beta, load) of the grid must
 * be present. Units at this edge are the rig's (deg, mV/V); the table is SI. */
#include "model/calibration.h"

#include <stdio.h>
#include <string.h>

#include "lib/csv_table.h"

#define HEADER "beta_deg,load_N,direction,Vx_mV_per_V,Vy_mV_per_V"

/* Inserts v into the sorted set a[0..*n) unless present (within tol); false when full. */
static bool insert_sorted(double *a, int *n, int max, double v, double tol)
{
    int i = 0;
    while (i < *n && a[i] < v - tol) i++;
    if (i < *n && fabs(a[i] - v) <= tol) return true;
    if (*n >= max) return false;
    memmove(a + i + 1, a + i, (size_t)(*n - i) * sizeof *a);
    a[i] = v;
    (*n)++;
    return true;
}

static int find(const double *a, int n, double v, double tol)
{
    for (int i = 0; i < n; i++)
        if (fabs(a[i] - v) <= tol) return i;
    return -1;
}

bool calibration_load(const Instance *inst, const char *path, Grid2 *table)
{
    static const double load_tol = 1e-6, beta_tol = 1e-9; /* [N], [deg] */
    CsvTable csv;
    char error[512];
    if (!csv_read(path, HEADER, &csv, error, sizeof error)) {
        fmu_error(inst, "calibration table %s", error);
        return false;
    }
    double loads[GRID_MAX_X], betas[GRID_MAX_Y];
    int n_loads = 0, n_betas = 0;
    for (int r = 0; r < csv.n_rows; r++) {
        double beta = csv.value[r][0], load = csv.value[r][1];
        if (load < 0.0) {
            fmu_error(inst, "%s:%d: negative load %g N.", path, csv.line[r], load);
            return false;
        }
        if (!insert_sorted(loads, &n_loads, GRID_MAX_X, load, load_tol) ||
            !insert_sorted(betas, &n_betas, GRID_MAX_Y, beta, beta_tol)) {
            fmu_error(inst, "%s:%d: more than %d loads or %d angles.", path, csv.line[r], GRID_MAX_X, GRID_MAX_Y);
            return false;
        }
    }
    if (n_loads < 2 || n_betas < 2) {
        fmu_error(inst, "%s: the grid needs at least 2 loads and 2 angles, found %d and %d.", path, n_loads, n_betas);
        return false;
    }
    int count[GRID_MAX_Y][GRID_MAX_X];
    memset(count, 0, sizeof count);
    memset(table, 0, sizeof *table);
    table->nx = n_loads;
    table->ny = n_betas;
    for (int i = 0; i < n_loads; i++) table->x[i] = loads[i];
    for (int j = 0; j < n_betas; j++) table->y[j] = betas[j] * M_PI / 180.0;
    for (int r = 0; r < csv.n_rows; r++) {
        int i = find(loads, n_loads, csv.value[r][1], load_tol), j = find(betas, n_betas, csv.value[r][0], beta_tol);
        table->f[0][j][i] += csv.value[r][3] * 1e-3;
        table->f[1][j][i] += csv.value[r][4] * 1e-3;
        count[j][i]++;
    }
    for (int j = 0; j < n_betas; j++)
        for (int i = 0; i < n_loads; i++) {
            if (count[j][i] == 0) {
                fmu_error(inst, "%s: no reading at beta %g deg, load %g N: the grid must be complete.", path, betas[j],
                          loads[i]);
                return false;
            }
            table->f[0][j][i] /= count[j][i];
            table->f[1][j][i] /= count[j][i];
        }
    return true;
}

/* Replaces each rotation's readings by its least-squares cubic in the load through zero,
 * V(L) = c1 s + c2 s^2 + c3 s^3 with s = L / L_max (the calibration equation of ISO 376, at most
 * third degree, here per rotation and bridge): the fit averages the rig's reading noise and
 * hysteresis, which interpolating the raw readings would keep. Returns the rms residual [V/V], or
 * a negative value when a rotation has fewer than 4 loads. */
double calibration_fit_cubic(Grid2 *table)
{
    if (table->nx < 4) return -1.0;
    double scale = table->x[table->nx - 1], sum_squares = 0.0;
    for (int k = 0; k < 2; k++)
        for (int j = 0; j < table->ny; j++) {
            double normal[3][3] = {{0}}, rhs[3] = {0};
            for (int i = 0; i < table->nx; i++) {
                double s = table->x[i] / scale, basis[3] = {s, s * s, s * s * s};
                for (int a = 0; a < 3; a++) {
                    rhs[a] += basis[a] * table->f[k][j][i];
                    for (int b = 0; b < 3; b++) normal[a][b] += basis[a] * basis[b];
                }
            }
            /* Gaussian elimination on the 3 x 3 normal equations (symmetric positive definite). */
            for (int a = 0; a < 3; a++)
                for (int r = a + 1; r < 3; r++) {
                    double factor = normal[r][a] / normal[a][a];
                    for (int b = a; b < 3; b++) normal[r][b] -= factor * normal[a][b];
                    rhs[r] -= factor * rhs[a];
                }
            double coefficient[3];
            for (int a = 2; a >= 0; a--) {
                double sum = rhs[a];
                for (int b = a + 1; b < 3; b++) sum -= normal[a][b] * coefficient[b];
                coefficient[a] = sum / normal[a][a];
            }
            for (int i = 0; i < table->nx; i++) {
                double s = table->x[i] / scale;
                double fitted = s * (coefficient[0] + s * (coefficient[1] + s * coefficient[2]));
                sum_squares += pow(fitted - table->f[k][j][i], 2);
                table->f[k][j][i] = fitted;
            }
        }
    return sqrt(sum_squares / (2.0 * table->nx * table->ny));
}
