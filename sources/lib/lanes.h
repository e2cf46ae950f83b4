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

/* The bank's functions compiled twice, for the baseline (SSE2: any x86-64) and for AVX2 (4 doubles a vector, a third
 * fewer instructions), and the CPU's picked when the FMU is loaded (GCC's target_clones, an ELF ifunc): the shipped
 * FMU runs everywhere it did and uses the wider vectors where they exist, with no machine flag. AVX2 without FMA (no
 * compiler can fuse a multiply and an add it has no instruction for), so each lane performs the same IEEE operations
 * and the two give the same bits (tests/test_estimator.py). Elsewhere, or built with -DLANES_NO_DISPATCH, the one
 * baseline version. */
#if defined(__GNUC__) && (!defined(__clang__) || __clang_major__ >= 14) && defined(__x86_64__) && defined(__ELF__) && \
    !defined(LANES_NO_DISPATCH) /* GCC, or Clang 14 on, which has target_clones too */
#define LANES_DISPATCH __attribute__((target_clones("avx2", "default")))
#else
#define LANES_DISPATCH
#endif

#endif
