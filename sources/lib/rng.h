/* Reproducible pseudo-random numbers: xoshiro256** seeded by splitmix64, Gaussian by Box-Muller.
 * The state is plain data so it lives inside an FMU state snapshot. */
#ifndef LIB_RNG_H
#define LIB_RNG_H

#include <stdint.h>

#include "fmi/fmu_defs.h"

typedef struct {
    uint64_t s[4];
} Rng;

FMU_INTERNAL void rng_seed(Rng *rng, uint64_t seed);
FMU_INTERNAL double rng_uniform(Rng *rng); /* in [0, 1) */
FMU_INTERNAL double rng_normal(Rng *rng);  /* zero mean, unit variance */

#endif
