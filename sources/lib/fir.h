/* Linear-phase FIR low-pass by the window method with a Kaiser window: the same taps as
 * scipy.signal.firwin(order + 1, cutoff, window=("kaiser", beta), fs=1/sample_period),
 * normalised to 0 dB at DC (so -6 dB at the cut-off). The filter starts from zero. */
#ifndef LIB_FIR_H
#define LIB_FIR_H

#include <stdbool.h>

#include "fmi/fmu_defs.h"

#define FIR_MAX_TAPS 65

typedef struct {
    int n_taps;
    double taps[FIR_MAX_TAPS];
    double history[FIR_MAX_TAPS]; /* ring buffer of past inputs */
    int head;
} Fir;

/* Returns false when the design is impossible (order, cut-off outside (0, fs/2), beta < 0). */
FMU_INTERNAL bool fir_design(Fir *fir, int order, double cutoff, double sample_period, double kaiser_beta);
FMU_INTERNAL double fir_filter(Fir *fir, double x);
FMU_INTERNAL double bessel_i0(double x);

#endif
