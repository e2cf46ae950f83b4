/* Force-included in every translation unit of a Linux x86_64 build (sources/CMakeLists.txt): the libm and libc
 * functions whose default symbol version is newer than glibc 2.17's bind to their original x86_64 versions
 * (GLIBC_2.2.5), so that the FMU loads on old distributions (RHEL 7/8, Ubuntu 18.04/20.04) as well as on the
 * build's. On the build's glibc the old versions are wrappers round the same implementations (they differ only in
 * how errors set errno, which the FMUs build with -fno-math-errno and never read), so its results are unchanged.
 * tests/test_fmi_glue.py checks every binary's version needs against GLIBC_2.17. */
#ifndef SHOVELSIM_GLIBC_COMPAT_H
#define SHOVELSIM_GLIBC_COMPAT_H
#if defined(__linux__) && defined(__x86_64__)
__asm__(".symver hypot,hypot@GLIBC_2.2.5");   /* 2.35: a new hypot */
__asm__(".symver exp,exp@GLIBC_2.2.5");       /* 2.29: new exp, log, log2, pow without the SVID wrappers */
__asm__(".symver log,log@GLIBC_2.2.5");
__asm__(".symver log2,log2@GLIBC_2.2.5");
__asm__(".symver pow,pow@GLIBC_2.2.5");
__asm__(".symver memcpy,memcpy@GLIBC_2.2.5"); /* 2.14: memcpy that may not overlap (the FMUs never overlap) */
#endif
#endif
