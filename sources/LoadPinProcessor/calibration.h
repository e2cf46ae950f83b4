/* Reading the load-pin calibration table (CSV) into the bilinear grid. */
#ifndef CALIBRATION_H
#define CALIBRATION_H

#include "fmi/fmu_glue.h"

/* Reads path; on success fills table (P [N] x beta [rad] -> Vx, Vy [V/V]) and returns true,
 * otherwise logs an error that names the file and line and returns false. */
FMU_INTERNAL bool calibration_load(const Instance *inst, const char *path, Grid2 *table);
FMU_INTERNAL double calibration_fit_cubic(Grid2 *table);

#endif
