/* The DC motor torque models shared by the ShovelDrives (which apply them) and the
 * PayloadEstimator (which inverts the measured currents through them). */
#ifndef LIB_DRIVE_MODEL_H
#define LIB_DRIVE_MODEL_H

#include "fmi/fmu_defs.h"

/* K(i_f) = K tanh(i_f / knee) / tanh(i_f_rated / knee): the torque (and back-EMF) constant [N m/A]. */
FMU_INTERNAL double flux_constant(double torque_constant, double field, double knee, double rated_field);
/* One hoist motor's torque Th(i_a, i_f) [N m]: bilinear in the generated table, clamped to its range. */
FMU_INTERNAL double hoist_table_torque(double armature, double field);

#endif
