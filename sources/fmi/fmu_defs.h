/* Definitions every C file of an FMU shares, before any model type: symbol visibility and M_PI. */
#ifndef FMU_DEFS_H
#define FMU_DEFS_H

#include <math.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif
#ifndef M_PI_2
#define M_PI_2 1.57079632679489661923
#endif

/* Only the FMI functions are exported; everything else is marked hidden explicitly, so the
 * binary exports nothing else even when built without -fvisibility=hidden. (A DLL exports only what is marked
 * dllexport: the FMI functions, by the FMI headers.) */
#ifndef FMU_INTERNAL /* a unit test may define it empty to reach the internals */
#if defined(__GNUC__) && !defined(_WIN32)
#define FMU_INTERNAL __attribute__((visibility("hidden")))
#else
#define FMU_INTERNAL
#endif
#endif
#if defined(__GNUC__)
#define FMU_PRINTF(a, b) __attribute__((format(printf, a, b)))
#else
#define FMU_PRINTF(a, b)
#endif

#endif
