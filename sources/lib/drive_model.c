#include "lib/drive_model.h"

#include <math.h>

#include "lib/hoist_torque_table.h"

double flux_constant(double torque_constant, double field, double knee, double rated_field)
{
    return torque_constant * tanh(field / knee) / tanh(rated_field / knee);
}

double hoist_table_torque(double armature, double field)
{
    const double *ia = HOIST_TABLE_ARMATURE, *f = HOIST_TABLE_FIELD;
    int na = HOIST_TABLE_N_ARMATURE, nf = HOIST_TABLE_N_FIELD;
    armature = fmin(fmax(armature, ia[0]), ia[na - 1]);
    field = fmin(fmax(field, f[0]), f[nf - 1]);
    int i = 0, j = 0;
    while (i < na - 2 && armature > ia[i + 1]) i++;
    while (j < nf - 2 && field > f[j + 1]) j++;
    double t = (armature - ia[i]) / (ia[i + 1] - ia[i]), u = (field - f[j]) / (f[j + 1] - f[j]);
    return (1 - t) * (1 - u) * HOIST_TABLE_TORQUE[j][i] + t * (1 - u) * HOIST_TABLE_TORQUE[j][i + 1] +
           (1 - t) * u * HOIST_TABLE_TORQUE[j + 1][i] + t * u * HOIST_TABLE_TORQUE[j + 1][i + 1];
}
