/* The estimator's data layout over its hypotheses: LANES filters computed together, every per-filter quantity an
 * array of LANES values (Lanes), indexed [element][lane]. Each kernel's innermost loop runs over the lanes with unit
 * stride and no dependence between them, so the compiler vectorises it for whatever vector width the build targets
 * (SSE2's 2 doubles on any x86-64, AVX's 4 or AVX-512's 8 where a build enables them), with each lane's result the
 * same IEEE operations in the same order as one filter's scalar code. 8: the widest of those, and a block's
 * per-filter terms (76 of them) stay within 5 kB. */
#ifndef LIB_LANES_H
#define LIB_LANES_H

#define LANES 8

typedef double Lanes[LANES];

#endif
