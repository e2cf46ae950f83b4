/* The calibration CSV: '#' comment lines, a header line
 *     beta_deg,load_N,direction,Vx_mV_per_V,Vy_mV_per_V
 * then one row per rig reading (direction "up" or "down"). Readings at the same (beta, load)
 * are averaged (up and down: the hysteresis averages out); every (beta, load) of the grid must
 * be present. Units at this edge are the rig's (deg, mV/V); the table is SI. */
#include "model/calibration.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define HEADER "beta_deg,load_N,direction,Vx_mV_per_V,Vy_mV_per_V"

typedef struct {
    double beta_deg, load, vx, vy;
} Row;

/* Parses one data line; returns 1 for a row, 0 for a comment/blank line, -1 for an error. */
static int parse_line(char *line, Row *row)
{
    char *p = line;
    while (*p == ' ' || *p == '\t') p++;
    if (*p == '#' || *p == '\0' || *p == '\n' || *p == '\r') return 0;
    char *end;
    errno = 0;
    row->beta_deg = strtod(p, &end);
    if (end == p || *end != ',') return -1;
    p = end + 1;
    row->load = strtod(p, &end);
    if (end == p || *end != ',') return -1;
    p = end + 1;
    if (strncmp(p, "up,", 3) == 0) p += 3;
    else if (strncmp(p, "down,", 5) == 0) p += 5;
    else return -1;
    row->vx = strtod(p, &end);
    if (end == p || *end != ',') return -1;
    p = end + 1;
    row->vy = strtod(p, &end);
    if (end == p) return -1;
    while (*end == ' ' || *end == '\r' || *end == '\n') end++;
    if (*end != '\0' || errno == ERANGE) return -1;
    if (!isfinite(row->beta_deg) || !isfinite(row->load) || !isfinite(row->vx) || !isfinite(row->vy)) return -1;
    return 1;
}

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
    FILE *file = fopen(path, "r");
    if (!file) {
        fmu_error(inst, "calibration table %s cannot be opened: %s.", path, strerror(errno));
        return false;
    }
    char line[512];
    int line_no = 0;
    bool header = false;
    double loads[GRID_MAX_X], betas[GRID_MAX_Y];
    int n_loads = 0, n_betas = 0;
    const double load_tol = 1e-6, beta_tol = 1e-9; /* [N], [deg] */
    bool ok = true;
    /* First pass: the grid. */
    while (ok && fgets(line, sizeof line, file)) {
        line_no++;
        if (!header) {
            char *p = line;
            while (*p == ' ') p++;
            if (*p == '#' || *p == '\n' || *p == '\r' || *p == '\0') continue;
            if (strncmp(p, HEADER, strlen(HEADER)) != 0) {
                fmu_error(inst, "%s:%d: expected the header '%s'.", path, line_no, HEADER);
                ok = false;
            }
            header = true;
            continue;
        }
        Row row;
        int r = parse_line(line, &row);
        if (r < 0) {
            fmu_error(inst, "%s:%d: not a row of 5 numbers and up/down: %.80s", path, line_no, line);
            ok = false;
        } else if (r > 0) {
            if (row.load < 0.0) {
                fmu_error(inst, "%s:%d: negative load %g N.", path, line_no, row.load);
                ok = false;
            } else if (!insert_sorted(loads, &n_loads, GRID_MAX_X, row.load, load_tol) ||
                       !insert_sorted(betas, &n_betas, GRID_MAX_Y, row.beta_deg, beta_tol)) {
                fmu_error(inst, "%s:%d: more than %d loads or %d angles.", path, line_no, GRID_MAX_X, GRID_MAX_Y);
                ok = false;
            }
        }
    }
    if (ok && !header) {
        fmu_error(inst, "%s: no header line '%s'.", path, HEADER);
        ok = false;
    }
    if (ok && (n_loads < 2 || n_betas < 2)) {
        fmu_error(inst, "%s: the grid needs at least 2 loads and 2 angles, found %d and %d.", path, n_loads, n_betas);
        ok = false;
    }
    /* Second pass: average the readings at each grid point. */
    int count[GRID_MAX_Y][GRID_MAX_X];
    memset(count, 0, sizeof count);
    if (ok) {
        memset(table, 0, sizeof *table);
        table->nx = n_loads;
        table->ny = n_betas;
        for (int i = 0; i < n_loads; i++) table->x[i] = loads[i];
        for (int j = 0; j < n_betas; j++) table->y[j] = betas[j] * M_PI / 180.0;
        rewind(file);
        header = false;
        while (fgets(line, sizeof line, file)) {
            Row row;
            char *p = line;
            while (*p == ' ') p++;
            if (!header) {
                if (*p != '#' && *p != '\n' && *p != '\r' && *p != '\0') header = true;
                continue;
            }
            if (parse_line(line, &row) <= 0) continue;
            int i = find(loads, n_loads, row.load, load_tol), j = find(betas, n_betas, row.beta_deg, beta_tol);
            table->f[0][j][i] += row.vx * 1e-3;
            table->f[1][j][i] += row.vy * 1e-3;
            count[j][i]++;
        }
        for (int j = 0; ok && j < n_betas; j++)
            for (int i = 0; ok && i < n_loads; i++) {
                if (count[j][i] == 0) {
                    fmu_error(inst, "%s: no reading at beta %g deg, load %g N: the grid must be complete.", path,
                              betas[j], loads[i]);
                    ok = false;
                    break;
                }
                table->f[0][j][i] /= count[j][i];
                table->f[1][j][i] /= count[j][i];
            }
    }
    fclose(file);
    return ok;
}
